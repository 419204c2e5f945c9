//! Identification on simulated data: the simulator library plays the rig (encoders quantised
//! at 10000 counts/rev with 0.5 counts of additive noise, commands applied one tick after the
//! sample they answer), and the fit starts from a rig with every physical parameter (length,
//! mass, centre of mass, inertia, friction) 20 % off. Independent check: the scale-free
//! combinations of the simulator's own rig file.

mod common;

use pendulum_identify::{identify, validate, Combos, FitOptions, FitReport, IdentError};
use pendulum_model::{rig::builtin, Rig};

const DEG: f64 = std::f64::consts::PI / 180.0;

fn fit(exps: &[pendulum_identify::Experiment], start: &Rig) -> Result<FitReport, IdentError> {
    let opts = FitOptions {
        noise_counts: 0.5,
        ..FitOptions::default()
    };
    let t = std::time::Instant::now();
    let r = identify(exps, &Combos::from_rig(start).unwrap(), &opts, &mut |p| {
        eprintln!(
            "pass {} it {:2}: cost {:.4e}, rms {:.3} counts, defect {:.2e}, lambda {:.1e}",
            p.pass, p.iteration, p.cost, p.rms_counts, p.max_defect, p.lambda
        )
    });
    eprintln!("fit took {:?}", t.elapsed());
    r
}

/// Prints every combination and asserts that each identified one is within 2 % of the truth
/// (and that the start was not already there: at least one was > 10 % off). Returns the
/// largest error of an identified combination [fraction].
fn check(rep: &FitReport, truth: &Rig, start: &Rig) -> f64 {
    let got = rep.combos.scale_free();
    let want = Combos::from_rig(truth).unwrap().scale_free();
    let from = Combos::from_rig(start).unwrap().scale_free();
    // A scale-free combination is identified when every fitted parameter it uses is.
    let unidentified: Vec<String> = rep
        .params
        .iter()
        .filter(|p| !p.identified)
        .map(|p| p.name.clone())
        .collect();
    let mut worst: f64 = 0.0;
    let mut worst_start: f64 = 0.0;
    for ((name, g, unit), ((_, w, _), (_, s, _))) in got.iter().zip(want.iter().zip(&from)) {
        let err = g / w - 1.0;
        let uses_unidentified = unidentified
            .iter()
            .any(|u| name.starts_with(&format!("{u}/")) || name == u);
        eprintln!(
            "{name:8} identified {g:.6e} true {w:.6e} {unit}: error {:+.4} %  (start {:+.1} %){}",
            100.0 * err,
            100.0 * (s / w - 1.0),
            if uses_unidentified {
                "  NOT IDENTIFIED"
            } else {
                ""
            }
        );
        if !uses_unidentified {
            assert!(err.abs() < 0.02, "{name}: {:.3} % off", 100.0 * err);
            worst = worst.max(err.abs());
            worst_start = worst_start.max((s / w - 1.0).abs());
        }
    }
    assert!(worst_start > 0.1);
    for p in &rep.params {
        eprintln!(
            "  {:4} = {:.5e} (start {:.5e}), rel. s.e. {:.2e}, 95 % [{:.5e}, {:.5e}], by {:?}{}",
            p.name,
            p.value,
            p.start,
            p.rel_std_error,
            p.ci95.0,
            p.ci95.1,
            p.identified_by,
            p.why_not
                .as_deref()
                .map(|w| format!(" -- {w}"))
                .unwrap_or_default()
        );
    }
    worst
}

