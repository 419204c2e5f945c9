//! The DDS executor: runs [`pendulum_runtime::Node`]s as ROS 2 nodes.
//!
//! One [`Executor`] is one process. With one node it is that node's binary; with several it
//! is a component container: each node is its own ROS 2 node on a shared DDS participant,
//! messages between the nodes of the process are handed over in process (by reference, in
//! publication order, before they go out) and still published on DDS for everyone else; an
//! input whose topic some node of the process publishes is not also subscribed on DDS (one
//! publisher per topic, as in the node set), and the process has one DDS subscription per
//! topic from outside, delivered to all its subscribers before their outputs are routed.
//!
//! The loop is one thread: it waits in `epoll` on the subscriptions and a `timerfd` armed for
//! the next timer, so a timer fires within microseconds of its deadline and a message is
//! handled as it arrives. With `use_sim_time` the clock is the newest `/clock`
//! (`rosgraph_msgs/Clock`, from DDS or from a node of the process) and timers fire on it;
//! otherwise it is ROS time that advances with `CLOCK_MONOTONIC` ([`WallClock`]). Each node
//! gets `/diagnostics` once per second of its clock, with the executor's own counters
//! (messages in, drops out, handler time percentiles from a bounded histogram).
//!
//! A message taken from DDS is handled with its [`Origin`] (writer GUID and the writer's
//! sequence number, [`Context::origin`]); one handed over in process has none.
//!
//! Idleness ([`Ports::idle_after`](pendulum_runtime::Ports)) is measured on the monotonic
//! clock in both modes: it is what lets a lockstep simulator go on when an answer does not
//! come.

use std::collections::VecDeque;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

use pendulum_msgs::{Clock, DiagnosticArray, Time};
use pendulum_runtime::lockstep::diagnostics;
use pendulum_runtime::rt::{RtGuard, RtSetup};
use pendulum_runtime::stats::Histogram;
use pendulum_runtime::{
    topics, AnyNode, Context, Every, Finish, Launch, Message, MsgKind, Origin, Port, Ports, Qos,
};
use ros2_client::Context as RosContext;

use crate::clock::{monotonic_ns, WallClock};
use crate::mio1::unix::SourceFd;
use crate::mio1::{Events, Interest, Poll, Token};
use crate::shutdown::Shutdown;
use crate::{qos, Publisher, RosEnv, RosError, RosNode, Subscription};

pub use pendulum_runtime::Wait;

/// Settings of an executor.
#[derive(Debug, Clone)]
pub struct ExecOptions {
    /// The clock is `/clock` (ROS `use_sim_time`).
    pub use_sim_time: bool,
    /// Real-time setup, applied before DDS starts its threads (they inherit it).
    pub rt: RtSetup,
    /// Conditions to meet before the nodes start.
    pub wait: Vec<Wait>,
    /// Give up waiting after this and start anyway.
    pub wait_timeout: Duration,
    /// After the conditions are met, wait this long more: a writer counts a reader as
    /// matched before the reader has matched the writer, and a volatile reader misses what
    /// is published in between.
    pub start_delay: Duration,
    /// `/diagnostics` period [s of the node clock]; 0: none.
    pub diagnostics_period_s: f64,
    /// After the nodes stopped, wait up to this long (in all) for every reliable reader to
    /// acknowledge what the nodes published, so that a lagging reader (a starved recorder)
    /// still gets the last samples; a dead reader, which never acknowledges, costs the whole
    /// wait once.
    pub linger: Duration,
}

impl Default for ExecOptions {
    fn default() -> Self {
        ExecOptions {
            use_sim_time: false,
            rt: RtSetup::off(),
            wait: Vec::new(),
            wait_timeout: Duration::ZERO,
            start_delay: Duration::ZERO,
            diagnostics_period_s: 1.0,
            linger: Duration::from_secs(3),
        }
    }
}

/// Errors of the executor.
#[derive(Debug, thiserror::Error)]
pub enum ExecError {
    /// ROS entity creation failed.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The OS refused (epoll, timerfd).
    #[error("{what}: {source}")]
    Os {
        /// What was attempted.
        what: &'static str,
        /// Why it failed.
        source: std::io::Error,
    },
    /// Two ports on one topic disagree on the type.
    #[error("topic {0}: its ports in this process disagree on the type")]
    TypeMismatch(String),
}

fn os(what: &'static str) -> impl FnOnce(std::io::Error) -> ExecError {
    move |source| ExecError::Os { what, source }
}

/// A typed subscription behind the message enum.
trait Input {
    fn take(&mut self) -> Result<Option<(Message, Origin)>, String>;
    fn source(&mut self) -> &mut dyn crate::mio1::event::Source;
    fn publishers(&self, node: &RosNode) -> usize;
}

