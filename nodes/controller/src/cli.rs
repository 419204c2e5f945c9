//! The controller's command line (feature `cli`): its arguments and the node they launch.

use anyhow::Context as _;
use pendulum_model::{Equilibrium, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::node::{rig_hash, Autostart, ControllerConfig, ControllerNode, LawConfig};
use crate::two_dof::TwoDofLimits;
use crate::LqConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
/// What the controller runs.
pub enum ModeArg {
    /// The LQR at an equilibrium.
    Balance,
    /// 2-DOF along the plan on /<ns>/plan, then the LQR at its target.
    Swingup,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
/// How it starts without an operator.
pub enum AutostartArg {
    /// Balance: arm at the first joint state.
    Balance,
    /// Swing-up: 2-DOF, --start-after seconds of sample time after a usable plan arrived.
    TwoDof,
    /// Swing-up: feedforward only, the same way.
    Feedforward,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
/// The balance gain after the swing-up.
pub enum BalanceGain {
    /// The LQR of --q/--r at the plan's target.
    Lqr,
    /// The TVLQR's terminal gain (from the plan).
    Plan,
}

/// LQ balance or 2-DOF swing-up. Nothing moves until started: `start` (or
/// `start-feedforward`, swing-up only) on /<ns>/controller/command (std_msgs/String), or
/// --autostart; `stop` brakes to a safe stop, `reset` returns to idle.
#[derive(clap::Args, Debug, Clone)]
pub struct ControllerArgs {
    /// Rig file (YAML): the model the gains are designed on.
    #[arg(long)]
    pub rig: String,
    /// Channel map (YAML); default: acceleration on DAC 0, 3 (m/s^2)/V.
    #[arg(long)]
    pub channels: Option<String>,
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// The unit's sample rate [Hz], up to 2000.
    #[arg(long, default_value_t = 1000.0, value_parser = parse::positive)]
    pub rate: f64,
    /// What to run.
    #[arg(long, value_enum, default_value_t = ModeArg::Balance)]
    pub mode: ModeArg,
    /// Balance: the equilibrium, e.g. up-up-up (default: all up).
    #[arg(long)]
    pub equilibrium: Option<String>,
    /// Diagonal of Q (default 100 on positions, 1 on rates, 10 on int y); also the balance
    /// LQR after the swing-up.
    #[arg(long, value_parser = parse::numbers)]
    pub q: Option<std::vec::Vec<f64>>,
    /// Input weight R (default 1).
    #[arg(long, value_parser = parse::positive)]
    pub r: Option<f64>,
    /// Safe stop when a joint is further than this from the equilibrium (balance) or target
    /// [deg].
    #[arg(long, default_value_t = 30.0, value_parser = parse::positive)]
    pub max_angle: f64,
    /// Swing-up: the balance gain after T.
    #[arg(long, value_enum, default_value_t = BalanceGain::Lqr)]
    pub balance_gain: BalanceGain,
    /// Start without an operator command.
    #[arg(long, value_enum)]
    pub autostart: Option<AutostartArg>,
    /// Swing-up autostart delay after the plan [s of sample time].
    #[arg(long, default_value_t = 1.0, value_parser = parse::non_negative)]
    pub start_after: f64,
    /// Swing-up: until the start, balance at the plan's start equilibrium with the balance
    /// gain's LQR there (for a transition from an unstable equilibrium); without it the
    /// outputs stay off until the start.
    #[arg(long)]
    pub hold_at_start: bool,
    /// Swing-up: safe stop while tracking when an angle is this far off the plan [rad].
    #[arg(long, default_value_t = 0.5, value_parser = parse::positive)]
    pub max_tracking_error: f64,
    /// Safe stop when samples came but no joint state for this long [ms of sample time]
    /// (at 5 ms, DDS jitter in real time on a 2-core machine stopped a healthy run).
    #[arg(long, default_value_t = 20.0, value_parser = parse::positive)]
    pub state_timeout_ms: f64,
    /// Swing-up: evaluate u* this many sample periods ahead (the command acts one tick after
    /// its sample).
    #[arg(long, default_value_t = 1.5, value_parser = parse::non_negative)]
    pub ff_lead_periods: f64,
    /// Finish this long [s of sample time] after reaching balance, or 0.5 s after a safe stop
    /// came to rest (default: run until SIGINT); logs "run finished ..." first.
    #[arg(long, value_parser = parse::non_negative)]
    pub exit_after_balance: Option<f64>,
    /// With --exit-after-balance: log the finish but keep controlling until SIGINT (a
    /// launch script stops the simulator first, so the recording ends balanced).
    #[arg(long)]
    pub hold_after_finish: bool,
}

/// The controller node of `a`.
pub fn launch(a: &ControllerArgs) -> anyhow::Result<Launch> {
    if a.rate > 2000.0 {
        anyhow::bail!("--rate {}: the unit samples at up to 2000 Hz", a.rate);
    }
    let rig_text =
        std::fs::read_to_string(&a.rig).with_context(|| format!("cannot read {}", a.rig))?;
    let rig = Rig::load(&a.rig)?;
    let n = rig.links.len();
    let mut weights = LqConfig::upright(n).weights;
    if let Some(q) = &a.q {
        weights.q = q.clone();
    }
    if let Some(r) = a.r {
        weights.r = r;
    }
    let law = match a.mode {
        ModeArg::Balance => {
            let mut cfg = LqConfig::upright(n);
            cfg.max_angle_deg = a.max_angle;
            if let Some(e) = &a.equilibrium {
                cfg.equilibrium = Equilibrium::parse_for(e, n)?;
            }
            cfg.weights = weights;
            LawConfig::Balance(cfg)
        }
        ModeArg::Swingup => {
            let mut limits = TwoDofLimits::for_rig(rig.limits.acceleration, rig.limits.position);
            limits.max_tracking_error = a.max_tracking_error;
            limits.max_balance_angle = a.max_angle.to_radians();
            limits.feedforward_lead = a.ff_lead_periods / a.rate;
            LawConfig::Swingup {
                limits,
                balance_weights: match a.balance_gain {
                    BalanceGain::Lqr => Some(weights),
                    BalanceGain::Plan => None,
                },
                start_after_s: a.start_after,
                hold_at_start: a.hold_at_start,
            }
        }
    };
    let autostart = match (a.autostart, a.mode) {
        (None, _) => Autostart::Off,
        (Some(AutostartArg::Balance), ModeArg::Balance)
        | (Some(AutostartArg::TwoDof), ModeArg::Swingup) => Autostart::On,
        (Some(AutostartArg::Feedforward), ModeArg::Swingup) => Autostart::Feedforward,
        (Some(s), m) => anyhow::bail!("--autostart {s:?} does not go with --mode {m:?}"),
    };
    let node = ControllerNode::new(ControllerConfig {
        ns: a.ns.clone(),
        map: ChannelMap::load_or_default(a.channels.as_deref(), n)?,
        rig_hash: rig_hash(&rig_text),
        rate_hz: a.rate,
        law,
        autostart,
        state_timeout_s: a.state_timeout_ms * 1e-3,
        exit_after_balance_s: a.exit_after_balance,
        hold_after_finish: a.hold_after_finish,
        max_position: (2.0 * rig.limits.position, 1e3),
        max_rate: 1e3,
        rig,
    })?;
    Ok(Launch::new(node, format!("{:?} at {} Hz", a.mode, a.rate)))
}
