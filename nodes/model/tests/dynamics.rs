//! Cart-pendulum dynamics: energy, independent formulas, linearisation.

mod common;

use common::{table2, triple, Rng};
use nalgebra::{DVector, Matrix2, Matrix3, Vector2, Vector3};
use pendulum_model::{
    dopri5_at, rk4_step_into, CartPendulum, Dopri5Options, Equilibrium, LinkPose,
};

/// Large-angle start of the energy tests: θ = [2, −1, 1.5], θ̇ = [1, −2, 0.5], ẏ = 0.
fn large_start() -> DVector<f64> {
    DVector::from_vec(vec![0.0, 2.0, -1.0, 1.5, 0.0, 1.0, -2.0, 0.5, 0.0])
}

#[test]
fn energy_conserved_dopri5() {
    let model = triple(false);
    let x0 = large_start();
    let e0 = model.energy(&x0);
    let times: Vec<f64> = (1..=100).map(|k| 0.1 * k as f64).collect();
    let opts = Dopri5Options {
        rtol: 1e-10,
        atol: 1e-12,
        ..Default::default()
    };
    let out = dopri5_at(|_, x| model.derivative(x, 0.0), 0.0, &x0, &times, &opts).unwrap();
    let drift = out
        .states
        .iter()
        .map(|x| (model.energy(x) - e0).abs() / e0.abs())
        .fold(0.0, f64::max);
    println!(
        "DP45 rtol 1e-10: E0 = {e0:.6} J, max relative drift over 10 s = {drift:.3e}, stats {:?}",
        out.stats
    );
    // The motion is really large: the links rotate.
    assert!(out
        .states
        .iter()
        .any(|x| x[3].abs() > 3.0 || x[1].abs() > 3.0));
    assert!(drift < 1e-7, "drift {drift:e}");
}

#[test]
fn energy_conserved_rk4_1ms() {
    let model = triple(false);
    let mut x = large_start();
    let e0 = model.energy(&x);
    let mut next = x.clone();
    let mut drift: f64 = 0.0;
    for _ in 0..10_000 {
        rk4_step_into(&model, x.as_slice(), 0.0, 1e-3, next.as_mut_slice()).unwrap();
        std::mem::swap(&mut x, &mut next);
        drift = drift.max((model.energy(&x) - e0).abs() / e0.abs());
    }
    println!("RK4 dt = 1 ms: max relative energy drift over 10 s = {drift:.3e}");
    // Measured 7.6e-7 (max over the run); bound ~3x.
    assert!(drift < 2.5e-6, "drift {drift:e}");
}

#[test]
fn friction_energy_balance() {
    let model = triple(true);
    let n = model.n_links();
    let d = model.state_dim();
    let c: Vec<f64> = model.links().iter().map(|l| l.friction).collect();
    // Augmented state: [x, D] with D' = Σ c_i θ̇_i².
    let mut z0 = DVector::zeros(d + 1);
    z0.rows_mut(0, d).copy_from(&large_start());
    let rhs = |_t: f64, z: &DVector<f64>| {
        let x = z.rows(0, d).into_owned();
        let dx = model.derivative(&x, 0.0);
        let mut dz = DVector::zeros(d + 1);
        dz.rows_mut(0, d).copy_from(&dx);
        dz[d] = (0..n)
            .map(|i| c[i] * x[model.idx_theta_dot(i)].powi(2))
            .sum();
        dz
    };
    let opts = Dopri5Options {
        rtol: 1e-11,
        atol: 1e-13,
        ..Default::default()
    };
    let out = dopri5_at(rhs, 0.0, &z0, &[10.0], &opts).unwrap();
    let z = &out.states[0];
    let x0 = z0.rows(0, d).into_owned();
    let x1 = z.rows(0, d).into_owned();
    let lost = model.energy(&x0) - model.energy(&x1);
    let dissipated = z[d];
    let rel = (lost - dissipated).abs() / dissipated;
    println!("friction: E lost = {lost:.9} J, ∫Σcθ̇² = {dissipated:.9} J, rel diff {rel:.3e}");
    assert!(dissipated > 1e-3, "friction must matter in this test");
    assert!(rel < 1e-6, "rel {rel:e}");
}

fn check_lin_vs_fd(model: &CartPendulum) {
    let n = model.n_links();
    let eqs = Equilibrium::all(n);
    assert_eq!(eqs.len(), 1 << n);
    let mut worst: f64 = 0.0;
    for eq in &eqs {
        let (a, b) = model.linearize(eq).unwrap();
        let (afd, bfd) = model.jacobian_fd(&eq.state(), 0.0).unwrap();
        let diff = (&a - &afd).amax().max((&b - &bfd).amax());
        worst = worst.max(diff);
        assert!(diff < 1e-5, "{eq}: max |A - A_fd|, |B - B_fd| = {diff:e}");
        // The equilibrium really is one: ẋ = 0.
        assert!(model.derivative(&eq.state(), 0.0).amax() < 1e-13, "{eq}");
    }
    println!(
        "{n} links: analytic vs central differences (step 1e-5·(1+|x|)), worst max abs diff {worst:.2e}"
    );
}