/// A typed publisher behind the message enum.
trait Output {
    fn publish(&self, m: Message) -> bool;
    fn dropped(&self) -> u64;
    fn subscribers(&self, node: &RosNode) -> usize;
    fn wait_for_acknowledgments(&self, max_wait: Duration) -> bool;
}

struct TypedInput<T: pendulum_runtime::Payload>(Subscription<T>);
struct TypedOutput<T: pendulum_runtime::Payload>(Publisher<T>);

impl<T: pendulum_runtime::Payload> Input for TypedInput<T> {
    fn take(&mut self) -> Result<Option<(Message, Origin)>, String> {
        match self.0.take() {
            Ok(Some((m, info))) => Ok(Some((
                m.into_message(),
                Origin {
                    writer: u128::from_le_bytes(info.publisher_gid().to_bytes16()),
                    sequence: info.sequence_number().max(0) as u64,
                },
            ))),
            Ok(None) => Ok(None),
            Err(e) => Err(e.to_string()),
        }
    }
    fn source(&mut self) -> &mut dyn crate::mio1::event::Source {
        &mut self.0
    }
    fn publishers(&self, node: &RosNode) -> usize {
        self.0.get_publisher_count(node.node())
    }
}

impl<T: pendulum_runtime::Payload> Output for TypedOutput<T> {
    fn publish(&self, m: Message) -> bool {
        match T::from_message(m) {
            Some(x) => self.0.publish(x),
            None => {
                log::error!(
                    "{}: a message of another type was published",
                    self.0.topic()
                );
                false
            }
        }
    }
    fn dropped(&self) -> u64 {
        self.0.dropped()
    }
    fn subscribers(&self, node: &RosNode) -> usize {
        self.0.subscription_count(node)
    }
    fn wait_for_acknowledgments(&self, max_wait: Duration) -> bool {
        self.0.wait_for_acknowledgments(max_wait)
    }
}

macro_rules! endpoints {
    ($($v:ident => $t:ty [$s:ty]),* $(,)?) => {
        fn make_input(node: &mut RosNode, port: &Port) -> Result<Box<dyn Input>, RosError> {
            let q = qos::profile(port.qos);
            Ok(match port.kind {
                $(MsgKind::$v => Box::new(TypedInput(node.subscription::<$t>(&port.topic, &q)?)),)*
            })
        }
        fn make_output(node: &mut RosNode, port: &Port) -> Result<Box<dyn Output>, RosError> {
            let q = qos::profile(port.qos);
            Ok(match port.kind {
                $(MsgKind::$v => Box::new(TypedOutput(node.publisher::<$t>(&port.topic, &q)?)),)*
            })
        }
    };
}
pendulum_runtime::for_each_message_kind!(endpoints);

/// Handle of a node in an [`Executor`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Handle(usize);

/// A hook that handles an extra file descriptor of a node (e.g. the bridge's serial link):
/// called with the node when the descriptor is readable.
pub type FdHandler = Box<dyn FnMut(&mut dyn AnyNode, &mut Context<'_>)>;

/// A hook called after every handler of a node (e.g. to write what it queued for a link).
pub type AfterHandler = Box<dyn FnMut(&mut dyn AnyNode)>;

/// An output's DDS publisher and its in-process subscribers (slot, input).
type RoutedOutput = (Box<dyn Output>, Vec<(usize, usize)>);

// `ros` (the ROS node) last: its endpoints in `outputs` and `diag_pub` drop first.
struct Slot {
    node: Box<dyn AnyNode>,
    ports: Ports,
    timers: Vec<Option<Time>>,
    finish: Option<Finish>,
    stopped: bool,
    diag: Every,
    diag_pub: Publisher<DiagnosticArray>,
    /// Per output: its DDS publisher and in-process subscribers (slot, input).
    outputs: Vec<RoutedOutput>,
    handler_us: Histogram,
    received: u64,
    undecodable: u64,
    last_input_mono: i64,
    after: Option<AfterHandler>,
    /// The node's ROS 2 parameter services.
    params: Option<crate::params::ParamServices>,
    ros: RosNode,
}

/// The publications of slot `slot`, straight into the routing queue.
struct Pending<'q> {
    slot: usize,
    queue: &'q mut VecDeque<(usize, usize, Message)>,
}

impl pendulum_runtime::node::Outbox for Pending<'_> {
    fn push(&mut self, output: usize, msg: Message) {
        self.queue.push_back((self.slot, output, msg));
    }
}

