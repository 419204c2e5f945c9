//! `pendulum-recorder`: records the rig's topics to MCAP (see the crate doc for the topics
//! and what the file holds).

use clap::Parser;
use pendulum_recorder::cli::{launch, RecorderArgs};
use pendulum_ros::exec::ExecOptions;
use pendulum_runtime::rt::RtSetup;

/// Records the rig's topics to an MCAP file that ROS 2 tools read (rosbag2's ros2 profile:
/// schemas, CDR messages, QoS metadata), until SIGINT/SIGTERM or --duration; then prints the
/// per-topic message, gap and duplicate counts.
#[derive(Parser, Debug)]
#[command(name = "pendulum-recorder", version)]
struct Cli {
    #[command(flatten)]
    recorder: RecorderArgs,
    /// SCHED_FIFO priority of the reception (its executor and DDS threads), when permitted:
    /// above normal work, below the loop's (the launch scripts ask for 10 beside loops at
    /// 50); 0: normal scheduling. The file I/O runs on a writer thread at normal scheduling
    /// in either case.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(i32).range(0..=99))]
    rt_priority: i32,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main("pendulum-recorder", |c: Cli| {
        // The writer thread starts here, before the real-time setup: it keeps normal
        // scheduling.
        let node = launch(&c.recorder)?;
        let rt = RtSetup {
            fifo_priority: (c.rt_priority > 0).then_some(c.rt_priority),
            ..RtSetup::off()
        };
        Ok((
            vec![node],
            ExecOptions {
                rt,
                ..ExecOptions::default()
            },
        ))
    })
}
