//! The command lines of the identification nodes (feature `cli`): their arguments and the
//! nodes they launch.

use anyhow::Context as _;
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::node::{ExciterNode, FrictionMonitorNode};
use crate::{Combos, FrictionTracker, Multisine, MultisineSpec};

/// The exciter's signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Signal {
    /// u = 0: the cart held still by the ideal drive while released links swing freely.
    Hold,
    /// A windowed multisine of the cart position within the rail, velocity and acceleration
    /// limits (starts and ends at rest).
    Multisine,
}

fn parse_rate(s: &str) -> Result<f64, String> {
    let v = parse::positive(s)?;
    if v > 2000.0 {
        return Err(format!("{s:?}: the unit samples at up to 2000 Hz"));
    }
    Ok(v)
}

/// Drives the cart for identification experiments: answers every rcp/sample with one armed
/// rcp/command, the cart acceleration of the chosen signal.
#[derive(clap::Args, Debug, Clone)]
pub struct ExciterArgs {
    /// Rig file (YAML): number of links and the cart limits.
    #[arg(long)]
    pub rig: String,
    /// Channel map (YAML); default: acceleration on DAC 0, 3 (m/s^2)/V.
    #[arg(long)]
    pub channels: Option<String>,
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// The unit's sample rate [Hz].
    #[arg(long, default_value_t = 1000.0, value_parser = parse_rate)]
    pub rate: f64,
    /// The signal.
    #[arg(long, value_enum, default_value_t = Signal::Hold)]
    pub signal: Signal,
    /// Multisine: length [s].
    #[arg(long, default_value_t = 10.0, value_parser = parse::positive)]
    pub duration: f64,
    /// Multisine: lowest frequency [Hz].
    #[arg(long, default_value_t = 0.3, value_parser = parse::positive)]
    pub f_min: f64,
    /// Multisine: highest frequency [Hz].
    #[arg(long, default_value_t = 4.0, value_parser = parse::positive)]
    pub f_max: f64,
    /// Multisine: number of sines.
    #[arg(long, default_value_t = 10)]
    pub components: usize,
    /// Multisine: ramp in and out [s].
    #[arg(long, default_value_t = 0.8, value_parser = parse::non_negative)]
    pub ramp: f64,
    /// Multisine: |y| bound [m] (default 0.6 x the rig's rail limit).
    #[arg(long, value_parser = parse::positive)]
    pub max_position: Option<f64>,
    /// Multisine: |y'| bound [m/s] (default 0.75 x the rig's limit).
    #[arg(long, value_parser = parse::positive)]
    pub max_velocity: Option<f64>,
    /// Multisine: |u| bound [m/s^2] (default 8, at most the rig's limit).
    #[arg(long, value_parser = parse::positive)]
    pub max_accel: Option<f64>,
}

/// The exciter node of `a`.
pub fn launch_exciter(a: &ExciterArgs) -> anyhow::Result<Launch> {
    let rig = Rig::load(&a.rig)?;
    let spec = MultisineSpec {
        duration_s: a.duration,
        f_min_hz: a.f_min,
        f_max_hz: a.f_max,
        components: a.components,
        ramp_s: a.ramp,
        max_position_m: a.max_position.unwrap_or(0.6 * rig.limits.position),
        max_velocity_m_s: a.max_velocity.unwrap_or(0.75 * rig.limits.velocity),
        max_accel_m_s2: a
            .max_accel
            .unwrap_or_else(|| 8.0f64.min(rig.limits.acceleration)),
    };
    if spec.max_position_m > rig.limits.position
        || spec.max_velocity_m_s > rig.limits.velocity
        || spec.max_accel_m_s2 > rig.limits.acceleration
    {
        anyhow::bail!(
            "the multisine bounds exceed the rig's limits {:?}",
            rig.limits
        );
    }
    let signal = match a.signal {
        Signal::Hold => None,
        Signal::Multisine => Some(Multisine::new(spec).context("--signal multisine")?),
    };
    let map = ChannelMap::load_or_default(a.channels.as_deref(), rig.links.len())?;
    let summary = match &signal {
        None => "hold (u = 0, armed)".to_string(),
        Some(m) => format!(
            "multisine {:.1} s, {}..{} Hz, {} sines, |y| <= {} m, |y'| <= {} m/s, |u| <= {} m/s^2",
            m.spec().duration_s,
            m.spec().f_min_hz,
            m.spec().f_max_hz,
            m.spec().components,
            m.spec().max_position_m,
            m.spec().max_velocity_m_s,
            m.spec().max_accel_m_s2
        ),
    };
    Ok(Launch::new(
        ExciterNode::new(&a.ns, map, a.rate, signal),
        summary,
    ))
}