/// One DDS subscription of the process to a topic no node of it publishes, delivered to every
/// node input on that topic, in node order, before what they publish is routed.
struct DdsInput {
    topic: String,
    /// (slot, input) pairs; the first slot's ROS node owns the subscription.
    targets: Vec<(usize, usize)>,
    sub: Box<dyn Input>,
}

struct ExtraFd {
    slot: usize,
    fd: RawFd,
    handler: FdHandler,
}

/// Runs nodes on DDS (see the module doc).
// Fields drop in declaration order: the endpoints (in `slots`, `inputs`, `clock_sub`) before
// the participant (`context`, last), or RustDDS reports every endpoint as not removable.
pub struct Executor {
    env: RosEnv,
    opts: ExecOptions,
    shutdown: Shutdown,
    rt: RtGuard,
    slots: Vec<Slot>,
    pending: Vec<Box<dyn AnyNode>>,
    inputs: Vec<DdsInput>,
    extra: Vec<ExtraFd>,
    clock_sub: Option<Subscription<Clock>>,
    wall: WallClock,
    sim_now: Time,
    queue: VecDeque<(usize, usize, Message)>,
    routing: bool,
    after_pending: Vec<(usize, AfterHandler)>,
    /// Where the DDS message about to be handled came from (taken by the next handler).
    origin: Option<Origin>,
    context: RosContext,
}

const CLOCK_TOKEN: Token = Token(usize::MAX - 1);
const TIMER_TOKEN: Token = Token(usize::MAX - 2);
const EXTRA_BASE: usize = 1 << 20;
/// Parameter services: slot `i` has tokens `PARAM_BASE + i * SERVICES ..`.
const PARAM_BASE: usize = 1 << 30;

/// Drains at most this many messages of one input per pass, so that a flood on one topic
/// cannot starve the timers.
const DRAIN_LIMIT: usize = 10_000;

impl Executor {
    /// An executor on the environment's DDS domain; applies `opts.rt` first, so that the DDS
    /// threads inherit it.
    pub fn new(env: &RosEnv, opts: ExecOptions, shutdown: Shutdown) -> Result<Self, ExecError> {
        let rt = opts.rt.apply();
        let context = env.context()?;
        Ok(Executor {
            context,
            env: env.clone(),
            opts,
            shutdown,
            rt,
            slots: Vec::new(),
            pending: Vec::new(),
            inputs: Vec::new(),
            extra: Vec::new(),
            clock_sub: None,
            wall: WallClock::new(),
            sim_now: Time::default(),
            queue: VecDeque::new(),
            routing: false,
            after_pending: Vec::new(),
            origin: None,
        })
    }

    /// What the real-time setup obtained (for the start-up line).
    pub fn rt(&self) -> &RtGuard {
        &self.rt
    }

    /// The DDS domain and discovery range, for the start-up line.
    pub fn describe_env(&self) -> String {
        format!(
            "domain {}{}",
            self.env.domain_id,
            if self.env.localhost_only {
                ", localhost only"
            } else {
                ""
            }
        )
    }

    /// Adds a node; it is wired when [`run`](Self::run) starts.
    pub fn add<N: AnyNode>(&mut self, node: N) -> Handle {
        self.add_boxed(Box::new(node))
    }

    /// Adds a boxed node.
    pub fn add_boxed(&mut self, node: Box<dyn AnyNode>) -> Handle {
        self.pending.push(node);
        Handle(self.pending.len() - 1)
    }

    /// Adds a launched node with its start-up requirements (merged with the others': all
    /// conditions, the longest timeout and delay, sim time if any asks for it).
    pub fn add_launch(&mut self, l: Launch) -> Handle {
        log::info!("{}: {}", l.node.name(), l.summary);
        self.opts.wait.extend(l.wait);
        self.opts.wait_timeout = self
            .opts
            .wait_timeout
            .max(Duration::from_secs_f64(l.wait_timeout_s.max(0.0)));
        self.opts.start_delay = self
            .opts
            .start_delay
            .max(Duration::from_secs_f64(l.start_delay_s.max(0.0)));
        self.opts.use_sim_time |= l.use_sim_time;
        self.add_boxed(l.node)
    }

    /// Calls `handler` with node `h` whenever `fd` is readable (the descriptor stays owned by
    /// the caller, who must keep it open while the executor runs). The descriptor is
    /// registered edge-triggered: the handler must read until it would block.
    pub fn add_fd(&mut self, h: Handle, fd: RawFd, handler: FdHandler) {
        self.extra.push(ExtraFd {
            slot: h.0,
            fd,
            handler,
        });
    }

