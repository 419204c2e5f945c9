//! The simulator as a [`Node`]: pacing (real time on a timer, or lockstep on the commands),
//! the run length, disturbance taps, and the loop-latency statistics.

use std::collections::VecDeque;

use pendulum_msgs::{Clock, DiagnosticStatus, RcpCommand, Time};
use pendulum_runtime::stats::Histogram;
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;

use crate::rotary::RotarySimulator;
use crate::{SimConfig, SimError, SimStats, Simulator, TickOutput};

/// The cart or the rotary rig, behind the same tick loop.
pub enum Plant {
    /// A cart pendulum.
    Cart(Box<Simulator>),
    /// A rotary (Furuta) pendulum.
    Rotary(Box<RotarySimulator>),
}

/// A cart plant to simulate: the rig, its encoder channels, the start, timing and noise.
#[derive(Debug, Clone)]
pub struct CartSetup {
    /// The rig file's contents.
    pub rig: Rig,
    /// Channel map.
    pub channels: ChannelMap,
    /// Initial joint angles [rad] (paper coordinates), one per link.
    pub angles: Vec<f64>,
    /// Initial cart position [m].
    pub cart_m: f64,
    /// Sample rate [Hz], RK4 substeps, encoder noise std [counts] and its seed.
    pub rate_hz: f64,
    /// RK4 substeps per sample.
    pub substeps: u32,
    /// Encoder noise std [counts].
    pub noise_counts: f64,
    /// Noise seed.
    pub seed: u64,
    /// Simulate a plant whose link parameters each differ from the rig's by a uniform ±this
    /// fraction (0..0.5), drawn with `param_seed`.
    pub param_error: f64,
    /// Seed of that draw.
    pub param_seed: u64,
    /// `frame_id` of the samples.
    pub frame_id: String,
    /// The unit's command watchdog [ticks], 0 off ([`crate::SimConfig::watchdog_ticks`]).
    pub watchdog_ticks: u32,
}

impl Plant {
    /// The cart plant of `s` (with its parameter error applied).
    pub fn cart(s: &CartSetup) -> Result<Self, SimError> {
        if !(0.0..0.5).contains(&s.param_error) {
            return Err(SimError::Config(format!(
                "parameter error {}: must be in [0, 0.5)",
                s.param_error
            )));
        }
        let rig = if s.param_error > 0.0 {
            let mut g = pendulum_model::SplitMix64::new(s.param_seed);
            let p = s.rig.perturbed(s.param_error, || g.uniform());
            p.validate()
                .map_err(|e| SimError::Config(format!("perturbed rig: {e}")))?;
            log::info!(
                "plant differs from the rig file by up to {}: {:?}",
                s.param_error,
                p.links
            );
            p
        } else {
            s.rig.clone()
        };
        let model = pendulum_model::CartPendulum::new(&rig)?;
        let x0 = crate::initial_state(&model, &s.angles, s.cart_m)?;
        let cfg = SimConfig {
            rate_hz: s.rate_hz,
            substeps: s.substeps,
            encoder_noise_counts: s.noise_counts,
            seed: s.seed,
            channels: s.channels.clone(),
            frame_id: s.frame_id.clone(),
            watchdog_ticks: s.watchdog_ticks,
        };
        let sim = Simulator::new(&rig, cfg, &x0)?.with_param_error(s.param_error, s.param_seed);
        Ok(Plant::Cart(Box::new(sim)))
    }

    /// Sample period [s].
    pub fn period(&self) -> f64 {
        match self {
            Plant::Cart(s) => s.period(),
            Plant::Rotary(s) => s.period(),
        }
    }

    /// Sim time of the next sample [s].
    pub fn time(&self) -> f64 {
        match self {
            Plant::Cart(s) => s.time(),
            Plant::Rotary(s) => s.time(),
        }
    }

    /// Sequence number of the last sample (0 before the first).
    pub fn last_sequence(&self) -> u32 {
        match self {
            Plant::Cart(s) => s.last_sequence(),
            Plant::Rotary(s) => s.last_sequence(),
        }
    }

    /// Counters.
    pub fn stats(&self) -> &SimStats {
        match self {
            Plant::Cart(s) => s.stats(),
            Plant::Rotary(s) => s.stats(),
        }
    }

