//! The controller node's supervisor, driven by timed inputs on a bench (no executor, no DDS):
//! plans, autostart in sample time, operator commands, the estimator timeout's safe stop on
//! the cart encoder, bad input, and the end of a run.

use pendulum_controller::node::{
    Autostart, ControllerConfig, ControllerNode, LawConfig, IN_OPERATOR, IN_PLAN, IN_SAMPLE,
    IN_STATE, OUT_COMMAND, OUT_STATUS,
};
use pendulum_controller::two_dof::TwoDofLimits;
use pendulum_controller::{LqConfig, LqWeights};
use pendulum_model::rig::{builtin, text_hash};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{
    ControllerStatus, Header, JointState, Plan, RcpCommand, RcpSample, StringMsg, Time,
};
use pendulum_runtime::bench::{on, Bench};
use pendulum_runtime::Message;

const PI: f64 = std::f64::consts::PI;
/// 1 kHz.
const TS: f64 = 1e-3;

fn rig() -> Rig {
    Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap()
}

fn config(law: LawConfig, autostart: Autostart) -> ControllerConfig {
    let rig = rig();
    ControllerConfig {
        ns: "cart_pendulum".into(),
        rig_hash: text_hash(builtin::TRIPLE_TABLE2),
        map: ChannelMap::for_links(3),
        rate_hz: 1000.0,
        law,
        autostart,
        state_timeout_s: 0.02,
        exit_after_balance_s: None,
        hold_after_finish: false,
        max_position: (1.0, 1e3),
        max_rate: 1e3,
        rig,
    }
}

fn swingup(autostart: Autostart) -> ControllerConfig {
    let r = rig();
    config(
        LawConfig::Swingup {
            limits: TwoDofLimits::for_rig(r.limits.acceleration, r.limits.position),
            balance_weights: Some(LqWeights::default_for(3)),
            start_after_s: 1.0,
            hold_at_start: false,
        },
        autostart,
    )
}

/// A 1 s "transition" that stays hanging at rest: x* = hanging, u* = 0, K = 0; the balance
/// after T is the LQR at down-down-down.
fn plan(rig_hash: &str) -> Plan {
    let p = 3;
    let mut x = vec![0.0; 9];
    x[1] = -PI;
    Plan {
        rig_name: "triple-table2".into(),
        rig_hash: rig_hash.into(),
        from_equilibrium: "down-down-down".into(),
        to_equilibrium: "down-down-down".into(),
        scheme: "trapezoidal".into(),
        usable: true,
        duration: 1.0,
        state_dim: 9,
        input_dim: 1,
        intervals: 2,
        status: "converged".into(),
        times: vec![0.0, 0.5, 1.0],
        states: (0..p).flat_map(|_| x.clone()).collect(),
        inputs: vec![0.0; p],
        gains: vec![0.0; p * 9],
        final_gain: vec![0.0; 9],
        ..Plan::default()
    }
}

fn stamp(t: f64) -> Time {
    Time::from_secs_f64(t)
}

fn sample(k: u32, y: f64) -> RcpSample {
    let mut s = RcpSample {
        header: Header {
            stamp: stamp(k as f64 * TS),
            frame_id: "cart_pendulum".into(),
        },
        sequence: k,
        ..RcpSample::default()
    };
    // The channel map's cart encoder at the rig's resolution.
    s.encoder[0] = (y * rig().sensors.cart_counts_per_metre).round() as i32;
    s
}