#[test]
fn linearisation_matches_finite_differences() {
    check_lin_vs_fd(&triple(true));
    let rig = table2();
    check_lin_vs_fd(&CartPendulum::from_links(&rig.links[..2], rig.gravity).unwrap());
}

#[test]
fn upright_triple_unstable_poles() {
    let model = triple(true);
    let (a, _) = model.linearize(&Equilibrium::upright(3)).unwrap();
    let eig = a.complex_eigenvalues();
    let mut unstable: Vec<f64> = eig.iter().filter(|e| e.re > 1e-6).map(|e| e.re).collect();
    unstable.sort_by(f64::total_cmp);
    println!("upright triple eigenvalues: {eig:?}");
    assert_eq!(unstable.len(), 3, "{eig:?}");
    for e in eig.iter().filter(|e| e.re > 1e-6) {
        assert!(e.im.abs() < 1e-9, "unstable poles are real");
    }
    for (got, want) in unstable.iter().zip([4.6, 10.1, 17.6]) {
        assert!((got - want).abs() < 0.1, "unstable poles {unstable:?}");
    }
}

#[test]
fn single_matches_textbook() {
    let rig = table2();
    let p = rig.links[0];
    let g = rig.gravity;
    let model = CartPendulum::from_links(&rig.links[..1], g).unwrap();
    let mut rng = Rng::new(1);
    for _ in 0..200 {
        let x = DVector::from_fn(5, |_, _| rng.uniform(-4.0, 4.0));
        let u = rng.uniform(-30.0, 30.0);
        let dx = model.derivative(&x, u);
        let (th, thd) = (x[1], x[3]);
        let want =
            (p.mass * p.com * g * th.sin() - p.mass * p.com * th.cos() * u - p.friction * thd)
                / (p.mass * p.com.powi(2) + p.inertia);
        assert!((dx[3] - want).abs() < 1e-12, "{} vs {want}", dx[3]);
        assert_eq!(dx[0], x[2]);
        assert_eq!(dx[1], x[3]);
        assert_eq!(dx[2], u);
        assert_eq!(dx[4], x[0]);
    }
}

/// Double pendulum on a cart, derived by hand from the Lagrangian in relative
/// coordinates (see the crate's test notes):
/// T = ½m1[(ẏ+l1c1θ̇1)²+(l1s1θ̇1)²] + ½I1θ̇1² + ½m2[(ẏ+L1c1θ̇1+l2c12ω12)²+(L1s1θ̇1+l2s12ω12)²] + ½I2ω12²,
/// ω12 = θ̇1+θ̇2, V = g[m1l1c1 + m2(L1c1+l2c12)].
fn double_by_hand(
    p: &[pendulum_model::LinkParams],
    g: f64,
    th: [f64; 2],
    thd: [f64; 2],
    u: f64,
) -> [f64; 2] {
    let (m1, l1, i1, c1f, big_l1) = (
        p[0].mass,
        p[0].com,
        p[0].inertia,
        p[0].friction,
        p[0].length,
    );
    let (m2, l2, i2, c2f) = (p[1].mass, p[1].com, p[1].inertia, p[1].friction);
    let (s1, c1) = th[0].sin_cos();
    let (s2, c2) = th[1].sin_cos();
    let (s12, c12) = (th[0] + th[1]).sin_cos();
    let h = m2 * big_l1 * l2;
    let m11 = m1 * l1 * l1 + i1 + m2 * big_l1 * big_l1 + m2 * l2 * l2 + i2 + 2.0 * h * c2;
    let m12 = m2 * l2 * l2 + i2 + h * c2;
    let m22 = m2 * l2 * l2 + i2;
    let n1 = (m1 * l1 + m2 * big_l1) * c1 + m2 * l2 * c12;
    let n2 = m2 * l2 * c12;
    // M θ̈ = r − n u
    let r1 = g * (m1 * l1 + m2 * big_l1) * s1
        + g * m2 * l2 * s12
        + h * s2 * (2.0 * thd[0] * thd[1] + thd[1] * thd[1])
        - c1f * thd[0];
    let r2 = g * m2 * l2 * s12 - h * s2 * thd[0] * thd[0] - c2f * thd[1];
    let m = Matrix2::new(m11, m12, m12, m22);
    let sol = m.try_inverse().unwrap() * Vector2::new(r1 - n1 * u, r2 - n2 * u);
    [sol[0], sol[1]]
}