    fn tick(&mut self, received: &[RcpCommand], stamp: Time) -> TickOutput {
        match self {
            Plant::Cart(s) => s.tick(received, stamp),
            Plant::Rotary(s) => s.tick(received, stamp),
        }
    }

    fn report(&self, r: &mut Report) {
        match self {
            Plant::Cart(s) => s.report(r),
            Plant::Rotary(s) => s.report(r),
        }
    }

    /// Sample rate \[Hz\], RK4 substeps, encoder noise std \[counts\], watchdog \[ticks\].
    fn timing(&self) -> (f64, u32, f64, u32) {
        match self {
            Plant::Cart(s) => {
                let c = s.config();
                (
                    c.rate_hz,
                    c.substeps,
                    c.encoder_noise_counts,
                    c.watchdog_ticks,
                )
            }
            Plant::Rotary(s) => {
                let c = s.config();
                (
                    c.rate_hz,
                    c.substeps,
                    c.encoder_noise_counts,
                    c.watchdog_ticks,
                )
            }
        }
    }

    fn set_encoder_noise(&mut self, counts: f64) -> Result<(), SimError> {
        match self {
            Plant::Cart(s) => s.set_encoder_noise(counts),
            Plant::Rotary(s) => s.set_encoder_noise(counts),
        }
    }
}

/// How the simulator keeps time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// One tick per sample period on the executor's clock; samples stamped with it.
    RealTime,
    /// One tick as soon as the command answering the last sample arrived, or when the node
    /// set is idle (over DDS: no command for `step_timeout_s` of wall time); samples stamped
    /// with simulation time, which is published on `/clock`.
    Lockstep {
        /// Idle time after which the simulator ticks without an answer [s].
        step_timeout_s: f64,
    },
}

/// Settings of the simulator node.
#[derive(Debug, Clone, PartialEq)]
pub struct SimNodeConfig {
    /// Topic namespace.
    pub ns: String,
    /// Pacing.
    pub pacing: Pacing,
    /// Stop after this much simulation time [s] (`None`: until shut down).
    pub duration_s: Option<f64>,
    /// Rotary rig only: add `rate` [rad/s] to the pendulum rate at sim time `t` [s].
    pub impulses: Vec<(f64, f64)>,
}

/// Input: the commands.
pub const IN_COMMAND: usize = 0;
/// Output: the samples.
pub const OUT_SAMPLE: usize = 0;
/// Output: the true plant state.
pub const OUT_TRUE_STATE: usize = 1;
/// Output: `/clock` (lockstep only).
pub const OUT_CLOCK: usize = 2;
const TICK: usize = 0;

/// How many published samples are remembered for matching their answers.
const ANSWER_HISTORY: usize = 256;

/// The plant simulator node (see the crate doc for its topics).
pub struct SimNode {
    name: String,
    topics: RigTopics,
    plant: Plant,
    cfg: SimNodeConfig,
    impulses: VecDeque<(f64, f64)>,
    /// Commands received since the last tick: the first `pending_len` of `pending` (the
    /// slots are kept and overwritten, so that receiving allocates nothing).
    pending: Vec<RcpCommand>,
    pending_len: usize,
    /// (sequence, publish time) of the last samples, oldest first, for the loop latency.
    published: VecDeque<(u32, Time)>,
    latency_us: Histogram,
    overruns: u64,
    next_tick: Time,
    started: bool,
    /// A tap set as a parameter, applied before the next tick \[rad/s\].
    tap: Option<f64>,
    /// The last tap applied \[rad/s\] (what the parameter reads back).
    last_tap: f64,
}