fn state(k: u32, q: [f64; 4], v: [f64; 4]) -> JointState {
    JointState {
        header: Header {
            stamp: stamp(k as f64 * TS),
            frame_id: "cart_pendulum".into(),
        },
        name: ["cart", "theta1", "theta2", "theta3"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        position: q.to_vec(),
        velocity: v.to_vec(),
        effort: vec![],
    }
}

const HANGING: [f64; 4] = [0.0, -PI, 0.0, 0.0];

/// One tick: sample k, then its joint state (hanging at rest); the status and command out.
fn tick(b: &mut Bench<ControllerNode>, k: u32) -> (ControllerStatus, RcpCommand) {
    let t = k as f64 * TS;
    let mut out = b.input(t, IN_SAMPLE, sample(k, 0.0));
    out.extend(b.input(t, IN_STATE, state(k, HANGING, [0.0; 4])));
    let st = on::<ControllerStatus>(&out, OUT_STATUS);
    let cmd = on::<RcpCommand>(&out, OUT_COMMAND);
    assert_eq!(
        (st.len(), cmd.len()),
        (1, 1),
        "one status and one command per state"
    );
    (st[0].clone(), cmd[0].clone())
}

fn operator(b: &mut Bench<ControllerNode>, t: f64, c: &str) {
    b.input(t, IN_OPERATOR, StringMsg { data: c.into() });
}

#[test]
fn a_plan_for_another_rig_file_is_refused_and_nothing_starts() {
    let (mut b, _) = Bench::start(ControllerNode::new(swingup(Autostart::On)).unwrap(), 0.0);
    b.input(0.0, IN_PLAN, plan("0123456789abcdef"));
    assert_eq!(b.node.plans_refused(), 1);
    operator(&mut b, 0.0, "start");
    for k in 1..=1500 {
        let (st, cmd) = tick(&mut b, k);
        assert_eq!(st.mode, "idle");
        assert!(!st.armed && cmd.flags & RcpCommand::FLAG_ARM == 0);
    }
    // The right rig's plan is then accepted.
    b.input(1.5, IN_PLAN, plan(&text_hash(builtin::TRIPLE_TABLE2)));
    assert_eq!(b.node.plans_refused(), 1);
    assert!(b
        .report()
        .values
        .iter()
        .any(|kv| kv.key == "plans_refused" && kv.value == "1"));
}

#[test]
fn autostart_comes_one_second_of_sample_time_after_the_plan() {
    let (mut b, _) = Bench::start(ControllerNode::new(swingup(Autostart::On)).unwrap(), 0.0);
    for k in 1..=250 {
        assert_eq!(tick(&mut b, k).0.mode, "idle");
    }
    // The plan arrives after sample 250; the first sample after it (251, t = 0.251 s)
    // starts the second.
    b.input(0.2505, IN_PLAN, plan(&text_hash(builtin::TRIPLE_TABLE2)));
    for k in 251..1251 {
        assert_eq!(tick(&mut b, k).0.mode, "idle", "sample {k}");
    }
    let (st, cmd) = tick(&mut b, 1251);
    assert_eq!(st.mode, "two-dof");
    assert!(st.armed && cmd.flags & RcpCommand::FLAG_ARM != 0);
    assert_eq!(cmd.answers_sample, 1251);
    // An autostart does not clear a tripped unit watchdog (an operator start does).
    assert_eq!(cmd.flags & RcpCommand::FLAG_CLEAR_WATCHDOG, 0);
}

/// With the hold: from the plan's arrival the controller balances at the plan's start
/// (mode `hold`, outputs armed) until the autostart, then tracks.
#[test]
fn with_the_hold_it_balances_at_the_start_until_the_autostart() {
    let mut cfg = swingup(Autostart::On);
    if let LawConfig::Swingup { hold_at_start, .. } = &mut cfg.law {
        *hold_at_start = true;
    }
    let (mut b, _) = Bench::start(ControllerNode::new(cfg).unwrap(), 0.0);
    for k in 1..=250 {
        assert_eq!(tick(&mut b, k).0.mode, "idle");
    }
    b.input(0.2505, IN_PLAN, plan(&text_hash(builtin::TRIPLE_TABLE2)));
    assert_eq!(b.node.plans_refused(), 0);
    for k in 251..1251 {
        let (st, cmd) = tick(&mut b, k);
        assert_eq!(st.mode, "hold", "sample {k}");
        assert!(st.armed && cmd.flags & RcpCommand::FLAG_ARM != 0);
    }
    assert_eq!(tick(&mut b, 1251).0.mode, "two-dof");
}

#[test]
fn start_stop_reset_from_the_operator() {
    let (mut b, _) = Bench::start(ControllerNode::new(swingup(Autostart::Off)).unwrap(), 0.0);
    b.input(0.0, IN_PLAN, plan(&text_hash(builtin::TRIPLE_TABLE2)));
    // No autostart: idle until told.
    for k in 1..=1500 {
        assert_eq!(tick(&mut b, k).0.mode, "idle");
    }
    operator(&mut b, 1.5, "start");
    let (st, cmd) = tick(&mut b, 1501);
    assert_eq!(st.mode, "two-dof");
    // The operator's start clears the unit's watchdog with its first armed command, once.
    assert_ne!(cmd.flags & RcpCommand::FLAG_CLEAR_WATCHDOG, 0);
    // A start from a running mode is refused; a stop brakes: at rest it disarms at once.
    operator(&mut b, 1.5015, "start");
    operator(&mut b, 1.502, "stop");
    let (st, cmd) = tick(&mut b, 1502);
    assert_eq!(cmd.flags & RcpCommand::FLAG_CLEAR_WATCHDOG, 0);
    assert_eq!(st.mode, "safe-stop");
    assert_eq!(st.reason, "stop requested");
    assert!(
        !st.armed && cmd.flags & RcpCommand::FLAG_ARM == 0,
        "at rest: disarmed"
    );
    // Stopped stays stopped until reset; then a start runs again.
    operator(&mut b, 1.503, "start");
    assert_eq!(tick(&mut b, 1503).0.mode, "safe-stop");
    operator(&mut b, 1.504, "reset");
    assert_eq!(tick(&mut b, 1504).0.mode, "idle");
    operator(&mut b, 1.505, "start-feedforward");
    assert_eq!(tick(&mut b, 1505).0.mode, "feedforward");
    operator(&mut b, 1.506, "dance");
    assert_eq!(
        tick(&mut b, 1506).0.mode,
        "feedforward",
        "unknown commands change nothing"
    );
}

#[test]
fn estimator_timeout_brakes_on_the_cart_encoder_and_disarms_at_rest() {
    let (mut b, _) = Bench::start(ControllerNode::new(swingup(Autostart::Off)).unwrap(), 0.0);
    b.input(0.0, IN_PLAN, plan(&text_hash(builtin::TRIPLE_TABLE2)));
    operator(&mut b, 0.0, "start");
    // The cart coasts at 0.5 m/s while the joint states come, then they stop at sample 100.
    let (mut y, mut v) = (0.0, 0.5);
    let mut last_state = 0;
    for k in 1..=100u32 {
        let t = k as f64 * TS;
        b.input(t, IN_SAMPLE, sample(k, y));
        let mut q = HANGING;
        q[0] = y;
        let out = b.input(t, IN_STATE, state(k, q, [v, 0.0, 0.0, 0.0]));
        assert_eq!(on::<ControllerStatus>(&out, OUT_STATUS)[0].mode, "two-dof");
        last_state = k;
        y += v * TS;
    }
    // Samples keep coming, no state: the applied acceleration moves the cart.
    let (mut first_stop, mut disarmed) = (None, None);
    let mut u_applied = 0.0;
    for k in 101..=3000u32 {
        let t = k as f64 * TS;
        let out = b.input(t, IN_SAMPLE, sample(k, y));
        let st = on::<ControllerStatus>(&out, OUT_STATUS);
        let cmd = on::<RcpCommand>(&out, OUT_COMMAND);
        if let Some(s) = st.first() {
            assert_eq!(s.mode, "safe-stop");
            assert!(s.reason.contains("no joint state"), "{}", s.reason);
            assert_eq!(cmd[0].answers_sample, k, "each such sample is answered");
            first_stop.get_or_insert(k);
            if s.armed {
                assert!(s.u < 0.0, "brakes against the motion: u = {}", s.u);
                assert!(s.u >= -30.0);
            } else if disarmed.is_none() {
                disarmed = Some((k, v));
            }
            u_applied = if s.armed { s.u } else { 0.0 };
        } else {
            assert!(first_stop.is_none(), "answers once stopped");
        }
        v += u_applied * TS;
        y += v * TS;
        if disarmed.is_some() && k > disarmed.unwrap().0 + 10 {
            break;
        }
    }
    let first_stop = first_stop.expect("a safe stop");
    // Within the 20 ms timeout (plus the sample that shows it).
    assert!(
        (first_stop - last_state) as f64 * TS <= 0.021 + 1e-9,
        "{first_stop} after {last_state}"
    );
    let (at, v_at) = disarmed.expect("disarmed at rest");
    assert!(v_at.abs() < 0.02, "disarmed at {v_at} m/s (sample {at})");
    assert!(at < 1000, "braking took {} ms", at - first_stop);
}

#[test]
fn bad_joint_states_are_rejected_and_answered_by_nothing() {
    let (mut b, _) = Bench::start(
        ControllerNode::new(config(
            LawConfig::Balance(LqConfig::upright(3)),
            Autostart::On,
        ))
        .unwrap(),
        0.0,
    );
    let up = [0.0; 4];
    b.input(0.001, IN_SAMPLE, sample(1, 0.0));
    let out = b.input(0.001, IN_STATE, state(1, up, [0.0; 4]));
    assert_eq!(on::<RcpCommand>(&out, OUT_COMMAND).len(), 1);
    let mut bad = vec![];
    let mut s = state(2, up, [0.0; 4]);
    s.velocity[1] = f64::NAN;
    bad.push(s);
    bad.push(state(2, [1e300, 0.0, 0.0, 0.0], [0.0; 4]));
    bad.push(state(2, up, [0.0, 1e300, 0.0, 0.0]));
    bad.push(state(1, up, [0.0; 4])); // not after the last one
    let mut zero = state(2, up, [0.0; 4]);
    zero.header.stamp = Time::default();
    bad.push(zero);
    let mut names = state(2, up, [0.0; 4]);
    names.name.swap(1, 2);
    bad.push(names);
    for (i, s) in bad.into_iter().enumerate() {
        let out = b.input(0.002, IN_STATE, s);
        assert!(out.is_empty(), "bad state {i} answered: {out:?}");
    }
    assert_eq!(b.node.bad_states(), 6);
    let out = b.input(0.002, IN_STATE, state(2, up, [0.0; 4]));
    assert_eq!(
        on::<RcpCommand>(&out, OUT_COMMAND).len(),
        1,
        "good ones still are"
    );
}

#[test]
fn balance_waits_for_a_start_and_a_stop_brakes_to_rest() {
    let (mut b, _) = Bench::start(
        ControllerNode::new(config(
            LawConfig::Balance(LqConfig::upright(3)),
            Autostart::Off,
        ))
        .unwrap(),
        0.0,
    );
    let mut k = 0;
    let mut step = |b: &mut Bench<ControllerNode>, v: f64| {
        k += 1;
        let t = k as f64 * TS;
        b.input(t, IN_SAMPLE, sample(k, 0.0));
        let out = b.input(t, IN_STATE, state(k, [0.0; 4], [v, 0.0, 0.0, 0.0]));
        on::<ControllerStatus>(&out, OUT_STATUS)[0].clone()
    };
    let st = step(&mut b, 0.0);
    assert_eq!((st.mode.as_str(), st.armed), ("idle", false));
    operator(&mut b, 0.0015, "start");
    assert_eq!(step(&mut b, 0.0).mode, "balance");
    operator(&mut b, 0.0025, "stop");
    let st = step(&mut b, 0.3);
    assert_eq!(st.mode, "safe-stop");
    assert!(st.armed && st.u < 0.0, "brakes while moving: {st:?}");
    let st = step(&mut b, 0.005);
    assert!(!st.armed && st.u == 0.0, "disarmed at rest");
    operator(&mut b, 0.005, "start");
    assert_eq!(
        step(&mut b, 0.0).mode,
        "safe-stop",
        "a start needs a reset first"
    );
    operator(&mut b, 0.006, "reset");
    operator(&mut b, 0.006, "start");
    assert_eq!(step(&mut b, 0.0).mode, "balance");
}

#[test]
fn the_run_finishes_after_the_balance_time() {
    let mut cfg = swingup(Autostart::Off);
    cfg.exit_after_balance_s = Some(0.5);
    let (mut b, _) = Bench::start(ControllerNode::new(cfg).unwrap(), 0.0);
    b.input(0.0, IN_PLAN, plan(&text_hash(builtin::TRIPLE_TABLE2)));
    operator(&mut b, 0.0, "start");
    let mut balance_from = None;
    for k in 1..=3000 {
        let (st, _) = tick(&mut b, k);
        if st.mode == "balance" {
            balance_from.get_or_insert(k);
        }
        if b.finished().is_some() {
            let from = balance_from.expect("balanced first");
            // The plan's T is 1 s from the first state (sample 1); τ is a difference of f64
            // stamps, so the boundary sample may round to the next one.
            assert!((1001..=1002).contains(&from), "balance from sample {from}");
            assert_eq!(k - from, 500);
            assert_eq!(b.finished().unwrap().code, 0);
            let out = b.stop();
            assert!(out.is_empty());
            return;
        }
    }
    panic!("the run did not finish");
}

#[test]
fn messages_of_the_wrong_kind_are_ignored() {
    let (mut b, _) = Bench::start(ControllerNode::new(swingup(Autostart::On)).unwrap(), 0.0);
    let out = b.input(0.0, IN_STATE, Message::from(StringMsg { data: "x".into() }));
    assert!(out.is_empty());
}

/// The balance LQ weights as parameters: a set while idle redesigns the gain (the commands
/// then equal those of a controller designed with that weight at start, a second code path),
/// a set while balancing is refused with the reason, an impossible weight is refused and
/// changes nothing.
#[test]
fn a_weight_set_while_idle_redesigns_the_gain() {
    use pendulum_runtime::{Node, ParamValue};
    let start = |cfg: LqConfig| {
        Bench::start(
            ControllerNode::new(config(LawConfig::Balance(cfg), Autostart::Off)).unwrap(),
            0.0,
        )
        .0
    };
    let mut heavy = LqConfig::upright(3);
    heavy.weights.r = 10.0;
    let mut set = start(LqConfig::upright(3));
    let mut designed = start(heavy);
    let mut default = start(LqConfig::upright(3));
    let r_of = |b: &Bench<ControllerNode>| {
        b.node()
            .parameters()
            .into_iter()
            .find(|d| d.name == "r")
            .map(|d| d.value)
    };
    assert_eq!(r_of(&set), Some(ParamValue::Double(1.0)));
    set.call(|n, _| {
        n.set_parameter("r", &ParamValue::Double(10.0)).unwrap();
        let e = n
            .set_parameter("q_theta1", &ParamValue::Double(-5.0))
            .unwrap_err();
        assert!(e.contains("refused"), "{e}");
    });
    assert_eq!(r_of(&set), Some(ParamValue::Double(10.0)));
    // /diagnostics reports the gain in use and its weights, exactly (what a recording shows).
    let reported = |b: &Bench<ControllerNode>, key: &str| {
        b.report()
            .values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.clone())
            .unwrap_or_else(|| panic!("no {key} in the report"))
    };
    let parse = |s: String| -> Vec<f64> {
        s.trim_matches(['[', ']'])
            .split(", ")
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let designed_gain = designed.node().balance_gain().unwrap().to_vec();
    assert_eq!(parse(reported(&set, "gain")), designed_gain);
    assert_ne!(parse(reported(&default, "gain")), designed_gain);
    assert_eq!(reported(&set, "r"), "10");
    assert_eq!(parse(reported(&set, "q")), LqConfig::upright(3).weights.q);
    let u = |b: &mut Bench<ControllerNode>| {
        operator(b, 0.0005, "start");
        b.input(TS, IN_SAMPLE, sample(1, 0.0));
        let out = b.input(TS, IN_STATE, state(1, [0.0, 0.02, 0.0, 0.0], [0.0; 4]));
        let st = on::<ControllerStatus>(&out, OUT_STATUS)[0].clone();
        assert_eq!((st.mode.as_str(), st.armed), ("balance", true));
        st.u
    };
    let (u_set, u_designed, u_default) = (u(&mut set), u(&mut designed), u(&mut default));
    assert_eq!(u_set, u_designed);
    assert!((u_set - u_default).abs() > 1e-3, "{u_set} vs {u_default}");
    set.call(|n, _| {
        let e = n.set_parameter("r", &ParamValue::Double(1.0)).unwrap_err();
        assert!(e.contains("idle") && e.contains("balance"), "{e}");
    });
}
