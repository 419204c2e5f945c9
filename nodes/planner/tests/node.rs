//! The planner node on a test bench: the start-up plan, requests, and the plan cache.

use std::path::PathBuf;

use pendulum_model::{rig::builtin, Rig};
use pendulum_msgs::Plan;
use pendulum_planner::node::{PlannerConfig, PlannerNode, IN_REQUEST, OUT_PLAN};
use pendulum_planner::planner::{PlanRequest, SWINGUP_MAX_JOINT_RATE};
use pendulum_planner::store::{FsPlanStore, PlanStore};
use pendulum_planner::tvlqr::LqWeights;
use pendulum_runtime::bench::{on, Bench};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pendulum_planner_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config(once: Option<f64>) -> PlannerConfig {
    let rig = Rig::from_yaml_str(builtin::SINGLE).unwrap();
    let mut startup = PlanRequest::new(&rig, "down", "up");
    startup.r_weight = 0.1;
    startup.intervals = 30;
    startup.max_joint_rate = Some(SWINGUP_MAX_JOINT_RATE);
    PlannerConfig {
        ns: "rig".into(),
        rig_text: builtin::SINGLE.into(),
        weights: LqWeights::default_for(rig.links.len()),
        rig,
        startup,
        once_linger_s: once,
    }
}

fn node(dir: Option<&PathBuf>) -> PlannerNode {
    PlannerNode::new(
        config(None),
        dir.map(|d| Box::new(FsPlanStore::new(d)) as Box<dyn PlanStore>),
    )
}

fn request(from: &str, to: &str) -> Plan {
    Plan {
        from_equilibrium: from.into(),
        to_equilibrium: to.into(),
        input_weight: 0.1,
        intervals: 30,
        ..Plan::default()
    }
}

fn value(b: &Bench<PlannerNode>, key: &str) -> String {
    b.report()
        .values
        .iter()
        .find(|kv| kv.key == key)
        .map(|kv| kv.value.clone())
        .unwrap_or_default()
}

#[test]
fn startup_plan_requests_and_the_cache() {
    let dir = tmp("cache");
    let (mut b, out) = Bench::start(node(Some(&dir)), 5.0);
    assert_eq!(b.ports().outputs[OUT_PLAN].topic, "/rig/plan");
    assert_eq!(b.ports().inputs[IN_REQUEST].topic, "/rig/plan_request");
    let plans = on::<Plan>(&out, OUT_PLAN);
    assert_eq!(plans.len(), 1);
    let first = &plans[0];
    assert_eq!(
        (&*first.from_equilibrium, &*first.to_equilibrium),
        ("down", "up")
    );
    assert!(first.usable, "{}", first.status);
    assert_eq!(first.times.len(), 2 * 30 + 1);
    assert_eq!(first.header.stamp.as_secs_f64(), 5.0);
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        1,
        "the plan is cached"
    );
    assert_eq!(value(&b, "solves"), "1");

    // A request that cannot be planned is refused; the node goes on.
    assert!(b
        .input(6.0, IN_REQUEST, request("sideways", "up"))
        .is_empty());
    assert_eq!(b.node.rejected(), 1);
    assert!(b.finished().is_none());
    // A plan (non-empty times) on the request topic is not a request.
    assert!(b.input(6.5, IN_REQUEST, first.clone()).is_empty());
    assert_eq!(value(&b, "requests"), "1");
    // A good request is answered, stamped when it was handled.
    let out = b.input(7.0, IN_REQUEST, request("up", "down"));
    let p = on::<Plan>(&out, OUT_PLAN);
    assert_eq!(p.len(), 1);
    assert_eq!(
        (&*p[0].from_equilibrium, &*p[0].to_equilibrium),
        ("up", "down")
    );
    assert_eq!(p[0].header.stamp.as_secs_f64(), 7.0);
    assert_eq!(b.node.published(), 2);

    // A second start answers from the cache with the same plan, solving nothing.
    let (again, out) = Bench::start(node(Some(&dir)), 100.0);
    let p = on::<Plan>(&out, OUT_PLAN);
    assert_eq!(
        (&p[0].times, &p[0].states, &p[0].inputs, &p[0].gains),
        (&first.times, &first.states, &first.inputs, &first.gains)
    );
    assert_eq!(value(&again, "solves"), "0");
    assert_eq!(value(&again, "cache_hits"), "1");

    // A corrupt entry is ignored and replaced.
    for e in std::fs::read_dir(&dir).unwrap() {
        std::fs::write(e.unwrap().path(), "{ not a plan").unwrap();
    }
    let (third, out) = Bench::start(node(Some(&dir)), 200.0);
    assert_eq!(on::<Plan>(&out, OUT_PLAN)[0].times, first.times);
    assert_eq!(value(&third, "cache_errors"), "1");
    assert_eq!(value(&third, "solves"), "1");
    let (fourth, _) = Bench::start(node(Some(&dir)), 300.0);
    assert_eq!(value(&fourth, "cache_hits"), "1");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn once_finishes_after_the_linger_and_a_bad_startup_fails() {
    let (mut b, out) = Bench::start(PlannerNode::new(config(Some(2.0)), None), 1.0);
    assert_eq!(on::<Plan>(&out, OUT_PLAN).len(), 1);
    // Requests are not served with --once.
    assert!(b.input(1.5, IN_REQUEST, request("up", "down")).is_empty());
    b.advance_to(2.9);
    assert!(b.finished().is_none());
    b.advance_to(3.0);
    assert_eq!(b.finished().map(|f| f.code), Some(0));

    let mut cfg = config(None);
    cfg.startup.to = "sideways".into();
    let (b, out) = Bench::start(PlannerNode::new(cfg, None), 0.0);
    assert!(out.is_empty());
    let f = b.finished().expect("finished");
    assert_eq!(f.code, 1);
    assert!(f.reason.contains("sideways"), "{}", f.reason);
}

/// The start-up request and the gains' weights are visible as read-only parameters.
#[test]
fn the_startup_request_is_a_set_of_read_only_parameters() {
    use pendulum_runtime::{Node, ParamValue};
    let p = node(None).parameters();
    let get = |n: &str| p.iter().find(|d| d.name == n).unwrap().value.clone();
    assert_eq!(get("from"), ParamValue::String("down".into()));
    assert_eq!(get("to"), ParamValue::String("up".into()));
    assert_eq!(get("r_weight"), ParamValue::Double(0.1));
    assert_eq!(get("intervals"), ParamValue::Integer(30));
    assert!(p.iter().all(|d| d.read_only));
}
