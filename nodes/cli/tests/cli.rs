//! Runs the built `pendulum` binary on a synthetic recording with known values.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

use pendulum_msgs::{
    Clock, DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, RcpCommand, RcpSample,
    Time,
};
use pendulum_recorder::BagWriter;

const NS: &str = "cart_pendulum";

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pendulum_cli_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// True state at t [s]: y = 0.2 sin(πt) before 5 s, 0.05 sin(πt) after; θ1 a swing before
/// 5 s, then 2π + 0.01 rad (upright, one turn on); θ2 −0.02 rad after 5 s; θ3 0.
fn truth(t: f64) -> (Vec<f64>, Vec<f64>) {
    if t < 5.0 {
        (
            vec![0.2 * (PI * t).sin(), 1.5 * (PI * t).sin(), 0.3, 0.0],
            vec![0.2 * PI * (PI * t).cos(), 0.0, 0.0, 0.0],
        )
    } else {
        (
            vec![0.05 * (PI * t).sin(), 2.0 * PI + 0.01, -0.02, 0.0],
            vec![0.05 * PI * (PI * t).cos(), 0.0, 0.0, 0.0],
        )
    }
}

/// 10 s at 100 Hz; sample 500 is missing (both its MCAP sequence and RcpSample.sequence).
fn write_bag(path: &Path) {
    let qos = pendulum_runtime::Qos::STREAM.offered_qos_yaml();
    let mut w = BagWriter::create(path).unwrap();
    w.write_metadata(
        "run",
        &BTreeMap::from([
            ("scenario".to_string(), "balance".to_string()),
            ("rig".to_string(), "triple-test".to_string()),
            ("accel_per_volt".to_string(), "3.0".to_string()),
        ]),
    )
    .unwrap();
    let sample = w
        .add_topic::<RcpSample>(&format!("/{NS}/rcp/sample"), &qos)
        .unwrap();
    let command = w
        .add_topic::<RcpCommand>(&format!("/{NS}/rcp/command"), &qos)
        .unwrap();
    let est = w
        .add_topic::<JointState>(&format!("/{NS}/joint_states"), &qos)
        .unwrap();
    let tru = w
        .add_topic::<JointState>(&format!("/{NS}/sim/true_state"), &qos)
        .unwrap();
    let clock = w.add_topic::<Clock>("/clock", &qos).unwrap();
    let diag = w
        .add_topic::<DiagnosticArray>("/diagnostics", &qos)
        .unwrap();
    let names: Vec<String> = ["cart", "theta1", "theta2", "theta3"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let t0 = 1_000_000_000_000i64; // 1000 s
    let mut diag_seq = 0;
    for i in 0..=1000u32 {
        if i == 499 {
            continue;
        }
        let t = i as f64 * 0.01;
        let ns = t0 + i as i64 * 10_000_000;
        let log = ns as u64 + 200_000; // received 0.2 ms after the stamp
        let header = Header {
            stamp: Time::from_nanos(ns),
            frame_id: NS.into(),
        };
        let seq = i + 1;
        let s = RcpSample {
            header: header.clone(),
            sequence: seq,
            ..Default::default()
        };
        w.write_message(sample, seq, log, ns as u64, &s).unwrap();
        let (p, v) = truth(t);
        let js = JointState {
            header: header.clone(),
            name: names.clone(),
            position: p.clone(),
            velocity: v.clone(),
            effort: vec![],
        };
        w.write_message(tru, seq, log, ns as u64, &js).unwrap();
        let mut e = js.clone();
        e.position[0] += 0.001;
        e.velocity[0] -= 0.01;
        e.position[1] += 0.002;
        w.write_message(est, seq, log + 100_000, ns as u64, &e)
            .unwrap();
        let mut c = RcpCommand {
            header,
            sequence: seq,
            answers_sample: seq,
            ..Default::default()
        };
        c.dac[0] = if t < 5.0 { 1.0 } else { -0.5 };
        w.write_message(command, seq, log + 300_000, ns as u64, &c)
            .unwrap();
        w.write_message(
            clock,
            seq,
            log,
            log,
            &Clock {
                clock: Time::from_nanos(ns),
            },
        )
        .unwrap();
        if i % 100 == 50 {
            diag_seq += 1;
            let p50 = if i < 900 { 100 } else { 150 };
            let d = DiagnosticArray {
                header: Header {
                    stamp: Time::from_nanos(ns),
                    frame_id: NS.into(),
                },
                status: vec![DiagnosticStatus {
                    name: "pendulum_sim: rcp".into(),
                    values: vec![
                        KeyValue::new("late_commands", 2),
                        KeyValue::new("bad_commands", 0),
                        KeyValue::new("loop_latency_count", i),
                        KeyValue::new("loop_latency_p50_us", p50),
                        KeyValue::new("loop_latency_p99_us", 900),
                        KeyValue::new("loop_latency_max_us", 2000),
                    ],
                    ..Default::default()
                }],
            };
            w.write_message(diag, diag_seq, log, ns as u64, &d).unwrap();
        }
    }
    // A later status of another node, without the latency keys: skipped.
    let d = DiagnosticArray {
        header: Header::default(),
        status: vec![DiagnosticStatus {
            name: "estimator".into(),
            values: vec![KeyValue::new("late_commands", 99)],
            ..Default::default()
        }],
    };
    w.write_message(diag, diag_seq + 1, t0 as u64 + 10_100_000_000, 0, &d)
        .unwrap();
    w.finish().unwrap();
}

/// Removes a test's files unless `PENDULUM_KEEP_TEST_FILES` is set (to look at them).
fn cleanup(dir: &Path) {
    if std::env::var_os("PENDULUM_KEEP_TEST_FILES").is_none() {
        let _ = std::fs::remove_dir_all(dir);
    }
}

fn pendulum(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn summary_of_a_synthetic_run() {
    let dir = tmp_dir("summary");
    let bag = dir.join("run.mcap");
    write_bag(&bag);
    let json = dir.join("summary.json");
    let (code, out, err) = pendulum(&[
        "bag",
        "summary",
        bag.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let f = |p: &str| {
        s.pointer(p)
            .and_then(|v| v.as_f64())
            .unwrap_or_else(|| panic!("{p} missing in {s:#}"))
    };
    assert_eq!(s["scenario"], "balance");
    assert_eq!(s["rig"], "triple-test");
    assert_eq!(s["complete"], true);
    assert!(close(f("/duration_s"), 10.0, 1e-9));
    assert_eq!(f("/messages/~1cart_pendulum~1rcp~1sample"), 1000.0);
    assert_eq!(f("/sequence_gaps/~1cart_pendulum~1rcp~1sample"), 1.0);
    assert_eq!(f("/sequence_gaps/~1clock"), 1.0);
    assert_eq!(f("/rcp_sample_sequence_gaps"), 1.0);
    assert_eq!(s["state_source"], "/cart_pendulum/sim/true_state");
    assert!(close(f("/max_abs_y_m"), 0.2, 1e-9), "{s:#}");
    assert!(close(f("/max_abs_y_m_after_settle"), 0.05, 1e-9), "{s:#}");
    let th = |n: &str| f(&format!("/max_abs_theta_deg_after_settle/{n}"));
    assert!(close(th("theta1"), 0.01f64.to_degrees(), 1e-6), "{s:#}");
    assert!(close(th("theta2"), 0.02f64.to_degrees(), 1e-9));
    assert_eq!(th("theta3"), 0.0);
    assert!(close(f("/final_state/t_s"), 10.0, 1e-9));
    assert!(close(f("/final_state/positions/1"), 2.0 * PI + 0.01, 1e-12));
    assert_eq!(s["final_state"]["names"][0], "cart");
    assert_eq!(f("/loop_latency_us/p50"), 150.0);
    assert_eq!(f("/loop_latency_us/p99"), 900.0);
    assert_eq!(f("/loop_latency_us/max"), 2000.0);
    assert_eq!(f("/loop_latency_us/count"), 950.0);
    assert_eq!(f("/late_commands"), 2.0);
    assert_eq!(f("/bad_commands"), 0.0);
    assert!(close(f("/estimator_rms_error/cart/position"), 0.001, 1e-9));
    assert!(close(f("/estimator_rms_error/cart/velocity"), 0.01, 1e-9));
    assert!(close(
        f("/estimator_rms_error/theta1/position"),
        0.002,
        1e-9
    ));
    assert_eq!(f("/estimator_rms_error/theta3/position"), 0.0);
    assert_eq!(f("/estimator_rms_error/cart/matched"), 1000.0);
    assert!(out.contains("scenario: balance"), "{out}");

    // --settle moves the window.
    let (code, out, _) = pendulum(&["bag", "summary", bag.to_str().unwrap(), "--settle", "0"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("max |y|: 0.2000 m (after 0 s: 0.2000 m)"),
        "{out}"
    );
    cleanup(&dir);
}

#[test]
fn info_plot_recover_and_usage() {
    let dir = tmp_dir("info");
    let bag = dir.join("run.mcap");
    write_bag(&bag);
    let b = bag.to_str().unwrap();

    let (code, out, err) = pendulum(&["bag", "info", b]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("complete"), "{out}");
    assert!(out.contains("/cart_pendulum/rcp/sample"), "{out}");
    assert!(out.contains("pendulum_msgs/msg/RcpSample"), "{out}");
    assert!(out.contains("scenario = balance"), "{out}");

    let png = dir.join("run.png");
    let (code, _, err) = pendulum(&["bag", "plot", b, png.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");

    // The stroboscope picture: a pose every 0.25 s of the 10 s run (41, both ends), up to
    // --until; a bad interval is a usage error, a missing rig file an error naming it.
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/rigs/triple-table2.yaml");
    let svg = dir.join("strobe.svg");
    let strobe = |extra: &[&str]| {
        let mut a = vec!["bag", "strobe", b, svg.to_str().unwrap()];
        a.extend_from_slice(extra);
        pendulum(&a)
    };
    let (code, _, err) = strobe(&["--rig", rig.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.contains("41 poses every 0.25 s, 0 to 10.00 s"),
        "{}",
        &text[..400]
    );
    let (code, _, err) = strobe(&[
        "--rig",
        rig.to_str().unwrap(),
        "--every",
        "1",
        "--until",
        "4.5",
    ]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.contains("5 poses every 1 s, 0 to 4.00 s"),
        "{}",
        &text[..400]
    );
    let (code, _, err) = strobe(&["--rig", rig.to_str().unwrap(), "--every", "0"]);
    assert_eq!(code, 2, "{err}");
    let (code, _, err) = strobe(&["--rig", "/nonexistent.yaml"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent.yaml"), "{err}");

    // A cut-off copy: info warns, recover finishes it.
    let all = std::fs::read(&bag).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &all[..all.len() * 2 / 3]).unwrap();
    let (code, _, err) = pendulum(&["bag", "info", cut.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(err.contains("not a finished recording"), "{err}");
    let fixed = dir.join("fixed.mcap");
    let (code, out, err) = pendulum(&[
        "bag",
        "recover",
        cut.to_str().unwrap(),
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("recovered"), "{out}");
    let (code, out, _) = pendulum(&["bag", "info", fixed.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(out.contains("complete"), "{out}");
    // Refuses to overwrite.
    let (code, _, err) = pendulum(&[
        "bag",
        "recover",
        cut.to_str().unwrap(),
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("exists already"), "{err}");

    // Failures exit 1 and name the problem.
    let (code, _, err) = pendulum(&["bag", "info", "/nonexistent.mcap"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent.mcap"), "{err}");
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"hello world").unwrap();
    let (code, _, err) = pendulum(&["bag", "summary", junk.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("not an MCAP file"), "{err}");

    // Usage errors exit 2 with the usage (clap's wording: "Usage:" and "--help").
    for args in [
        &[][..],
        &["nope"][..],
        &["bag"][..],
        &["bag", "info"][..],
        &["bag", "summary", b, "--bogus", "1"][..],
        &["bag", "summary", b, "--settle", "abc"][..],
        &["bag", "summary", b, "--settle", "-1"][..],
        // A flag takes no value: the extra word is an error, not swallowed.
        &["bag", "summary", b, "--check-balance", "1"][..],
        // The limits belong to the check.
        &["bag", "summary", b, "--max-y", "0.1"][..],
        &["bag", "info", b, b][..],
    ] {
        let (code, _, err) = pendulum(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("Usage:") || err.contains("--help"), "{err}");
    }
    cleanup(&dir);
}

/// `pendulum transitions` on the single pendulum with |u| ≤ 3 m/s²: both transitions end
/// locally infeasible (the bound named) from the default 2.5 s guess, and converge when
/// planned again from 4 and 6 s. Measured: 8.7 s and 15.6 s (30 intervals).
#[test]
fn transitions_retry_failed_ones_from_other_guesses() {
    let dir = tmp_dir("transitions");
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/rigs/single.yaml");
    let rig = rig.to_str().unwrap();
    let base = [
        "transitions",
        "--rig",
        rig,
        "--intervals",
        "30",
        "--umax",
        "3",
    ];
    let rows = |retry: &str, name: &str| -> (Vec<serde_json::Value>, String) {
        let json = dir.join(name);
        let mut args = base.to_vec();
        args.extend(["--retry-guesses", retry, "--json", json.to_str().unwrap()]);
        let (code, out, err) = pendulum(&args);
        assert_eq!(code, 0, "{out}\n{err}");
        let text = std::fs::read_to_string(&json).unwrap();
        (serde_json::from_str(&text).unwrap(), out)
    };
    let (first, out) = rows("none", "none.json");
    assert_eq!(first.len(), 2, "{out}");
    for r in &first {
        assert_eq!(r["converged"], false, "{out}");
        assert_eq!(r["retried"], false, "{out}");
        let status = r["status"].as_str().unwrap();
        assert!(
            status.contains("infeasible") && status.contains("|u|"),
            "{status}"
        );
    }
    assert!(out.contains("0/2 converged (no retry)"), "{out}");
    let (second, out) = rows("4,6", "retry.json");
    for r in &second {
        assert_eq!(r["converged"], true, "{out}");
        assert_eq!(r["retried"], true, "{out}");
        assert!(r["max_abs_input"].as_f64().unwrap() <= 3.0 + 1e-6, "{out}");
    }
    assert!(out.contains("converged+retry"), "{out}");
    assert!(
        out.contains("2/2 converged (2 on the retry from [4.0, 6.0] s)"),
        "{out}"
    );
    // a bad retry list is a usage error, not a run
    let mut args = base.to_vec();
    args.extend(["--retry-guesses", "4,-1"]);
    let (code, _, err) = pendulum(&args);
    assert_ne!(code, 0);
    assert!(err.contains("--retry-guesses"), "{err}");
    cleanup(&dir);
}

/// Every subcommand has its help (exit 0, on stdout) with the options and their units.
#[test]
fn every_subcommand_has_help() {
    for (args, wants) in [
        (
            &["--help"][..],
            &["linearize", "transitions", "validate", "bag"][..],
        ),
        (
            &["bag", "--help"][..],
            &["recover", "info", "summary", "plot"][..],
        ),
        (
            &["bag", "recover", "--help"][..],
            &["IN.mcap", "OUT.mcap"][..],
        ),
        (&["bag", "info", "--help"][..], &["FILE.mcap"][..]),
        (
            &["bag", "summary", "--help"][..],
            &["--check-swingup", "[default: 5]"][..],
        ),
        (&["bag", "plot", "--help"][..], &["--ns"][..]),
        (
            &["linearize", "--help"][..],
            &["--equilibrium", "--lqr"][..],
        ),
        (
            &["plan", "--help"][..],
            &["--intervals", "[s^4/m^2]", "[default: 60]"][..],
        ),
        (
            &["transitions", "--help"][..],
            &["--retry-guesses", "[default: 2,3,4]"][..],
        ),
        (
            &["sweep", "--help"][..],
            &["--param-error", "[default: 200]"][..],
        ),
        (
            &["compare", "--help"][..],
            &["--threshold-deg", "[deg]"][..],
        ),
        (
            &["identify", "--help"][..],
            &["--max-rel-se", "--accel-window"][..],
        ),
        (&["validate", "--help"][..], &["--plant", "--baseline"][..]),
        (&["help", "plan"][..], &["--from"][..]),
    ] {
        let (code, out, err) = pendulum(args);
        assert_eq!(code, 0, "{args:?}: {err}");
        for w in wants {
            assert!(out.contains(w), "{args:?} help lacks {w:?}:\n{out}");
        }
    }
}

/// Sizes that allocate or run in proportion to the value are bounded when the arguments are
/// parsed: exit 2, the bound named, nothing run (`plan --intervals 100000000` used to run
/// until the kernel killed it at 24 GB). The bounds are also in the help.
#[test]
fn sizes_are_bounded_at_parse_time() {
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/rigs/single.yaml");
    let rig = rig.to_str().unwrap();
    let owned = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<String>>();
    let with = |base: &[String], extra: &[&str]| {
        let mut v = base.to_vec();
        v.extend(extra.iter().map(|x| x.to_string()));
        v
    };
    let plan = owned(&["plan", "--rig", rig, "--from", "down", "--to", "up"]);
    let transitions = owned(&["transitions", "--rig", rig]);
    let sweep = owned(&["sweep", "--rig", rig, "--plan", "/nonexistent/plan.json"]);
    let identify = owned(&[
        "identify",
        "/nonexistent.mcap",
        "--rig",
        rig,
        "--out",
        "/nonexistent/x.yaml",
    ]);
    // 101 guesses, one more than a list may hold.
    let many = vec!["1"; 101].join(",");
    let many = many.as_str();
    for (args, bound) in [
        (with(&plan, &["--intervals", "100000000"]), "2..=5000"),
        (with(&plan, &["--coarse", "5001"]), "2..=5000"),
        (with(&plan, &["--max-intervals", "1000000"]), "2..=5000"),
        (with(&plan, &["--intervals", "1"]), "2..=5000"),
        (with(&plan, &["--refinements", "1000"]), "0..=100"),
        (with(&plan, &["--max-iter", "10000000"]), "1..=100000"),
        (with(&plan, &["--starts", "100000"]), "0..=1000"),
        (with(&plan, &["--guesses", many]), "at most 100"),
        (
            with(&transitions, &["--retry-guesses", many]),
            "at most 100",
        ),
        (with(&sweep, &["--runs", "100001"]), "1..=100000"),
        (with(&sweep, &["--runs", "0"]), "1..=100000"),
        (with(&sweep, &["--balance", "1e9"]), "3600"),
        (
            with(&identify, &["--max-iterations", "1000000"]),
            "1..=10000",
        ),
        (
            with(
                &identify,
                &["--input", "cart", "--accel-window", "99999999999"],
            ),
            "2..=1000",
        ),
    ] {
        let (code, out, err) = pendulum(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(bound), "{args:?}: {err}");
        assert!(out.is_empty(), "{args:?} ran: {out}");
    }
    let (_, out, _) = pendulum(&["plan", "--help"]);
    for bound in [
        "2..=5000",
        "1..=100000",
        "0..=1000",
        "at most 100",
        "0..=100 ",
    ] {
        assert!(out.contains(bound), "plan --help lacks {bound}:\n{out}");
    }
    let (_, out, _) = pendulum(&["sweep", "--help"]);
    assert!(
        out.contains("1..=100000") && out.contains("(0, 3600]"),
        "{out}"
    );
}

/// A repeated option is an error (it used to keep the last value silently); so is an option
/// that is not declared, and a value that is not a number where one is needed.
#[test]
fn repeated_and_malformed_options_are_usage_errors() {
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/rigs/single.yaml");
    let rig = rig.to_str().unwrap();
    for (args, what) in [
        (
            &[
                "plan",
                "--rig",
                rig,
                "--from",
                "down",
                "--to",
                "up",
                "--intervals",
                "30",
                "--intervals",
                "40",
            ][..],
            "cannot be used multiple times",
        ),
        (
            &["linearize", "--rig", rig, "--rig", rig][..],
            "cannot be used multiple times",
        ),
        (
            &["linearize", "--rig", rig, "--lqr", "--lqr"][..],
            "cannot be used multiple times",
        ),
        (
            &["linearize", "--rig", rig, "--q", "1,1,1,1,1"][..],
            "--lqr",
        ),
        (&["linearize", "--rig", rig, "--lqr", "--r", "0"][..], "--r"),
        (
            &["plan", "--rig", rig, "--from", "down", "--to", "sideways"][..],
            "sideways",
        ),
        (
            &[
                "plan", "--rig", rig, "--from", "down", "--to", "up", "--R", "nan",
            ][..],
            "--R",
        ),
        (
            &[
                "plan", "--rig", rig, "--from", "down", "--to", "up", "--scheme", "euler",
            ][..],
            "euler",
        ),
        (
            &[
                "plan", "--rig", rig, "--from", "down", "--to", "up", "--tmax", "0.1",
            ][..],
            "0.2",
        ),
        // The number of Q weights depends on the rig: 2N+3 = 5 for the single pendulum.
        (
            &[
                "plan", "--rig", rig, "--from", "down", "--to", "up", "--lq-q", "1,2",
            ][..],
            "needs 5",
        ),
        (
            &[
                "sweep",
                "--rig",
                rig,
                "--plan",
                "p.json",
                "--param-error",
                "0.5",
            ][..],
            "--param-error",
        ),
        (
            &["sweep", "--rig", rig, "--plan", "p.json", "--filter", "ukf"][..],
            "ukf",
        ),
        (
            &["validate", "--rig", rig, "--plan", "p.json"][..],
            "--plant",
        ),
        (
            &[
                "validate", "--rig", rig, "--plan", "p.json", "--plant", rig, "x.mcap",
            ][..],
            "cannot be used with",
        ),
        (
            &["validate", "--rig", rig, "x.mcap", "--noise", "1"][..],
            "--plan",
        ),
        (
            &[
                "identify",
                "x.mcap",
                "--rig",
                rig,
                "--out",
                "o.yaml",
                "--accel-window",
                "5",
            ][..],
            "--input cart",
        ),
        (&["compare"][..], "RUN.mcap"),
    ] {
        let (code, out, err) = pendulum(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(what), "{args:?}: {err}");
        assert!(out.is_empty(), "{args:?} ran: {out}");
    }
}