#[test]
fn double_matches_hand_derivation() {
    let rig = table2();
    let model = CartPendulum::from_links(&rig.links[..2], rig.gravity).unwrap();
    let mut rng = Rng::new(2);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let th = [rng.uniform(-4.0, 4.0), rng.uniform(-4.0, 4.0)];
        let thd = [rng.uniform(-10.0, 10.0), rng.uniform(-10.0, 10.0)];
        let u = rng.uniform(-30.0, 30.0);
        let got = model.accelerations(&th, &thd, u).unwrap();
        let want = double_by_hand(&rig.links, rig.gravity, th, thd, u);
        for i in 0..2 {
            let err = (got[i] - want[i]).abs() / (1.0 + want[i].abs());
            worst = worst.max(err);
            assert!(err < 1e-12, "θ̈{} {} vs {}", i + 1, got[i], want[i]);
        }
    }
    println!("double vs hand derivation: worst relative diff {worst:.2e}");
}

/// Paper 1, eq. (1)–(2), transcribed from the seed text with the
/// correction of docs/model.md, g·h7·sin(θ1+θ2) (printed: g·h9·…) in r1 and r2.
fn triple_paper(
    p: &[pendulum_model::LinkParams],
    g: f64,
    th: [f64; 3],
    thd: [f64; 3],
    u: f64,
) -> Vector3<f64> {
    let (m1, m2, m3) = (p[0].mass, p[1].mass, p[2].mass);
    let (l1, l2, l3) = (p[0].com, p[1].com, p[2].com);
    let (i1, i2, i3) = (p[0].inertia, p[1].inertia, p[2].inertia);
    let (c1, c2, c3) = (p[0].friction, p[1].friction, p[2].friction);
    let (big_l1, big_l2) = (p[0].length, p[1].length);
    let h1 = m1 * l1 * l1 + i1;
    let h2 = m2 * l2 * l2 + i2;
    let h3 = m3 * l3 * l3 + i3;
    let h4 = big_l1 * big_l1 * m2 + big_l1 * big_l1 * m3;
    let h5 = big_l2 * big_l2 * m3;
    let h6 = l1 * m1 + big_l1 * m2 + big_l1 * m3;
    let h7 = l2 * m2 + big_l2 * m3;
    let h8 = l3 * m3;
    let h9 = big_l1 * l2 * m2 + big_l1 * big_l2 * m3;
    let h10 = big_l1 * l3 * m3;
    let h11 = big_l2 * l3 * m3;
    let [t1, t2, t3] = th;
    let [w1, w2, w3] = thd;
    let d1 = (2.0 * w1 + w2 + w3) * (w2 + w3);
    let d2 = (2.0 * w1 + w2) * w2;
    let d3 = (2.0 * w1 + 2.0 * w2 + w3) * w3;
    let d4 = w1 * w1;
    let d5 = (w1 + w2).powi(2);
    let n1 = h6 * t1.cos() + h7 * (t1 + t2).cos() + h8 * (t1 + t2 + t3).cos();
    let n2 = h7 * (t1 + t2).cos() + h8 * (t1 + t2 + t3).cos();
    let n3 = h8 * (t1 + t2 + t3).cos();
    let m11 = h1
        + h2
        + h3
        + h4
        + h5
        + 2.0 * h9 * t2.cos()
        + 2.0 * h11 * t3.cos()
        + 2.0 * h10 * (t2 + t3).cos();
    let m12 = h2 + h3 + h5 + h9 * t2.cos() + 2.0 * h11 * t3.cos() + h10 * (t2 + t3).cos();
    let m13 = h3 + h11 * t3.cos() + h10 * (t2 + t3).cos();
    let m22 = h2 + h3 + h5 + 2.0 * h11 * t3.cos();
    let m23 = h3 + h11 * t3.cos();
    let m33 = h3;
    let r1 = g * h8 * (t1 + t2 + t3).sin()
        + g * h7 * (t1 + t2).sin()
        + g * h6 * t1.sin()
        + h10 * d1 * (t2 + t3).sin()
        + h9 * d2 * t2.sin()
        + h11 * d3 * t3.sin()
        - c1 * w1;
    let r2 = g * h8 * (t1 + t2 + t3).sin() + g * h7 * (t1 + t2).sin()
        - h10 * d4 * (t2 + t3).sin()
        - h9 * d4 * t2.sin()
        + h11 * d3 * t3.sin()
        - c2 * w2;
    let r3 =
        g * h8 * (t1 + t2 + t3).sin() - h10 * d4 * (t2 + t3).sin() - h11 * d5 * t3.sin() - c3 * w3;
    let m = Matrix3::new(m11, m12, m13, m12, m22, m23, m13, m23, m33);
    let n = Vector3::new(n1, n2, n3);
    let r = Vector3::new(r1, r2, r3);
    // eq. (2): θ̈ = −M⁻¹ (n ÿ − r)
    -(m.try_inverse().unwrap() * (n * u - r))
}

