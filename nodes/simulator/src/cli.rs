//! The simulator's command line (feature `cli`): its arguments and the node they launch.

use std::time::Duration;

use anyhow::{bail, Context as _};
use pendulum_model::rotary::{is_rotary_rig_file, RotaryRig};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{Launch, Wait};

use crate::rotary::{RotarySimConfig, RotarySimulator};
use crate::{CartSetup, Pacing, Plant, SimNode, SimNodeConfig};

/// The rig's physics playing the I/O unit: one RcpSample per tick, commands applied at the
/// next tick.
#[derive(clap::Args, Debug, Clone)]
pub struct SimArgs {
    /// Rig file (YAML), e.g. nodes/model/rigs/triple-table2.yaml, or a rotary rig
    /// (nodes/model/rigs/rotary-qube2.yaml: recognised by its `motor:` section).
    #[arg(long)]
    pub rig: String,
    /// Channel map (YAML); default: cart on encoder 0, links on 1.., acceleration on DAC 0;
    /// rotary: arm on encoder 0, pendulum on 1, motor on PWM 0 (10 V).
    #[arg(long)]
    pub channels: Option<String>,
    /// Topic namespace (default cart_pendulum; rotary_pendulum for a rotary rig).
    #[arg(long)]
    pub ns: Option<String>,
    /// Sample rate [Hz], 1..=2000.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Advance one sample per command and publish /clock (default: real time).
    #[arg(long)]
    pub lockstep: bool,
    /// Stop after this many seconds of sim time (default: until SIGINT/SIGTERM).
    #[arg(long, value_parser = parse::positive)]
    pub duration: Option<f64>,
    /// Cart rig: initial joint angles [deg] (paper coordinates; default 0,..: upright).
    #[arg(long, value_parser = parse::numbers, allow_hyphen_values = true)]
    pub theta: Option<std::vec::Vec<f64>>,
    /// Cart rig: initial cart position [m].
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub cart: f64,
    /// Rotary rig: initial arm angle [deg].
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub arm: f64,
    /// Rotary rig: initial pendulum angle from upright [deg] (180: hanging).
    #[arg(long, default_value_t = 180.0, allow_hyphen_values = true)]
    pub alpha: f64,
    /// Rotary rig: add R rad/s to the pendulum rate at sim time S, as S:R,S:R,...
    #[arg(long, value_parser = parse_impulses)]
    pub impulse: Option<std::vec::Vec<(f64, f64)>>,
    /// Std of additive encoder noise [counts].
    #[arg(long, default_value_t = 0.0, value_parser = parse::non_negative)]
    pub noise: f64,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// RK4 steps per sample, 1..=100.
    #[arg(long, default_value_t = 2)]
    pub substeps: u32,
    /// The unit's command watchdog [ticks]: once commands have come, this many ticks without
    /// one latch the outputs off until a command clears it (0: off).
    #[arg(long, default_value_t = crate::DEFAULT_WATCHDOG_TICKS)]
    pub watchdog_ticks: u32,
    /// Cart rig: simulate a plant whose link masses, lengths, centres of mass and inertias
    /// each differ from the rig file by a uniform +-F, 0 <= F < 0.5.
    #[arg(long, default_value_t = 0.0, value_parser = parse::non_negative)]
    pub param_error: f64,
    /// Seed of that draw.
    #[arg(long, default_value_t = 1)]
    pub param_seed: u64,
    /// Wait for this many subscribers of rcp/sample and a command publisher before the first
    /// tick (2: estimator and recorder).
    #[arg(long, default_value_t = 2)]
    pub wait_subscribers: usize,
    /// Give up waiting after this many seconds and start anyway.
    #[arg(long, default_value = "20", value_parser = parse::seconds)]
    pub wait_timeout: Duration,
    /// After the subscribers matched, wait this many seconds more before the first tick, so
    /// that every reader is ready for sample 1.
    #[arg(long, default_value = "0.5", value_parser = parse::seconds)]
    pub start_delay: Duration,
    /// Lockstep: tick without an answer after this many seconds without a command.
    #[arg(long, default_value_t = 2.0, value_parser = parse::positive)]
    pub step_timeout: f64,
}