impl SimNode {
    /// A simulator node of `plant`.
    pub fn new(plant: Plant, cfg: SimNodeConfig) -> Self {
        let topics = RigTopics::new(&cfg.ns);
        let mut impulses = cfg.impulses.clone();
        impulses.sort_by(|a, b| a.0.total_cmp(&b.0));
        SimNode {
            name: topics.node("sim"),
            topics,
            plant,
            impulses: impulses.into(),
            cfg,
            pending: Vec::new(),
            pending_len: 0,
            published: VecDeque::with_capacity(ANSWER_HISTORY),
            latency_us: Histogram::new(),
            overruns: 0,
            next_tick: Time::default(),
            started: false,
            tap: None,
            last_tap: 0.0,
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Loop latency (sample published → its answer received) [µs], real time only.
    pub fn latency(&self) -> &Histogram {
        &self.latency_us
    }

    /// Ticks more than one period late (real time).
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    fn lockstep(&self) -> bool {
        matches!(self.cfg.pacing, Pacing::Lockstep { .. })
    }

    /// One tick: the pending commands applied, a sample out. Ends the run instead once the
    /// duration is reached.
    fn tick(&mut self, ctx: &mut Context<'_>) {
        if self
            .cfg
            .duration_s
            .is_some_and(|d| self.plant.time() >= d - 1e-9)
        {
            ctx.finish(0, "duration reached");
            return;
        }
        if let Some(v) = self.tap.take() {
            log::info!("tap {v} rad/s at {:.3} s", self.plant.time());
            match &mut self.plant {
                Plant::Cart(s) => s.kick(v),
                Plant::Rotary(r) => r.kick(v),
            }
            self.last_tap = v;
        }
        if let Plant::Rotary(r) = &mut self.plant {
            while self
                .impulses
                .front()
                .is_some_and(|(t, _)| *t <= r.time() + 1e-9)
            {
                if let Some((t, v)) = self.impulses.pop_front() {
                    log::info!("impulse {v} rad/s on the pendulum at {t} s");
                    r.kick(v);
                }
            }
        }
        let stamp = if self.lockstep() {
            Time::from_secs_f64(self.plant.time())
        } else {
            ctx.now()
        };
        let out = self.plant.tick(&self.pending[..self.pending_len], stamp);
        self.pending_len = 0;
        if self.lockstep() {
            ctx.publish(OUT_CLOCK, Clock { clock: stamp });
        }
        if self.published.len() == ANSWER_HISTORY {
            self.published.pop_front();
        }
        self.published.push_back((out.sample.sequence, ctx.now()));
        ctx.publish(OUT_SAMPLE, out.sample);
        ctx.publish(OUT_TRUE_STATE, out.true_state);
    }
}

impl Node for SimNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpCommand>(self.topics.command(), Qos::STREAM);
        p.output::<pendulum_msgs::RcpSample>(self.topics.sample(), Qos::STREAM);
        p.output::<pendulum_msgs::JointState>(self.topics.true_state(), Qos::STREAM);
        p.output::<Clock>(topics::CLOCK, Qos::CLOCK);
        p.timers = 1;
        if let Pacing::Lockstep { step_timeout_s } = self.cfg.pacing {
            p.idle_after = Some(step_timeout_s);
        }
        p
    }

    fn start(&mut self, ctx: &mut Context<'_>) {
        self.started = true;
        self.tick(ctx);
        if !self.lockstep() {
            self.next_tick =
                Time::from_nanos(ctx.now().as_nanos() + (self.plant.period() * 1e9).round() as i64);
            ctx.set_timer(TICK, self.next_tick);
        }
    }

    fn on_message(&mut self, _input: usize, msg: &Message, ctx: &mut Context<'_>) {
        let Some(cmd) = msg.get::<RcpCommand>() else {
            return;
        };
        // The first answer to a sample counts (late ones too, so that the tail is measured).
        if !self.lockstep() {
            if let Some(i) = self
                .published
                .iter()
                .rposition(|(s, _)| *s == cmd.answers_sample)
            {
                let (_, at) = self.published.remove(i).expect("index from rposition");
                let us = (ctx.now().as_nanos() - at.as_nanos()).max(0) / 1000;
                self.latency_us.record(us as u64);
            }
        }
        match self.pending.get_mut(self.pending_len) {
            Some(slot) => crate::copy_command(slot, cmd),
            None => self.pending.push(cmd.clone()),
        }
        self.pending_len += 1;
        if self.lockstep()
            && self.started
            && !ctx.finished()
            && cmd.answers_sample == self.plant.last_sequence()
        {
            self.tick(ctx);
        }
    }

    fn on_timer(&mut self, _timer: usize, ctx: &mut Context<'_>) {
        let period_ns = (self.plant.period() * 1e9).round() as i64;
        let late = ctx.now().as_nanos() - self.next_tick.as_nanos();
        if late > period_ns {
            self.overruns += 1;
        }
        self.tick(ctx);
        let mut next = self.next_tick.as_nanos() + period_ns;
        if late > 10 * period_ns {
            // Far behind (suspended?): re-anchor instead of bursting.
            next = ctx.now().as_nanos() + period_ns;
        }
        self.next_tick = Time::from_nanos(next);
        if !ctx.finished() {
            ctx.set_timer(TICK, self.next_tick);
        }
    }

