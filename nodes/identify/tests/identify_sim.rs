//! Identification on simulated data: the simulator library plays the rig (quantised encoders
//! with additive noise), the fit starts from a rig with every physical parameter 20 % off.

mod common;

use pendulum_identify::{identify, validate, Combos, FitOptions};
use pendulum_model::{rig::builtin, Rig};

const DEG: f64 = std::f64::consts::PI / 180.0;

#[test]
fn double_from_20_percent_off() {
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let start = common::off_by(&truth, 0.2);
    let ms = common::multisine(8.0);
    let t0 = std::time::Instant::now();
    let exps = vec![
        common::experiment("swing1", &truth, &[-130.0 * DEG, 0.0], 5.0, 0.5, 1, &|_| 0.0),
        common::experiment("swing2", &truth, &[-180.0 * DEG, 100.0 * DEG], 5.0, 0.5, 2, &|_| 0.0),
        common::experiment("multisine", &truth, &[-180.0 * DEG, 0.0], 8.0, 0.5, 3, &|t| ms.acceleration(t)),
    ];
    let gen = t0.elapsed();
    let sc = Combos::from_rig(&start).unwrap();
    let tc = Combos::from_rig(&truth).unwrap();
    let opts = FitOptions { noise_counts: 0.5, ..FitOptions::default() };
    let t1 = std::time::Instant::now();
    let rep = identify(&exps, &sc, &opts, &mut |p| {
        eprintln!("pass {} it {:2}: cost {:.4e} rms {:.3} counts, defect {:.2e}, lambda {:.1e}", p.pass, p.iteration, p.cost, p.rms_counts, p.max_defect, p.lambda)
    })
    .unwrap();
    eprintln!("generate {:?}, fit {:?}, {} iterations, converged {}", gen, t1.elapsed(), rep.iterations, rep.converged);
    for p in &rep.params {
        eprintln!("{:4} {:>12.5e} (start {:>12.5e}) rse {:.2e} identified {} by {:?} {:?}", p.name, p.value, p.start, p.rel_std_error, p.identified, p.identified_by, p.why_not);
    }
    let got = rep.combos.scale_free();
    let want = tc.scale_free();
    let from = sc.scale_free();
    for ((name, g, unit), ((_, w, _), (_, s, _))) in got.iter().zip(want.iter().zip(&from)) {
        eprintln!("{name:8} identified {g:.6e} true {w:.6e} start {s:.6e} {unit}: error {:+.3} % (start {:+.1} %)", 100.0 * (g / w - 1.0), 100.0 * (s / w - 1.0));
    }
    let _ = validate;
}
