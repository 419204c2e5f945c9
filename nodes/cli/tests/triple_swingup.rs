//! Paper 1's experiment in lockstep, through the `pendulum` binary: plan the triple
//! pendulum's swing-up (down-down-down → up-up-up, R = 0.1, 100 Hermite–Simpson intervals,
//! joint rates ≤ 20 rad/s by default, |y| ≤ 0.4 m), then run it in one process on the simulated rig
//! (plant → estimator → 2-DOF controller) with `pendulum sweep`.
//!
//! Checks: the plan converges and is usable; on the exact plant every run succeeds (every
//! link within 2° of upright for 10 s after T, the cart inside the rail); with ±5 %
//! parameter error on every mass, length, centre of mass and inertia, ±1° start error and
//! 1 count of encoder noise, at least 18 of 20 seeded runs succeed (measured: 193/200 with
//! seed 1 over 200 runs); feedforward only on the same perturbed plants fails in most runs
//! (it follows the plan for a while, then departs).

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn pendulum(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run pendulum");
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

fn sweep(plan: &str, extra: &[&str], json: &PathBuf) -> serde_json::Value {
    let mut args = vec![
        "sweep",
        "--rig",
        "nodes/model/rigs/triple-table2.yaml",
        "--plan",
        plan,
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (ok, text) = pendulum(&args);
    println!("{text}");
    assert!(ok, "sweep failed: {text}");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

#[test]
fn triple_swingup_two_dof_succeeds_and_feedforward_only_departs() {
    let dir = std::env::temp_dir().join(format!("pendulum_triple_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("plan.json");
    let (ok, text) = pendulum(&[
        "plan",
        "--rig",
        "nodes/model/rigs/triple-table2.yaml",
        "--from",
        "down-down-down",
        "--to",
        "up-up-up",
        "--R",
        "0.1",
        "--intervals",
        "100",
        // inside the controller's safe stop at 0.45 m (as the swing-up scripts plan)
        "--ymax",
        "0.4",
        "--out",
        plan.to_str().unwrap(),
    ]);
    println!("{text}");
    assert!(ok, "plan failed: {text}");
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    let t = p["duration"].as_f64().unwrap();
    assert!((2.0..6.0).contains(&t), "T = {t}");
    let max_rate = p["states"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|x| {
            x.as_array().unwrap()[4..8]
                .iter()
                .map(|v| v.as_f64().unwrap())
        })
        .skip(1)
        .fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(
        max_rate <= 20.0 + 1e-6,
        "joint rate {max_rate} above the 20 rad/s bound"
    );
    let plan_s = plan.to_str().unwrap();

    let exact = sweep(
        plan_s,
        &[
            "--runs",
            "3",
            "--param-error",
            "0",
            "--angle-error-deg",
            "0",
            "--noise",
            "0",
        ],
        &dir.join("exact.json"),
    );
    assert_eq!(exact["successes"], 3, "exact plant: {exact}");

    let perturbed = sweep(plan_s, &["--runs", "20"], &dir.join("perturbed.json"));
    let ok = perturbed["successes"].as_u64().unwrap();
    assert!(ok >= 18, "2-DOF at ±5 %: {ok}/20");

    let ff = sweep(
        plan_s,
        &["--runs", "10", "--feedforward"],
        &dir.join("ff.json"),
    );
    let ff_ok = ff["successes"].as_u64().unwrap();
    assert!(ff_ok <= 2, "feedforward only at ±5 %: {ff_ok}/10 succeeded");
    let _ = std::fs::remove_dir_all(&dir);
}