    /// Calls `hook` with node `h` after each of its handlers ran.
    pub fn after_each(&mut self, h: Handle, hook: AfterHandler) {
        self.after_pending.push((h.0, hook));
    }

    fn now(&self) -> Time {
        if self.opts.use_sim_time {
            self.sim_now
        } else {
            self.wall.now()
        }
    }

    /// Creates the ROS nodes, publishers and subscriptions.
    fn wire(&mut self) -> Result<(), ExecError> {
        let nodes = std::mem::take(&mut self.pending);
        let ports: Vec<Ports> = nodes.iter().map(|n| n.ports()).collect();
        // Types agree per topic.
        let all: Vec<&Port> = ports
            .iter()
            .flat_map(|p| p.inputs.iter().chain(&p.outputs))
            .collect();
        for (i, a) in all.iter().enumerate() {
            if all[..i]
                .iter()
                .any(|b| b.topic == a.topic && b.kind != a.kind)
            {
                return Err(ExecError::TypeMismatch(a.topic.clone()));
            }
        }
        let produced = |topic: &str| {
            ports
                .iter()
                .any(|p| p.outputs.iter().any(|o| o.topic == topic))
        };
        for (i, (node, p)) in nodes.into_iter().zip(ports.iter()).enumerate() {
            let mut ros = RosNode::in_context(node.name(), &self.context)?;
            let mut outputs = Vec::new();
            for o in &p.outputs {
                let subs: Vec<(usize, usize)> = ports
                    .iter()
                    .enumerate()
                    .flat_map(|(j, q)| {
                        q.inputs
                            .iter()
                            .enumerate()
                            .filter(|(_, inp)| inp.topic == o.topic)
                            .map(move |(k, _)| (j, k))
                    })
                    .collect();
                outputs.push((make_output(&mut ros, o)?, subs));
            }
            for (k, inp) in p.inputs.iter().enumerate() {
                if produced(&inp.topic) {
                    continue;
                }
                if let Some(d) = self.inputs.iter_mut().find(|d| d.topic == inp.topic) {
                    d.targets.push((i, k));
                } else {
                    let sub = make_input(&mut ros, inp)?;
                    self.inputs.push(DdsInput {
                        topic: inp.topic.clone(),
                        targets: vec![(i, k)],
                        sub,
                    });
                }
            }
            let diag_pub = ros.publisher(topics::DIAGNOSTICS, &qos::profile(Qos::DEFAULT))?;
            let params = crate::params::ParamServices::new(&mut ros, self.parameters(&*node))?;
            self.slots.push(Slot {
                timers: vec![None; p.timers],
                ports: p.clone(),
                node,
                ros,
                finish: None,
                stopped: false,
                diag: Every::new(self.opts.diagnostics_period_s.max(1e-9)),
                diag_pub,
                outputs,
                handler_us: Histogram::new(),
                received: 0,
                undecodable: 0,
                last_input_mono: monotonic_ns(),
                after: None,
                params: Some(params),
            });
        }
        for (i, hook) in std::mem::take(&mut self.after_pending) {
            if let Some(s) = self.slots.get_mut(i) {
                s.after = Some(hook);
            }
        }
        if self.opts.use_sim_time && !produced(topics::CLOCK) {
            let ros = &mut self.slots.first_mut().expect("a node").ros;
            self.clock_sub =
                Some(ros.subscription::<Clock>(topics::CLOCK, &qos::profile(Qos::CLOCK))?);
        }
        Ok(())
    }

