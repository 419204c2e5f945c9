//! `pendulum linearize` as a user runs it.

use std::process::Command;

fn rig(name: &str) -> String {
    format!("{}/../model/rigs/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn upright_triple_has_the_papers_unstable_poles_and_a_stabilising_lqr() {
    let (code, out, err) = run(&["linearize", "--rig", &rig("triple-table2.yaml"), "--lqr"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["equilibrium"], "up-up-up");
    let a = v["a"].as_array().unwrap();
    assert_eq!(a.len(), 9);
    assert!(a.iter().all(|r| r.as_array().unwrap().len() == 9));
    assert_eq!(v["b"].as_array().unwrap().len(), 9);
    // docs/model.md: three unstable poles near 4.6, 10.1 and 17.6 1/s.
    let mut unstable: Vec<f64> = v["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_f64().unwrap())
        .filter(|re| *re > 1e-6)
        .collect();
    unstable.sort_by(f64::total_cmp);
    assert_eq!(unstable.len(), 3, "{unstable:?}");
    for (got, want) in unstable.iter().zip([4.6, 10.1, 17.6]) {
        assert!((got - want).abs() < 0.1, "{unstable:?}");
    }
    let lqr = &v["lqr"];
    assert_eq!(lqr["k"].as_array().unwrap().len(), 9);
    assert!(lqr["riccati_residual"].as_f64().unwrap() < 1e-9);
    assert!(lqr["closed_loop_eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .all(|e| e[0].as_f64().unwrap() < 0.0));
}

#[test]
fn hanging_double_is_stable_and_bad_input_is_named() {
    let (code, out, err) = run(&[
        "linearize",
        "--rig",
        &rig("double.yaml"),
        "--equilibrium",
        "down-down",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .all(|e| e[0].as_f64().unwrap() <= 1e-9));
    assert!(v.get("lqr").is_none());

    let (code, _, err) = run(&["linearize", "--rig", "/nonexistent/rig.yaml"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/rig.yaml"), "{err}");
    let (code, _, err) = run(&[
        "linearize",
        "--rig",
        &rig("double.yaml"),
        "--equilibrium",
        "up",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("names 1 links, expected 2"), "{err}");
    let (code, _, err) = run(&["linearize"]);
    assert_eq!(code, 2, "{err}");
}
