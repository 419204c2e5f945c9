//! The bridge node and the virtual unit in one process on one simulated clock, through the
//! protocol bytes: the handshake, one sample and one unit command per tick, the held set-point
//! and the silence when the controller stops, the unit's watchdog, a unit that goes quiet and
//! comes back (new session), a byte-stream link that is lost and reopened, and the bounded
//! statistics in the node's diagnostics. Nothing here reads a clock or touches a device.

use pendulum_bridge::node::{
    BridgeNode, BridgeNodeConfig, LinkKind, LinkState, IN_COMMAND, OUT_SAMPLE,
};
use pendulum_bridge::protocol::{self, status, Frame};
use pendulum_bridge::unit::{UnitConfig, VirtualUnit};
use pendulum_bridge::{Bridge, BridgeConfig, DriveChain, Framing, Vunit, VunitConfig};
use pendulum_model::Rig;
use pendulum_msgs::{RcpCommand, RcpSample, Time};
use pendulum_runtime::{Context, Finish, Message, Node, ParamValue, Report};

const MS: i64 = 1_000_000;

/// The node with the executor's part: its timers and what it publishes.
struct Host {
    node: BridgeNode,
    timers: Vec<Option<Time>>,
    out: Vec<(usize, Message)>,
    finish: Option<Finish>,
    samples: Vec<RcpSample>,
}

impl Host {
    fn new(link: LinkKind) -> Self {
        let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
        let cfg = BridgeConfig::from_yaml(include_str!("../config/bldc-drive.yaml"), 3).unwrap();
        let bridge = Bridge::new(
            cfg,
            rig.sensors.cart_counts_per_metre,
            rig.limits.velocity,
            "cart_pendulum",
        )
        .unwrap();
        let node = BridgeNode::new(bridge, BridgeNodeConfig::new("cart_pendulum", link, "test"));
        let timers = vec![None; node.ports().timers];
        let mut h = Host {
            node,
            timers,
            out: Vec::new(),
            finish: None,
            samples: Vec::new(),
        };
        h.call(0, |n, ctx| n.start(ctx));
        h
    }