#[test]
fn triple_matches_paper_eq1_with_spec_correction() {
    let rig = table2();
    let model = CartPendulum::new(&rig).unwrap();
    let mut rng = Rng::new(3);
    let mut worst: f64 = 0.0;
    for _ in 0..500 {
        let th = [
            rng.uniform(-4.0, 4.0),
            rng.uniform(-4.0, 4.0),
            rng.uniform(-4.0, 4.0),
        ];
        let thd = [
            rng.uniform(-10.0, 10.0),
            rng.uniform(-10.0, 10.0),
            rng.uniform(-10.0, 10.0),
        ];
        let u = rng.uniform(-30.0, 30.0);
        let got = model.accelerations(&th, &thd, u).unwrap();
        let want = triple_paper(&rig.links, rig.gravity, th, thd, u);
        for i in 0..3 {
            let err = (got[i] - want[i]).abs();
            worst = worst.max(err);
            assert!(err < 1e-10, "θ̈{}: {} vs {}", i + 1, got[i], want[i]);
        }
    }
    println!("triple vs paper eq. (1) (h7 corrected): worst abs diff {worst:.2e} rad/s^2");
}

#[test]
fn equilibrium_text_and_states() {
    let all = Equilibrium::all(3);
    let names: Vec<String> = all.iter().map(|e| e.to_string()).collect();
    assert_eq!(names[0], "up-up-up");
    assert_eq!(names[7], "down-down-down");
    for (e, s) in all.iter().zip(&names) {
        assert_eq!(&Equilibrium::parse_for(s, 3).unwrap(), e);
    }
    let pi = std::f64::consts::PI;
    let e: Equilibrium = "Down-UP-up".parse().unwrap();
    assert_eq!(e.poses(), &[LinkPose::Down, LinkPose::Up, LinkPose::Up]);
    assert_eq!(e.relative_angles(), vec![-pi, -pi, 0.0]);
    assert_eq!(
        Equilibrium::hanging(3).state().as_slice(),
        &[0.0, -pi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
    assert_eq!(
        "down-up-down"
            .parse::<Equilibrium>()
            .unwrap()
            .relative_angles(),
        vec![-pi, -pi, -pi]
    );
    assert!(Equilibrium::parse_for("up-up", 3).is_err());
    assert!("up-sideways-up".parse::<Equilibrium>().is_err());
    assert!("".parse::<Equilibrium>().is_err());
    assert!("up-up-up-up-up-up".parse::<Equilibrium>().is_err());
    // Each link is where the name says, in absolute terms: centre of mass above/below its pivot.
    let model = triple(true);
    for eq in &all {
        let phi = eq.absolute_angles();
        for (p, f) in eq.poses().iter().zip(phi) {
            let want = if *p == LinkPose::Up { 1.0 } else { -1.0 };
            assert!((f.cos() - want).abs() < 1e-15);
        }
        // mismatched link count is an error, not a panic
        assert!(CartPendulum::from_links(&model.links()[..2], 9.81)
            .unwrap()
            .linearize(eq)
            .is_err());
    }
}

#[test]
fn no_panic_on_bad_input() {
    let model = triple(true);
    // wrong length
    assert!(model.try_derivative(&DVector::zeros(5), 0.0).is_err());
    assert!(model
        .derivative(&DVector::zeros(5), 0.0)
        .iter()
        .all(|v| v.is_nan()));
    assert_eq!(model.derivative(&DVector::zeros(5), 0.0).len(), 9);
    assert!(model.energy(&DVector::zeros(2)).is_nan());
    assert!(model.accelerations(&[0.0; 2], &[0.0; 3], 0.0).is_err());
    assert!(model.jacobian_fd(&DVector::zeros(3), 0.0).is_err());
    let mut out = [0.0; 9];
    assert!(model
        .derivative_into(&[0.0; 9], 0.0, &mut out[..8])
        .is_err());
    // non-finite input gives non-finite output
    let mut x = DVector::zeros(9);
    x[1] = f64::NAN;
    assert!(model.derivative(&x, 0.0).iter().any(|v| v.is_nan()));
    assert!(!model.derivative(&DVector::zeros(9), f64::INFINITY)[7].is_finite());
    // huge but finite input
    let x = DVector::from_element(9, 1e300);
    let _ = model.derivative(&x, 1e300);
    // bad parameters
    let mut rig = table2();
    rig.links[1].mass = 0.0;
    assert!(CartPendulum::new(&rig).is_err());
    assert!(CartPendulum::from_links(&[], 9.81).is_err());
    assert!(CartPendulum::from_links(&rig.links[..1], f64::NAN).is_err());
}
