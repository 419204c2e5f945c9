//! # pendulum_container — several nodes in one process
//!
//! `pendulum-container` runs the nodes named on its command line in one process, each with
//! the arguments its own binary takes, separated by `::`:
//!
//! ```text
//! pendulum-container [OPTIONS] :: estimator --rig R.yaml :: controller --rig R.yaml --autostart balance
//! ```
//!
//! - On DDS (default), as a ROS 2 component container: each node is its own ROS 2 node on
//!   one participant; messages between them are handed over in process (no serialisation, no
//!   DDS hop) and still published for everyone else.
//! - With `--lockstep`, on the one-process lockstep executor: no DDS at all, the clock is the
//!   simulator's `/clock`, and a run is deterministic (the same node set over DDS in lockstep
//!   gives the same messages).
//!
//! The kinds are [`KINDS`]. The executor is one thread, so a node's handler holds up the
//! others of its container while it runs: a `planner` solving a plan (seconds) stalls the
//! loop nodes beside it on DDS; put it with nodes that can wait (the recorder, the tf
//! publisher) or in its own process. In lockstep the simulated clock stands still meanwhile.
//!
//! This library parses the node chunks ([`parse_nodes`]); the binary runs them.

use anyhow::{bail, Context as _};
use clap::Parser;
use pendulum_runtime::Launch;

/// The node kinds the container can run, as named on its command line.
pub const KINDS: &[&str] = &[
    "sim",
    "estimator",
    "controller",
    "tf",
    "recorder",
    "planner",
    "deadbeat",
    "exciter",
    "friction-monitor",
    "live-view",
];