#[test]
fn double_from_20_percent_off_within_2_percent_and_validated_on_a_held_out_run() {
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let start = common::off_by(&truth, 0.2);
    let ms = common::multisine(8.0);
    let exps = vec![
        common::experiment("swing1", &truth, &[-130.0 * DEG, 0.0], 5.0, 0.5, 1, &|_| {
            0.0
        }),
        common::experiment(
            "swing2",
            &truth,
            &[-180.0 * DEG, 100.0 * DEG],
            5.0,
            0.5,
            2,
            &|_| 0.0,
        ),
        common::experiment(
            "multisine",
            &truth,
            &[-180.0 * DEG, 0.0],
            8.0,
            0.5,
            3,
            &|t| ms.acceleration(t),
        ),
    ];
    let rep = fit(&exps, &start).unwrap();
    assert!(rep.converged);
    let worst = check(&rep, &truth, &start);
    eprintln!(
        "double: worst identified combination {:.4} % off",
        100.0 * worst
    );
    // Noise-level fit: RMS residual close to the encoder noise (sqrt(1/12 + 0.25) = 0.58
    // counts); the segments join.
    for e in &rep.experiments {
        for r in &e.rms_counts {
            assert!(*r < 0.7, "{}: rms {r} counts", e.name);
        }
    }
    assert!(rep.max_defect < 0.1, "defect {}", rep.max_defect);
    assert!(
        (rep.sigma_factor - 1.0).abs() < 0.1,
        "s = {}",
        rep.sigma_factor
    );
    // c2 = 1.6e-6 N m s/rad (Table 2) damps over hours: not identifiable from 18 s, refused.
    let c2 = rep.params.iter().find(|p| p.name == "c2").unwrap();
    assert!(!c2.identified);
    assert!(c2.why_not.as_deref().unwrap().contains("c2"));
    // The rig file: physical, and with the identified combinations.
    let rig = rep.combos.to_rig(&start, "double-identified").unwrap();
    rig.validate().unwrap();
    let back = Combos::from_rig(&rig).unwrap().scale_free();
    for ((n, a, _), (_, b, _)) in back.iter().zip(rep.combos.scale_free()) {
        assert!((a / b - 1.0).abs() < 1e-9, "{n}: {a} vs {b}");
    }
    // Held out: a different multisine from another start, other noise.
    let ms2 = pendulum_identify::Multisine::new(pendulum_identify::MultisineSpec {
        duration_s: 6.0,
        f_min_hz: 0.5,
        f_max_hz: 3.0,
        components: 7,
        ramp_s: 0.5,
        max_position_m: 0.25,
        max_velocity_m_s: 1.2,
        max_accel_m_s2: 6.0,
    })
    .unwrap();
    let held = common::experiment(
        "held-out",
        &truth,
        &[-160.0 * DEG, 30.0 * DEG],
        6.0,
        0.5,
        9,
        &|t| ms2.acceleration(t),
    );
    let thr = 5.0 * DEG;
    let v_id = validate(&held, &rep.combos, thr, 0.2, 2.0).unwrap();
    let v_start = validate(&held, &Combos::from_rig(&start).unwrap(), thr, 0.2, 2.0).unwrap();
    eprintln!(
        "held-out: identified parts at {:?} s (rms over 2 s {:?} rad), start rig parts at {:?} s (rms {:?} rad)",
        v_id.parted_at_s, v_id.rms_rad, v_start.parted_at_s, v_start.rms_rad
    );
    assert!(
        v_id.parted_at_s.is_none(),
        "identified model parted at {:?}",
        v_id.parted_at_s
    );
    assert!(v_id.rms_rad.iter().all(|r| *r < 5e-3));
    assert!(v_start.parted_at_s.is_some_and(|t| t < 3.0));
}

#[test]
fn triple_from_20_percent_off_within_2_percent() {
    let truth = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
    let start = common::off_by(&truth, 0.2);
    let ms = common::multisine(6.0);
    let exps = vec![
        common::experiment(
            "swing1",
            &truth,
            &[-140.0 * DEG, 0.0, 0.0],
            3.0,
            0.5,
            1,
            &|_| 0.0,
        ),
        common::experiment(
            "swing2",
            &truth,
            &[-180.0 * DEG, 90.0 * DEG, 0.0],
            3.0,
            0.5,
            2,
            &|_| 0.0,
        ),
        common::experiment(
            "swing3",
            &truth,
            &[-180.0 * DEG, 0.0, 90.0 * DEG],
            3.0,
            0.5,
            3,
            &|_| 0.0,
        ),
        common::experiment(
            "multisine",
            &truth,
            &[-180.0 * DEG, 0.0, 0.0],
            6.0,
            0.5,
            4,
            &|t| ms.acceleration(t),
        ),
    ];
    let rep = fit(&exps, &start).unwrap();
    assert!(rep.converged);
    let worst = check(&rep, &truth, &start);
    eprintln!(
        "triple: worst identified combination {:.4} % off",
        100.0 * worst
    );
    let identified = rep.params.iter().filter(|p| p.identified).count();
    assert!(identified >= 9, "only {identified} of 10 identified");
    rep.combos.to_rig(&start, "triple-identified").unwrap();
}

#[test]
fn hanging_at_rest_is_refused() {
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let ex = common::experiment(
        "at-rest",
        &truth,
        &[-180.0 * DEG, 0.0],
        2.0,
        0.5,
        1,
        &|_| 0.0,
    );
    let e = fit(&[ex], &truth).unwrap_err().to_string();
    eprintln!("{e}");
    assert!(
        e.contains("too little excitation") && e.contains("at-rest") && e.contains("hardly move"),
        "{e}"
    );
}

#[test]
fn a_short_small_swing_leaves_the_friction_unidentified_and_says_so() {
    // Link 1 released 3 deg from hanging for 0.4 s: the joint friction (decay time ~10 s)
    // changes the angles by about a count, far too little; the geometry is still seen
    // (both modes of the linear free response are excited and both angles measured).
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let ex = common::experiment("short", &truth, &[-177.0 * DEG, 0.0], 0.4, 0.5, 1, &|_| 0.0);
    let rep = fit(&[ex], &common::off_by(&truth, 0.2)).unwrap();
    for p in &rep.params {
        eprintln!(
            "{}: identified {} rse {:.3e} {:?}",
            p.name, p.identified, p.rel_std_error, p.why_not
        );
    }
    for name in ["c1", "c2"] {
        let p = rep.params.iter().find(|p| p.name == name).unwrap();
        assert!(!p.identified, "{name} identified from 0.4 s");
        let why = p.why_not.as_deref().unwrap();
        assert!(
            why.contains(name) && why.contains("relative standard error"),
            "{why}"
        );
        assert_eq!(p.value, p.start);
    }
}

