//! `pendulum-estimator`: `rcp/sample` → `joint_states` (see the crate doc).

use clap::Parser;
use pendulum_estimator::cli::{launch, EstimatorArgs};
use pendulum_ros::cli::{RosArgs, RtArgs};

/// Encoder counts to joint states: rcp/sample in, joint_states out.
#[derive(Parser, Debug)]
#[command(name = "pendulum-estimator", version)]
struct Cli {
    #[command(flatten)]
    estimator: EstimatorArgs,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-estimator", |c: Cli| {
        Ok((
            vec![launch(&c.estimator)?],
            c.ros.exec_options(c.rt.setup()),
        ))
    })
}
