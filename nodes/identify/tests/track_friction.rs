//! Online friction tracking on a simulated run whose joint-1 friction drifts: the plant is
//! integrated here (RK4 with 4 sub-steps per sample, the model written in the combinations),
//! encoders quantised at 10000 counts/rev with 0.5 counts of Gaussian noise, the cart driven
//! by a repeating multisine with the pendulum hanging.

use pendulum_identify::combos::{CombosS, LinkDynamics};
use pendulum_identify::{Combos, FrictionTracker, Multisine, MultisineSpec};
use pendulum_model::{rig::builtin, Rig, MAX_LINKS};

#[test]
fn tracks_a_drifting_friction() {
    let rig = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let mut truth = Combos::from_rig(&rig).unwrap();
    truth.c[1] = 3e-4; // a joint-2 friction that matters (Table 2's 1.6e-6 is invisible)
    let c1 = |t: f64| 1.0e-3 + 0.6e-3 * (t / 40.0).min(1.0); // +60 % over 40 s
    let ms = Multisine::new(MultisineSpec {
        duration_s: 8.0,
        ..MultisineSpec::default()
    })
    .unwrap();
    let dt = 1e-3;
    let q = std::f64::consts::TAU / 10000.0;
    let mut start = truth.clone();
    start.c = vec![1.3e-3, 2.0e-4]; // the tracker starts off
    let mut tr = FrictionTracker::new(
        &start,
        dt,
        0.5,
        0.9,
        &[q * (1.0f64 / 12.0 + 0.25).sqrt(); 2],
    )
    .unwrap();
    let mut x = [0.0; 2 * MAX_LINKS];
    x[0] = -std::f64::consts::PI;
    let mut rng = pendulum_model::SplitMix64::new(12345);
    let mut gauss = move || rng.normal();
    let mut worst_after_10s: f64 = 0.0;
    let mut last = None;
    for k in 0..50_000 {
        let t = k as f64 * dt;
        let meas: Vec<f64> = (0..2)
            .map(|i| ((x[i] / q + 0.5 * gauss()).round()) * q)
            .collect();
        let u = ms.acceleration((t + 0.5 * dt) % 8.0);
        if let Some(e) = tr.push(&meas, u) {
            if t > 10.0 {
                worst_after_10s = worst_after_10s.max((e.c[0] / c1(t) - 1.0).abs());
            }
            last = Some((t, e));
        }
        let mut tc = truth.clone();
        tc.c[0] = c1(t);
        let cs = CombosS::<f64>::from_combos(&tc);
        for _ in 0..4 {
            assert!(cs.rk4(&mut x, u, dt / 4.0));
        }
    }
    let (t, e) = last.unwrap();
    eprintln!(
        "after {t:.1} s ({} windows): c1 = {:.4e} (true {:.4e}, s.e. {:.1e}), c2 = {:.4e} (true {:.1e}, s.e. {:.1e}); worst c1 error after 10 s {:.2} %",
        e.windows, e.c[0], c1(t), e.std_error[0], e.c[1], truth.c[1], e.std_error[1], 100.0 * worst_after_10s
    );
    assert!(
        worst_after_10s < 0.1,
        "c1 off by {:.1} % after 10 s",
        100.0 * worst_after_10s
    );
    assert!((e.c[0] / c1(t) - 1.0).abs() < 0.05);
    assert!((e.c[1] / truth.c[1] - 1.0).abs() < 0.1);
}
