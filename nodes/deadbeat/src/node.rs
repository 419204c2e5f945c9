//! The deadbeat controller as a [`Node`]: one command and one `deadbeat/signals` message per
//! joint state, the arm set-point schedule and the run length, all in sample time (the joint
//! states' stamps), so that a run is the same in real time and in lockstep.

use pendulum_controller::SampleIndex;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::{DiagnosticStatus, Header, JointState, RcpCommand, RcpSample};
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use crate::{ControlMode, DeadbeatController, StepOutput};

/// Input: the samples (sample sequences by stamp).
pub const IN_SAMPLE: usize = 0;
/// Input: the joint states.
pub const IN_STATE: usize = 1;
/// Output: the commands.
pub const OUT_COMMAND: usize = 0;
/// Output: the controller's signals.
pub const OUT_SIGNALS: usize = 1;

/// Names of the values on `deadbeat/signals`, in `position`.
pub const SIGNALS: [&str; 7] = [
    "voltage",
    "u",
    "w",
    "arm_setpoint",
    "pendulum_energy",
    "mode",
    "deadbeat_sample",
];

/// Bad joint states are logged for the first ten, then every this many.
const LOG_EVERY: u64 = 1000;

/// The code of a mode on `deadbeat/signals`: 0 swing-up, 1 deadbeat episode, 2 deadbeat
/// hold, 3 LQ.
pub fn mode_code(m: ControlMode) -> f64 {
    match m {
        ControlMode::SwingUp => 0.0,
        ControlMode::Deadbeat { .. } => 1.0,
        ControlMode::Hold => 2.0,
        ControlMode::Lq => 3.0,
    }
}

/// The `deadbeat/signals` message of one step.
pub fn signals(header: &Header, o: &StepOutput, setpoint: f64) -> JointState {
    JointState {
        header: header.clone(),
        name: SIGNALS.iter().map(|s| s.to_string()).collect(),
        position: vec![
            o.voltage,
            o.u,
            o.w,
            setpoint,
            o.energy,
            mode_code(o.mode),
            if o.deadbeat_sample { 1.0 } else { 0.0 },
        ],
        velocity: vec![],
        effort: vec![],
    }
}

/// What the node does besides the controller.
#[derive(Debug, Clone)]
pub struct DeadbeatNodeConfig {
    /// Topic namespace.
    pub ns: String,
    /// Where the motor voltage goes (PWM channel and full scale).
    pub map: RotaryChannelMap,
    /// Arm set-point changes: (seconds after the first joint state, angle [rad]), sorted.
    pub setpoints: Vec<(f64, f64)>,
    /// Finish this long [s] after the first joint state.
    pub exit_after_s: Option<f64>,
}

/// The deadbeat node (see the crate doc for its topics).
pub struct DeadbeatNode {
    name: String,
    topics: RigTopics,
    cfg: DeadbeatNodeConfig,
    ctl: DeadbeatController,
    period: f64,
    index: SampleIndex,
    seq: u32,
    bad_states: u64,
    inferred: u64,
    t_first: Option<f64>,
    next_setpoint: usize,
    last_mode: ControlMode,
    finished: bool,
}

impl DeadbeatNode {
    /// A node around `ctl` (already in its start mode).
    pub fn new(cfg: DeadbeatNodeConfig, ctl: DeadbeatController) -> Self {
        let topics = RigTopics::new(&cfg.ns);
        let mut cfg = cfg;
        cfg.setpoints.sort_by(|a, b| a.0.total_cmp(&b.0));
        DeadbeatNode {
            name: topics.node("deadbeat"),
            topics,
            period: ctl.config().tick_s(),
            last_mode: ctl.mode(),
            ctl,
            cfg,
            index: SampleIndex::new(256),
            seq: 0,
            bad_states: 0,
            inferred: 0,
            t_first: None,
            next_setpoint: 0,
            finished: false,
        }
    }

    /// The controller.
    pub fn controller(&self) -> &DeadbeatController {
        &self.ctl
    }

    /// Commands sent.
    pub fn commands(&self) -> u32 {
        self.seq
    }

    /// Joint states that could not be used.
    pub fn bad_states(&self) -> u64 {
        self.bad_states
    }

    fn bad(&mut self, why: &dyn std::fmt::Display) {
        self.bad_states += 1;
        if self.bad_states <= 10 || self.bad_states.is_multiple_of(LOG_EVERY) {
            log::warn!("joint state rejected ({} so far): {why}", self.bad_states);
        }
    }