#[derive(Parser)]
#[command(no_binary_name = true)]
struct SimCli {
    #[command(flatten)]
    a: pendulum_sim::cli::SimArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct EstimatorCli {
    #[command(flatten)]
    a: pendulum_estimator::cli::EstimatorArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct ControllerCli {
    #[command(flatten)]
    a: pendulum_controller::cli::ControllerArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct RecorderCli {
    #[command(flatten)]
    a: pendulum_recorder::cli::RecorderArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct TfCli {
    #[command(flatten)]
    a: pendulum_tf::cli::TfArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct PlannerCli {
    #[command(flatten)]
    a: pendulum_planner::cli::PlannerArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct DeadbeatCli {
    #[command(flatten)]
    a: pendulum_deadbeat::cli::DeadbeatArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct ExciterCli {
    #[command(flatten)]
    a: pendulum_identify::cli::ExciterArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct FrictionMonitorCli {
    #[command(flatten)]
    a: pendulum_identify::cli::FrictionMonitorArgs,
}

#[derive(Parser)]
#[command(no_binary_name = true)]
struct LiveCli {
    #[command(flatten)]
    a: pendulum_foxglove::cli::LiveArgs,
}

/// One node from its kind and arguments (what its own binary takes, without the real-time
/// and ROS options, which the container sets for all).
pub fn launch(kind: &str, args: &[String]) -> anyhow::Result<Launch> {
    let ctx = || format!("{kind} {}", args.join(" "));
    match kind {
        "sim" => pendulum_sim::cli::launch(&SimCli::try_parse_from(args).with_context(ctx)?.a),
        "estimator" => pendulum_estimator::cli::launch(
            &EstimatorCli::try_parse_from(args).with_context(ctx)?.a,
        ),
        "controller" => pendulum_controller::cli::launch(
            &ControllerCli::try_parse_from(args).with_context(ctx)?.a,
        ),
        "tf" => pendulum_tf::cli::launch(&TfCli::try_parse_from(args).with_context(ctx)?.a),
        "recorder" => {
            pendulum_recorder::cli::launch(&RecorderCli::try_parse_from(args).with_context(ctx)?.a)
        }
        "planner" => {
            pendulum_planner::cli::launch(&PlannerCli::try_parse_from(args).with_context(ctx)?.a)
        }
        "deadbeat" => {
            pendulum_deadbeat::cli::launch(&DeadbeatCli::try_parse_from(args).with_context(ctx)?.a)
        }
        "exciter" => pendulum_identify::cli::launch_exciter(
            &ExciterCli::try_parse_from(args).with_context(ctx)?.a,
        ),
        "live-view" => {
            pendulum_foxglove::cli::launch(&LiveCli::try_parse_from(args).with_context(ctx)?.a)
        }
        "friction-monitor" => pendulum_identify::cli::launch_friction_monitor(
            &FrictionMonitorCli::try_parse_from(args)
                .with_context(ctx)?
                .a,
        ),
        other => bail!("unknown node kind {other:?} (known: {})", KINDS.join(", ")),
    }
}

/// Splits a command line at `::`: the container's own arguments, then one
/// `(kind, arguments)` per node.
pub fn split(argv: &[String]) -> (Vec<String>, Vec<(String, Vec<String>)>) {
    let mut chunks = argv.split(|a| a == "::");
    let own = chunks.next().map(<[String]>::to_vec).unwrap_or_default();
    let nodes = chunks
        .filter(|c| !c.is_empty())
        .map(|c| (c[0].clone(), c[1..].to_vec()))
        .collect();
    (own, nodes)
}

/// Every node chunk launched.
pub fn parse_nodes(nodes: &[(String, Vec<String>)]) -> anyhow::Result<Vec<Launch>> {
    if nodes.is_empty() {
        bail!(
            "no node given: add `:: KIND ARGS...` for each (kinds: {})",
            KINDS.join(", ")
        );
    }
    nodes.iter().map(|(k, a)| launch(k, a)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn command_lines_split_at_double_colons() {
        let (own, nodes) = split(&s(&[
            "--lockstep",
            "::",
            "sim",
            "--rig",
            "r.yaml",
            "::",
            "estimator",
            "--rig",
            "r.yaml",
        ]));
        assert_eq!(own, s(&["--lockstep"]));
        assert_eq!(nodes.len(), 2);
        assert_eq!(nodes[0], ("sim".into(), s(&["--rig", "r.yaml"])));
        assert_eq!(nodes[1].0, "estimator");
        assert!(parse_nodes(&[]).is_err());
        let e = launch("nope", &[]).unwrap_err().to_string();
        assert!(e.contains("unknown node kind"), "{e}");
        let e = format!("{:#}", launch("sim", &s(&["--rate", "x"])).unwrap_err());
        assert!(e.contains("--rate"), "{e}");
    }

    /// Every kind launches from the command line its own binary takes, and its node has the
    /// ROS name that binary's node has.
    #[test]
    fn every_kind_launches_its_node() {
        let rigs = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/rigs");
        let triple = format!("{rigs}/triple-table2.yaml");
        let rotary = format!("{rigs}/rotary-qube2.yaml");
        let out = std::env::temp_dir().join(format!("container-kinds-{}.mcap", std::process::id()));
        let cases: Vec<(&str, Vec<String>, &str)> = vec![
            ("sim", s(&["--rig", &triple]), "sim"),
            ("estimator", s(&["--rig", &triple]), "estimator"),
            ("controller", s(&["--rig", &triple]), "controller"),
            ("tf", s(&["--rig", &triple]), "tf_publisher"),
            ("recorder", s(&["--out", out.to_str().unwrap()]), "recorder"),
            ("planner", s(&["--rig", &triple, "--no-cache"]), "planner"),
            ("deadbeat", s(&["--rig", &rotary]), "deadbeat"),
            ("exciter", s(&["--rig", &triple]), "exciter"),
            (
                "friction-monitor",
                s(&["--rig", &triple]),
                "friction_monitor",
            ),
            ("live-view", s(&["--port", "0"]), "live_view"),
        ];
        assert_eq!(
            cases.iter().map(|c| c.0).collect::<Vec<_>>(),
            KINDS.to_vec(),
            "every kind is tried"
        );
        for (kind, args, name) in cases {
            let l = launch(kind, &args).unwrap_or_else(|e| panic!("{kind}: {e:#}"));
            assert!(
                l.node.name().ends_with(name),
                "{kind}: node {}",
                l.node.name()
            );
        }
        let _ = std::fs::remove_file(out);
    }
}
