//! The node contract: a node declares its ports, and reacts to messages, timers and idleness
//! with the time passed in. It performs no I/O and reads no clock; an executor does both.

use std::any::Any;

use pendulum_msgs::{KeyValue, Time};

use crate::message::{Message, MsgKind, Payload};
use crate::params::{ParamDecl, ParamValue};
use crate::qos::Qos;

/// One input or output of a node: a topic, its message kind and QoS.
#[derive(Debug, Clone, PartialEq)]
pub struct Port {
    /// Fully qualified topic name, e.g. `/cart_pendulum/rcp/sample`.
    pub topic: String,
    /// Message kind.
    pub kind: MsgKind,
    /// QoS.
    pub qos: Qos,
}

impl Port {
    /// A port of message type `T`.
    pub fn of<T: Payload>(topic: impl Into<String>, qos: Qos) -> Self {
        Port {
            topic: topic.into(),
            kind: T::KIND,
            qos,
        }
    }
}

/// What a node declares to its executor.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ports {
    /// Subscriptions; [`Node::on_message`] names them by index.
    pub inputs: Vec<Port>,
    /// Publications; [`Context::publish`] names them by index.
    pub outputs: Vec<Port>,
    /// Number of timer slots ([`Context::set_timer`] ids are `0..timers`).
    pub timers: usize,
    /// Call [`Node::on_idle`] when no input arrived for this long [s]. In real time that is
    /// measured on the executor's clock; in the one-process lockstep executor a node is idle
    /// when no message is in flight anywhere.
    pub idle_after: Option<f64>,
}

impl Ports {
    /// No ports.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an input of type `T` and returns its index.
    pub fn input<T: Payload>(&mut self, topic: impl Into<String>, qos: Qos) -> usize {
        self.inputs.push(Port::of::<T>(topic, qos));
        self.inputs.len() - 1
    }

    /// Adds an output of type `T` and returns its index.
    pub fn output<T: Payload>(&mut self, topic: impl Into<String>, qos: Qos) -> usize {
        self.outputs.push(Port::of::<T>(topic, qos));
        self.outputs.len() - 1
    }
}

/// How a node ended its run ([`Context::finish`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Finish {
    /// Process exit code when the node runs alone (0: success).
    pub code: i32,
    /// Why, for the log.
    pub reason: String,
}

/// A node's contribution to `/diagnostics`, once per second of its clock.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// `DiagnosticStatus::OK`, `WARN` or `ERROR`.
    pub level: u8,
    /// One-line summary.
    pub message: String,
    /// Counters and values.
    pub values: Vec<KeyValue>,
}

impl Report {
    /// Sets level and message.
    pub fn status(&mut self, level: u8, message: impl Into<String>) {
        self.level = level;
        self.message = message.into();
    }

    /// Adds a value.
    pub fn value(&mut self, key: &str, v: impl std::fmt::Display) {
        self.values.push(KeyValue::new(key, v));
    }
}

/// Where a node's publications go: an executor's delivery queue (in publication order).
pub trait Outbox {
    /// Output `output` published `msg`.
    fn push(&mut self, output: usize, msg: Message);
}

impl Outbox for Vec<(usize, Message)> {
    fn push(&mut self, output: usize, msg: Message) {
        Vec::push(self, (output, msg));
    }
}

/// Where the message being handled came from, as its transport numbers it: the DDS writer
/// and the writer's sequence number of the sample (1, 2, 3, … per writer), so that a node can
/// tell samples lost on the way from samples never sent (the recorder's gap statistics).
/// Executors that hand messages over in process, where nothing is lost, give none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Origin {
    /// The writer (its DDS GUID as a number): tells the publishers of one topic apart.
    pub writer: u128,
    /// The writer's sequence number of the sample.
    pub sequence: u64,
}

/// What a node may do while it handles an event: read the time, publish, set timers, end.
///
/// Handed to the node by its executor; its publications go straight into the executor's
/// queue and are delivered (in process) or published (on DDS) after the handler returns,
/// in order.
pub struct Context<'a> {
    now: Time,
    out: &'a mut dyn Outbox,
    timers: &'a mut [Option<Time>],
    finish: &'a mut Option<Finish>,
    origin: Option<Origin>,
}

impl<'a> Context<'a> {
    /// A context at `now` writing into the executor's buffers.
    pub fn new(
        now: Time,
        out: &'a mut dyn Outbox,
        timers: &'a mut [Option<Time>],
        finish: &'a mut Option<Finish>,
    ) -> Self {
        Context {
            now,
            out,
            timers,
            finish,
            origin: None,
        }
    }

    /// The same context, handling a message that came from `origin`.
    pub fn with_origin(mut self, origin: Option<Origin>) -> Self {
        self.origin = origin;
        self
    }

    /// Where the message being handled came from, when the executor knows (see [`Origin`]).
    pub fn origin(&self) -> Option<Origin> {
        self.origin
    }

    /// The node's clock: ROS time in real time, simulation time in lockstep.
    pub fn now(&self) -> Time {
        self.now
    }

    /// [`now`](Self::now) in seconds.
    pub fn now_s(&self) -> f64 {
        self.now.as_secs_f64()
    }

    /// Publishes `msg` on output `output`.
    pub fn publish(&mut self, output: usize, msg: impl Into<Message>) {
        self.out.push(output, msg.into());
    }