    fn on_state(&mut self, js: &JointState, ctx: &mut Context<'_>) {
        let t = js.header.stamp.as_secs_f64();
        let t0 = *self.t_first.get_or_insert(t);
        while let Some(&(ts, r)) = self.cfg.setpoints.get(self.next_setpoint) {
            if t - t0 < ts - 1e-9 {
                break;
            }
            self.next_setpoint += 1;
            match self.ctl.set_arm_setpoint(r) {
                Ok(()) => log::info!("arm set-point {r} rad at {ts} s"),
                Err(e) => log::warn!("arm set-point {r} rad at {ts} s refused: {e}"),
            }
        }
        if let (Some(after), false) = (self.cfg.exit_after_s, self.finished) {
            if t - t0 >= after {
                // This state is still answered; then the run ends.
                self.finished = true;
                ctx.finish(0, format!("{after} s after the first joint state"));
            }
        }
        let out = match self.ctl.step(js, t) {
            Ok(o) => o,
            Err(e) => {
                self.bad(&e);
                return;
            }
        };
        if std::mem::discriminant(&out.mode) != std::mem::discriminant(&self.last_mode) {
            log::info!("{:.3} s: {:?} -> {:?}", t - t0, self.last_mode, out.mode);
            self.last_mode = out.mode;
        }
        let answers = match self.index.lookup_or_infer(js.header.stamp, self.period) {
            Some((a, exact)) => {
                if !exact {
                    self.inferred += 1;
                }
                a
            }
            None => {
                self.inferred += 1;
                0
            }
        };
        self.seq = self.seq.wrapping_add(1);
        let mut cmd = RcpCommand {
            header: js.header.clone(),
            sequence: self.seq,
            answers_sample: answers,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        if let Some(p) = cmd.pwm.get_mut(self.cfg.map.motor_pwm) {
            *p = self.cfg.map.volts_to_duty(out.voltage);
        }
        ctx.publish(OUT_COMMAND, cmd);
        ctx.publish(OUT_SIGNALS, signals(&js.header, &out, self.ctl.setpoint()));
    }
}

impl Node for DeadbeatNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.input::<JointState>(self.topics.joint_states(), Qos::STREAM);
        p.output::<RcpCommand>(self.topics.command(), Qos::STREAM);
        p.output::<JointState>(self.topics.deadbeat_signals(), Qos::STREAM);
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        match (input, msg) {
            (IN_SAMPLE, Message::RcpSample(s)) => self.index.insert(s.header.stamp, s.sequence),
            (IN_STATE, Message::JointState(js)) => self.on_state(js, ctx),
            _ => {}
        }
    }

    fn diagnostics(&self, r: &mut Report) {
        let s = self.ctl.stats();
        r.status(
            if s.failures > 0 || self.bad_states > 0 {
                DiagnosticStatus::WARN
            } else {
                DiagnosticStatus::OK
            },
            format!("{:?}", self.ctl.mode()),
        );
        r.value("commands", self.seq);
        r.value("bad_states", self.bad_states);
        r.value("inferred_sequences", self.inferred);
        r.value("episodes", s.episodes);
        r.value("solves", s.solves);
        r.value("tail_solves", s.tail_solves);
        r.value("solve_failures", s.failures);
        r.value("catches", s.catches);
        r.value("falls", s.falls);
    }

    /// The deadbeat design, read-only (the sequences are designed at start): horizon N,
    /// period T, the smoothing element's ωn and ζ, the unit rate, the input weight.
    fn parameters(&self) -> Vec<ParamDecl> {
        let c = self.ctl.config();
        let ro = ParamDecl::read_only;
        let d = ParamValue::Double;
        vec![
            ro(
                "horizon",
                ParamValue::Integer(c.horizon as i64),
                "N: samples to settle (≥ 6)",
            ),
            ro(
                "period_s",
                d(c.period_s),
                "T: the deadbeat sample period [s]",
            ),
            ro(
                "omega_n",
                d(c.omega_n),
                "ωn of the 2nd-order smoothing element [rad/s]",
            ),
            ro("zeta", d(c.zeta), "ζ of the smoothing element"),
            ro(
                "unit_rate_hz",
                d(c.unit_rate_hz),
                "the unit's sample rate [Hz]",
            ),
            ro(
                "input_weight",
                d(c.input_weight),
                "r: weight on v_k² (N > 6)",
            ),
            ro(
                "resolve_min_horizon",
                ParamValue::Integer(c.resolve_min_horizon as i64),
                "shrinking horizon: re-solved while at least this many samples remain",
            ),
        ]
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        log::info!(
            "{} commands, {} bad states, {} sample sequences inferred; {:?}",
            self.seq,
            self.bad_states,
            self.inferred,
            self.ctl.stats()
        );
    }
}
