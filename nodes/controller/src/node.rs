//! The controller as a [`Node`]: the supervisor around the control laws.
//!
//! Everything it decides is in sample time (the stamps of the samples and joint states), so a
//! run is the same in real time, in lockstep over DDS and in the one-process lockstep
//! executor:
//!
//! - **Arming.** Nothing moves until an operator `start` (`std_msgs/String` on
//!   `controller/command`: `start`, `start-feedforward`, `stop`, `reset`), or an autostart:
//!   the balance at the first joint state, the swing-up one `start_after` seconds of sample
//!   time after a usable plan arrived. A controller started again (after a crash) is idle
//!   until told.
//! - **Plans** (swing-up): accepted only for this rig file (the plan's rig hash), only while
//!   idle; refused ones are counted.
//! - **Lost inputs.** When samples keep coming but no joint state for `state_timeout_s` of
//!   sample time, the estimator is taken as gone: the controller brakes the cart to rest on
//!   the cart encoder of the samples and then disarms (the safe stop), answering every sample.
//! - **Bad input.** A joint state that does not fit the rig (names, lengths, NaN, absurd
//!   values, a stamp that does not increase) is rejected and counted, logged at a bounded
//!   rate, and answered by nothing.
//! - **End of run.** With `exit_after_balance` = S the node finishes S s of sample time after
//!   reaching balance (or 0.5 s after a safe stop came to rest); with `hold_after_finish` it
//!   only logs that and keeps controlling.

use pendulum_model::{rig, CartPendulum, Equilibrium, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{
    ControllerStatus, DiagnosticStatus, Header, JointState, Plan, RcpCommand, RcpSample, StringMsg,
};
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use crate::two_dof::{brake, Mode, Reference, TwoDof, TwoDofLimits, TwoDofOutput};
use crate::{command, ControlOutput, LqBalance, LqConfig, LqWeights, SampleIndex};

/// Input: the samples (sample sequences by stamp, and the cart encoder for braking).
pub const IN_SAMPLE: usize = 0;
/// Input: the joint states.
pub const IN_STATE: usize = 1;
/// Input: operator commands.
pub const IN_OPERATOR: usize = 2;
/// Input: plans (swing-up only).
pub const IN_PLAN: usize = 3;
/// Output: the commands.
pub const OUT_COMMAND: usize = 0;
/// Output: the status, one per command.
pub const OUT_STATUS: usize = 1;
/// Output (swing-up only): the plan's state x*(τ) while tracking, once per
/// [`REFERENCE_PERIOD_S`] of plan time.
pub const OUT_REFERENCE: usize = 2;
/// The reference is published at the first step of every such slot of plan time [s] while
/// tracking: 100 Hz at any loop rate, enough to draw θ*(t) beside θ(t) at a tenth of a
/// 1 kHz loop's messages.
pub const REFERENCE_PERIOD_S: f64 = 0.01;

/// What the controller does.
#[derive(Debug, Clone)]
pub enum LawConfig {
    /// LQ balance at an equilibrium.
    Balance(LqConfig),
    /// The 2-DOF swing-up along the plan it receives, then the LQR of `balance_weights` at
    /// the plan's target (the plan's final gain if `None`).
    Swingup {
        /// Limits of the 2-DOF law.
        limits: TwoDofLimits,
        /// Weights of the balance after T.
        balance_weights: Option<LqWeights>,
        /// Start by itself this long [s of sample time] after a usable plan arrived.
        start_after_s: f64,
        /// Until the start, balance at the plan's start equilibrium (mode `hold`) with the
        /// LQR of `balance_weights` there (the plan's gain K(0) if `None`), from the plan's
        /// arrival; otherwise wait with the outputs off.
        hold_at_start: bool,
    },
}

/// How the controller starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autostart {
    /// Only on an operator command.
    Off,
    /// Balance: at the first joint state; swing-up: 2-DOF after the plan.
    On,
    /// Swing-up: feedforward only after the plan.
    Feedforward,
}

/// Settings of the controller node.
#[derive(Debug, Clone)]
pub struct ControllerConfig {
    /// Topic namespace.
    pub ns: String,
    /// The rig the gains are designed on.
    pub rig: Rig,
    /// FNV-1a hash of the rig file's text (plans must carry it).
    pub rig_hash: String,
    /// Channel map.
    pub map: ChannelMap,
    /// The unit's sample rate [Hz].
    pub rate_hz: f64,
    /// The law.
    pub law: LawConfig,
    /// Autostart.
    pub autostart: Autostart,
    /// Safe stop when samples came but no joint state for this long [s of sample time].
    pub state_timeout_s: f64,
    /// Finish this long [s of sample time] after reaching balance (or 0.5 s after a safe
    /// stop came to rest).
    pub exit_after_balance_s: Option<f64>,
    /// With `exit_after_balance_s`: log the finish but keep controlling.
    pub hold_after_finish: bool,
    /// Reject joint states whose |position| exceeds these bounds (cart [m], angles [rad]),
    /// and whose |velocity| exceeds `max_rate` [m/s, rad/s].
    pub max_position: (f64, f64),
    /// Largest plausible |velocity| [m/s or rad/s].
    pub max_rate: f64,
}

