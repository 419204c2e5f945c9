//! `pendulum-container`: several nodes in one process (see the crate doc).

use clap::Parser;
use pendulum_container::{parse_nodes, split};
use pendulum_ros::cli::{RosArgs, RtArgs};
use pendulum_runtime::{Lockstep, RunEnd};

/// Runs several pendulum nodes in one process: `pendulum-container [OPTIONS] :: KIND ARGS...
/// :: KIND ARGS...`, KIND one of sim, estimator, controller, tf, each with the arguments of its
/// own binary. On DDS by default (messages between them handed over in process, and
/// published); with --lockstep in one thread on the simulator's clock, without DDS.
#[derive(Parser, Debug)]
#[command(name = "pendulum-container", version)]
struct Cli {
    /// Run the nodes in lockstep in one thread, on the simulator's /clock, without DDS.
    #[arg(long)]
    lockstep: bool,
    /// Lockstep: stop when the clock passes this many seconds (default: when a node ends
    /// the run).
    #[arg(long, value_parser = pendulum_runtime::cli::positive)]
    until: Option<f64>,
    #[command(flatten)]
    ros: RosArgs,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (own, nodes) = split(&argv);
    let cli = Cli::parse_from(std::iter::once("pendulum-container".to_string()).chain(own));
    if cli.lockstep {
        pendulum_ros::logging::init("pendulum-container");
        return match lockstep(&cli, &nodes) {
            Ok(code) => std::process::ExitCode::from(code.clamp(0, 255) as u8),
            Err(e) => {
                log::error!("{e:#}");
                std::process::ExitCode::FAILURE
            }
        };
    }
    pendulum_ros::exec::run_main("pendulum-container", || {
        Ok((parse_nodes(&nodes)?, cli.ros.exec_options(cli.rt.setup())))
    })
}

fn lockstep(cli: &Cli, nodes: &[(String, Vec<String>)]) -> anyhow::Result<i32> {
    let launches = parse_nodes(nodes)?;
    let mut ls = Lockstep::new();
    for l in launches {
        log::info!("{}: {} (lockstep)", l.node.name(), l.summary);
        ls.add_boxed(l.node);
    }
    let until = cli.until.map(pendulum_msgs::Time::from_secs_f64);
    let end = ls.run(until, None)?;
    ls.stop();
    log::info!(
        "lockstep run ended at {:.3} s: {end:?}",
        ls.now().as_secs_f64()
    );
    Ok(match end {
        RunEnd::Finished { finish, .. } => finish.code,
        _ => 0,
    })
}