    /// Arms timer `id` to fire once at `at` (the node's clock); re-arming replaces it.
    /// An id outside the declared [`Ports::timers`] is ignored (and logged).
    pub fn set_timer(&mut self, id: usize, at: Time) {
        match self.timers.get_mut(id) {
            Some(t) => *t = Some(at),
            None => log::error!("timer {id} set but only {} are declared", self.timers.len()),
        }
    }

    /// Disarms timer `id`.
    pub fn cancel_timer(&mut self, id: usize) {
        if let Some(t) = self.timers.get_mut(id) {
            *t = None;
        }
    }

    /// When timer `id` fires next, if armed.
    pub fn timer(&self, id: usize) -> Option<Time> {
        self.timers.get(id).copied().flatten()
    }

    /// Ends the node's run with exit `code` (0: success). The executor calls [`Node::stop`]
    /// and stops delivering to the node; a node running alone ends its process with `code`.
    pub fn finish(&mut self, code: i32, reason: impl Into<String>) {
        if self.finish.is_none() {
            *self.finish = Some(Finish {
                code,
                reason: reason.into(),
            });
        }
    }

    /// Whether [`finish`](Self::finish) was called.
    pub fn finished(&self) -> bool {
        self.finish.is_some()
    }
}

/// A node: its state and decisions, driven by an executor.
///
/// Handlers take the time through their [`Context`]; they must not block, sleep, read a clock
/// or do I/O. A handler that meets bad input logs it (at a bounded rate) and carries on.
pub trait Node {
    /// Fully qualified node name, e.g. `/cart_pendulum/controller`.
    fn name(&self) -> &str;

    /// Inputs, outputs, timers and idleness. Called once, before [`start`](Self::start).
    fn ports(&self) -> Ports;

    /// The run begins (subscriptions matched where the executor waits for them).
    fn start(&mut self, _ctx: &mut Context<'_>) {}

    /// A message arrived on input `input`.
    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>);

    /// Timer `timer` fired.
    fn on_timer(&mut self, _timer: usize, _ctx: &mut Context<'_>) {}

    /// No input for [`Ports::idle_after`].
    fn on_idle(&mut self, _ctx: &mut Context<'_>) {}

    /// The node's `/diagnostics` status: level, message, values.
    fn diagnostics(&self, _report: &mut Report) {}

    /// The run ends (shutdown requested, or the node finished): last outputs, final log line.
    fn stop(&mut self, _ctx: &mut Context<'_>) {}

    /// The node's settings as ROS 2 parameters (name, value, description, range, read-only),
    /// with their current values. The DDS executor serves them to `ros2 param` and rclpy's
    /// parameter client; default: none.
    fn parameters(&self) -> Vec<ParamDecl> {
        Vec::new()
    }

    /// A request to set parameter `name` to `value`, which has passed its declaration's
    /// checks (known, same type, in range, not read-only: [`ParamDecl::check`]). Apply it and
    /// return `Ok`, or refuse it with the reason (e.g. not while the controller is armed).
    /// Default: every change is refused.
    fn set_parameter(&mut self, name: &str, _value: &ParamValue) -> Result<(), String> {
        Err(format!("{name} cannot be changed while the node runs"))
    }
}

/// A [`Node`] that can be downcast, for executors that hold nodes of several types.
pub trait AnyNode: Node + Any {
    /// As `&dyn Any`.
    fn as_any(&self) -> &dyn Any;
    /// As `&mut dyn Any`.
    fn as_any_mut(&mut self) -> &mut dyn Any;
    /// As `Box<dyn Any>`.
    fn into_any(self: Box<Self>) -> Box<dyn Any>;
}

impl<T: Node + Any> AnyNode for T {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
    fn into_any(self: Box<Self>) -> Box<dyn Any> {
        self
    }
}

/// Whether a report is due: once per `period` seconds of a node's clock, the first one
/// `period` after the first look. Executors use it for `/diagnostics`.
#[derive(Debug, Clone, Default)]
pub struct Every {
    next: Option<Time>,
    period_ns: i64,
}

impl Every {
    /// Every `period_s` seconds.
    pub fn new(period_s: f64) -> Self {
        Every {
            next: None,
            period_ns: (period_s * 1e9).round().max(1.0) as i64,
        }
    }

    /// Whether a report is due at `now` (the first call only arms it). After a jump of
    /// several periods one report is due, not one per period missed.
    pub fn due(&mut self, now: Time) -> bool {
        match self.next {
            None => {
                self.next = Some(Time::from_nanos(now.as_nanos() + self.period_ns));
                false
            }
            Some(n) if now >= n => {
                let mut next = n.as_nanos() + self.period_ns;
                if next <= now.as_nanos() {
                    next = now.as_nanos() + self.period_ns;
                }
                self.next = Some(Time::from_nanos(next));
                true
            }
            Some(_) => false,
        }
    }

    /// When the next report is due, once armed.
    pub fn next(&self) -> Option<Time> {
        self.next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fires_once_per_period_and_skips_missed_ones() {
        let mut e = Every::new(1.0);
        assert!(!e.due(Time::from_secs_f64(0.0)));
        assert!(!e.due(Time::from_secs_f64(0.999)));
        assert!(e.due(Time::from_secs_f64(1.0)));
        assert!(!e.due(Time::from_secs_f64(1.5)));
        assert!(e.due(Time::from_secs_f64(2.0)));
        // A jump over several periods gives one report, then the period again.
        assert!(e.due(Time::from_secs_f64(10.2)));
        assert!(!e.due(Time::from_secs_f64(11.0)));
        assert!(e.due(Time::from_secs_f64(11.2)));
    }
}