/// Braking on the cart encoder when the estimator is gone.
#[derive(Debug, Default, Clone)]
struct CartTracker {
    last: Option<(f64, f64)>,
    velocity: f64,
}

impl CartTracker {
    fn update(&mut self, t: f64, y: f64) {
        if let Some((lt, ly)) = self.last {
            let dt = t - lt;
            if dt > 0.0 {
                // First-order smoothing, 5 ms.
                let a = (dt / 0.005).min(1.0);
                self.velocity += a * ((y - ly) / dt - self.velocity);
            }
        }
        self.last = Some((t, y));
    }
}

/// The balance law with its supervisor state.
struct Balance {
    lq: LqBalance,
    eq_name: String,
    mode: Mode,
    reason: String,
}

/// The swing-up law with its plan handling.
struct Swingup {
    ctrl: Option<TwoDof>,
    limits: TwoDofLimits,
    model: CartPendulum,
    balance_weights: Option<LqWeights>,
    start_after_s: f64,
    hold_at_start: bool,
    /// Sample time the plan's autostart counts from (the first sample after it arrived).
    plan_at: Option<f64>,
    plan_waiting: bool,
    plans_refused: u64,
}

enum Law {
    Balance(Box<Balance>),
    Swingup(Box<Swingup>),
}

/// The controller node (see the crate doc for its topics).
pub struct ControllerNode {
    name: String,
    topics: RigTopics,
    cfg: ControllerConfig,
    law: Law,
    autostart: Autostart,
    index: SampleIndex,
    cart: CartTracker,
    period: f64,
    seq: u32,
    /// An operator start was accepted: the next armed command clears the unit's watchdog.
    clear_watchdog: bool,
    bad_states: u64,
    inferred: u64,
    /// Newest sample (header, sequence) and the sample sequence last answered.
    newest: Option<(Header, u32)>,
    answered: u32,
    /// A decision whose sample had not been seen (stamp, output, state header).
    held_answer: Option<(pendulum_msgs::Time, ControlOutput, Header)>,
    last_state_t: Option<f64>,
    /// Sample time of the newest sign of the estimator: its last joint state, or the start
    /// of the run (the first state may follow the sample the run started on).
    alive_t: Option<f64>,
    settled_since: Option<f64>,
    finished: bool,
    reported_fault: bool,
    /// The slot of plan time (τ / [`REFERENCE_PERIOD_S`]) of the last reference published
    /// while tracking; None when not tracking.
    reference_slot: Option<i64>,
}

/// The ROS parameter names of the LQ state weights, in state order
/// `[y, θ1..θN, ẏ, θ̇1..θ̇N, ∫y]`: `q_y`, `q_theta1`, …, `q_y_rate`, `q_theta1_rate`, …,
/// `q_y_integral`.
fn weight_names(n: usize) -> Vec<String> {
    let pos = std::iter::once("y".to_string()).chain((1..=n).map(|i| format!("theta{i}")));
    let pos: Vec<String> = pos.collect();
    let mut out: Vec<String> = pos.iter().map(|p| format!("q_{p}")).collect();
    out.extend(pos.iter().map(|p| format!("q_{p}_rate")));
    out.push("q_y_integral".into());
    out
}

/// Numbers written `[a, b, …]`, each in Rust's shortest form that parses back to the same
/// `f64`.
struct RoundTrip<'a>(&'a [f64]);

impl std::fmt::Display for RoundTrip<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("[")?;
        for (i, v) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{v:?}")?;
        }
        f.write_str("]")
    }
}

