//! The identification nodes: [`ExciterNode`] drives the cart for the experiments,
//! [`FrictionMonitorNode`] tracks the joint frictions online during any run. Both decide in
//! sample time (the unit's clock in the samples), so a run is the same in real time and in
//! lockstep.

use std::collections::{BTreeMap, VecDeque};

use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue, RcpCommand, RcpSample};
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{Context, Message, Node, Ports, Qos, Report};

use crate::{FrictionEstimate, FrictionTracker, Multisine};

/// Input of both nodes: the samples.
pub const IN_SAMPLE: usize = 0;
/// Input of the friction monitor: the commands applied.
pub const IN_COMMAND: usize = 1;
/// Output of the exciter: the commands.
pub const OUT_COMMAND: usize = 0;
/// Output of the friction monitor: its estimate after every window.
pub const OUT_ESTIMATE: usize = 0;

/// Answers every sample with one armed command: the cart acceleration of the multisine, or
/// 0 (the cart held still while released links swing freely).
pub struct ExciterNode {
    name: String,
    topics: RigTopics,
    map: ChannelMap,
    signal: Option<Multisine>,
    period: f64,
    seq: u32,
    t0_us: Option<u64>,
    done_reported: bool,
}

impl ExciterNode {
    /// An exciter under namespace `ns` for a unit sampling at `rate_hz`, with the multisine
    /// `signal` (`None`: hold, u = 0), the acceleration written through `map`.
    pub fn new(ns: &str, map: ChannelMap, rate_hz: f64, signal: Option<Multisine>) -> Self {
        let topics = RigTopics::new(ns);
        ExciterNode {
            name: topics.node("exciter"),
            topics,
            map,
            signal,
            period: 1.0 / rate_hz,
            seq: 0,
            t0_us: None,
            done_reported: false,
        }
    }

    /// Commands sent.
    pub fn commands(&self) -> u32 {
        self.seq
    }

    fn on_sample(&mut self, s: &RcpSample, ctx: &mut Context<'_>) {
        let t0 = *self.t0_us.get_or_insert(s.unit_time_us);
        let t = s.unit_time_us.saturating_sub(t0) as f64 * 1e-6;
        // The answer to this sample is applied over the next sample interval: its midpoint.
        let u = self
            .signal
            .as_ref()
            .map_or(0.0, |m| m.acceleration(t + 1.5 * self.period));
        if let Some(m) = &self.signal {
            if t > m.spec().duration_s && !self.done_reported {
                log::info!("multisine finished at t = {t:.3} s; holding");
                self.done_reported = true;
            }
        }
        self.seq = self.seq.wrapping_add(1);
        let mut c = RcpCommand {
            header: s.header.clone(),
            sequence: self.seq,
            answers_sample: s.sequence,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        if let Some(v) = c.dac.get_mut(self.map.accel_dac) {
            *v = self.map.accel_to_volts(u);
        }
        ctx.publish(OUT_COMMAND, c);
    }
}

impl Node for ExciterNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.output::<RcpCommand>(self.topics.command(), Qos::STREAM);
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        if let (IN_SAMPLE, Message::RcpSample(s)) = (input, msg) {
            self.on_sample(s, ctx);
        }
    }

    fn diagnostics(&self, r: &mut Report) {
        r.status(
            DiagnosticStatus::OK,
            match (&self.signal, self.done_reported) {
                (None, _) => "hold (u = 0)",
                (Some(_), false) => "multisine",
                (Some(_), true) => "multisine finished; holding",
            },
        );
        r.value("commands", self.seq);
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        log::info!("{} commands sent", self.seq);
    }
}

/// Recent commands remembered for the samples that report them.
const COMMAND_HISTORY: usize = 4096;
/// Samples waiting for their command; beyond this the oldest is given up.
const MAX_WAITING: usize = 200;

/// Tracks the joint friction coefficients from the encoder samples and the commands applied
/// ([`FrictionTracker`]), and publishes the estimate on `/diagnostics` after every window.
pub struct FrictionMonitorNode {
    name: String,
    topics: RigTopics,
    rig: Rig,
    map: ChannelMap,
    tracker: FrictionTracker,
    /// Applied cart acceleration by command sequence.
    commands: BTreeMap<u32, f64>,
    /// Samples waiting until the command they report is known, oldest first.
    waiting: VecDeque<RcpSample>,
    used: u64,
    dropped: u64,
    last: Option<FrictionEstimate>,
}

impl FrictionMonitorNode {
    /// A monitor under namespace `ns` of `rig` (its model; its frictions are the start
    /// estimate), wired as `map`, with `tracker`.
    pub fn new(ns: &str, rig: Rig, map: ChannelMap, tracker: FrictionTracker) -> Self {
        let topics = RigTopics::new(ns);
        FrictionMonitorNode {
            name: topics.node("friction_monitor"),
            topics,
            rig,
            map,
            tracker,
            commands: BTreeMap::new(),
            waiting: VecDeque::new(),
            used: 0,
            dropped: 0,
            last: None,
        }
    }

