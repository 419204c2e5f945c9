//! The one-process lockstep executor: a whole node set in one thread on a simulated clock.
//!
//! Messages are handed over by reference, in the order they were published (FIFO), each to
//! its subscribers in the order the nodes were added, so a run is a pure function of its
//! nodes and inputs: the same run twice gives the same messages, byte for byte.
//!
//! The clock is the newest `rosgraph_msgs/Clock` any node published (the simulator's, in
//! lockstep), as a ROS node with `use_sim_time` sees it; timers and scheduled inputs fire when
//! it passes them. When no message is in flight the nodes that declared
//! [`Ports::idle_after`](crate::Ports::idle_after) are idle (the simulator then ticks with the
//! command it holds, as it does after its step timeout over DDS); if that produces nothing
//! either, the clock jumps to the next timer or scheduled input, and a run with none of those
//! left is over.
//!
//! `/diagnostics` (`diagnostic_msgs/DiagnosticArray`) is published for every node once per
//! second of the clock, stamped with it, to whoever subscribes in the set.

use std::collections::VecDeque;

use pendulum_msgs::{DiagnosticArray, DiagnosticStatus, Header, Time};

use crate::message::{Message, MsgKind};
use crate::node::{AnyNode, Context, Every, Finish, Outbox, Ports, Report};
use crate::qos::Qos;
use crate::topics;

/// Errors of assembling a node set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LockstepError {
    /// Two ports on one topic disagree on the type.
    #[error("topic {topic}: {a} and {b} disagree on its type ({ka:?} vs {kb:?})")]
    TypeMismatch {
        /// Topic.
        topic: String,
        /// One node.
        a: String,
        /// The other.
        b: String,
        /// Its kind there.
        ka: MsgKind,
        /// And here.
        kb: MsgKind,
    },
    /// A node handle of another executor, or of the wrong type.
    #[error("no node {0} of that type in this executor")]
    NoSuchNode(usize),
}

/// Handle of a node in a [`Lockstep`] executor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeId(usize);

/// Why [`Lockstep::run`] returned.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEnd {
    /// A node finished ([`Context::finish`]).
    Finished {
        /// Its name.
        node: String,
        /// How.
        finish: Finish,
    },
    /// The clock reached the `until` time.
    Until,
    /// Nothing left to do: no message in flight, no idle node acted, no timer or input due.
    Quiescent,
    /// The delivery budget of the call was used up.
    Budget,
}

struct Slot {
    node: Box<dyn AnyNode>,
    name: String,
    ports: Ports,
    timers: Vec<Option<Time>>,
    finish: Option<Finish>,
    stopped: bool,
    diag: Every,
    /// For each output: the (node, input) pairs it is delivered to.
    routes: Vec<Vec<(usize, usize)>>,
}

/// The publications of node `slot`, straight into the delivery queue.
struct Pending<'q> {
    slot: usize,
    outputs: usize,
    name: &'q str,
    queue: &'q mut VecDeque<(Source, Message)>,
}

impl Outbox for Pending<'_> {
    fn push(&mut self, output: usize, msg: Message) {
        if output < self.outputs {
            self.queue.push_back((Source::Node(self.slot, output), msg));
        } else {
            log::error!("{}: output {output} is not declared", self.name);
        }
    }
}

/// Where a message in flight came from.
#[derive(Clone, Copy)]
enum Source {
    Node(usize, usize),
    /// Executor-made `/diagnostics`, or a scheduled/injected message on this topic index.
    Topic(usize),
}

/// A node set run in lockstep in one thread.
pub struct Lockstep {
    slots: Vec<Slot>,
    /// Topic index → its subscribers (node, input), for executor-made and injected messages.
    topics: Vec<(String, Vec<(usize, usize)>)>,
    queue: VecDeque<(Source, Message)>,
    now: Time,
    started: bool,
    /// Scheduled inputs (time, topic index, message), soonest last.
    scheduled: Vec<(Time, usize, Message)>,
    diagnostics_period_s: f64,
    delivered: u64,
}

impl Default for Lockstep {
    fn default() -> Self {
        Self::new()
    }
}

impl Lockstep {
    /// An empty executor at time 0.
    pub fn new() -> Self {
        Lockstep {
            slots: Vec::new(),
            topics: Vec::new(),
            queue: VecDeque::new(),
            now: Time::default(),
            started: false,
            scheduled: Vec::new(),
            diagnostics_period_s: 1.0,
            delivered: 0,
        }
    }

    /// `/diagnostics` every `s` seconds of the clock (default 1; 0 = none).
    pub fn diagnostics_period(mut self, s: f64) -> Self {
        self.diagnostics_period_s = s;
        self
    }

    /// Adds a node (before the first run).
    pub fn add<N: AnyNode>(&mut self, node: N) -> NodeId {
        self.add_boxed(Box::new(node))
    }

    /// Adds a boxed node (before the first run).
    pub fn add_boxed(&mut self, node: Box<dyn AnyNode>) -> NodeId {
        let ports = node.ports();
        self.slots.push(Slot {
            timers: vec![None; ports.timers],
            name: node.name().to_string(),
            ports,
            node,
            finish: None,
            stopped: false,
            diag: Every::new(self.diagnostics_period_s.max(1e-9)),
            routes: Vec::new(),
        });
        NodeId(self.slots.len() - 1)
    }

