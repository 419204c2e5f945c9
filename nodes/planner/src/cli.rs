//! The planner node's command line (feature `cli`): its arguments, the plan cache on disk,
//! and the node they launch.

use std::path::PathBuf;

use anyhow::Context as _;
use pendulum_model::{Rig, Scheme};
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::node::{PlannerConfig, PlannerNode};
use crate::planner::{PlanRequest, SWINGUP_MAX_JOINT_RATE};
use crate::store::{FsPlanStore, PlanStore};
use crate::tvlqr::LqWeights;

/// Plans the transition given here at start-up (or loads it from the plan cache) and
/// publishes it on /<ns>/plan (pendulum_msgs/Plan; reliable, transient-local, keep-last 1: a
/// controller that joins later still gets it). A Plan message with empty `times` on
/// /<ns>/plan_request asks for another transition (its from/to/input_weight/intervals/scheme
/// are read).
#[derive(clap::Args, Debug, Clone)]
pub struct PlannerArgs {
    /// Rig file (YAML).
    #[arg(long)]
    pub rig: String,
    /// Start equilibrium of the transition planned at start-up, e.g. down-down-down
    /// (default: every link down).
    #[arg(long)]
    pub from: Option<String>,
    /// Its target equilibrium (default: every link up).
    #[arg(long)]
    pub to: Option<String>,
    /// Input weight R of the objective, integral of (1 + R u^2) dt (0: minimum time).
    #[arg(long = "R", default_value_t = 0.1, value_parser = parse::non_negative)]
    pub r: f64,
    /// Collocation intervals.
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u32).range(2..))]
    pub intervals: u32,
    /// Collocation scheme: hermite-simpson or trapezoidal.
    #[arg(long, default_value = "hermite-simpson", value_parser = parse_scheme)]
    pub scheme: Scheme,
    /// Bound on every |joint rate| in the plan [rad/s]; 0: free.
    #[arg(long, default_value_t = SWINGUP_MAX_JOINT_RATE, value_parser = parse::non_negative)]
    pub max_rate: f64,
    /// Bound on the cart's |y| in the plan [m] (default: the rig's limit; the swing-up
    /// scripts use 0.4, inside the controller's safe stop).
    #[arg(long, value_parser = parse::positive)]
    pub ymax: Option<f64>,
    /// Mesh refinement rounds.
    #[arg(long, default_value_t = 0)]
    pub refinements: usize,
    /// TVLQR weights: the diagonal of Q, 2N+3 values (default 200 on y and the angles, 1 on
    /// the rates, 10 on int y).
    #[arg(long)]
    pub lq_q: Option<String>,
    /// TVLQR input weight (default 0.1).
    #[arg(long, value_parser = parse::positive)]
    pub lq_r: Option<f64>,
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// Plan cache directory (default $PENDULUM_PLAN_CACHE, else
    /// $XDG_CACHE_HOME/pendulum/plans, else ~/.cache/pendulum/plans).
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Always plan (neither read nor write the cache).
    #[arg(long)]
    pub no_cache: bool,
    /// Publish the start-up plan, wait --linger seconds, exit.
    #[arg(long)]
    pub once: bool,
    /// With --once: how long to stay after publishing [s].
    #[arg(long, default_value_t = 2.0, value_parser = parse::non_negative)]
    pub linger: f64,
}

fn parse_scheme(s: &str) -> Result<Scheme, String> {
    s.parse()
}

/// The plan cache directory: `--cache-dir`, else `$PENDULUM_PLAN_CACHE`, else
/// `$XDG_CACHE_HOME/pendulum/plans`, else `~/.cache/pendulum/plans` (`None` without `HOME`).
pub fn cache_dir(opt: Option<PathBuf>, env: impl Fn(&str) -> Option<String>) -> Option<PathBuf> {
    if let Some(d) = opt {
        return Some(d);
    }
    if let Some(d) = env("PENDULUM_PLAN_CACHE") {
        return Some(d.into());
    }
    if let Some(d) = env("XDG_CACHE_HOME") {
        return Some(PathBuf::from(d).join("pendulum/plans"));
    }
    env("HOME").map(|h| PathBuf::from(h).join(".cache/pendulum/plans"))
}

