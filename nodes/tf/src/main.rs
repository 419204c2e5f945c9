//! `pendulum-tf`: `joint_states` → `/tf`, the URDF on `robot_description` (see the crate doc).

use clap::Parser;
use pendulum_ros::cli::{RosArgs, RtArgs};
use pendulum_tf::cli::{launch, TfArgs};

/// Joint states to /tf (estimate and true state), the rig's URDF latched on robot_description.
#[derive(Parser, Debug)]
#[command(name = "pendulum-tf", version)]
struct Cli {
    #[command(flatten)]
    tf: TfArgs,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-tf", |c: Cli| {
        Ok((vec![launch(&c.tf)?], c.ros.exec_options(c.rt.setup())))
    })
}
