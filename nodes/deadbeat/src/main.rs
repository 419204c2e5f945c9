//! `pendulum-deadbeat`: the rotary pendulum's controller node (see the crate doc for its
//! topics).

use clap::Parser;
use pendulum_deadbeat::cli::{launch, DeadbeatArgs};
use pendulum_ros::cli::{RosArgs, RtArgs};

/// The rotary pendulum's controller: energy swing-up, catch, and balance by the
/// shrinking-horizon continuous-time deadbeat controller (or LQR). One rcp/command and one
/// deadbeat/signals message per joint state.
#[derive(Parser, Debug)]
#[command(name = "pendulum-deadbeat", version)]
struct Cli {
    #[command(flatten)]
    deadbeat: DeadbeatArgs,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-deadbeat", |c: Cli| {
        Ok((vec![launch(&c.deadbeat)?], c.ros.exec_options(c.rt.setup())))
    })
}
