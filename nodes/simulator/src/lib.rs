//! # pendulum_sim — the plant simulator
//!
//! Simulates a cart-pendulum rig (N = 1..3 links, [`pendulum_model::CartPendulum`]) and plays
//! the LW-RCP02 unit's role: one [`RcpSample`] per tick with quantised (optionally noisy)
//! encoder counts, and the [`RcpCommand`]s that answer them applied at the next tick, as the
//! unit does. The drive is ideal for now: the cart acceleration u [m/s²] is the DAC channel of
//! the [`ChannelMap`] times its scale (default DAC 0, 3 (m/s²)/V, so ±10 V ↔ ±30 m/s²).
//!
//! The library is pure: [`Simulator::tick`] takes the commands received since the last tick and
//! the stamp to put on the sample, and returns the sample; no clock, no I/O, no threads. The
//! binary `pendulum-sim` runs it in real time (paced by the wall clock) or in lockstep (one tick
//! per command, publishing `/clock`).
//!
//! ## Node `pendulum-sim`
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | pub | 1 kHz (`--rate`, ≤ 2 kHz) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/sim/true_state` | `sensor_msgs/msg/JointState` | pub | every tick | same |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | sub | one per sample | same |
//! | `/clock` | `rosgraph_msgs/msg/Clock` | pub (lockstep only) | every tick | reliable, volatile, keep-last 1000 |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz | reliable, volatile, keep-last 10 |
//!
//! `<ns>` defaults to `cart_pendulum`.
//!
//! With a rotary rig file (`--rig nodes/model/rigs/rotary-qube2.yaml`, recognised by its
//! `motor:` section) the node serves the rotary (Furuta) pendulum ([`rotary`]) under
//! `<ns>` = `rotary_pendulum`, with the same topics, types, rates and QoS: `rcp/sample` carries
//! the arm (encoder 0, 2000 pulses/rev ×4) and pendulum (encoder 1, 1024 ×4) counts, the
//! motor voltage is PWM channel 0 × 10 V (a [`pendulum_msgs::rotary_io::RotaryChannelMap`]),
//! `sim/true_state` has names `arm`, `pendulum` (positions rad, rates rad/s, effort: the motor
//! torque N m), and `--impulse S:R` taps the pendulum (adds R rad/s to α̇ at sim time S).
//!
//! ROS parameters (`ros2 param list /<ns>/sim`): `rate_hz`, `substeps`, `lockstep`,
//! `duration_s`, `watchdog_ticks`, `param_error`, `param_seed` (the plant's parameter error
//! and its seed, `--param-error`) (read-only, fixed at start), `encoder_noise_counts`
//! (settable while it runs, from the next sample on), `tap_rad_s` (fault injection: each set
//! adds that rate to θ̇1, the rotary pendulum's α̇, before the next sample), `use_sim_time`.
//!
//! ## Tick semantics (the unit's)
//!
//! At tick k the simulator (1) takes the newest valid command received since tick k−1 and
//! applies it (a command that does not answer sample k−1 is *late*, and if none came the
//! previous one stays applied — both counted); (2) samples the encoders at t_k = k·Ts;
//! (3) integrates the plant to t_{k+1} with the applied input held (zero-order hold, RK4 with
//! `substeps` steps). A command is *bad* — rejected and counted, the last good one staying
//! applied — if any output is NaN/infinite or outside its range (|DAC| ≤ 10 V, |PWM|, |BLDC|
//! ≤ 1, 0 ≤ frequency ≤ 40 kHz). Outputs are applied only while the last good command has
//! `FLAG_ARM` and the [`Watchdog`] is not latched; otherwise u = 0. The watchdog (the unit's,
//! `watchdog_ticks`, default [`DEFAULT_WATCHDOG_TICKS`]) latches the outputs off once commands
//! stop for that many ticks, reports `STATUS_WATCHDOG_TRIPPED` in every sample while latched,
//! and is cleared only by a command with `FLAG_CLEAR_WATCHDOG` (the controller sets it on an
//! operator's start, not on an autostart): a crashed controller leaves the rig with its
//! outputs off, and a restarted one does not turn them on by itself.

use nalgebra::DVector;
use pendulum_model::{CartPendulum, Rig, Sensors};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{DiagnosticStatus, Header, JointState, RcpCommand, RcpSample, Time};

#[cfg(feature = "cli")]
pub mod cli;
pub mod node;
pub mod rotary;
pub mod watchdog;

pub use watchdog::Watchdog;

pub use node::{CartSetup, Pacing, Plant, SimNode, SimNodeConfig};
use pendulum_runtime::Report;

/// Errors of setting up a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The model rejected the rig.
    #[error("model: {0}")]
    Model(#[from] pendulum_model::ModelError),
    /// The channel map does not fit.
    #[error("channel map: {0}")]
    Channels(#[from] pendulum_msgs::io::ChannelMapError),
    /// A configuration value is out of range.
    #[error("{0}")]
    Config(String),
}

/// Why a command was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// An output is NaN or infinite.
    #[error("{field}[{index}] is not finite ({value})")]
    NotFinite {
        /// Field name.
        field: &'static str,
        /// Channel.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An output is outside its range.
    #[error("{field}[{index}] = {value} is outside {min}..={max}")]
    OutOfRange {
        /// Field name.
        field: &'static str,
        /// Channel.
        index: usize,
        /// The value.
        value: f32,
        /// Lower bound.
        min: f32,
        /// Upper bound.
        max: f32,
    },
}

/// The settings both simulators share: sample rate [Hz] within the unit's 1..=2000, RK4
/// substeps per sample 1..=100, encoder noise std [counts] finite and ≥ 0.
pub(crate) fn check_timing(rate_hz: f64, substeps: u32, noise_counts: f64) -> Result<(), SimError> {
    if !(1.0..=2000.0).contains(&rate_hz) {
        return Err(SimError::Config(format!(
            "rate {rate_hz} Hz: the unit samples at 1..=2000 Hz"
        )));
    }
    if substeps == 0 || substeps > 100 {
        return Err(SimError::Config(format!(
            "substeps = {substeps}: must be 1..=100"
        )));
    }
    if !(noise_counts >= 0.0 && noise_counts.is_finite()) {
        return Err(SimError::Config(format!(
            "encoder noise {noise_counts} counts: must be finite and >= 0"
        )));
    }
    Ok(())
}

/// The command intake of one tick, shared by the cart and rotary simulators: the newest
/// valid command of `received` (oldest first) becomes `active`; invalid ones are counted and
/// flagged; the tick is flagged late when no valid command answered sample `seq` (the sample
/// of the previous tick; none is expected before the first). The `watchdog` sees the tick.
/// Returns the status bits and whether the outputs are enabled (the watchdog not latched).
pub(crate) fn take_commands(
    received: &[RcpCommand],
    seq: u32,
    active: &mut Option<RcpCommand>,
    stats: &mut SimStats,
    watchdog: &mut Watchdog,
) -> (u32, bool) {
    let mut status = 0;
    let mut newest: Option<&RcpCommand> = None;
    for c in received {
        match validate_command(c) {
            Ok(()) => newest = Some(c),
            Err(e) => {
                stats.bad_commands += 1;
                stats.last_bad_reason = Some(format!("command {}: {e}", c.sequence));
                status |= RcpSample::STATUS_BAD_COMMAND;
            }
        }
    }
    let answered = newest.is_some_and(|c| c.answers_sample == seq);
    if seq > 0 && !answered {
        stats.late_commands += 1;
        status |= RcpSample::STATUS_LATE_COMMAND;
    }
    if let Some(c) = newest {
        match active {
            Some(a) => copy_command(a, c),
            None => *active = Some(c.clone()),
        }
        stats.commands_applied += 1;
    }
    let (wd, enabled) = watchdog.tick(newest);
    stats.watchdog_trips = watchdog.trips();
    (status | wd, enabled)
}

/// `*dst = src.clone()` without allocating: the frame id is copied into `dst`'s string.
pub(crate) fn copy_command(dst: &mut RcpCommand, src: &RcpCommand) {
    // Every field named, so that a new one cannot be forgotten here.
    let RcpCommand {
        header,
        sequence,
        answers_sample,
        flags,
        pwm,
        bldc,
        dac,
        digital_out,
        frequency_hz,
    } = src;
    dst.header.stamp = header.stamp;
    dst.header.frame_id.clone_from(&header.frame_id);
    dst.sequence = *sequence;
    dst.answers_sample = *answers_sample;
    dst.flags = *flags;
    dst.pwm = *pwm;
    dst.bldc = *bldc;
    dst.dac = *dac;
    dst.digital_out = *digital_out;
    dst.frequency_hz = *frequency_hz;
}

/// Checks every output of a command against the unit's ranges.
pub fn validate_command(cmd: &RcpCommand) -> Result<(), CommandError> {
    let groups: [(&'static str, &[f32], f32, f32); 4] = [
        ("pwm", &cmd.pwm, -1.0, 1.0),
        ("bldc", &cmd.bldc, -1.0, 1.0),
        (
            "dac",
            &cmd.dac,
            -RcpCommand::DAC_LIMIT_V,
            RcpCommand::DAC_LIMIT_V,
        ),
        (
            "frequency_hz",
            &cmd.frequency_hz,
            0.0,
            RcpCommand::FREQUENCY_LIMIT_HZ,
        ),
    ];
    // Every value in range (false for NaN): the usual case, decided without naming a field.
    if groups
        .iter()
        .all(|(_, values, min, max)| values.iter().all(|&v| v >= *min && v <= *max))
    {
        return Ok(());
    }
    for (field, values, min, max) in groups {
        for (index, &value) in values.iter().enumerate() {
            if !value.is_finite() {
                return Err(CommandError::NotFinite {
                    field,
                    index,
                    value,
                });
            }
            if value < min || value > max {
                return Err(CommandError::OutOfRange {
                    field,
                    index,
                    value,
                    min,
                    max,
                });
            }
        }
    }
    Ok(())
}

/// Simulation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Sample rate [Hz], 1..=2000 (the unit's maximum).
    pub rate_hz: f64,
    /// RK4 steps per tick.
    pub substeps: u32,
    /// Standard deviation of additive encoder noise [counts] (0: quantisation only).
    pub encoder_noise_counts: f64,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Channel map.
    pub channels: ChannelMap,
    /// `frame_id` of the samples.
    pub frame_id: String,
    /// The unit's command watchdog [ticks]: once commands have come, this many ticks in a row
    /// without a valid one latch the outputs off ([`Watchdog`]); 0 turns it off.
    pub watchdog_ticks: u32,
}

/// The simulators' default watchdog [ticks]: 100 ms at 1 kHz, 50 ms at 2 kHz — far beyond a
/// late command, well inside the time a held acceleration takes the cart to the rail end.
pub const DEFAULT_WATCHDOG_TICKS: u32 = 100;

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            rate_hz: 1000.0,
            substeps: 2,
            encoder_noise_counts: 0.0,
            seed: 1,
            channels: ChannelMap::default(),
            frame_id: "cart_pendulum".into(),
            watchdog_ticks: DEFAULT_WATCHDOG_TICKS,
        }
    }
}

/// Counters of the simulated unit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimStats {
    /// Samples produced.
    pub ticks: u64,
    /// Good commands applied.
    pub commands_applied: u64,
    /// Ticks at which no command answered the previous sample.
    pub late_commands: u64,
    /// Commands rejected.
    pub bad_commands: u64,
    /// Why the last bad command was rejected.
    pub last_bad_reason: Option<String>,
    /// Ticks at which the cart was held at a rail end.
    pub end_stop_ticks: u64,
    /// Times the command watchdog latched the outputs off.
    pub watchdog_trips: u64,
}

/// What one tick produces.
#[derive(Debug, Clone)]
pub struct TickOutput {
    /// The sample of this tick.
    pub sample: RcpSample,
    /// The true plant state at the sampling instant (names `cart`, `theta1`, …; SI units).
    pub true_state: JointState,
    /// Sim time of the sample [s] (k·Ts).
    pub t: f64,
}

/// The simulated rig and unit.
pub struct Simulator {
    model: CartPendulum,
    cfg: SimConfig,
    sensors: Sensors,
    rail_limit: f64,
    x: Vec<f64>,
    x_next: Vec<f64>,
    k: u64,
    seq: u32,
    active: Option<RcpCommand>,
    enabled: bool,
    watchdog: Watchdog,
    stats: SimStats,
    rng: pendulum_model::SplitMix64,
    names: Vec<String>,
    /// (fraction, seed) the simulated rig was perturbed with ((0, 0): the rig file's).
    param_error: (f64, u64),
}

impl Simulator {
    /// The configuration it runs with.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Changes the encoder noise std \[counts\] from the next sample on (finite, ≥ 0).
    pub fn set_encoder_noise(&mut self, counts: f64) -> Result<(), SimError> {
        check_timing(self.cfg.rate_hz, self.cfg.substeps, counts)?;
        self.cfg.encoder_noise_counts = counts;
        Ok(())
    }

    /// Adds `d_rate` \[rad/s\] to θ̇1, the bottom link's rate, before the next tick (a tap on
    /// the pendulum: fault injection). A non-finite value is ignored.
    pub fn kick(&mut self, d_rate: f64) {
        let n = self.model.n_links();
        if d_rate.is_finite() {
            self.x[n + 2] += d_rate;
        }
    }

    /// A simulator of `rig` starting from state `x0` (length 2N+3, see
    /// [`pendulum_model::chain`]) at t = 0.
    pub fn new(rig: &Rig, cfg: SimConfig, x0: &[f64]) -> Result<Self, SimError> {
        let model = CartPendulum::new(rig)?;
        let n = model.n_links();
        cfg.channels.validate(n)?;
        check_timing(cfg.rate_hz, cfg.substeps, cfg.encoder_noise_counts)?;
        if x0.len() != model.state_dim() || x0.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Config(format!(
                "initial state must be {} finite numbers, got {:?}",
                model.state_dim(),
                x0
            )));
        }
        if rig.sensors.link_counts_per_rev.len() != n {
            return Err(SimError::Config(format!(
                "rig has {n} links but {} link encoders",
                rig.sensors.link_counts_per_rev.len()
            )));
        }
        let mut names = vec!["cart".to_string()];
        names.extend((1..=n).map(|i| format!("theta{i}")));
        Ok(Simulator {
            sensors: rig.sensors.clone(),
            rail_limit: rig.limits.position,
            x: x0.to_vec(),
            x_next: vec![0.0; x0.len()],
            k: 0,
            seq: 0,
            active: None,
            enabled: true,
            watchdog: Watchdog::new(cfg.watchdog_ticks),
            stats: SimStats::default(),
            rng: pendulum_model::SplitMix64::new(cfg.seed),
            names,
            model,
            cfg,
            param_error: (0.0, 0),
        })
    }

    /// Notes that the rig this simulator was built on is a rig file's with its link
    /// parameters perturbed by up to ±`fraction`, drawn with `seed` (what
    /// [`Simulator::param_error`] reports; the simulation itself is unchanged).
    pub fn with_param_error(mut self, fraction: f64, seed: u64) -> Self {
        self.param_error = (fraction, seed);
        self
    }

    /// (fraction, seed) of the perturbation the simulated rig differs from its rig file by
    /// ((0, 0): none).
    pub fn param_error(&self) -> (f64, u64) {
        self.param_error
    }

    /// Sample period [s].
    pub fn period(&self) -> f64 {
        1.0 / self.cfg.rate_hz
    }

    /// Sim time of the next sample [s].
    pub fn time(&self) -> f64 {
        self.k as f64 * self.period()
    }

    /// The plant state now (at the next sample's instant), length 2N+3.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The model being simulated.
    pub fn model(&self) -> &CartPendulum {
        &self.model
    }

    /// Counters.
    pub fn stats(&self) -> &SimStats {
        &self.stats
    }

    /// Sequence number of the last sample produced (0 before the first).
    pub fn last_sequence(&self) -> u32 {
        self.seq
    }

    /// The cart acceleration [m/s²] currently applied (0 unless the active command is armed
    /// and the watchdog is not latched).
    pub fn applied_acceleration(&self) -> f64 {
        match &self.active {
            Some(c) if self.enabled && c.flags & RcpCommand::FLAG_ARM != 0 => self
                .cfg
                .channels
                .volts_to_accel(c.dac[self.cfg.channels.accel_dac]),
            _ => 0.0,
        }
    }

    /// One tick: apply the newest valid command of `received` (those that arrived since the
    /// last tick, oldest first), sample at t_k, integrate to t_{k+1}. `stamp` goes on the
    /// sample's header (wall time in real time, sim time in lockstep).
    pub fn tick(&mut self, received: &[RcpCommand], stamp: Time) -> TickOutput {
        let (mut status, enabled) = take_commands(
            received,
            self.seq,
            &mut self.active,
            &mut self.stats,
            &mut self.watchdog,
        );
        self.enabled = enabled;
        let u = self.applied_acceleration();
        if enabled
            && self
                .active
                .as_ref()
                .is_some_and(|c| c.flags & RcpCommand::FLAG_ARM != 0)
        {
            status |= RcpSample::STATUS_ARMED;
        }

        // Sample.
        let t = self.time();
        self.seq = self.seq.wrapping_add(1);
        let n = self.model.n_links();
        let map = &self.cfg.channels;
        let mut sample = RcpSample {
            header: Header {
                stamp,
                frame_id: self.cfg.frame_id.clone(),
            },
            sequence: self.seq,
            unit_time_us: (self.k as f64 * 1e6 / self.cfg.rate_hz).round() as u64,
            status,
            last_command_sequence: self.active.as_ref().map_or(0, |c| c.sequence),
            ..RcpSample::default()
        };
        let noise = self.cfg.encoder_noise_counts;
        let cart = self.sensors.cart_counts(self.x[0], map.cart_zero_m);
        sample.encoder[map.cart_encoder] = quantise(&mut self.rng, cart, noise);
        for i in 0..n {
            let c = self
                .sensors
                .link_counts(i, self.x[1 + i], map.link_zero_rad[i]);
            sample.encoder[map.link_encoders[i]] = quantise(&mut self.rng, c, noise);
        }
        let true_state = JointState {
            header: sample.header.clone(),
            name: self.names.clone(),
            position: self.x[..=n].to_vec(),
            velocity: self.x[n + 1..2 * n + 2].to_vec(),
            effort: vec![],
        };

        // Integrate to the next tick.
        let h = self.period() / self.cfg.substeps as f64;
        for _ in 0..self.cfg.substeps {
            // Lengths are fixed at construction, so this cannot fail.
            let _ = pendulum_model::rk4_step_into(&self.model, &self.x, u, h, &mut self.x_next);
            std::mem::swap(&mut self.x, &mut self.x_next);
        }
        // Rail end stops: the cart is held at the end (its velocity is zeroed; the impulse on
        // the links is not modelled — a run that reaches the stops is a failed run anyway).
        let ydot = n + 1;
        if self.x[0].abs() > self.rail_limit {
            self.x[0] = self.x[0].clamp(-self.rail_limit, self.rail_limit);
            self.x[ydot] = 0.0;
            self.stats.end_stop_ticks += 1;
        }
        self.k += 1;
        self.stats.ticks += 1;
        TickOutput {
            sample,
            true_state,
            t,
        }
    }

    /// The counters as a `/diagnostics` report.
    pub fn report(&self, r: &mut Report) {
        report_stats(&self.stats, self.time(), self.watchdog.latched(), r);
        r.value("end_stop_ticks", self.stats.end_stop_ticks);
    }
}

/// The counters both simulators report on `/diagnostics`: WARN after a bad command or an
/// end-stop hit, ERROR while the watchdog holds the outputs off.
pub(crate) fn report_stats(s: &SimStats, time: f64, latched: bool, r: &mut Report) {
    let (level, what) = if latched {
        (DiagnosticStatus::ERROR, "watchdog tripped: outputs off, ")
    } else if s.bad_commands > 0 || s.end_stop_ticks > 0 {
        (DiagnosticStatus::WARN, "")
    } else {
        (DiagnosticStatus::OK, "")
    };
    r.status(
        level,
        format!(
            "{what}{} late, {} bad commands",
            s.late_commands, s.bad_commands
        ),
    );
    r.value("ticks", s.ticks);
    r.value("sim_time_s", format!("{time:.6}"));
    r.value("commands_applied", s.commands_applied);
    r.value("late_commands", s.late_commands);
    r.value("bad_commands", s.bad_commands);
    r.value("watchdog_trips", s.watchdog_trips);
    r.value("watchdog_latched", latched);
    if let Some(b) = &s.last_bad_reason {
        r.value("last_bad_command", b);
    }
}

/// Encoder reading of a continuous position in counts: additive Gaussian noise of std `noise`
/// counts, rounding, and the wrap-around of a 32-bit hardware counter.
pub(crate) fn quantise(rng: &mut pendulum_model::SplitMix64, counts: f64, noise: f64) -> i32 {
    let c = if noise > 0.0 {
        counts + noise * rng.normal()
    } else {
        counts
    };
    (c.round() as i64) as i32
}

/// An initial state: equilibrium-relative angles plus perturbations, e.g. upright with θ1 = 5°.
pub fn initial_state(
    model: &CartPendulum,
    angles: &[f64],
    cart: f64,
) -> Result<Vec<f64>, SimError> {
    let n = model.n_links();
    if angles.len() != n {
        return Err(SimError::Config(format!(
            "{} initial angles given, the rig has {n} links",
            angles.len()
        )));
    }
    let mut x = DVector::zeros(model.state_dim());
    x[0] = cart;
    for (i, a) in angles.iter().enumerate() {
        x[1 + i] = *a;
    }
    Ok(x.as_slice().to_vec())
}
