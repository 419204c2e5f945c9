//! The planner and the deadbeat controller as container kinds: whole loops in one process, in
//! lockstep (no DDS, so no network), checked from the recording each run leaves.

use std::process::Command;

use pendulum_msgs::{JointState, Plan};
use pendulum_recorder::{read_bag, Bag};

fn rig(name: &str) -> String {
    format!("{}/../model/rigs/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Runs `pendulum-container --lockstep` with a recorder (its extra arguments `recorder`) and
/// the `nodes`, and returns what the recorder wrote.
fn run(name: &str, recorder: &[&str], nodes: &[&[&str]]) -> Bag {
    let bag = std::env::temp_dir().join(format!("{name}-{}.mcap", std::process::id()));
    let mut args = vec!["--lockstep".to_string(), "::".into(), "recorder".into()];
    args.extend(["--out".to_string(), bag.display().to_string()]);
    args.extend(recorder.iter().map(|s| s.to_string()));
    for n in nodes {
        args.push("::".into());
        args.extend(n.iter().map(|s| s.to_string()));
    }
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum-container"))
        .args(&args)
        .output()
        .expect("pendulum-container runs");
    assert!(
        out.status.success(),
        "{:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let b = read_bag(&bag).unwrap_or_else(|e| panic!("{}: {e}", bag.display()));
    let _ = std::fs::remove_file(&bag);
    b
}

fn messages<T: serde::de::DeserializeOwned>(bag: &Bag, topic: &str) -> Vec<T> {
    bag.channels_of(topic)
        .flat_map(|c| c.messages.iter())
        .map(|m| pendulum_msgs::from_cdr(&m.data).expect("decodes"))
        .collect()
}

/// Planner, estimator, 2-DOF controller, simulator and recorder in one process: the planner's
/// plan is recorded, and the single pendulum ends balanced upright.
#[test]
fn the_planner_plans_the_swingup_that_the_controller_flies_in_one_process() {
    let r = rig("single.yaml");
    let b = run(
        "container-planner",
        &[],
        &[
            &["planner", "--rig", &r, "--intervals", "30", "--no-cache"],
            &["estimator", "--rig", &r, "--await-commands"],
            &[
                "controller",
                "--rig",
                &r,
                "--mode",
                "swingup",
                "--autostart",
                "two-dof",
            ],
            &[
                "sim",
                "--rig",
                &r,
                "--lockstep",
                "--theta",
                "-180",
                "--duration",
                "5",
                "--wait-subscribers",
                "2",
            ],
        ],
    );
    let plans: Vec<Plan> = messages(&b, "/cart_pendulum/plan");
    assert_eq!(plans.len(), 1);
    let states: Vec<JointState> = messages(&b, "/cart_pendulum/joint_states");
    assert_eq!(states.len(), 5000);
    // From hanging (-pi) to within 2 degrees of upright at the end.
    assert!(
        states[0].position[1].abs() > 3.0,
        "{:?}",
        states[0].position
    );
    let last = states.last().unwrap();
    assert!(
        last.position[1].abs() < 2f64.to_radians(),
        "{:?}",
        last.position
    );
    // The reference the controller tracked, every 10th step of the plan: it starts at the
    // plan's first state, ends at its target, and each one is stamped as a joint state of
    // the run, which it is within the controller's tracking bound of.
    let plan = &plans[0];
    let refs: Vec<JointState> = messages(&b, "/cart_pendulum/controller/reference");
    let expected = plan.duration * 1000.0 / 10.0;
    assert!(
        (refs.len() as f64 - expected).abs() <= 2.0,
        "{} references for T = {} s",
        refs.len(),
        plan.duration
    );
    assert_eq!(refs[0].name, ["cart", "theta1"]);
    let n = plan.state_dim as usize;
    assert!(
        (refs[0].position[1] - plan.states[1]).abs() < 0.05,
        "{:?}",
        refs[0]
    );
    let target = &plan.states[plan.states.len() - n..];
    let end = refs.last().unwrap();
    assert!((end.position[1] - target[1]).abs() < 0.05, "{:?}", end);
    let stamp = |j: &JointState| j.header.stamp.as_nanos();
    for r in &refs {
        let s = states
            .iter()
            .find(|s| stamp(s) == stamp(r))
            .expect("a joint state");
        assert!(
            (s.position[1] - r.position[1]).abs() < 0.5,
            "{s:?} vs {r:?}"
        );
    }
}

/// Estimator, deadbeat controller, simulator and recorder for the rotary pendulum in one
/// process: from hanging, swung up and caught, balanced at the end.
#[test]
fn the_deadbeat_controller_catches_the_rotary_pendulum_in_one_process() {
    let r = rig("rotary-qube2.yaml");
    let b = run(
        "container-deadbeat",
        &["--ns", "rotary_pendulum"],
        &[
            &["estimator", "--rig", &r],
            &["deadbeat", "--rig", &r],
            &[
                "sim",
                "--rig",
                &r,
                "--lockstep",
                "--alpha",
                "180",
                "--duration",
                "6",
                "--wait-subscribers",
                "3",
            ],
        ],
    );
    let states: Vec<JointState> = messages(&b, "/rotary_pendulum/joint_states");
    assert_eq!(states.len(), 6000);
    assert_eq!(states[0].name, ["arm", "pendulum"]);
    let last = states.last().unwrap();
    // alpha = 0 is upright; within 2 degrees at the end.
    let alpha = pendulum_model::angle::wrap_pi(last.position[1]);
    assert!(alpha.abs() < 2f64.to_radians(), "{:?}", last.position);
}
