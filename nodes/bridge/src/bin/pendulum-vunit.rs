//! `pendulum-vunit`: a virtual LW-RCP02 that speaks protocol version 1 on a pseudo-terminal
//! (like the unit's USB CDC port) or on UDP (see `pendulum_bridge::vunit`). Not a ROS node:
//! this main owns the clock and paces the unit's ticks on it.

use std::time::Duration;

use clap::Parser;
use pendulum_bridge::cli::VunitArgs;
use pendulum_bridge::transport::{wait_readable, UnitLink};
use pendulum_ros::clock::monotonic_ns;
use pendulum_ros::{cli::RtArgs, shutdown::Shutdown};

/// A virtual LW-RCP02 on a pty (the default; like the unit's USB CDC port) or UDP: the plant
/// with the BLDC drive chain, the unit's clock and latching watchdog. Prints the tick lateness
/// and the unit-measured sample->command times (p50, p99, p99.9, max) at exit.
#[derive(Parser, Debug)]
#[command(name = "pendulum-vunit", version)]
struct Cli {
    #[command(flatten)]
    unit: VunitArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn run(c: Cli) -> anyhow::Result<()> {
    // First: the loop's priority, locked memory and idle-latency request.
    let rt = c.rt.setup().apply();
    let shutdown = Shutdown::install()?;
    let mut link = UnitLink::open(&c.unit.link())?;
    log::info!("{}", link.describe());
    let (mut unit, what) = c.unit.unit(link.framing(), monotonic_ns())?;
    log::info!("{what}; {rt}");
    let mut buf = vec![0u8; 4096];
    while !shutdown.requested() && !unit.finished() {
        let now = monotonic_ns();
        let wait = unit.next_tick_ns() - now;
        if wait <= 0 {
            unit.tick(now);
        } else if wait_readable(link.fd(), Duration::from_nanos(wait as u64))? {
            link.receive(&mut unit, monotonic_ns(), &mut buf)?;
        }
        unit.flush(|b| link.send(b));
    }
    unit.log_summary();
    Ok(())
}

fn main() -> std::process::ExitCode {
    pendulum_ros::logging::init("pendulum-vunit");
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            log::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