/// Logs a balance gain the way the start-up line does.
fn log_gain(what: &str, lq: &LqBalance) {
    log::info!(
        "{what}, K = {:?}, Riccati residual {:.1e}",
        lq.gain()
            .iter()
            .map(|k| (k * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        lq.riccati_residual()
    );
}

/// The LQR gain at the equilibrium named `eq` of `rig` with weights `w`.
fn balance_gain(rig: &Rig, eq: &str, w: &LqWeights) -> Result<Vec<f64>, String> {
    let n = rig.links.len();
    let mut cfg = LqConfig::upright(n);
    cfg.equilibrium = Equilibrium::parse_for(eq, n).map_err(|e| e.to_string())?;
    cfg.weights = w.clone();
    Ok(LqBalance::new(rig, cfg)
        .map_err(|e| e.to_string())?
        .gain()
        .to_vec())
}

impl ControllerNode {
    /// A controller node; the balance LQR is solved here (an error if it has no solution).
    pub fn new(cfg: ControllerConfig) -> Result<Self, crate::ControlError> {
        let topics = RigTopics::new(&cfg.ns);
        let law = match &cfg.law {
            LawConfig::Balance(lq) => {
                let eq_name = lq.equilibrium.to_string();
                let lq = LqBalance::new(&cfg.rig, lq.clone())?;
                log_gain(&format!("LQR at {eq_name}"), &lq);
                Law::Balance(Box::new(Balance {
                    lq,
                    eq_name,
                    mode: Mode::Idle,
                    reason: "started idle".into(),
                }))
            }
            LawConfig::Swingup {
                limits,
                balance_weights,
                start_after_s,
                hold_at_start,
            } => {
                log::info!(
                    "2-DOF swing-up, waiting for a plan for rig {} (file hash {})",
                    cfg.rig.name,
                    cfg.rig_hash
                );
                Law::Swingup(Box::new(Swingup {
                    ctrl: None,
                    limits: limits.clone(),
                    model: CartPendulum::new(&cfg.rig)
                        .map_err(|e| crate::ControlError::Model(e.to_string()))?,
                    balance_weights: balance_weights.clone(),
                    start_after_s: *start_after_s,
                    hold_at_start: *hold_at_start,
                    plan_at: None,
                    plan_waiting: false,
                    plans_refused: 0,
                }))
            }
        };
        Ok(ControllerNode {
            name: topics.node("controller"),
            topics,
            period: 1.0 / cfg.rate_hz,
            autostart: cfg.autostart,
            cfg,
            law,
            index: SampleIndex::new(256),
            cart: CartTracker::default(),
            seq: 0,
            clear_watchdog: false,
            bad_states: 0,
            inferred: 0,
            newest: None,
            answered: 0,
            held_answer: None,
            last_state_t: None,
            alive_t: None,
            settled_since: None,
            finished: false,
            reported_fault: false,
            reference_slot: None,
        })
    }

    /// The mode (balance: `Idle`, `Balance` or `SafeStop`; swing-up: the 2-DOF law's, `Idle`
    /// without a plan).
    pub fn mode(&self) -> Mode {
        match &self.law {
            Law::Balance(b) => b.mode,
            Law::Swingup(s) => s.ctrl.as_ref().map_or(Mode::Idle, |c| c.mode()),
        }
    }

    /// Why the last mode change happened.
    pub fn reason(&self) -> &str {
        match &self.law {
            Law::Balance(b) => &b.reason,
            Law::Swingup(s) => s.ctrl.as_ref().map_or("no plan received", |c| c.reason()),
        }
    }

    /// Commands sent.
    pub fn commands(&self) -> u32 {
        self.seq
    }

    /// Joint states rejected.
    pub fn bad_states(&self) -> u64 {
        self.bad_states
    }

    /// Plans refused (swing-up).
    pub fn plans_refused(&self) -> u64 {
        match &self.law {
            Law::Swingup(s) => s.plans_refused,
            Law::Balance(_) => 0,
        }
    }

    /// The balance gain in use (balance mode).
    pub fn balance_gain(&self) -> Option<&[f64]> {
        match &self.law {
            Law::Balance(b) => Some(b.lq.gain()),
            Law::Swingup(_) => None,
        }
    }

    /// The newest sample's time counts as a sign of the estimator (at a start).
    fn mark_alive(&mut self) {
        if let Some((h, _)) = &self.newest {
            let t = h.stamp.as_secs_f64();
            self.alive_t = Some(self.alive_t.map_or(t, |a| a.max(t)));
        }
    }

    fn reject(&mut self, why: &str) {
        self.bad_states += 1;
        if self.bad_states <= 10 || self.bad_states.is_multiple_of(1000) {
            log::warn!("joint state rejected ({} so far): {why}", self.bad_states);
        }
    }

    /// Checks what [`joint_state_vector`](crate::joint_state_vector) does not: physical
    /// bounds and an increasing stamp.
    fn plausible(&self, js: &JointState) -> Result<(), String> {
        let t = js.header.stamp.as_secs_f64();
        if js.header.stamp.as_nanos() <= 0 && self.last_state_t.is_some() {
            return Err("zero stamp".into());
        }
        if let Some(l) = self.last_state_t {
            if t <= l {
                return Err(format!("stamp {t:.6} s does not follow {l:.6} s"));
            }
        }
        let (ymax, amax) = self.cfg.max_position;
        for (i, p) in js.position.iter().enumerate() {
            let lim = if i == 0 { ymax } else { amax };
            if p.abs() > lim {
                return Err(format!("position {i} = {p} beyond ±{lim}"));
            }
        }
        if let Some(v) = js.velocity.iter().find(|v| v.abs() > self.cfg.max_rate) {
            return Err(format!("velocity {v} beyond ±{}", self.cfg.max_rate));
        }
        Ok(())
    }

    fn publish(
        &mut self,
        out: ControlOutput,
        answers: u32,
        header: &Header,
        ctx: &mut Context<'_>,
    ) {
        self.seq = self.seq.wrapping_add(1);
        self.answered = answers;
        let mut c = command(&self.cfg.map, out, self.seq, answers, header);
        // A tripped unit watchdog is cleared only by an operator's start (not by an autostart):
        // a controller restarted after a crash leaves the outputs off until someone looks.
        if self.clear_watchdog && out.armed {
            c.flags |= RcpCommand::FLAG_CLEAR_WATCHDOG;
            self.clear_watchdog = false;
        }
        ctx.publish(OUT_COMMAND, c);
    }

    fn status(&mut self, header: &Header, o: &TwoDofOutput, ctx: &mut Context<'_>) {
        let duration = match &self.law {
            Law::Swingup(s) => s.ctrl.as_ref().map_or(0.0, |c| c.reference().duration()),
            Law::Balance(_) => 0.0,
        };
        let tracking = matches!(o.mode, Mode::Feedforward | Mode::TwoDof);
        let slot = tracking.then(|| (o.plan_time / REFERENCE_PERIOD_S).floor() as i64);
        if let (Law::Swingup(s), Some(k)) = (&self.law, slot) {
            if let (Some(c), true) = (&s.ctrl, self.reference_slot != Some(k)) {
                ctx.publish(OUT_REFERENCE, reference_state(c, header, o.plan_time));
            }
        }
        self.reference_slot = slot;
        ctx.publish(
            OUT_STATUS,
            ControllerStatus {
                header: header.clone(),
                mode: o.mode.name().into(),
                plan_time: o.plan_time,
                plan_duration: duration,
                tracking_error: o.tracking_error,
                u: o.u,
                armed: o.armed,
                reason: self.reason().into(),
            },
        );
    }

    fn plan(&mut self, p: &Plan) {
        let Law::Swingup(s) = &mut self.law else {
            return;
        };
        if s.ctrl
            .as_ref()
            .is_some_and(|c| !matches!(c.mode(), Mode::Idle | Mode::Hold))
        {
            log::warn!("a new plan arrived while running; ignored");
            return;
        }
        let r = match Reference::from_plan(p, Some(&self.cfg.rig_hash))
            .and_then(|r| r.with_model(&s.model))
        {
            Ok(r) => r,
            Err(e) => {
                s.plans_refused += 1;
                log::warn!("plan refused: {e}");
                return;
            }
        };
        log::info!(
            "plan {} -> {} accepted: T = {:.3} s, {} points",
            p.from_equilibrium,
            p.to_equilibrium,
            r.duration(),
            p.times.len()
        );
        let mut c = TwoDof::new(r, s.limits.clone());
        if let Some(w) = &s.balance_weights {
            match balance_gain(&self.cfg.rig, &p.to_equilibrium, w) {
                Ok(k) if c.set_balance_gain(k.clone()) => log::info!(
                    "balance after T with the LQR (R = {}), K = {:?}",
                    w.r,
                    k.iter()
                        .map(|v| (v * 10.0).round() / 10.0)
                        .collect::<Vec<_>>()
                ),
                Ok(_) => {
                    s.plans_refused += 1;
                    log::warn!("plan refused: balance gain does not fit");
                    return;
                }
                Err(e) => {
                    s.plans_refused += 1;
                    log::warn!("plan refused: balance LQR: {e}");
                    return;
                }
            }
        }
        if s.hold_at_start {
            let k = match &s.balance_weights {
                Some(w) => balance_gain(&self.cfg.rig, &p.from_equilibrium, w),
                None => Ok(c.reference().at(0.0).k),
            };
            match k {
                Ok(k) if c.hold(k.clone()) => log::info!(
                    "holding at {} until the start, K = {:?}",
                    p.from_equilibrium,
                    k.iter()
                        .map(|v| (v * 10.0).round() / 10.0)
                        .collect::<Vec<_>>()
                ),
                Ok(_) => {
                    s.plans_refused += 1;
                    log::warn!("plan refused: hold gain does not fit");
                    return;
                }
                Err(e) => {
                    s.plans_refused += 1;
                    log::warn!("plan refused: hold LQR: {e}");
                    return;
                }
            }
        }
        s.ctrl = Some(c);
        s.plan_at = None;
        s.plan_waiting = true;
    }

    fn operator(&mut self, cmd: &str) {
        let cmd = cmd.trim();
        let ok = match &mut self.law {
            Law::Balance(b) => match cmd {
                "start" => {
                    let ok = b.mode == Mode::Idle && b.lq.fault().is_none();
                    if ok {
                        b.mode = Mode::Balance;
                        b.reason = "start requested".into();
                    }
                    ok
                }
                "stop" => {
                    if b.mode == Mode::Balance {
                        b.mode = Mode::SafeStop;
                        b.reason = "stop requested".into();
                    }
                    true
                }
                "reset" => {
                    b.lq.reset();
                    b.mode = Mode::Idle;
                    b.reason = "reset".into();
                    true
                }
                other => {
                    log::warn!("unknown command {other:?} (start, stop, reset)");
                    return;
                }
            },
            Law::Swingup(s) => {
                let Some(c) = s.ctrl.as_mut() else {
                    log::warn!("{cmd:?} ignored: no usable plan yet");
                    return;
                };
                match cmd {
                    "start" => c.start(false),
                    "start-feedforward" => c.start(true),
                    "stop" => {
                        c.stop("stop requested");
                        true
                    }
                    "reset" => {
                        c.reset();
                        true
                    }
                    other => {
                        log::warn!(
                            "unknown command {other:?} (start, start-feedforward, stop, reset)"
                        );
                        return;
                    }
                }
            }
        };
        // An operator decision ends any pending autostart; a start counts as a sign of life
        // for the state timeout.
        self.autostart = Autostart::Off;
        if ok && self.mode() != Mode::Idle {
            self.mark_alive();
        }
        if ok && cmd.starts_with("start") {
            self.clear_watchdog = true;
        }
        log::info!(
            "{cmd:?} -> {}{}",
            self.mode().name(),
            if ok { "" } else { " (not from this mode)" }
        );
    }

    /// Autostart of the swing-up, `start_after_s` of sample time after the plan.
    fn maybe_autostart(&mut self, t: f64) {
        let Law::Swingup(s) = &mut self.law else {
            return;
        };
        if s.plan_waiting && s.plan_at.is_none() {
            s.plan_at = Some(t);
        }
        if let (Some(at), Some(c)) = (s.plan_at, s.ctrl.as_mut()) {
            let ff = match self.autostart {
                Autostart::Off => return,
                Autostart::On => false,
                Autostart::Feedforward => true,
            };
            if t - at >= s.start_after_s - 1e-9 && matches!(c.mode(), Mode::Idle | Mode::Hold) {
                c.start(ff);
                s.plan_waiting = false;
                log::info!("autostart at t = {t:.3} s -> {}", c.mode().name());
                self.autostart = Autostart::Off;
                self.alive_t = Some(self.alive_t.map_or(t, |a| a.max(t)));
            }
        }
    }

    fn on_sample(&mut self, s: &RcpSample, ctx: &mut Context<'_>) {
        self.index.insert(s.header.stamp, s.sequence);
        if let Some((stamp, out, h)) = self.held_answer.take() {
            let answers = match self.index.lookup_or_infer(stamp, self.period) {
                Some((a, true)) => a,
                Some((a, false)) => {
                    self.inferred += 1;
                    a
                }
                None => 0,
            };
            self.publish(out, answers, &h, ctx);
        }
        let y = self.cfg.map.cart_zero_m
            + s.encoder[self.cfg.map.cart_encoder] as f64
                / self.cfg.rig.sensors.cart_counts_per_metre;
        let t = s.header.stamp.as_secs_f64();
        self.cart.update(t, y);
        // The newest sample's header, its frame id copied into the one kept (no allocation).
        match &mut self.newest {
            Some((h, q)) => {
                h.stamp = s.header.stamp;
                h.frame_id.clone_from(&s.header.frame_id);
                *q = s.sequence;
            }
            None => self.newest = Some((s.header.clone(), s.sequence)),
        }
        self.maybe_autostart(t);
        self.check_timeout(ctx);
    }

    /// Samples without joint states for longer than the state timeout: brake on the cart
    /// encoder, answering each such sample.
    fn check_timeout(&mut self, ctx: &mut Context<'_>) {
        let Some((h, sample_seq)) = &self.newest else {
            return;
        };
        let (t, sample_seq) = (h.stamp.as_secs_f64(), *sample_seq);
        if self.mode() == Mode::Idle {
            return;
        }
        // Running, and no sign of the estimator yet (started before the first sample): the
        // timeout counts from this sample.
        let alive = *self.alive_t.get_or_insert(t);
        if t - alive <= self.cfg.state_timeout_s + 1e-9 || sample_seq == self.answered {
            return;
        }
        let h = h.clone();
        let (y, ydot) = (self.cart.last.map_or(0.0, |(_, y)| y), self.cart.velocity);
        let reason = "no joint state from the estimator";
        let o = match &mut self.law {
            Law::Swingup(s) => match s.ctrl.as_mut() {
                Some(c) => c.state_timeout(t, y, ydot, reason),
                None => return,
            },
            Law::Balance(b) => {
                if b.mode == Mode::Balance {
                    b.mode = Mode::SafeStop;
                    b.reason = reason.into();
                }
                let lim = &self.cfg.rig.limits;
                let (u, armed) = if b.mode == Mode::SafeStop && ydot.abs() >= 0.01 {
                    (brake(ydot, 0.05, lim.acceleration), true)
                } else {
                    (0.0, false)
                };
                TwoDofOutput {
                    u,
                    armed,
                    mode: b.mode,
                    plan_time: 0.0,
                    tracking_error: 0.0,
                }
            }
        };
        self.status(&h, &o, ctx);
        self.after_decision(t, &o, ctx);
        self.publish(
            ControlOutput {
                u: o.u,
                armed: o.armed,
            },
            sample_seq,
            &h,
            ctx,
        );
    }

    /// Balance step with the supervisor's mode.
    fn balance_step(b: &mut Balance, js: &JointState) -> Result<TwoDofOutput, String> {
        let o = b.lq.step(js).map_err(|e| e.to_string())?;
        if let Some(f) = b.lq.fault() {
            if b.mode != Mode::Idle && b.mode != Mode::SafeStop {
                b.mode = Mode::SafeStop;
                b.reason = f.to_string();
            }
        }
        let (u, armed) = match b.mode {
            Mode::Balance => (o.u, o.armed),
            Mode::SafeStop => {
                // A fallen pendulum is not chased: brake the cart to rest, then disarm.
                let v = js.velocity.first().copied().unwrap_or(0.0);
                if v.abs() >= 0.01 {
                    (brake(v, 0.05, b.lq.acceleration_limit()), true)
                } else {
                    (0.0, false)
                }
            }
            _ => (0.0, false),
        };
        Ok(TwoDofOutput {
            u,
            armed,
            mode: b.mode,
            plan_time: 0.0,
            tracking_error: 0.0,
        })
    }

    fn on_state(&mut self, js: &JointState, ctx: &mut Context<'_>) {
        if let Err(e) = self.plausible(js) {
            self.reject(&e);
            return;
        }
        let t = js.header.stamp.as_secs_f64();
        if self.autostart == Autostart::On {
            if let Law::Balance(b) = &mut self.law {
                if b.mode == Mode::Idle {
                    b.mode = Mode::Balance;
                    b.reason = "autostart".into();
                    log::info!("autostart at t = {t:.3} s -> balance");
                }
                self.alive_t = Some(t);
                self.autostart = Autostart::Off;
            }
        }
        self.maybe_autostart(t);
        let o = match &mut self.law {
            Law::Balance(b) => Self::balance_step(b, js),
            Law::Swingup(s) => match s.ctrl.as_mut() {
                None => Ok(TwoDofOutput {
                    u: 0.0,
                    armed: false,
                    mode: Mode::Idle,
                    plan_time: 0.0,
                    tracking_error: 0.0,
                }),
                Some(c) => c.step(js).map_err(|e| e.to_string()),
            },
        };
        let o = match o {
            Ok(o) => o,
            Err(e) => {
                self.reject(&e);
                return;
            }
        };
        self.last_state_t = Some(t);
        self.alive_t = Some(t);
        if let (Law::Balance(b), false) = (&self.law, self.reported_fault) {
            if let Some(f) = b.lq.fault() {
                log::warn!("FAULT (braking to rest, then outputs disarmed): {f}");
                self.reported_fault = true;
            }
        }
        self.status(&js.header, &o, ctx);
        self.after_decision(t, &o, ctx);
        let out = ControlOutput {
            u: o.u,
            armed: o.armed,
        };
        match self.index.lookup_or_infer(js.header.stamp, self.period) {
            Some((answers, exact)) => {
                if !exact {
                    self.inferred += 1;
                }
                self.publish(out, answers, &js.header, ctx);
            }
            // No sample seen yet (the state overtook the very first one): answer when it
            // comes, so that the command names its sample.
            None => {
                if let Some((_, held, h)) = self.held_answer.take() {
                    self.inferred += 1;
                    self.publish(held, 0, &h, ctx);
                }
                self.held_answer = Some((js.header.stamp, out, js.header.clone()));
            }
        }
    }

    /// The end-of-run rule, after each decision at sample time `t`.
    fn after_decision(&mut self, t: f64, o: &TwoDofOutput, ctx: &mut Context<'_>) {
        let Some(after) = self.cfg.exit_after_balance_s else {
            return;
        };
        if self.finished {
            return;
        }
        let settled = o.mode == Mode::Balance || (o.mode == Mode::SafeStop && !o.armed);
        if !settled {
            self.settled_since = None;
            return;
        }
        let since = *self.settled_since.get_or_insert(t);
        let wait = if o.mode == Mode::Balance { after } else { 0.5 };
        if t - since >= wait {
            self.finished = true;
            log::info!(
                "run finished at t = {t:.3} s in mode {}{}",
                o.mode.name(),
                if self.cfg.hold_after_finish {
                    "; holding until shut down"
                } else {
                    ""
                }
            );
            if !self.cfg.hold_after_finish {
                ctx.finish(0, format!("run finished in mode {}", o.mode.name()));
            }
        }
    }
}

impl Node for ControllerNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.input::<JointState>(self.topics.joint_states(), Qos::STREAM);
        p.input::<StringMsg>(self.topics.controller_command(), Qos::DEFAULT);
        if matches!(self.law, Law::Swingup(_)) {
            p.input::<Plan>(self.topics.plan(), Qos::LATCHED);
        }
        p.output::<RcpCommand>(self.topics.command(), Qos::STREAM);
        p.output::<ControllerStatus>(self.topics.controller_status(), Qos::STREAM);
        if matches!(self.law, Law::Swingup(_)) {
            p.output::<JointState>(self.topics.controller_reference(), Qos::STREAM);
        }
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        match (input, msg) {
            (IN_SAMPLE, Message::RcpSample(s)) => self.on_sample(s, ctx),
            (IN_STATE, Message::JointState(js)) => self.on_state(js, ctx),
            (IN_OPERATOR, Message::String(c)) => self.operator(&c.data),
            (IN_PLAN, Message::Plan(p)) => self.plan(p),
            _ => {}
        }
    }

    fn diagnostics(&self, r: &mut Report) {
        let refused = self.plans_refused();
        let fault = match &self.law {
            Law::Balance(b) => b.lq.fault().map(str::to_string),
            Law::Swingup(_) => None,
        };
        r.status(
            if fault.is_some() {
                DiagnosticStatus::ERROR
            } else if refused > 0 || self.bad_states > 0 {
                DiagnosticStatus::WARN
            } else {
                DiagnosticStatus::OK
            },
            fault.unwrap_or_else(|| match &self.law {
                Law::Balance(b) => format!("{} at {}", self.mode().name(), b.eq_name),
                Law::Swingup(s) if s.ctrl.is_none() => "no plan".into(),
                Law::Swingup(_) => self.mode().name().into(),
            }),
        );
        r.value("mode", self.mode().name());
        r.value("commands", self.seq);
        r.value("bad_states", self.bad_states);
        r.value("inferred_sample_sequences", self.inferred);
        match &self.law {
            // The gain in use and the weights it was designed with, each number in its
            // shortest round-trip form, so that a recording shows exactly which law ran.
            Law::Balance(b) => {
                r.value("gain", RoundTrip(b.lq.gain()));
                r.value("q", RoundTrip(&b.lq.config().weights.q));
                r.value("r", b.lq.config().weights.r);
            }
            Law::Swingup(_) => r.value("plans_refused", refused),
        }
    }

    /// The settings as ROS 2 parameters: what the command line fixed is read-only; the
    /// supervisor's bounds may change, but only while the outputs are off (idle), so that a
    /// running law never sees its supervision change under it.
    fn parameters(&self) -> Vec<ParamDecl> {
        let mut p = vec![
            ParamDecl::read_only(
                "mode",
                ParamValue::String(
                    match self.law {
                        Law::Balance(_) => "balance",
                        Law::Swingup(_) => "swingup",
                    }
                    .into(),
                ),
                "the law: balance (LQR at an equilibrium) or swingup (2-DOF along a plan)",
            ),
            ParamDecl::read_only(
                "rig",
                ParamValue::String(self.cfg.rig.name.clone()),
                "the rig the gains are designed on",
            ),
            ParamDecl::read_only(
                "rate_hz",
                ParamValue::Double(self.cfg.rate_hz),
                "the unit's sample rate [Hz]",
            )
            .double_range(1.0, 2000.0, 0.0),
            ParamDecl::new(
                "state_timeout_s",
                ParamValue::Double(self.cfg.state_timeout_s),
                "safe stop when samples come but no joint state for this long [s of sample time]",
            )
            .double_range(0.001, 1.0, 0.0)
            .constraints("only while the controller is idle (outputs off)"),
            ParamDecl::new(
                "max_rate",
                ParamValue::Double(self.cfg.max_rate),
                "joint states with a |velocity| beyond this are rejected [m/s, rad/s]",
            )
            .double_range(0.1, 1000.0, 0.0)
            .constraints("only while the controller is idle (outputs off)"),
        ];
        if let Law::Balance(b) = &self.law {
            let w = &b.lq.config().weights;
            let redesign =
                "only while the controller is idle; each change redesigns the gain (CARE)";
            for (name, &q) in weight_names(b.lq.config().equilibrium.n_links())
                .iter()
                .zip(&w.q)
            {
                p.push(
                    ParamDecl::new(
                        name,
                        ParamValue::Double(q),
                        "LQ state weight (diagonal of Q) [1/unit² of the state]",
                    )
                    .double_range(0.0, 1e6, 0.0)
                    .constraints(redesign),
                );
            }
            p.push(
                ParamDecl::new("r", ParamValue::Double(w.r), "LQ input weight R [s⁴/m²]")
                    .double_range(1e-6, 1e6, 0.0)
                    .constraints(redesign),
            );
        }
        if let Law::Swingup(s) = &self.law {
            // Fixed at start: the plan's time-varying gains and the balance after it are
            // designed once, when the plan is accepted.
            let l = &s.limits;
            let ro = |name: &str, v: f64, what: &str| {
                ParamDecl::read_only(name, ParamValue::Double(v), what)
            };
            p.push(ro(
                "max_tracking_error",
                l.max_tracking_error,
                "safe stop while tracking when the largest |θ − θ*| exceeds this [rad]",
            ));
            p.push(ro(
                "max_balance_angle",
                l.max_balance_angle,
                "safe stop in balance when a joint is further than this from the target [rad]",
            ));
            p.push(ro(
                "feedforward_lead",
                l.feedforward_lead,
                "how far ahead u*(τ) is evaluated [s]",
            ));
            p.push(ro(
                "start_after_s",
                s.start_after_s,
                "the autostart comes this long after the plan arrived [s of sample time]",
            ));
            p.push(ParamDecl::read_only(
                "hold_at_start",
                ParamValue::Bool(s.hold_at_start),
                "balance at the plan's start from its arrival until the autostart",
            ));
            p.push(ParamDecl::read_only(
                "balance_gain",
                ParamValue::String(if s.balance_weights.is_some() { "lqr" } else { "plan" }.into()),
                "the balance after the swing-up: lqr (the LQR of the weights below at the plan's end) or plan (the plan's gain K(T))",
            ));
            if let Some(w) = &s.balance_weights {
                let n = s.model.n_links();
                for (name, &q) in weight_names(n).iter().zip(&w.q) {
                    p.push(ro(
                        name,
                        q,
                        "LQ state weight (diagonal of Q) of the balance after the swing-up [1/unit² of the state]",
                    ));
                }
                p.push(ro(
                    "r",
                    w.r,
                    "LQ input weight R of the balance after the swing-up [s⁴/m²]",
                ));
            }
        }
        p
    }

    fn set_parameter(&mut self, name: &str, value: &ParamValue) -> Result<(), String> {
        if self.mode() != Mode::Idle {
            return Err(format!(
                "{name} can only change while the controller is idle; it is {} (send stop, then reset)",
                self.mode().name()
            ));
        }
        match (name, value) {
            ("state_timeout_s", ParamValue::Double(v)) => self.cfg.state_timeout_s = *v,
            ("max_rate", ParamValue::Double(v)) => self.cfg.max_rate = *v,
            (_, ParamValue::Double(v)) if name == "r" || name.starts_with("q_") => {
                let Law::Balance(b) = &mut self.law else {
                    return Err(format!("{name}: the swing-up's weights are fixed at start"));
                };
                let mut cfg = b.lq.config().clone();
                let names = weight_names(cfg.equilibrium.n_links());
                match names.iter().position(|n| n == name) {
                    Some(i) => cfg.weights.q[i] = *v,
                    None if name == "r" => cfg.weights.r = *v,
                    None => return Err(format!("{name} is not a weight")),
                }
                let lq = LqBalance::new(&self.cfg.rig, cfg)
                    .map_err(|e| format!("{name} = {v} refused: the LQR has no solution: {e}"))?;
                log_gain(&format!("{name} = {v}: LQR at {}", b.eq_name), &lq);
                b.lq = lq;
            }
            _ => return Err(format!("{name} cannot be changed while the node runs")),
        }
        Ok(())
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        log::info!(
            "{} commands, {} bad states, {} sample sequences inferred, mode {}: {}",
            self.seq,
            self.bad_states,
            self.inferred,
            self.mode().name(),
            self.reason()
        );
    }
}

/// The FNV-1a hash plans carry for a rig file's text.
pub fn rig_hash(rig_text: &str) -> String {
    rig::text_hash(rig_text)
}

/// The plan's state at plan time `tau` as a joint state of the rig's joints (positions y,
/// θ1..θN [m, rad], velocities [m/s, rad/s]; ∫y left out), stamped as the step's state.
fn reference_state(c: &TwoDof, header: &Header, tau: f64) -> JointState {
    let x = c.reference().at(tau).x;
    let names = c.joint_names().to_vec();
    let k = names.len();
    JointState {
        header: header.clone(),
        name: names,
        position: x[..k].to_vec(),
        velocity: x[k..2 * k].to_vec(),
        effort: Vec::new(),
    }
}
