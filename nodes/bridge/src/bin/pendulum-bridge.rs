//! `pendulum-bridge`: the LW-RCP02 unit on ROS 2 (see the crate doc for topics, diagnostics
//! and the two modes): the bridge node on the DDS executor, its link on one descriptor.

use clap::Parser;
use pendulum_bridge::cli::{launch, BridgeArgs};
use pendulum_bridge::transport::BridgeLink;
use pendulum_ros::cli::RtArgs;
use pendulum_ros::exec::{ExecOptions, Setup};

/// The LW-RCP02 unit on ROS 2: its samples on rcp/sample, rcp/command to the unit through the
/// host-side cart drive (or passed through, per the config), /diagnostics. Reconnects when the
/// unit goes away.
#[derive(Parser, Debug)]
#[command(name = "pendulum-bridge", version)]
struct Cli {
    #[command(flatten)]
    bridge: BridgeArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    pendulum_ros::exec::main_with("pendulum-bridge", |c: Cli| {
        let launch = launch(&c.bridge)?;
        let (fd, on_readable, after_each) = BridgeLink::new(&c.bridge.link())?.into_hooks();
        let opts = ExecOptions {
            rt: c.rt.setup(),
            ..ExecOptions::default()
        };
        let setup: Setup = Box::new(move |e| {
            let h = e.add_launch(launch);
            e.add_fd(h, fd, on_readable);
            e.after_each(h, after_each);
            Ok(())
        });
        Ok((opts, setup))
    })
}