#[test]
fn bags_round_trip_and_a_missing_topic_is_named() {
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let (s, c) = common::run(&truth, &[-150.0 * DEG, 0.0], 0.5, 0.5, 1, &|t| t.sin());
    let map = pendulum_msgs::io::ChannelMap::for_links(2);
    let cpr = &truth.sensors;
    let direct = pendulum_identify::Experiment::from_samples("x", &s, &c, &map, cpr).unwrap();
    let full = common::write_bag("full", &s, Some(&c));
    let bag = pendulum_recorder::read_bag(&full).unwrap();
    assert_eq!(
        pendulum_identify::bag_namespace(&bag).unwrap(),
        "cart_pendulum"
    );
    let from_bag =
        pendulum_identify::Experiment::from_bag("x", &bag, "cart_pendulum", &map, cpr).unwrap();
    assert_eq!(from_bag, direct);
    // u is the command applied (one tick late): u_k = sin(t_k + dt/2) from sample 1 on.
    assert_eq!(direct.u[0], 0.0);
    assert!(
        (direct.u[10] - (0.0105f64).sin()).abs() < 1e-6,
        "{}",
        direct.u[10]
    );
    let only = common::write_bag("samples-only", &s, None);
    let bag = pendulum_recorder::read_bag(&only).unwrap();
    let e = pendulum_identify::Experiment::from_bag("only", &bag, "cart_pendulum", &map, cpr)
        .unwrap_err()
        .to_string();
    eprintln!("{e}");
    assert!(
        e.contains("/cart_pendulum/rcp/command") && e.contains("cart acceleration"),
        "{e}"
    );
    // A lost sample is refused.
    let mut gap = s.clone();
    gap.remove(100);
    let e = pendulum_identify::Experiment::from_samples("gap", &gap, &c, &map, cpr)
        .unwrap_err()
        .to_string();
    assert!(e.contains("gap"), "{e}");
    let _ = std::fs::remove_file(full);
    let _ = std::fs::remove_file(only);
}

/// The shipped demo start rigs are the `off_by(…, 0.2)` of the shipped rigs (same rule as the
/// tests), to 6 significant digits.
#[test]
fn shipped_off20_rigs_follow_the_rule() {
    for (truth, off) in [
        (builtin::DOUBLE, include_str!("../rigs/double-off20.yaml")),
        (
            builtin::TRIPLE_TABLE2,
            include_str!("../rigs/triple-off20.yaml"),
        ),
    ] {
        let want = common::off_by(&Rig::from_yaml_str(truth).unwrap(), 0.2);
        let got = Rig::from_yaml_str(off).unwrap();
        for (a, b) in got.links.iter().zip(&want.links) {
            for (x, y) in [
                (a.length, b.length),
                (a.mass, b.mass),
                (a.com, b.com),
                (a.inertia, b.inertia),
                (a.friction, b.friction),
            ] {
                assert!((x / y - 1.0).abs() < 1e-5, "{x} vs {y}");
            }
        }
    }
}

/// A drive that lags the command (first-order, 20 ms, as a velocity loop would): with the
/// commanded acceleration as the input the fit is biased; with the acceleration measured by the
/// cart encoder (Savitzky–Golay, 2 × 15 samples) it is back within 2 %.
#[test]
fn a_lagging_drive_needs_the_measured_input() {
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let start = common::off_by(&truth, 0.2);
    let ms = common::multisine(8.0);
    let lag = 0.02;
    let exps = vec![
        common::experiment_with_drive(
            "swing1",
            &truth,
            &[-130.0 * DEG, 0.0],
            4.0,
            0.5,
            1,
            &|_| 0.0,
            lag,
        ),
        common::experiment_with_drive(
            "swing2",
            &truth,
            &[-180.0 * DEG, 100.0 * DEG],
            4.0,
            0.5,
            2,
            &|_| 0.0,
            lag,
        ),
        common::experiment_with_drive(
            "multisine",
            &truth,
            &[-180.0 * DEG, 0.0],
            8.0,
            0.5,
            3,
            &|t| ms.acceleration(t),
            lag,
        ),
    ];
    let want = Combos::from_rig(&truth).unwrap().scale_free();
    let worst = |rep: &FitReport| {
        rep.combos
            .scale_free()
            .iter()
            .zip(&want)
            .filter(|((n, _, _), _)| !n.starts_with("c2"))
            .map(|((_, g, _), (_, w, _))| (g / w - 1.0).abs())
            .fold(0.0f64, f64::max)
    };
    let commanded = fit(&exps, &start).unwrap();
    let measured: Vec<_> = exps
        .iter()
        .map(|e| e.with_measured_input(15).unwrap())
        .collect();
    let rep = fit(&measured, &start).unwrap();
    eprintln!(
        "lagging drive: commanded input: worst {:.3} %, s = {:.2}; measured input: worst {:.3} %, s = {:.2}",
        100.0 * worst(&commanded),
        commanded.sigma_factor,
        100.0 * worst(&rep),
        rep.sigma_factor
    );
    check(&rep, &truth, &start);
    assert!(worst(&commanded) > 2.0 * worst(&rep));
}