/// `S:RADPS,S:RADPS,…`.
pub fn parse_impulses(s: &str) -> Result<Vec<(f64, f64)>, String> {
    s.split(',')
        .map(|p| {
            let (t, v) = p
                .split_once(':')
                .ok_or_else(|| format!("{p:?}: expected SECONDS:RAD_PER_S"))?;
            let t: f64 = t.trim().parse().map_err(|e| format!("{t:?}: {e}"))?;
            let v: f64 = v.trim().parse().map_err(|e| format!("{v:?}: {e}"))?;
            if !(t.is_finite() && t >= 0.0 && v.is_finite()) {
                return Err(format!("{p:?}: time must be >= 0 and both finite"));
            }
            Ok((t, v))
        })
        .collect()
}

/// The simulator node of `a`, with what its executor waits for: this many subscribers of
/// the samples and a command publisher.
pub fn launch(a: &SimArgs) -> anyhow::Result<Launch> {
    let rotary = is_rotary_rig_file(&a.rig);
    let ns = a.ns.clone().unwrap_or_else(|| {
        if rotary {
            topics::ROTARY_PENDULUM.into()
        } else {
            topics::CART_PENDULUM.into()
        }
    });
    let frame_id = RigTopics::new(&ns).namespace().to_string();
    let (plant, what) = if rotary {
        if a.theta.is_some() || a.cart != 0.0 || a.param_error != 0.0 {
            bail!("--theta, --cart and --param-error are for cart rigs; use --arm/--alpha");
        }
        let rig = RotaryRig::load(&a.rig)?;
        let channels = RotaryChannelMap::load_or_default(a.channels.as_deref())
            .map_err(|e| anyhow::anyhow!(e))?;
        let cfg = RotarySimConfig {
            rate_hz: a.rate,
            substeps: a.substeps,
            encoder_noise_counts: a.noise,
            seed: a.seed,
            channels,
            frame_id,
            watchdog_ticks: a.watchdog_ticks,
        };
        let x0 = [a.arm.to_radians(), a.alpha.to_radians(), 0.0, 0.0];
        let name = format!("{} (rotary)", rig.name);
        (
            Plant::Rotary(Box::new(RotarySimulator::new(&rig, cfg, x0)?)),
            name,
        )
    } else {
        if a.impulse.is_some() {
            bail!("--impulse is for rotary rigs");
        }
        let rig = Rig::load(&a.rig)?;
        let n = rig.links.len();
        let setup = CartSetup {
            channels: ChannelMap::load_or_default(a.channels.as_deref(), n)?,
            angles: a
                .theta
                .clone()
                .unwrap_or_else(|| vec![0.0; n])
                .iter()
                .map(|d| d.to_radians())
                .collect(),
            cart_m: a.cart,
            rate_hz: a.rate,
            substeps: a.substeps,
            noise_counts: a.noise,
            seed: a.seed,
            param_error: a.param_error,
            param_seed: a.param_seed,
            frame_id,
            watchdog_ticks: a.watchdog_ticks,
            rig,
        };
        let name = format!("{} ({n} links)", setup.rig.name);
        (Plant::cart(&setup).context("simulator")?, name)
    };
    let topics = RigTopics::new(&ns);
    let node = SimNode::new(
        plant,
        SimNodeConfig {
            ns,
            pacing: if a.lockstep {
                Pacing::Lockstep {
                    step_timeout_s: a.step_timeout,
                }
            } else {
                Pacing::RealTime
            },
            duration_s: a.duration,
            impulses: a.impulse.clone().unwrap_or_default(),
        },
    );
    let mut l = Launch::new(
        node,
        format!(
            "{what} at {} Hz, {}",
            a.rate,
            if a.lockstep { "lockstep" } else { "real time" }
        ),
    );
    l.wait = vec![
        Wait::Subscribers {
            topic: topics.sample(),
            count: a.wait_subscribers,
        },
        Wait::Publishers {
            topic: topics.command(),
            count: 1,
        },
    ];
    l.wait_timeout_s = a.wait_timeout.as_secs_f64();
    l.start_delay_s = a.start_delay.as_secs_f64();
    // In lockstep the node's clock (its diagnostics stamps) is its own /clock.
    l.use_sim_time = a.lockstep;
    Ok(l)
}
