//! The deadbeat node in the one-process lockstep executor with the simulator and estimator
//! nodes: the node set of `launch-scripts/deadbeat-sim`, without DDS.

use pendulum_deadbeat::node::{DeadbeatNode, DeadbeatNodeConfig, SIGNALS};
use pendulum_deadbeat::{ControlMode, DeadbeatConfig, DeadbeatController};
use pendulum_estimator::node::{Est, EstimatorNode};
use pendulum_estimator::rotary::RotaryEstimator;
use pendulum_estimator::EstimatorConfig;
use pendulum_model::rotary::RotaryRig;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::JointState;
use pendulum_runtime::bench::Bench;
use pendulum_runtime::{Lockstep, RunEnd};
use pendulum_sim::rotary::{RotarySimConfig, RotarySimulator};
use pendulum_sim::{Pacing, Plant, SimNode, SimNodeConfig};

const NS: &str = "rotary_pendulum";

fn deadbeat(setpoints: Vec<(f64, f64)>, exit_after_s: Option<f64>) -> DeadbeatNode {
    let ctl = DeadbeatController::new(&RotaryRig::qube2(), DeadbeatConfig::default()).unwrap();
    DeadbeatNode::new(
        DeadbeatNodeConfig {
            ns: NS.into(),
            map: RotaryChannelMap::default(),
            setpoints,
            exit_after_s,
        },
        ctl,
    )
}

#[test]
fn swings_up_catches_and_follows_the_setpoint_in_lockstep() {
    let rig = RotaryRig::qube2();
    let sim = RotarySimulator::new(
        &rig,
        RotarySimConfig {
            frame_id: NS.into(),
            ..RotarySimConfig::default()
        },
        [0.0, std::f64::consts::PI, 0.0, 0.0],
    )
    .unwrap();
    let est = RotaryEstimator::new(
        &rig,
        RotaryChannelMap::default(),
        &EstimatorConfig::default(),
    )
    .unwrap();
    let mut ls = Lockstep::new();
    let sim = ls.add(SimNode::new(
        Plant::Rotary(Box::new(sim)),
        SimNodeConfig {
            ns: NS.into(),
            pacing: Pacing::Lockstep {
                step_timeout_s: 1.0,
            },
            duration_s: None,
            impulses: vec![],
        },
    ));
    ls.add(EstimatorNode::new(NS, Est::Rotary(Box::new(est)), None));
    let db = ls.add(deadbeat(vec![(5.0, 0.3)], Some(7.0)));
    let end = ls.run(None, None).unwrap();
    assert!(
        matches!(&end, RunEnd::Finished { node, finish } if node == "/rotary_pendulum/deadbeat" && finish.code == 0),
        "{end:?}"
    );
    let d = ls.node::<DeadbeatNode>(db).unwrap();
    let s = d.controller().stats();
    assert!(s.catches >= 1 && s.falls == 0, "{s:?}");
    assert!(
        !matches!(d.controller().mode(), ControlMode::SwingUp),
        "{:?}",
        d.controller().mode()
    );
    assert_eq!(d.controller().setpoint(), 0.3);
    assert_eq!(d.bad_states(), 0);
    // Every sample answered in time: one command per tick (the last tick's answer was the
    // deadbeat's final output).
    let p = ls.node::<SimNode>(sim).unwrap().plant();
    assert_eq!(p.stats().late_commands, 0);
    assert_eq!(p.stats().bad_commands, 0);
    assert_eq!(d.commands() as u64, p.stats().ticks);
    assert!((p.time() - 7.0).abs() < 0.01, "{}", p.time());
}

#[test]
fn bad_joint_states_are_counted_and_answered_by_nothing() {
    let (mut b, _) = Bench::start(deadbeat(vec![], None), 0.0);
    let bad = JointState {
        name: vec!["arm".into()],
        position: vec![0.0],
        ..JointState::default()
    };
    assert!(b.input(0.001, 1, bad).is_empty());
    assert_eq!(b.node.bad_states(), 1);
    let good = JointState {
        name: vec!["arm".into(), "pendulum".into()],
        position: vec![0.0, std::f64::consts::PI],
        velocity: vec![0.0, 0.0],
        ..JointState::default()
    };
    let out = b.input(0.002, 1, good);
    // A command (answering no known sample: 0) and the signals.
    assert_eq!(out.len(), 2);
    let sig = out[1].1.get::<JointState>().unwrap();
    assert_eq!(sig.name, SIGNALS);
    assert_eq!(sig.position[5], 0.0, "swing-up");
    assert_eq!(b.report().level, pendulum_msgs::DiagnosticStatus::WARN);
}

/// The deadbeat design is visible as read-only parameters.
#[test]
fn the_design_is_a_set_of_read_only_parameters() {
    use pendulum_runtime::{Node, ParamValue};
    let d = DeadbeatConfig::default();
    let p = deadbeat(vec![], None).parameters();
    let get = |n: &str| p.iter().find(|x| x.name == n).unwrap().value.clone();
    assert_eq!(get("horizon"), ParamValue::Integer(d.horizon as i64));
    assert_eq!(get("omega_n"), ParamValue::Double(d.omega_n));
    assert_eq!(get("period_s"), ParamValue::Double(d.period_s));
    assert!(p.iter().all(|x| x.read_only));
}