    fn on_idle(&mut self, ctx: &mut Context<'_>) {
        if self.started && !ctx.finished() {
            self.tick(ctx);
        }
    }

    fn diagnostics(&self, r: &mut Report) {
        self.plant.report(r);
        r.value("overruns", self.overruns);
        if let Some(p) = self.latency_us.percentiles() {
            r.value("loop_latency_count", p.count);
            r.value("loop_latency_p50_us", p.p50);
            r.value("loop_latency_p99_us", p.p99);
            r.value("loop_latency_p999_us", p.p999);
            r.value("loop_latency_max_us", p.max);
        }
        if r.level == DiagnosticStatus::OK && self.overruns > 0 {
            r.level = DiagnosticStatus::WARN;
        }
    }

    /// The timing, the plant's parameter error and the unit's watchdog are fixed at start
    /// (read-only); the encoder noise may change while it runs, from the next sample on.
    fn parameters(&self) -> Vec<ParamDecl> {
        let (rate_hz, substeps, noise, watchdog) = self.plant.timing();
        let param_error = match &self.plant {
            Plant::Cart(s) => s.param_error(),
            Plant::Rotary(_) => (0.0, 0),
        };
        vec![
            ParamDecl::read_only(
                "rate_hz",
                ParamValue::Double(rate_hz),
                "the simulated unit's sample rate [Hz]",
            )
            .double_range(1.0, 2000.0, 0.0),
            ParamDecl::read_only(
                "substeps",
                ParamValue::Integer(substeps.into()),
                "RK4 steps per sample",
            )
            .int_range(1, 100, 1),
            ParamDecl::read_only(
                "lockstep",
                ParamValue::Bool(self.lockstep()),
                "one sample per answered command on a simulated clock (/clock) instead of real time",
            ),
            ParamDecl::read_only(
                "duration_s",
                ParamValue::Double(self.cfg.duration_s.unwrap_or(0.0)),
                "the run ends after this much simulated time [s] (0: when shut down)",
            ),
            ParamDecl::read_only(
                "param_error",
                ParamValue::Double(param_error.0),
                "the plant's link masses, lengths, centres of mass and inertias each differ from the rig file's by a uniform draw in ±this fraction (0: the rig file's)",
            )
            .double_range(0.0, 0.5, 0.0),
            ParamDecl::read_only(
                "param_seed",
                ParamValue::Integer(param_error.1 as i64),
                "the seed of that draw",
            ),
            ParamDecl::read_only(
                "watchdog_ticks",
                ParamValue::Integer(watchdog.into()),
                "ticks without a command after which the outputs latch off (0: no watchdog)",
            ),
            ParamDecl::new(
                "encoder_noise_counts",
                ParamValue::Double(noise),
                "std of the additive encoder noise [counts] (0: quantisation only)",
            )
            .double_range(0.0, 100.0, 0.0),
            ParamDecl::new(
                "tap_rad_s",
                ParamValue::Double(self.last_tap),
                "fault injection: each set adds this to the bottom link's rate (θ̇1; the rotary pendulum's α̇) before the next sample [rad/s]",
            )
            .double_range(-50.0, 50.0, 0.0),
        ]
    }

    fn set_parameter(&mut self, name: &str, value: &ParamValue) -> Result<(), String> {
        match (name, value) {
            ("encoder_noise_counts", ParamValue::Double(v)) => {
                self.plant.set_encoder_noise(*v).map_err(|e| e.to_string())
            }
            ("tap_rad_s", ParamValue::Double(v)) => {
                self.tap = Some(self.tap.unwrap_or(0.0) + v);
                Ok(())
            }
            _ => Err(format!("{name} cannot be changed while the node runs")),
        }
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        let s = self.plant.stats();
        log::info!(
            "{} ticks ({:.3} s sim time), {} late, {} bad commands, {} overruns, {} end-stop ticks, {} watchdog trips; loop latency {}",
            s.ticks,
            self.plant.time(),
            s.late_commands,
            s.bad_commands,
            self.overruns,
            s.end_stop_ticks,
            s.watchdog_trips,
            self.latency_us.percentiles().map_or("n/a".to_string(), |p| format!(
                "p50 {} us, p99 {} us, p99.9 {} us, max {} us over {}",
                p.p50, p.p99, p.p999, p.max, p.count
            ))
        );
    }
}