    /// The estimate now.
    pub fn estimate(&self) -> FrictionEstimate {
        self.tracker.estimate()
    }

    /// Samples used and dropped (their command never came).
    pub fn counts(&self) -> (u64, u64) {
        (self.used, self.dropped)
    }

    fn theta(&self, s: &RcpSample) -> Option<Vec<f64>> {
        let n = self.rig.links.len();
        (0..n)
            .map(|i| {
                let counts = *s.encoder.get(*self.map.link_encoders.get(i)?)?;
                let zero = self.map.link_zero_rad.get(i).copied().unwrap_or(0.0);
                let theta = self.rig.sensors.link_angle(i, counts as f64, zero);
                theta.is_finite().then_some(theta)
            })
            .collect()
    }

    /// Feeds the waiting samples whose command is known to the tracker, in order.
    fn drain(&mut self, ctx: &mut Context<'_>) {
        while let Some(s) = self.waiting.front() {
            let u = if s.last_command_sequence == 0 {
                Some(0.0)
            } else {
                self.commands.get(&s.last_command_sequence).copied()
            };
            let Some(u) = u else {
                if self.waiting.len() > MAX_WAITING {
                    // The command never came: this sample's input is unknown; restart.
                    self.waiting.pop_front();
                    self.dropped += 1;
                    self.tracker.push(&[f64::NAN], 0.0);
                    continue;
                }
                break;
            };
            let Some(s) = self.waiting.pop_front() else {
                break;
            };
            let theta = self.theta(&s).unwrap_or_default();
            self.used += 1;
            if let Some(e) = self.tracker.push(&theta, u) {
                ctx.publish(OUT_ESTIMATE, self.estimate_message(&s, &e));
                self.last = Some(e);
            }
        }
    }

    fn estimate_message(&self, s: &RcpSample, e: &FrictionEstimate) -> DiagnosticArray {
        let mut values = vec![
            KeyValue::new("windows", e.windows),
            KeyValue::new("samples_used", self.used),
            KeyValue::new("samples_dropped", self.dropped),
            KeyValue::new("window_rms_rad", format!("{:.3e}", e.rms_rad)),
        ];
        for (i, (c, se)) in e.c.iter().zip(&e.std_error).enumerate() {
            values.push(KeyValue::new(&format!("c{}", i + 1), format!("{c:.6e}")));
            values.push(KeyValue::new(
                &format!("c{}_std_error", i + 1),
                format!("{se:.3e}"),
            ));
        }
        DiagnosticArray {
            header: s.header.clone(),
            status: vec![pendulum_msgs::DiagnosticStatus {
                level: DiagnosticStatus::OK,
                name: "pendulum_identify: friction".into(),
                message: format!("c = [{}] N m s/rad", join(&e.c, |c| format!("{c:.3e}"))),
                hardware_id: format!("rig:{}", self.rig.name),
                values,
            }],
        }
    }
}

fn join(v: &[f64], f: impl Fn(f64) -> String) -> String {
    v.iter().map(|&x| f(x)).collect::<Vec<_>>().join(", ")
}

impl Node for FrictionMonitorNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.input::<RcpCommand>(self.topics.command(), Qos::STREAM);
        p.output::<DiagnosticArray>(topics::DIAGNOSTICS, Qos::DEFAULT);
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        match (input, msg) {
            (IN_COMMAND, Message::RcpCommand(c)) => {
                let u = if c.flags & RcpCommand::FLAG_ARM != 0 {
                    c.dac
                        .get(self.map.accel_dac)
                        .map_or(0.0, |&v| self.map.volts_to_accel(v))
                } else {
                    0.0
                };
                self.commands.insert(c.sequence, u);
                while self.commands.len() > COMMAND_HISTORY {
                    self.commands.pop_first();
                }
            }
            (IN_SAMPLE, Message::RcpSample(s)) => self.waiting.push_back(s.clone()),
            _ => return,
        }
        self.drain(ctx);
    }

    fn diagnostics(&self, r: &mut Report) {
        r.status(
            if self.dropped > 0 {
                DiagnosticStatus::WARN
            } else {
                DiagnosticStatus::OK
            },
            match &self.last {
                None => "no window yet".to_string(),
                Some(e) => format!(
                    "{} windows, c = [{}] N m s/rad",
                    e.windows,
                    join(&e.c, |c| format!("{c:.3e}"))
                ),
            },
        );
        r.value("samples_used", self.used);
        r.value("samples_dropped", self.dropped);
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        let e = self.tracker.estimate();
        log::info!(
            "{} windows, {} samples ({} dropped); c = {:?}, s.e. {:?}",
            e.windows,
            self.used,
            self.dropped,
            e.c,
            e.std_error
        );
    }
}
