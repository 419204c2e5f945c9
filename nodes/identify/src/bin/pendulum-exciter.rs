//! `pendulum-exciter`: drives the cart for identification experiments (see the crate doc for
//! its topics).

use clap::Parser;
use pendulum_identify::cli::{launch_exciter, ExciterArgs};
use pendulum_ros::cli::{RosArgs, RtArgs};

/// Drives the cart for identification experiments: answers every rcp/sample with one armed
/// rcp/command, the cart acceleration of the chosen signal.
#[derive(Parser, Debug)]
#[command(name = "pendulum-exciter", version)]
struct Cli {
    #[command(flatten)]
    exciter: ExciterArgs,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-exciter", |c: Cli| {
        Ok((
            vec![launch_exciter(&c.exciter)?],
            c.ros.exec_options(c.rt.setup()),
        ))
    })
}