/// The planner node of `a`, caching on disk.
pub fn launch(a: &PlannerArgs) -> anyhow::Result<Launch> {
    let rig_text =
        std::fs::read_to_string(&a.rig).with_context(|| format!("cannot read {}", a.rig))?;
    let rig = Rig::from_yaml_str(&rig_text).with_context(|| a.rig.clone())?;
    let n = rig.links.len();
    let from = a.from.clone().unwrap_or_else(|| vec!["down"; n].join("-"));
    let to = a.to.clone().unwrap_or_else(|| vec!["up"; n].join("-"));
    let mut req = PlanRequest::new(&rig, &from, &to);
    req.r_weight = a.r;
    req.intervals = a.intervals as usize;
    req.scheme = a.scheme;
    req.max_joint_rate = (a.max_rate > 0.0).then_some(a.max_rate);
    if let Some(y) = a.ymax {
        if y > rig.limits.position {
            anyhow::bail!(
                "--ymax {y}: must be in (0, {}] m (the rig's limit)",
                rig.limits.position
            );
        }
        req.limits.position = y;
    }
    req.max_refinements = a.refinements;
    let weights =
        LqWeights::from_options(n, a.lq_q.as_deref(), a.lq_r).map_err(anyhow::Error::msg)?;
    let dir = if a.no_cache {
        None
    } else {
        cache_dir(a.cache_dir.clone(), |k| std::env::var(k).ok())
    };
    let summary = format!(
        "{from} -> {to}, R = {}, {} intervals, cache {}",
        a.r,
        a.intervals,
        match (&dir, a.no_cache) {
            (_, true) => "off".to_string(),
            (None, false) => "none (no HOME)".to_string(),
            (Some(d), false) => d.display().to_string(),
        }
    );
    let store = dir.map(|d| Box::new(FsPlanStore::new(d)) as Box<dyn PlanStore>);
    let node = PlannerNode::new(
        PlannerConfig {
            ns: a.ns.clone(),
            rig_text,
            rig,
            startup: req,
            weights,
            once_linger_s: a.once.then_some(a.linger),
        },
        store,
    );
    Ok(Launch::new(node, summary))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: PlannerArgs,
    }

    #[test]
    fn the_launch_scripts_arguments_parse() {
        let c = Cli::try_parse_from([
            "x",
            "--rig",
            "r.yaml",
            "--R",
            "0.1",
            "--intervals",
            "100",
            "--ymax",
            "0.4",
            "--scheme",
            "trap",
            "--lq-q",
            "1,2,3",
            "--no-cache",
            "--once",
        ])
        .unwrap()
        .a;
        assert_eq!((c.r, c.intervals, c.ymax), (0.1, 100, Some(0.4)));
        assert_eq!(c.scheme, Scheme::Trapezoidal);
        assert_eq!(c.lq_q.as_deref(), Some("1,2,3"));
        assert!(c.no_cache && c.once);
        assert_eq!((c.linger, c.max_rate), (2.0, SWINGUP_MAX_JOINT_RATE));
        for bad in [["--intervals", "1"], ["--R", "-1"], ["--scheme", "euler"]] {
            assert!(Cli::try_parse_from(["x", "--rig", "r", bad[0], bad[1]]).is_err());
        }
    }

    #[test]
    fn bad_rigs_and_bounds_are_named_at_launch() {
        let c = Cli::try_parse_from(["x", "--rig", "/no/such/rig.yaml"])
            .unwrap()
            .a;
        let e = format!("{:#}", launch(&c).err().unwrap());
        assert!(e.contains("/no/such/rig.yaml"), "{e}");
        let rig = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/rigs/single.yaml");
        let c = Cli::try_parse_from(["x", "--rig", rig, "--ymax", "100"])
            .unwrap()
            .a;
        let e = format!("{:#}", launch(&c).err().unwrap());
        assert!(e.contains("--ymax 100"), "{e}");
    }

    #[test]
    fn cache_dir_precedence() {
        let env = |vars: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                vars.iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        let all: &[(&str, &str)] = &[
            ("PENDULUM_PLAN_CACHE", "/p"),
            ("XDG_CACHE_HOME", "/x"),
            ("HOME", "/h"),
        ];
        assert_eq!(
            cache_dir(Some("/o".into()), env(all)),
            Some(PathBuf::from("/o"))
        );
        assert_eq!(cache_dir(None, env(all)), Some(PathBuf::from("/p")));
        assert_eq!(
            cache_dir(None, env(&all[1..])),
            Some(PathBuf::from("/x/pendulum/plans"))
        );
        assert_eq!(
            cache_dir(None, env(&all[2..])),
            Some(PathBuf::from("/h/.cache/pendulum/plans"))
        );
        assert_eq!(cache_dir(None, env(&[])), None);
    }
}
