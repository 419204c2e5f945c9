//! A test bench for one node: timed inputs in, outputs out, no executor, no DDS (in the
//! manner of dora-rs node tests). Timers fire when the bench's clock passes them.

use pendulum_msgs::Time;

use crate::message::Message;
use crate::node::{Context, Finish, Node, Ports, Report};

/// One node driven by hand.
pub struct Bench<N: Node> {
    /// The node under test.
    pub node: N,
    ports: Ports,
    now: Time,
    timers: Vec<Option<Time>>,
    out: Vec<(usize, Message)>,
    finish: Option<Finish>,
}

impl<N: Node> Bench<N> {
    /// Starts `node` at time `t0` [s]; returns the bench and what `start` published.
    pub fn start(node: N, t0: f64) -> (Self, Vec<(usize, Message)>) {
        let ports = node.ports();
        let mut b = Bench {
            timers: vec![None; ports.timers],
            ports,
            node,
            now: Time::from_secs_f64(t0),
            out: Vec::new(),
            finish: None,
        };
        let out = b.call(|n, ctx| n.start(ctx));
        (b, out)
    }

    /// The node, to read its state.
    pub fn node(&self) -> &N {
        &self.node
    }

    /// Calls `f` with the node and a context at the current time (e.g. a node method that is
    /// not a handler, such as bytes from a link); returns what it published.
    pub fn call(&mut self, f: impl FnOnce(&mut N, &mut Context<'_>)) -> Vec<(usize, Message)> {
        {
            let mut ctx = Context::new(self.now, &mut self.out, &mut self.timers, &mut self.finish);
            f(&mut self.node, &mut ctx);
        }
        std::mem::take(&mut self.out)
    }

    /// The declared ports.
    pub fn ports(&self) -> &Ports {
        &self.ports
    }

    /// The clock [s].
    pub fn now(&self) -> f64 {
        self.now.as_secs_f64()
    }

    /// Moves the clock to `t` [s] (never back), firing due timers in time order; returns what
    /// they published.
    pub fn advance_to(&mut self, t: f64) -> Vec<(usize, Message)> {
        let target = Time::from_secs_f64(t).max(self.now);
        let mut all = Vec::new();
        loop {
            let due = self
                .timers
                .iter()
                .enumerate()
                .filter_map(|(i, t)| t.filter(|at| *at <= target).map(|at| (at, i)))
                .min();
            let Some((at, id)) = due else { break };
            self.now = self.now.max(at);
            self.timers[id] = None;
            all.extend(self.call(|n, ctx| n.on_timer(id, ctx)));
        }
        self.now = target;
        all
    }

    /// Delivers `msg` on input `input` at time `t` [s] (after firing timers due by then).
    pub fn input(
        &mut self,
        t: f64,
        input: usize,
        msg: impl Into<Message>,
    ) -> Vec<(usize, Message)> {
        let mut out = self.advance_to(t);
        let msg = msg.into();
        out.extend(self.call(|n, ctx| n.on_message(input, &msg, ctx)));
        out
    }

    /// Calls `on_idle` at the current time.
    pub fn idle(&mut self) -> Vec<(usize, Message)> {
        self.call(|n, ctx| n.on_idle(ctx))
    }

    /// Calls `stop`.
    pub fn stop(&mut self) -> Vec<(usize, Message)> {
        self.call(|n, ctx| n.stop(ctx))
    }

    /// When timer `id` fires next.
    pub fn timer(&self, id: usize) -> Option<f64> {
        self.timers
            .get(id)
            .copied()
            .flatten()
            .map(|t| t.as_secs_f64())
    }

    /// How the node finished, if it did.
    pub fn finished(&self) -> Option<&Finish> {
        self.finish.as_ref()
    }

    /// The node's diagnostics report now.
    pub fn report(&self) -> Report {
        let mut r = Report::default();
        self.node.diagnostics(&mut r);
        r
    }
}

/// The messages of `out` published on output `output`, as `T`.
pub fn on<T: crate::Payload + Clone>(out: &[(usize, Message)], output: usize) -> Vec<T> {
    out.iter()
        .filter(|(o, _)| *o == output)
        .filter_map(|(_, m)| m.get::<T>().cloned())
        .collect()
}