    /// Waits for the [`ExecOptions::wait`] conditions; returns them with the counts reached.
    fn wait_for_peers(&self) -> Vec<(Wait, usize)> {
        let end = monotonic_ns() + self.opts.wait_timeout.as_nanos() as i64;
        if !self.opts.wait.is_empty() {
            // ros2-client's spinner learns of the node's own endpoints on its thread; a count
            // asked for before that is logged as an error (an unknown endpoint) and is 0.
            std::thread::sleep(Duration::from_millis(250));
        }
        loop {
            let counts: Vec<(Wait, usize)> = self
                .opts
                .wait
                .iter()
                .map(|w| (w.clone(), self.count(w)))
                .collect();
            let met = counts.iter().all(|(w, c)| match w {
                Wait::Subscribers { count, .. } | Wait::Publishers { count, .. } => c >= count,
            });
            if met || monotonic_ns() >= end || self.shutdown.requested() {
                if met && !self.opts.start_delay.is_zero() {
                    std::thread::sleep(self.opts.start_delay);
                }
                return counts;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn count(&self, w: &Wait) -> usize {
        match w {
            Wait::Subscribers { topic, .. } => {
                for s in &self.slots {
                    for (i, p) in s.ports.outputs.iter().enumerate() {
                        if &p.topic == topic {
                            return s.outputs[i].0.subscribers(&s.ros);
                        }
                    }
                }
                0
            }
            Wait::Publishers { topic, .. } => self
                .inputs
                .iter()
                .find(|d| &d.topic == topic)
                .map_or(0, |d| d.sub.publishers(&self.slots[d.targets[0].0].ros)),
        }
    }

    /// Runs handler `f` of slot `i` at the executor's clock and routes what it published.
    fn handle(&mut self, i: usize, f: impl FnOnce(&mut dyn AnyNode, &mut Context<'_>)) {
        let now = self.now();
        let t0 = monotonic_ns();
        let origin = self.origin.take();
        let s = &mut self.slots[i];
        if s.stopped {
            return;
        }
        {
            let mut out = Pending {
                slot: i,
                queue: &mut self.queue,
            };
            let mut ctx =
                Context::new(now, &mut out, &mut s.timers, &mut s.finish).with_origin(origin);
            f(s.node.as_mut(), &mut ctx);
        }
        if let Some(after) = s.after.as_mut() {
            after(s.node.as_mut());
        }
        s.handler_us
            .record(((monotonic_ns() - t0).max(0) / 1000) as u64);
        if !self.routing {
            self.routing = true;
            self.route();
            self.routing = false;
        }
    }

    /// Delivers queued outputs in process, then publishes them on DDS, in publication order
    /// (what the deliveries publish is queued behind).
    fn route(&mut self) {
        while let Some((i, o, m)) = self.queue.pop_front() {
            let Some((_, subs)) = self.slots[i].outputs.get(o) else {
                log::error!("{}: output {o} is not declared", self.slots[i].node.name());
                continue;
            };
            let n = subs.len();
            if let (true, Message::Clock(c)) = (self.opts.use_sim_time, &m) {
                if c.clock > self.sim_now {
                    self.sim_now = c.clock;
                }
            }
            for r in 0..n {
                let (j, k) = self.slots[i].outputs[o].1[r];
                self.slots[j].received += 1;
                self.handle(j, |node, ctx| node.on_message(k, &m, ctx));
            }
            self.slots[i].outputs[o].0.publish(m);
        }
    }

    /// Waits, up to [`ExecOptions::linger`] in all, until every reliable reader has
    /// acknowledged what the nodes published.
    fn flush(&self) {
        let end = monotonic_ns() + self.opts.linger.as_nanos() as i64;
        let mut late: Vec<&str> = Vec::new();
        for s in &self.slots {
            let outputs = s.outputs.iter().map(|(p, _)| p.as_ref() as &dyn Output);
            for (j, p) in outputs.enumerate() {
                let left = Duration::from_nanos((end - monotonic_ns()).max(0) as u64);
                if !p.wait_for_acknowledgments(left) {
                    late.push(&s.ports.outputs[j].topic);
                }
            }
            let left = Duration::from_nanos((end - monotonic_ns()).max(0) as u64);
            s.diag_pub.wait_for_acknowledgments(left);
        }
        if !late.is_empty() {
            log::info!(
                "not acknowledged by every reader within {:?} (a dead or lagging reader): {}",
                self.opts.linger,
                late.join(", ")
            );
        }
    }

    fn report(&mut self, i: usize, now: Time) {
        let s = &self.slots[i];
        let node: &dyn pendulum_runtime::Node = s.node.as_ref();
        let mut d = diagnostics(node, now);
        if let Some(st) = d.status.first_mut() {
            let v = &mut st.values;
            v.push(pendulum_msgs::KeyValue::new("messages_in", s.received));
            if s.undecodable > 0 {
                v.push(pendulum_msgs::KeyValue::new(
                    "undecodable_in",
                    s.undecodable,
                ));
            }
            let dropped: u64 = s.outputs.iter().map(|(p, _)| p.dropped()).sum();
            v.push(pendulum_msgs::KeyValue::new("dropped_out", dropped));
            if let Some(p) = s.handler_us.percentiles() {
                v.push(pendulum_msgs::KeyValue::new("handler_p50_us", p.p50));
                v.push(pendulum_msgs::KeyValue::new("handler_p99_us", p.p99));
                v.push(pendulum_msgs::KeyValue::new("handler_max_us", p.max));
            }
        }
        s.diag_pub.publish(d);
    }

    /// The earliest timer deadline of the running nodes, on the node clock.
    fn next_timer(&self) -> Option<Time> {
        self.slots
            .iter()
            .filter(|s| !s.stopped)
            .flat_map(|s| s.timers.iter().flatten().copied())
            .min()
    }

    /// Starts the nodes and runs until shutdown is requested or every node finished. Returns
    /// the finish of the first node that finished, if any.
    pub fn run(mut self) -> Result<Option<Finish>, ExecError> {
        self.wire()?;
        let mut poll = Poll::new().map_err(os("epoll"))?;
        // SAFETY: timerfd_create returns a new descriptor or -1.
        let tfd = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if tfd < 0 {
            return Err(os("timerfd")(std::io::Error::last_os_error()));
        }
        // SAFETY: tfd is a fresh descriptor owned here.
        let tfd = unsafe { OwnedFd::from_raw_fd(tfd) };
        poll.registry()
            .register(
                &mut SourceFd(&tfd.as_raw_fd()),
                TIMER_TOKEN,
                Interest::READABLE,
            )
            .map_err(os("epoll add timerfd"))?;
        for (k, d) in self.inputs.iter_mut().enumerate() {
            poll.registry()
                .register(d.sub.source(), Token(k), Interest::READABLE)
                .map_err(os("epoll add subscription"))?;
        }
        if let Some(c) = self.clock_sub.as_mut() {
            poll.registry()
                .register(c, CLOCK_TOKEN, Interest::READABLE)
                .map_err(os("epoll add /clock"))?;
        }
        for (i, s) in self.slots.iter_mut().enumerate() {
            if let Some(p) = s.params.as_mut() {
                p.register(poll.registry(), PARAM_BASE + i * crate::params::SERVICES)
                    .map_err(os("epoll add parameter services"))?;
            }
        }
        for (k, x) in self.extra.iter().enumerate() {
            poll.registry()
                .register(
                    &mut SourceFd(&x.fd),
                    Token(EXTRA_BASE + k),
                    Interest::READABLE,
                )
                .map_err(os("epoll add descriptor"))?;
        }
        let counts = self.wait_for_peers();
        let mut seen = Vec::new();
        for (w, c) in &counts {
            match w {
                Wait::Subscribers { topic, count } => {
                    if c < count {
                        log::warn!("{topic}: {c} of {count} subscribers after the wait");
                    }
                    seen.push(format!("{topic}: {c} subscriber(s)"));
                }
                Wait::Publishers { topic, count } => {
                    if c < count {
                        log::warn!("{topic}: {c} of {count} publishers after the wait");
                    }
                    seen.push(format!("{topic}: {c} publisher(s)"));
                }
            }
        }
        if !seen.is_empty() {
            log::info!("{}; starting", seen.join(", "));
        }
        for i in 0..self.slots.len() {
            self.handle(i, |n, ctx| n.start(ctx));
        }
        let mut events = Events::with_capacity(64);
        let mut first_finish: Option<Finish> = None;
        let mut armed_ns: Option<i64> = None;
        let mut buf = [0u8; 8];
        while !self.shutdown.requested() {
            // Finished nodes stop.
            for i in 0..self.slots.len() {
                if !self.slots[i].stopped && self.slots[i].finish.is_some() {
                    let f = self.slots[i].finish.clone().expect("checked");
                    log::info!(
                        "{}: finished ({}): {}",
                        self.slots[i].node.name(),
                        f.code,
                        f.reason
                    );
                    self.handle(i, |n, ctx| n.stop(ctx));
                    let now = self.now();
                    self.report(i, now);
                    self.slots[i].stopped = true;
                    first_finish.get_or_insert(f);
                }
            }
            if self.slots.iter().all(|s| s.stopped) {
                break;
            }
            // Wait for a message, the next timer or idle deadline, or 100 ms (shutdown check).
            let now_mono = monotonic_ns();
            let mut wake = now_mono + 100_000_000;
            if let Some(t) = self.next_timer() {
                if !self.opts.use_sim_time {
                    wake = wake.min(self.wall.monotonic_of(t));
                }
            }
            for s in self.slots.iter().filter(|s| !s.stopped) {
                if let Some(idle) = s.ports.idle_after {
                    wake = wake.min(s.last_input_mono + (idle * 1e9) as i64);
                }
            }
            if wake > now_mono && armed_ns != Some(wake) {
                arm_timerfd(tfd.as_raw_fd(), wake);
                armed_ns = Some(wake);
            }
            events.clear();
            if wake > now_mono {
                if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(200))) {
                    if e.kind() != std::io::ErrorKind::Interrupted {
                        return Err(os("epoll_wait")(e));
                    }
                }
            }
            let mut extra_ready = Vec::new();
            let mut params_ready = Vec::new();
            for ev in events.iter() {
                match ev.token() {
                    TIMER_TOKEN => {
                        // SAFETY: reading the 8-byte expiry count of our timerfd.
                        unsafe { libc::read(tfd.as_raw_fd(), buf.as_mut_ptr().cast(), 8) };
                        armed_ns = None;
                    }
                    Token(k) if (PARAM_BASE..TIMER_TOKEN.0).contains(&k) => {
                        params_ready.push((k - PARAM_BASE) / crate::params::SERVICES)
                    }
                    Token(k) if (EXTRA_BASE..PARAM_BASE).contains(&k) => {
                        extra_ready.push(k - EXTRA_BASE)
                    }
                    _ => {}
                }
            }
            self.drain_clock();
            let _ = self.drain_inputs();
            params_ready.dedup();
            for i in params_ready {
                self.serve_params(i);
            }
            for k in extra_ready {
                let slot = self.extra[k].slot;
                let mut h = std::mem::replace(&mut self.extra[k].handler, Box::new(|_, _| {}));
                self.slots[slot].last_input_mono = monotonic_ns();
                self.handle(slot, |n, ctx| h(n, ctx));
                self.extra[k].handler = h;
            }
            // Timers due on the node clock.
            let now = self.now();
            for i in 0..self.slots.len() {
                for id in 0..self.slots[i].timers.len() {
                    if self.slots[i].timers[id].is_some_and(|at| at <= now) {
                        self.slots[i].timers[id] = None;
                        self.handle(i, |n, ctx| n.on_timer(id, ctx));
                    }
                }
            }
            // Idle nodes.
            let now_mono = monotonic_ns();
            for i in 0..self.slots.len() {
                if let Some(idle) = self.slots[i].ports.idle_after {
                    if now_mono - self.slots[i].last_input_mono >= (idle * 1e9) as i64 {
                        self.slots[i].last_input_mono = now_mono;
                        self.handle(i, |n, ctx| n.on_idle(ctx));
                    }
                }
            }
            // Diagnostics, once per second of each node's clock.
            if self.opts.diagnostics_period_s > 0.0 {
                let now = self.now();
                for i in 0..self.slots.len() {
                    if !self.slots[i].stopped && self.slots[i].diag.due(now) {
                        self.report(i, now);
                    }
                }
            }
        }
        // Shutdown requested: what DDS already delivered is handled before the nodes stop
        // (a recorder behind its publishers keeps it), for up to a second.
        let end = monotonic_ns() + 1_000_000_000;
        while self.slots.iter().any(|s| !s.stopped)
            && self.drain_inputs() > 0
            && monotonic_ns() < end
        {}
        for i in 0..self.slots.len() {
            if !self.slots[i].stopped {
                self.handle(i, |n, ctx| n.stop(ctx));
                let now = self.now();
                self.report(i, now);
                self.slots[i].stopped = true;
                // A node that fails while stopping (e.g. the recorder cannot finish its file)
                // sets the exit code.
                if let Some(f) = self.slots[i].finish.clone() {
                    log::info!(
                        "{}: finished ({}): {}",
                        self.slots[i].node.name(),
                        f.code,
                        f.reason
                    );
                    first_finish.get_or_insert(f);
                }
            }
        }
        self.flush();
        Ok(first_finish)
    }

    /// The parameters served for `node`: the node's own, then `use_sim_time` (read-only:
    /// the executor's clock is chosen at start).
    fn parameters(&self, node: &dyn AnyNode) -> Vec<pendulum_runtime::ParamDecl> {
        let mut d = node.parameters();
        if !d.iter().any(|p| p.name == "use_sim_time") {
            d.push(pendulum_runtime::ParamDecl::read_only(
                "use_sim_time",
                pendulum_runtime::ParamValue::Bool(self.opts.use_sim_time),
                "the node's clock is /clock (rosgraph_msgs/Clock) instead of the system clock",
            ));
        }
        d
    }

    /// Answers the pending parameter requests of slot `i`, between handlers, so that the
    /// node decides on a set with its current state.
    fn serve_params(&mut self, i: usize) {
        let now = self.now();
        let Some(s) = self.slots.get_mut(i) else {
            return;
        };
        if let Some(p) = s.params.as_mut() {
            p.serve(s.node.as_mut(), now);
        }
    }

    fn drain_clock(&mut self) {
        let Some(c) = self.clock_sub.as_ref() else {
            return;
        };
        while let Ok(Some((m, _))) = c.take() {
            if m.clock > self.sim_now {
                self.sim_now = m.clock;
            }
        }
    }

    /// Hands every node what DDS delivered (up to [`DRAIN_LIMIT`] per input); returns how
    /// many messages that was.
    fn drain_inputs(&mut self) -> usize {
        let mut taken = 0;
        for k in 0..self.inputs.len() {
            for _ in 0..DRAIN_LIMIT {
                match self.inputs[k].sub.take() {
                    Ok(Some((m, origin))) => {
                        taken += 1;
                        // Every subscriber first, then what they published.
                        self.routing = true;
                        for t in 0..self.inputs[k].targets.len() {
                            let (slot, input) = self.inputs[k].targets[t];
                            let s = &mut self.slots[slot];
                            s.received += 1;
                            s.last_input_mono = monotonic_ns();
                            self.origin = Some(origin);
                            self.handle(slot, |n, ctx| n.on_message(input, &m, ctx));
                        }
                        self.route();
                        self.routing = false;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        let (slot, _) = self.inputs[k].targets[0];
                        let s = &mut self.slots[slot];
                        s.undecodable += 1;
                        if s.undecodable == 1 || s.undecodable.is_multiple_of(1000) {
                            log::warn!(
                                "{}: {} undecodable message(s) so far: {e}",
                                self.inputs[k].topic,
                                s.undecodable
                            );
                        }
                    }
                }
            }
        }
        taken
    }
}

fn arm_timerfd(fd: RawFd, at_mono_ns: i64) {
    let spec = libc::itimerspec {
        it_interval: libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        },
        it_value: libc::timespec {
            tv_sec: at_mono_ns.div_euclid(1_000_000_000),
            tv_nsec: at_mono_ns.rem_euclid(1_000_000_000),
        },
    };
    // SAFETY: a valid itimerspec for our timerfd; the old value is not asked for.
    unsafe { libc::timerfd_settime(fd, libc::TFD_TIMER_ABSTIME, &spec, std::ptr::null_mut()) };
}

/// Runs one node alone (a node binary): the executor with just `node`. Returns the process
/// exit code: the node's finish code, or 0 after a shutdown request.
pub fn run_node<N: AnyNode>(
    node: N,
    env: &RosEnv,
    opts: ExecOptions,
    shutdown: Shutdown,
) -> Result<i32, ExecError> {
    let mut e = Executor::new(env, opts, shutdown)?;
    e.add(node);
    Ok(e.run()?.map_or(0, |f| f.code))
}

/// What a binary adds to its executor once it exists (nodes, descriptors, hooks).
pub type Setup = Box<dyn FnOnce(&mut Executor) -> anyhow::Result<()>>;

/// The whole `main` of a node binary: installs the logger for `program`, parses the command
/// line into `C`, lets `launch` make the node(s) and the executor settings, runs them, and
/// turns the outcome into the exit code (the first node's finish code; 1 with the error
/// logged on failure).
pub fn main<C: clap::Parser>(
    program: &str,
    launch: impl FnOnce(C) -> anyhow::Result<(Vec<Launch>, ExecOptions)>,
) -> std::process::ExitCode {
    let c = C::parse();
    run_main(program, || launch(c))
}

/// As [`main`], with the command line already parsed.
pub fn run_main(
    program: &str,
    launch: impl FnOnce() -> anyhow::Result<(Vec<Launch>, ExecOptions)>,
) -> std::process::ExitCode {
    run_with(program, || {
        let (launches, opts) = launch()?;
        let setup: Setup = Box::new(move |e: &mut Executor| {
            for l in launches {
                e.add_launch(l);
            }
            Ok(())
        });
        Ok((opts, setup))
    })
}

/// As [`main`] for a binary that needs the executor itself (e.g. to add a descriptor):
/// `make` returns the settings and a [`Setup`] that adds what the binary needs.
pub fn main_with<C: clap::Parser>(
    program: &str,
    make: impl FnOnce(C) -> anyhow::Result<(ExecOptions, Setup)>,
) -> std::process::ExitCode {
    let c = C::parse();
    run_with(program, || make(c))
}

fn run_with(
    program: &str,
    make: impl FnOnce() -> anyhow::Result<(ExecOptions, Setup)>,
) -> std::process::ExitCode {
    crate::logging::init(program);
    crate::rosout::install();
    let run = || -> anyhow::Result<i32> {
        let (opts, setup) = make()?;
        let env = RosEnv::from_env()?;
        let mut e = Executor::new(&env, opts, Shutdown::install()?)?;
        log::info!("{}; {}", e.describe_env(), e.rt());
        setup(&mut e)?;
        Ok(e.run()?.map_or(0, |f| f.code))
    };
    match run() {
        Ok(code) => std::process::ExitCode::from(code.clamp(0, 255) as u8),
        Err(e) => {
            log::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