    /// The node `id` as its concrete type.
    pub fn node<N: AnyNode>(&self, id: NodeId) -> Result<&N, LockstepError> {
        self.slots
            .get(id.0)
            .and_then(|s| s.node.as_any().downcast_ref::<N>())
            .ok_or(LockstepError::NoSuchNode(id.0))
    }

    /// The node `id` as its concrete type, mutably (e.g. to change a setting between runs).
    pub fn node_mut<N: AnyNode>(&mut self, id: NodeId) -> Result<&mut N, LockstepError> {
        self.slots
            .get_mut(id.0)
            .and_then(|s| s.node.as_any_mut().downcast_mut::<N>())
            .ok_or(LockstepError::NoSuchNode(id.0))
    }

    /// The clock.
    pub fn now(&self) -> Time {
        self.now
    }

    /// Messages delivered so far (one per subscriber reached).
    pub fn delivered(&self) -> u64 {
        self.delivered
    }

    fn topic_index(&mut self, topic: &str) -> usize {
        if let Some(i) = self.topics.iter().position(|(t, _)| t == topic) {
            return i;
        }
        let subs = self.subscribers(topic);
        self.topics.push((topic.to_string(), subs));
        self.topics.len() - 1
    }

    fn subscribers(&self, topic: &str) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for (j, s) in self.slots.iter().enumerate() {
            for (k, p) in s.ports.inputs.iter().enumerate() {
                if p.topic == topic {
                    v.push((j, k));
                }
            }
        }
        v
    }

    /// Routes every output to its subscribers, checks types, and starts every node in order.
    fn start(&mut self) -> Result<(), LockstepError> {
        let mut seen: Vec<(String, MsgKind, String)> = Vec::new();
        for s in &self.slots {
            for p in s.ports.inputs.iter().chain(&s.ports.outputs) {
                if let Some((_, k, who)) = seen.iter().find(|(t, _, _)| *t == p.topic) {
                    if *k != p.kind {
                        return Err(LockstepError::TypeMismatch {
                            topic: p.topic.clone(),
                            a: who.clone(),
                            b: s.node.name().to_string(),
                            ka: *k,
                            kb: p.kind,
                        });
                    }
                } else {
                    seen.push((p.topic.clone(), p.kind, s.node.name().to_string()));
                }
            }
        }
        for i in 0..self.slots.len() {
            let routes = self.slots[i]
                .ports
                .outputs
                .iter()
                .map(|p| self.subscribers(&p.topic))
                .collect();
            self.slots[i].routes = routes;
        }
        self.topic_index(topics::DIAGNOSTICS);
        self.started = true;
        for i in 0..self.slots.len() {
            self.handle(i, |n, ctx| n.start(ctx));
        }
        Ok(())
    }

    /// Delivers `msg` on `topic` to its subscribers now, as if it came from outside the set.
    pub fn inject(&mut self, topic: &str, msg: impl Into<Message>) {
        let t = self.topic_index(topic);
        self.queue.push_back((Source::Topic(t), msg.into()));
    }

    /// Delivers `msg` on `topic` when the clock reaches `at` (timed inputs).
    pub fn schedule(&mut self, at: Time, topic: &str, msg: impl Into<Message>) {
        let t = self.topic_index(topic);
        self.scheduled.push((at, t, msg.into()));
        // Soonest last; equal times keep the order they were scheduled in.
        self.scheduled.sort_by_key(|s| std::cmp::Reverse(s.0));
    }

    /// Runs a handler of node `i`; what it publishes is queued.
    fn handle(&mut self, i: usize, f: impl FnOnce(&mut dyn AnyNode, &mut Context<'_>)) {
        let now = self.now;
        let s = &mut self.slots[i];
        if s.stopped {
            return;
        }
        let mut out = Pending {
            slot: i,
            outputs: s.ports.outputs.len(),
            name: &s.name,
            queue: &mut self.queue,
        };
        let mut ctx = Context::new(now, &mut out, &mut s.timers, &mut s.finish);
        f(s.node.as_mut(), &mut ctx);
    }

    fn deliver(&mut self, src: Source, msg: Message) {
        // The clock advances when a node's /clock is delivered (before its subscribers run).
        if let (Source::Node(i, o), Message::Clock(c)) = (src, &msg) {
            if self.slots[i].ports.outputs[o].topic == topics::CLOCK && c.clock > self.now {
                self.now = c.clock;
            }
        }
        let n = match src {
            Source::Node(i, o) => self.slots[i].routes[o].len(),
            Source::Topic(t) => self.topics[t].1.len(),
        };
        for r in 0..n {
            let (j, k) = match src {
                Source::Node(i, o) => self.slots[i].routes[o][r],
                Source::Topic(t) => self.topics[t].1[r],
            };
            self.delivered += 1;
            self.handle(j, |node, ctx| node.on_message(k, &msg, ctx));
        }
    }

    /// Fires the timers, scheduled inputs and diagnostics due at the clock.
    fn fire_due(&mut self) {
        loop {
            let mut fired = false;
            while let Some((at, _, _)) = self.scheduled.last() {
                if *at > self.now {
                    break;
                }
                let (_, t, m) = self.scheduled.pop().expect("checked");
                self.queue.push_back((Source::Topic(t), m));
                fired = true;
            }
            for i in 0..self.slots.len() {
                for id in 0..self.slots[i].timers.len() {
                    if self.slots[i].timers[id].is_some_and(|at| at <= self.now) {
                        self.slots[i].timers[id] = None;
                        self.handle(i, |n, ctx| n.on_timer(id, ctx));
                        fired = true;
                    }
                }
            }
            if !fired {
                break;
            }
        }
        if self.diagnostics_period_s > 0.0 {
            let d = self.topic_index(topics::DIAGNOSTICS);
            for i in 0..self.slots.len() {
                if self.slots[i].stopped || !self.slots[i].diag.due(self.now) {
                    continue;
                }
                let msg = diagnostics(self.slots[i].node.as_ref(), self.now);
                self.queue.push_back((Source::Topic(d), msg.into()));
            }
        }
    }

    /// The earliest timer or scheduled input after the clock.
    fn next_event(&self) -> Option<Time> {
        let timers = self
            .slots
            .iter()
            .filter(|s| !s.stopped)
            .flat_map(|s| s.timers.iter().flatten().copied());
        timers
            .chain(self.scheduled.last().map(|(t, _, _)| *t))
            .min()
    }

    /// A node that finished: stop it; returns how.
    fn take_finished(&mut self) -> Option<RunEnd> {
        let i = self
            .slots
            .iter()
            .position(|s| !s.stopped && s.finish.is_some())?;
        let finish = self.slots[i].finish.clone().expect("checked");
        self.handle(i, |n, ctx| n.stop(ctx));
        self.slots[i].stopped = true;
        Some(RunEnd::Finished {
            node: self.slots[i].node.name().to_string(),
            finish,
        })
    }

    /// Runs until a node finishes, the clock passes `until` (if given), nothing is left to
    /// do, or `budget` deliveries were made (if given). Can be called again to go on.
    pub fn run(
        &mut self,
        until: Option<Time>,
        budget: Option<u64>,
    ) -> Result<RunEnd, LockstepError> {
        if !self.started {
            self.start()?;
        }
        let limit = budget.map(|b| self.delivered.saturating_add(b));
        let mut last_now = self.now;
        self.fire_due();
        loop {
            if let Some(end) = self.take_finished() {
                return Ok(end);
            }
            if until.is_some_and(|u| self.now > u) {
                return Ok(RunEnd::Until);
            }
            if limit.is_some_and(|l| self.delivered >= l) {
                return Ok(RunEnd::Budget);
            }
            if let Some((src, msg)) = self.queue.pop_front() {
                self.deliver(src, msg);
                if self.now != last_now {
                    last_now = self.now;
                    self.fire_due();
                }
                continue;
            }
            // Nothing in flight: idle nodes act first.
            for i in 0..self.slots.len() {
                if self.slots[i].ports.idle_after.is_some() {
                    self.handle(i, |n, ctx| n.on_idle(ctx));
                }
            }
            if !self.queue.is_empty() {
                continue;
            }
            match self.next_event() {
                Some(t) if until.is_none_or(|u| t <= u) => {
                    if t > self.now {
                        self.now = t;
                        last_now = t;
                    }
                    self.fire_due();
                }
                Some(_) => {
                    self.now = until.expect("checked");
                    return Ok(RunEnd::Until);
                }
                None => return Ok(RunEnd::Quiescent),
            }
        }
    }

    /// Ends the run: [`Node::stop`](crate::Node::stop) on every node still running, in
    /// order, and delivers what they publish then.
    pub fn stop(&mut self) {
        for i in 0..self.slots.len() {
            if !self.slots[i].stopped {
                self.handle(i, |n, ctx| n.stop(ctx));
            }
        }
        while let Some((src, msg)) = self.queue.pop_front() {
            self.deliver(src, msg);
        }
        for s in &mut self.slots {
            s.stopped = true;
        }
    }
}

/// The `/diagnostics` message of `node` at `now`: one status named after the node, with its
/// namespace as hardware id.
pub fn diagnostics(node: &dyn crate::Node, now: Time) -> DiagnosticArray {
    let mut r = Report::default();
    node.diagnostics(&mut r);
    let name = node.name().to_string();
    let ns = name
        .trim_start_matches('/')
        .split('/')
        .next()
        .unwrap_or_default()
        .to_string();
    DiagnosticArray {
        header: Header {
            stamp: now,
            frame_id: ns.clone(),
        },
        status: vec![DiagnosticStatus {
            level: r.level,
            name,
            message: r.message,
            hardware_id: ns,
            values: r.values,
        }],
    }
}

/// The QoS of executor-made `/diagnostics`.
pub const DIAGNOSTICS_QOS: Qos = Qos::DEFAULT;
