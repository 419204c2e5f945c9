//! Are the reported standard errors right? Eight noise realisations of the same experiments
//! (double pendulum with a visible joint-2 friction, 0.5 counts of noise, start 20 % off): the
//! normalised errors z = ln(estimate / truth) / (relative standard error) must have an RMS
//! near 1 for every parameter (accepted: 0.4..2, i.e. a factor of 2 either way with 8 samples).
//! About 10 s of release-mode CPU; alone, with the figures:
//! `cargo test --release -p pendulum_identify --test calibration -- --nocapture`.

mod common;

use pendulum_identify::{identify, Combos, FitOptions, ParamKind};
use pendulum_model::{rig::builtin, Rig};

const DEG: f64 = std::f64::consts::PI / 180.0;

#[test]
fn standard_errors_are_calibrated() {
    let mut truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    truth.links[1].friction = 3e-4;
    let start = common::off_by(&truth, 0.2);
    let ms = common::multisine(6.0);
    let tc = Combos::from_rig(&truth).unwrap();
    let sc = Combos::from_rig(&start).unwrap();
    // The fit's scale is b1 = the start's: the truth in that scale.
    let k = sc.b[0] / tc.b[0];
    let mut zs: Vec<Vec<f64>> = vec![];
    for seed in 0..8u64 {
        let exps = vec![
            common::experiment(
                "swing1",
                &truth,
                &[-130.0 * DEG, 0.0],
                3.0,
                0.5,
                100 + seed,
                &|_| 0.0,
            ),
            common::experiment(
                "swing2",
                &truth,
                &[-180.0 * DEG, 100.0 * DEG],
                3.0,
                0.5,
                200 + seed,
                &|_| 0.0,
            ),
            common::experiment(
                "multisine",
                &truth,
                &[-180.0 * DEG, 0.0],
                6.0,
                0.5,
                300 + seed,
                &|t| ms.acceleration(t),
            ),
        ];
        let opts = FitOptions {
            noise_counts: 0.5,
            ..FitOptions::default()
        };
        let rep = identify(&exps, &sc, &opts, &mut |_| {}).unwrap();
        assert!(rep.fixed.is_empty(), "{:?} not identified", rep.fixed);
        let z: Vec<f64> = rep
            .params
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let tv = match tc.param_info(i).1 {
                    ParamKind::Length => tc.param(i),
                    _ => tc.param(i) * k,
                };
                (p.value / tv).ln() / p.rel_std_error
            })
            .collect();
        eprintln!(
            "seed {seed}: z = {:?}",
            z.iter().map(|v| format!("{v:+.2}")).collect::<Vec<_>>()
        );
        zs.push(z);
    }
    for j in 0..zs[0].len() {
        let rms = (zs.iter().map(|z| z[j] * z[j]).sum::<f64>() / zs.len() as f64).sqrt();
        eprintln!("{}: rms z = {rms:.2}", tc.param_info(j).0);
        assert!(
            (0.4..2.0).contains(&rms),
            "{}: rms z = {rms}",
            tc.param_info(j).0
        );
    }
}
