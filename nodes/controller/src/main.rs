//! `pendulum-controller`: LQ balancing (`--mode balance`) or the 2-DOF swing-up
//! (`--mode swingup`) as a ROS 2 node (see the crate doc for topics).

use clap::Parser;
use pendulum_controller::cli::{launch, ControllerArgs};
use pendulum_ros::cli::{RosArgs, RtArgs};

/// LQ balance or 2-DOF swing-up. Nothing moves until started: `start` (or
/// `start-feedforward`, swing-up only) on /<ns>/controller/command (std_msgs/String), or
/// --autostart; `stop` brakes to a safe stop, `reset` returns to idle.
#[derive(Parser, Debug)]
#[command(name = "pendulum-controller", version)]
struct Cli {
    #[command(flatten)]
    controller: ControllerArgs,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-controller", |c: Cli| {
        Ok((
            vec![launch(&c.controller)?],
            c.ros.exec_options(c.rt.setup()),
        ))
    })
}