    /// Runs `f` on the node at `t_ns`, after the timers due by then.
    fn call(&mut self, t_ns: i64, f: impl FnOnce(&mut BridgeNode, &mut Context<'_>)) {
        self.timers_until(t_ns);
        self.run(t_ns, f);
    }

    fn run(&mut self, t_ns: i64, f: impl FnOnce(&mut BridgeNode, &mut Context<'_>)) {
        {
            let mut ctx = Context::new(
                Time::from_nanos(t_ns),
                &mut self.out,
                &mut self.timers,
                &mut self.finish,
            );
            f(&mut self.node, &mut ctx);
        }
        for (o, m) in self.out.drain(..) {
            if let (OUT_SAMPLE, Message::RcpSample(s)) = (o, m) {
                self.samples.push(s);
            }
        }
    }

    /// Fires the timers due by `t_ns`, in time order, each at its own time.
    fn timers_until(&mut self, t_ns: i64) {
        let t = Time::from_nanos(t_ns);
        while let Some((at, id)) = self
            .timers
            .iter()
            .enumerate()
            .filter_map(|(i, x)| x.filter(|at| *at <= t).map(|at| (at, i)))
            .min()
        {
            self.timers[id] = None;
            self.run(at.as_nanos(), |n, ctx| n.on_timer(id, ctx));
        }
    }

    fn report(&self) -> Report {
        let mut r = Report::default();
        self.node.diagnostics(&mut r);
        r
    }

    fn value(&self, key: &str) -> String {
        let r = self.report();
        r.values
            .iter()
            .find(|kv| kv.key == key)
            .unwrap_or_else(|| panic!("no {key} in {:?}", r.values))
            .value
            .clone()
    }
}

fn unit(framing: Framing) -> Vunit {
    let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
    // Hanging at rest: nothing moves without a duty.
    let mut x0 = vec![0.0; 9];
    x0[1] = -std::f64::consts::PI;
    let u = VirtualUnit::new(&rig, DriveChain::default(), UnitConfig::default(), &x0).unwrap();
    let cfg = VunitConfig {
        framing,
        ..VunitConfig::default()
    };
    Vunit::new(u, cfg, MS)
}

/// The wire between them, both ways, at `t_ns`.
fn exchange(h: &mut Host, u: &mut Vunit, t_ns: i64) {
    let framing = match h.node.link_kind() {
        LinkKind::Stream => Framing::Stream,
        LinkKind::Datagram => Framing::Datagram,
    };
    let frames: Vec<Frame> = h.node.outgoing().collect();
    for f in frames {
        match framing {
            Framing::Datagram => {
                u.on_datagram(&mut protocol::encode_datagram(&f), t_ns);
            }
            Framing::Stream => u.on_bytes(&mut protocol::encode_stream(&f), t_ns),
        }
    }
    let mut to_host: Vec<Vec<u8>> = Vec::new();
    u.flush(|b| {
        to_host.push(b.to_vec());
        true
    });
    for b in to_host {
        h.call(t_ns, |n, ctx| match framing {
            Framing::Datagram => n.on_datagram(&b, ctx),
            Framing::Stream => n.on_bytes(&b, ctx),
        });
    }
}

/// The controller: answers sample `s` with an armed acceleration of 0.
fn answer(s: &RcpSample, seq: u32) -> RcpCommand {
    RcpCommand {
        sequence: seq,
        answers_sample: s.sequence,
        flags: RcpCommand::FLAG_ARM,
        ..RcpCommand::default()
    }
}

/// Brings the link up and runs `ticks` ticks from `t_ns`, the controller answering each
/// sample 200 us after it when `answering`; returns the time after the last tick.
fn run_ticks(h: &mut Host, u: &mut Vunit, mut t: i64, ticks: u32, answering: bool) -> i64 {
    for _ in 0..ticks {
        u.tick(t);
        exchange(h, u, t + MS / 10);
        if answering {
            let news: Vec<RcpSample> = h.samples.drain(..).collect();
            for s in &news {
                let c: Message = answer(s, s.sequence).into();
                h.call(t + MS / 5, |n, ctx| n.on_message(IN_COMMAND, &c, ctx));
            }
            exchange(h, u, t + MS / 5);
        } else {
            h.samples.clear();
        }
        t += MS;
        h.timers_until(t - 1);
        exchange(h, u, t - 1);
    }
    t
}

fn handshake(h: &mut Host, u: &mut Vunit) {
    assert!(
        h.node.take_open_request(),
        "the node asks for the link at start"
    );
    h.call(0, |n, ctx| n.link_up(ctx));
    assert_eq!(h.node.link_state(), LinkState::Handshake);
    exchange(h, u, MS / 2);
    assert_eq!(h.node.link_state(), LinkState::Open);
    assert_eq!(h.node.bridge().stats().sessions, 1);
}

#[test]
fn one_command_per_tick_held_set_point_then_silence_and_the_watchdog() {
    let mut h = Host::new(LinkKind::Datagram);
    let mut u = unit(Framing::Datagram);
    handshake(&mut h, &mut u);
    // The link as read-only parameters: what the config asked for, what the unit granted.
    let p = h.node.parameters();
    let get = |n: &str| p.iter().find(|d| d.name == n).unwrap().value.clone();
    assert_eq!(get("link_kind"), ParamValue::String("datagram".into()));
    assert_eq!(get("host_drive"), ParamValue::Bool(true));
    assert_eq!(get("granted_repeat"), ParamValue::Integer(2));
    assert_eq!(get("repeat"), ParamValue::Integer(2));
    assert!(p.iter().all(|d| d.read_only));
    // 500 ticks answered: every tick applies a command that answers the previous sample.
    let t = run_ticks(&mut h, &mut u, MS, 500, true);
    let st = u.unit().stats();
    assert_eq!(st.ticks, 500);
    assert!(st.commands_applied >= 498, "{st:?}");
    assert_eq!(st.late_commands, 0, "{st:?}");
    let b = h.node.bridge().stats();
    assert_eq!(
        (b.samples, b.repeated_samples),
        (500, 500),
        "two copies of each"
    );
    assert_eq!(b.held_setpoints, 0);
    // The controller stops: the set-point is held for 100 ms (one command per tick, at the
    // answer deadline), then the bridge goes silent and the unit's watchdog (20 ticks) trips.
    let t = run_ticks(&mut h, &mut u, t, 200, false);
    let b = h.node.bridge().stats();
    assert!((99..=101).contains(&b.held_setpoints), "{b:?}");
    assert!(b.stale_ticks > 50, "{b:?}");
    assert!(u.unit().tripped());
    assert_eq!(u.unit().stats().watchdog_trips, 1);
    // The deadline timer ran on time on this clock, every time.
    let late = h.node.deadline_late().percentiles().unwrap();
    assert_eq!(late.max, 0);
    assert!(late.count >= 199, "{late:?}");
    // Diagnostics: the counters and the bounded histograms.
    assert_eq!(h.value("samples"), "700");
    assert_eq!(h.value("watchdog_trips"), "1");
    assert_eq!(h.value("controller_latency_p50_us"), "100");
    assert_eq!(h.value("controller_latency_count"), "500");
    // On the unit's clock: 200 us for the controller's answers, a period for the held ones.
    assert_eq!(h.value("unit_latency_p50_us"), "200");
    let max: u64 = h.value("unit_latency_max_us").parse().unwrap();
    assert!((990..=1000).contains(&max), "{max}");
    assert_eq!(h.value("link_state"), "open");
    assert_eq!(h.report().level, pendulum_msgs::DiagnosticStatus::ERROR);
    // The trip shows in the samples (latched).
    u.tick(t);
    exchange(&mut h, &mut u, t + MS / 10);
    assert!(h.samples.last().unwrap().status & status::WATCHDOG_TRIPPED as u32 != 0);
}

#[test]
fn a_quiet_unit_is_handshaken_again_and_a_lost_stream_reopened() {
    let mut h = Host::new(LinkKind::Stream);
    let mut u = unit(Framing::Stream);
    handshake(&mut h, &mut u);
    let t = run_ticks(&mut h, &mut u, MS, 50, true);
    // The unit stops. The ticks whose samples do not come are answered with the held
    // set-point for its 100 ms; after 200 ms without a sample the node says HELLO again,
    // and again every 200 ms; the unit answers once it runs again: session 2.
    let hellos = |h: &mut Host| {
        h.node
            .outgoing()
            .filter(|f| matches!(f, Frame::Hello(_)))
            .count()
    };
    h.timers_until(t + 199 * MS);
    assert_eq!(h.node.link_state(), LinkState::Open);
    assert_eq!(h.node.bridge().stats().lost_sample_answers, 100);
    h.timers_until(t + 201 * MS);
    assert_eq!(h.node.link_state(), LinkState::Handshake);
    assert!(!h.node.bridge().session_open());
    assert_eq!(hellos(&mut h), 1);
    h.timers_until(t + 401 * MS);
    // The unit runs again and gets the HELLO resent 200 ms later.
    exchange(&mut h, &mut u, t + 401 * MS);
    assert_eq!(h.node.bridge().stats().sessions, 2);
    assert_eq!(h.node.link_state(), LinkState::Open);
    // The stream hangs up: no commands are queued while it is closed, and it is reopened
    // every 100 ms until it opens.
    let t = t + 500 * MS;
    h.call(t, |n, ctx| n.link_down("the device hung up", ctx));
    assert_eq!(h.node.link_state(), LinkState::Closed);
    assert!(!h.node.take_open_request());
    let c: Message = answer(&RcpSample::default(), 1000).into();
    h.call(t + MS, |n, ctx| n.on_message(IN_COMMAND, &c, ctx));
    assert_eq!(h.node.outgoing().count(), 0);
    h.timers_until(t + 99 * MS);
    assert!(!h.node.take_open_request());
    h.timers_until(t + 100 * MS);
    assert!(h.node.take_open_request());
    h.call(t + 100 * MS, |n, ctx| {
        n.link_open_failed("no such device", ctx)
    });
    h.timers_until(t + 200 * MS);
    assert!(h.node.take_open_request());
    h.call(t + 200 * MS, |n, ctx| n.link_up(ctx));
    exchange(&mut h, &mut u, t + 201 * MS);
    assert_eq!(h.node.bridge().stats().sessions, 3);
    assert_eq!(h.node.link_stats().link_failures, 3);
    assert_eq!(h.value("link_state"), "open");
}
