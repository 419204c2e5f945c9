//! `pendulum-sim`: the plant simulator as a ROS 2 node (see the crate doc for topics and
//! semantics).

use clap::Parser;
use pendulum_ros::cli::{RosArgs, RtArgs};
use pendulum_sim::cli::{launch, SimArgs};

/// The rig's physics playing the I/O unit: one RcpSample per tick, commands applied at the
/// next tick.
#[derive(Parser, Debug)]
#[command(name = "pendulum-sim", version)]
struct Cli {
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-sim", |c: Cli| {
        let opts = c.ros.exec_options(c.rt.setup());
        Ok((vec![launch(&c.sim)?], opts))
    })
}
