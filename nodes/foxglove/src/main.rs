//! `pendulum-foxglove`: the rig's topics live to the Foxglove app (see the crate doc).

use clap::Parser;
use pendulum_foxglove::cli::{launch, LiveArgs};
use pendulum_ros::cli::RosArgs;
use pendulum_runtime::rt::RtSetup;

/// Forwards the rig's topics live to the Foxglove app over the Foxglove WebSocket protocol
/// (ros2msg schemas, CDR): in the app, Open connection → Foxglove WebSocket →
/// ws://localhost:8765.
#[derive(Parser, Debug)]
#[command(name = "pendulum-foxglove", version)]
struct Cli {
    #[command(flatten)]
    live: LiveArgs,
    #[command(flatten)]
    ros: RosArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-foxglove", |c: Cli| {
        // Not a loop node: normal scheduling.
        Ok((vec![launch(&c.live)?], c.ros.exec_options(RtSetup::off())))
    })
}
