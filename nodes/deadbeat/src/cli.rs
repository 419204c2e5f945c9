//! The deadbeat node's command line (feature `cli`): its arguments and the node they launch.

use pendulum_model::rotary::RotaryRig;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::config::BalanceMode;
use crate::node::{DeadbeatNode, DeadbeatNodeConfig};
use crate::{DeadbeatConfig, DeadbeatController};

/// How the balance is done (overrides the configuration's `balance`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BalanceArg {
    /// The shrinking-horizon deadbeat controller (paper 2).
    Deadbeat,
    /// The infinite-horizon LQR, for comparison.
    Lq,
}

/// Where the run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StartArg {
    /// From hanging: energy swing-up, then the catch.
    Swingup,
    /// Already near upright: balance at once.
    Balance,
}

/// The rotary pendulum's controller: energy swing-up, catch, and balance by the
/// shrinking-horizon continuous-time deadbeat controller (or LQR). One rcp/command and one
/// deadbeat/signals message per joint state.
#[derive(clap::Args, Debug, Clone)]
pub struct DeadbeatArgs {
    /// Rotary rig file (YAML), e.g. nodes/model/rigs/rotary-qube2.yaml.
    #[arg(long)]
    pub rig: String,
    /// Controller configuration (YAML): N, T, omega_n, zeta, poles, weights, swing-up gains
    /// (default: nodes/deadbeat/config/deadbeat.yaml, built in).
    #[arg(long)]
    pub config: Option<String>,
    /// Rotary channel map (YAML); default: motor on PWM 0, 10 V full scale.
    #[arg(long)]
    pub channels: Option<String>,
    /// Topic namespace.
    #[arg(long, default_value = topics::ROTARY_PENDULUM)]
    pub ns: String,
    /// Balance controller (default: the configuration's).
    #[arg(long, value_enum)]
    pub balance: Option<BalanceArg>,
    /// Where the run starts.
    #[arg(long, value_enum, default_value_t = StartArg::Swingup)]
    pub start: StartArg,
    /// Arm set-point changes as S:RAD,S:RAD,... (S seconds after the first joint state).
    // `std::vec::Vec`: one value holding the list (clap reads a plain `Vec` as repeated values).
    #[arg(long, value_parser = parse_setpoints, allow_hyphen_values = true)]
    pub setpoint: Option<std::vec::Vec<(f64, f64)>>,
    /// Finish this many seconds after the first joint state (default: run until SIGINT).
    #[arg(long, value_parser = parse::positive)]
    pub exit_after: Option<f64>,
}

/// `S:RAD,S:RAD,…` (S ≥ 0, both finite), sorted by time.
pub fn parse_setpoints(s: &str) -> Result<Vec<(f64, f64)>, String> {
    let mut v = s
        .split(',')
        .map(|p| {
            let (t, r) = p
                .split_once(':')
                .ok_or_else(|| format!("{p:?}: expected SECONDS:RAD"))?;
            let t: f64 = t.trim().parse().map_err(|e| format!("{t:?}: {e}"))?;
            let r: f64 = r.trim().parse().map_err(|e| format!("{r:?}: {e}"))?;
            if !(t.is_finite() && t >= 0.0 && r.is_finite()) {
                return Err(format!("{p:?}: time must be >= 0 and both finite"));
            }
            Ok((t, r))
        })
        .collect::<Result<Vec<_>, String>>()?;
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(v)
}

/// The deadbeat node of `a`.
pub fn launch(a: &DeadbeatArgs) -> anyhow::Result<Launch> {
    let rig = RotaryRig::load(&a.rig)?;
    let mut cfg = match &a.config {
        Some(p) => DeadbeatConfig::load(p)?,
        None => DeadbeatConfig::default(),
    };
    match a.balance {
        None => {}
        Some(BalanceArg::Deadbeat) => cfg.balance = BalanceMode::Deadbeat,
        Some(BalanceArg::Lq) => cfg.balance = BalanceMode::Lq,
    }
    let map =
        RotaryChannelMap::load_or_default(a.channels.as_deref()).map_err(|e| anyhow::anyhow!(e))?;
    let mut ctl = DeadbeatController::new(&rig, cfg.clone())?;
    if a.start == StartArg::Balance {
        ctl.start_balancing();
    }
    let setpoints = a.setpoint.clone().unwrap_or_default();
    // A set-point the design cannot reach is refused now rather than mid-run.
    for &(_, r) in &setpoints {
        ctl.clone()
            .set_arm_setpoint(r)
            .map_err(|e| anyhow::anyhow!("--setpoint {r}: {e}"))?;
    }
    let gains = |k: &mut dyn Iterator<Item = &f64>| {
        k.map(|k| format!("{k:.4}")).collect::<Vec<_>>().join(", ")
    };
    let summary = format!(
        "{} ({:?}), N = {}, T = {} s, omega_n = {}, zeta = {}, K = [{}], LQ K = [{}]",
        rig.name,
        cfg.balance,
        cfg.horizon,
        cfg.period_s,
        cfg.omega_n,
        cfg.zeta,
        gains(&mut ctl.augmented().k.iter()),
        gains(&mut ctl.lq_gain().iter()),
    );
    let node = DeadbeatNode::new(
        DeadbeatNodeConfig {
            ns: a.ns.clone(),
            map,
            setpoints,
            exit_after_s: a.exit_after,
        },
        ctl,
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
        a: DeadbeatArgs,
    }

    #[test]
    fn the_launch_scripts_arguments_parse() {
        let c = Cli::try_parse_from([
            "x",
            "--rig",
            "r.yaml",
            "--config",
            "c.yaml",
            "--balance",
            "lq",
            "--setpoint",
            "5:0.5,2:-0.25",
            "--exit-after",
            "12",
        ])
        .unwrap()
        .a;
        assert_eq!(c.balance, Some(BalanceArg::Lq));
        assert_eq!(c.setpoint, Some(vec![(2.0, -0.25), (5.0, 0.5)]));
        assert_eq!(c.exit_after, Some(12.0));
        assert_eq!(c.start, StartArg::Swingup);
        assert_eq!(c.ns, "rotary_pendulum");
        for bad in [
            ["--setpoint", "5"],
            ["--setpoint", "-1:0.5"],
            ["--balance", "pid"],
        ] {
            assert!(Cli::try_parse_from(["x", "--rig", "r", bad[0], bad[1]]).is_err());
        }
    }

    #[test]
    fn a_missing_rig_is_named_at_launch() {
        let c = Cli::try_parse_from(["x", "--rig", "/no/such/rig.yaml"])
            .unwrap()
            .a;
        let e = format!("{:#}", launch(&c).err().unwrap());
        assert!(e.contains("/no/such/rig.yaml"), "{e}");
    }
}
