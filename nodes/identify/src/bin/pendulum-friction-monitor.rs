//! `pendulum-friction-monitor`: online tracking of the joint frictions (see the crate doc for
//! its topics).

use clap::Parser;
use pendulum_identify::cli::{launch_friction_monitor, FrictionMonitorArgs};

/// Tracks the joint friction coefficients online during any run from the unit's encoder
/// samples and the commands applied, and publishes them on /diagnostics after every window.
#[derive(Parser, Debug)]
#[command(name = "pendulum-friction-monitor", version)]
struct Cli {
    #[command(flatten)]
    monitor: FrictionMonitorArgs,
}

fn main() -> std::process::ExitCode {
    // Not in the loop: normal scheduling.
    pendulum_ros::exec::main("pendulum-friction-monitor", |c: Cli| {
        Ok((
            vec![launch_friction_monitor(&c.monitor)?],
            Default::default(),
        ))
    })
}