/// Tracks the joint friction coefficients online during any run from the unit's encoder
/// samples and the commands applied, and publishes them on /diagnostics after every window.
#[derive(clap::Args, Debug, Clone)]
pub struct FrictionMonitorArgs {
    /// Rig file (YAML): the model (e.g. from `pendulum identify`); its frictions are the start
    /// estimate.
    #[arg(long)]
    pub rig: String,
    /// Channel map (YAML); default: links on encoders 1.., acceleration on DAC 0.
    #[arg(long)]
    pub channels: Option<String>,
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// The unit's sample rate [Hz].
    #[arg(long, default_value_t = 1000.0, value_parser = parse_rate)]
    pub rate: f64,
    /// Estimation window [s].
    #[arg(long, default_value_t = 0.5, value_parser = parse::positive)]
    pub window: f64,
    /// Information kept per window, 0 < L <= 1.
    #[arg(long, default_value_t = 0.95, value_parser = parse::positive)]
    pub forgetting: f64,
    /// Encoder noise besides quantisation, std [counts].
    #[arg(long, default_value_t = 0.5, value_parser = parse::non_negative)]
    pub noise: f64,
}

/// The friction monitor node of `a`.
pub fn launch_friction_monitor(a: &FrictionMonitorArgs) -> anyhow::Result<Launch> {
    let rig = Rig::load(&a.rig)?;
    let n = rig.links.len();
    let map = ChannelMap::load_or_default(a.channels.as_deref(), n)?;
    let sigma: Vec<f64> = (0..rig.links.len())
        .map(|i| rig.sensors.link_resolution(i) * (1.0 / 12.0 + a.noise * a.noise).sqrt())
        .collect();
    let tracker = FrictionTracker::new(
        &Combos::from_rig(&rig)?,
        1.0 / a.rate,
        a.window,
        a.forgetting,
        &sigma,
    )?;
    let summary = format!(
        "{n} links, window {} s, forgetting {}, start c = {:?}",
        a.window,
        a.forgetting,
        rig.links.iter().map(|l| l.friction).collect::<Vec<_>>()
    );
    Ok(Launch::new(
        FrictionMonitorNode::new(&a.ns, rig, map, tracker),
        summary,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Exciter {
        #[command(flatten)]
        a: ExciterArgs,
    }

    #[derive(Parser)]
    struct Monitor {
        #[command(flatten)]
        a: FrictionMonitorArgs,
    }

    #[test]
    fn the_launch_scripts_arguments_parse() {
        let e = Exciter::try_parse_from([
            "x",
            "--rig",
            "r.yaml",
            "--signal",
            "multisine",
            "--duration",
            "5.5",
            "--f-min",
            "0.5",
            "--f-max",
            "3",
            "--components",
            "7",
            "--ramp",
            "0.5",
            "--max-position",
            "0.25",
            "--max-velocity",
            "1.2",
            "--max-accel",
            "6",
        ])
        .unwrap()
        .a;
        assert_eq!(e.signal, Signal::Multisine);
        assert_eq!((e.duration, e.components), (5.5, 7));
        assert_eq!(
            (e.max_position, e.max_velocity, e.max_accel),
            (Some(0.25), Some(1.2), Some(6.0))
        );
        assert!(Exciter::try_parse_from(["x", "--rig", "r", "--rate", "5000"]).is_err());
        let m = Monitor::try_parse_from(["x", "--rig", "r.yaml", "--noise", "0.5"])
            .unwrap()
            .a;
        assert_eq!((m.noise, m.window, m.forgetting), (0.5, 0.5, 0.95));
    }

    #[test]
    fn multisine_bounds_beyond_the_rig_are_refused() {
        let rig = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/rigs/double.yaml");
        let e = Exciter::try_parse_from([
            "x",
            "--rig",
            rig,
            "--signal",
            "multisine",
            "--max-accel",
            "1000",
        ])
        .unwrap()
        .a;
        let err = format!("{:#}", launch_exciter(&e).err().unwrap());
        assert!(err.contains("exceed the rig's limits"), "{err}");
    }
}
