//! `pendulum-recorder`: records the rig's topics to MCAP (see the crate doc for the topics
//! and what the file holds).

use clap::Parser;
use pendulum_recorder::cli::{launch, RecorderArgs};

/// Records the rig's topics to an MCAP file that ROS 2 tools read (rosbag2's ros2 profile:
/// schemas, CDR messages, QoS metadata), until SIGINT/SIGTERM or --duration; then prints the
/// per-topic message, gap and duplicate counts.
#[derive(Parser, Debug)]
#[command(name = "pendulum-recorder", version)]
struct Cli {
    #[command(flatten)]
    recorder: RecorderArgs,
}

fn main() -> std::process::ExitCode {
    // Not a loop node: normal scheduling, so that chunk compression never competes with the
    // control loop.
    pendulum_ros::exec::main("pendulum-recorder", |c: Cli| {
        Ok((vec![launch(&c.recorder)?], Default::default()))
    })
}
