//! Integrators and the Riccati/LQR solver.

mod common;

use common::triple;
use nalgebra::{DMatrix, DVector};
use pendulum_model::{
    care, dopri5, dopri5_at, lqr, rk4, rk4_step, rk4_step_into, Dopri5Options, Equilibrium,
    IntegrateError, LqrError,
};

fn rk4_decay_error(dt: f64) -> f64 {
    let f = |x: &[f64; 1], k: &mut [f64; 1]| -> Result<(), ()> {
        k[0] = -x[0];
        Ok(())
    };
    let mut x = [1.0];
    let steps = (1.0 / dt).round() as usize;
    for _ in 0..steps {
        let x0 = x;
        rk4(f, &x0, 1, dt, &mut x).unwrap();
    }
    (x[0] - (-1.0f64).exp()).abs()
}

#[test]
fn rk4_decay_closed_form_and_order() {
    let e1 = rk4_decay_error(0.01);
    let e2 = rk4_decay_error(0.005);
    println!(
        "RK4 x' = -x, t = 1: err(dt=0.01) = {e1:.3e}, err(dt=0.005) = {e2:.3e}, ratio {:.2}",
        e1 / e2
    );
    // Global error ≈ t e^{-t} h⁴/120 = 3.07e-11 at h = 0.01.
    assert!(e1 < 4e-11, "{e1:e}");
    // Fourth order: halving the step divides the error by ~16.
    assert!((e1 / e2 - 16.0).abs() < 0.5, "ratio {}", e1 / e2);
}

#[test]
fn rk4_harmonic_oscillator() {
    // x'' = −ω² x, ω = 2, x(0) = 1, x'(0) = 0, for 10 s at dt = 1 ms.
    let w = 2.0;
    let f = |x: &[f64; 2], k: &mut [f64; 2]| -> Result<(), ()> {
        *k = [x[1], -w * w * x[0]];
        Ok(())
    };
    let mut x = [1.0, 0.0];
    for _ in 0..10_000 {
        let x0 = x;
        rk4(f, &x0, 2, 1e-3, &mut x).unwrap();
    }
    let t: f64 = 10.0;
    let err = (x[0] - (w * t).cos())
        .abs()
        .max((x[1] + w * (w * t).sin()).abs());
    println!("RK4 oscillator, dt = 1 ms, t = 10 s: max error {err:.3e}");
    // Phase error ≈ t ω⁵ h⁴ / 120 = 2.7e-12 (per unit amplitude, times ω for x').
    assert!(err < 1e-10, "{err:e}");
}

#[test]
fn dopri5_closed_forms() {
    let opts = Dopri5Options {
        rtol: 1e-10,
        atol: 1e-12,
        ..Default::default()
    };
    // Decay, at requested times, stepping exactly onto each.
    let times = [0.0, 0.5, 1.0, 1.0, 2.0, 5.0];
    let out = dopri5_at(
        |_, x| -x,
        0.0,
        &DVector::from_element(1, 1.0),
        &times,
        &opts,
    )
    .unwrap();
    for (t, x) in times.iter().zip(&out.states) {
        let rel = (x[0] - (-t).exp()).abs() / (-t).exp();
        assert!(rel < 1e-9, "t = {t}: rel err {rel:e}");
    }
    // Oscillator over 10 s.
    let w = 2.0;
    let (x, stats) = dopri5(
        |_, x| DVector::from_vec(vec![x[1], -w * w * x[0]]),
        0.0,
        &DVector::from_vec(vec![1.0, 0.0]),
        10.0,
        &opts,
    )
    .unwrap();
    let err = (x[0] - (20.0f64).cos())
        .abs()
        .max((x[1] + 2.0 * (20.0f64).sin()).abs());
    println!("DP45 oscillator rtol 1e-10, t = 10 s: max error {err:.3e}, {stats:?}");
    assert!(err < 1e-8, "{err:e}");
    // Backwards in time: x(1) = e^{-1} → x(0) = 1.
    let (x, _) = dopri5(
        |_, x| -x,
        1.0,
        &DVector::from_element(1, (-1.0f64).exp()),
        0.0,
        &opts,
    )
    .unwrap();
    assert!((x[0] - 1.0).abs() < 1e-9, "{}", x[0]);
    // Time-dependent right-hand side: x' = cos t → x = sin t.
    let (x, _) = dopri5(
        |t, _| DVector::from_element(1, t.cos()),
        0.0,
        &DVector::zeros(1),
        3.0,
        &opts,
    )
    .unwrap();
    assert!((x[0] - 3.0f64.sin()).abs() < 1e-9);
}

#[test]
fn dopri5_errors_instead_of_panicking() {
    let opts = Dopri5Options::default();
    // x' = x², x(0) = 1 blows up at t = 1 (the integrator may hop just past the pole
    // before the step size underflows, so accept any t within 1e-3 of it).
    let err = dopri5(
        |_, x| x.map(|v| v * v),
        0.0,
        &DVector::from_element(1, 1.0),
        2.0,
        &opts,
    )
    .unwrap_err();
    println!("blow-up: {err}");
    match err {
        IntegrateError::StepSizeUnderflow { t, .. }
        | IntegrateError::NonFiniteState { t }
        | IntegrateError::MaxSteps { t, .. } => assert!((t - 1.0).abs() < 1e-3, "t = {t}"),
        e => panic!("unexpected {e}"),
    }
    let x1 = DVector::from_element(1, 1.0);
    // step budget
    let few = Dopri5Options {
        max_steps: 10,
        ..opts
    };
    assert!(matches!(
        dopri5(|_, x| -x, 0.0, &x1, 1e3, &few),
        Err(IntegrateError::MaxSteps { .. })
    ));
    // unsorted times, bad tolerances, NaN state, wrong rhs length
    assert!(matches!(
        dopri5_at(|_, x| -x, 0.0, &x1, &[1.0, 0.5], &opts),
        Err(IntegrateError::InvalidArgument(_))
    ));
    let bad = Dopri5Options { rtol: 0.0, ..opts };
    assert!(dopri5(|_, x| -x, 0.0, &x1, 1.0, &bad).is_err());
    assert!(matches!(
        dopri5(
            |_, x| -x,
            0.0,
            &DVector::from_element(1, f64::NAN),
            1.0,
            &opts
        ),
        Err(IntegrateError::NonFiniteState { .. })
    ));
    assert!(matches!(
        dopri5(|_, _| DVector::zeros(2), 0.0, &x1, 1.0, &opts),
        Err(IntegrateError::WrongLength { .. })
    ));
    // a right-hand side that turns NaN later
    let err = dopri5(
        |t, x| if t > 0.5 { x * f64::NAN } else { -x },
        0.0,
        &x1,
        1.0,
        &opts,
    )
    .unwrap_err();
    assert!(
        matches!(err, IntegrateError::NonFiniteState { t } if (t - 0.5).abs() < 1e-3),
        "{err}"
    );
}

#[test]
fn rk4_model_matches_dopri5() {
    // The pendulum under a constant input: RK4 at 1 ms vs DP45 at rtol 1e-11 over 1 s.
    let model = triple(true);
    let mut x = Equilibrium::hanging(3).state();
    x[1] += 0.3;
    x[6] = 1.0;
    let x0 = x.clone();
    let u = 3.0;
    for _ in 0..1000 {
        x = rk4_step(&model, &x, u, 1e-3);
    }
    let opts = Dopri5Options {
        rtol: 1e-11,
        atol: 1e-13,
        ..Default::default()
    };
    let (x_ref, _) = dopri5(|_, x| model.derivative(x, u), 0.0, &x0, 1.0, &opts).unwrap();
    let diff = (&x - &x_ref).amax();
    println!("RK4 1 ms vs DP45 over 1 s (u = 3 m/s^2): max abs state diff {diff:.3e}");
    // The cart rows are exact polynomials: y = ½ u t², ẏ = u t, ∫y = u t³/6.
    assert!((x_ref[0] - 1.5).abs() < 1e-9 && (x_ref[4] - 3.0).abs() < 1e-9);
    assert!((x_ref[8] - 0.5).abs() < 1e-9);
    assert!(diff < 1e-8, "{diff:e}");
    // The allocation-free step gives the identical result.
    let mut out = DVector::zeros(9);
    rk4_step_into(&model, x0.as_slice(), u, 1e-3, out.as_mut_slice()).unwrap();
    assert_eq!(out, rk4_step(&model, &x0, u, 1e-3));
    assert!(rk4_step_into(&model, &x0.as_slice()[..8], u, 1e-3, out.as_mut_slice()).is_err());
}

#[test]
fn care_upright_triple() {
    let model = triple(true);
    let (a, b) = model.linearize(&Equilibrium::upright(3)).unwrap();
    let q = DMatrix::from_diagonal(&DVector::from_vec(vec![
        100.0, 100.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1.0, 10.0,
    ]));
    let r = DMatrix::from_element(1, 1, 1.0);
    let sol = care(&a, &b, &q, &r).unwrap();
    let p = &sol.p;
    // independent residual computation
    let res = a.transpose() * p + p * &a - p * &b * b.transpose() * p + &q;
    let rel = res.norm() / q.norm();
    let asym = (p - p.transpose()).norm() / p.norm();
    println!(
        "CARE triple: residual {rel:.3e} (reported {:.3e}), asymmetry {asym:.1e}, sign iterations {}, Newton steps {}",
        sol.residual, sol.sign_iterations, sol.newton_steps
    );
    assert!(rel < 1e-9, "{rel:e}");
    assert!(asym < 1e-10, "{asym:e}");
    assert!(p.clone().cholesky().is_some(), "P positive definite");
    let gain = lqr(&a, &b, &q, &r).unwrap();
    assert_eq!(gain.k.shape(), (1, 9));
    let k_direct = b.transpose() * &gain.p;
    assert!((&gain.k - k_direct).amax() < 1e-12 * gain.k.amax());
    let eig = (&a - &b * &gain.k).complex_eigenvalues();
    let max_re = eig.iter().map(|e| e.re).fold(f64::MIN, f64::max);
    println!("K = {:.4}", gain.k);
    println!(
        "closed-loop max Re = {max_re:.4} 1/s; eigenvalues {:?}",
        gain.closed_loop_eigenvalues
    );
    assert!(max_re < 0.0);
    assert!(gain.closed_loop_eigenvalues.iter().all(|e| e.re < 0.0));
    assert_eq!(gain.closed_loop_eigenvalues.len(), 9);
}

#[test]
fn care_known_answers() {
    // Scalar: 2p − p² + 1 = 0 → p = 1 + √2.
    let one = DMatrix::from_element(1, 1, 1.0);
    let sol = care(&one, &one, &one, &one).unwrap();
    assert!(
        (sol.p[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-13,
        "{}",
        sol.p
    );
    // Double integrator, Q = I, R = 1: P = [[√3, 1], [1, √3]], K = [1, √3].
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b = DMatrix::from_column_slice(2, 1, &[0.0, 1.0]);
    let g = lqr(&a, &b, &DMatrix::identity(2, 2), &one).unwrap();
    let s3 = 3f64.sqrt();
    let want = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
    assert!((&g.p - want).amax() < 1e-12, "{}", g.p);
    assert!((g.k[(0, 0)] - 1.0).abs() < 1e-12 && (g.k[(0, 1)] - s3).abs() < 1e-12);
    // Stable A with B = 0 and Q = I: P solves the Lyapunov equation, p = 1/2 for a = −1.
    let sol = care(&(-&one), &DMatrix::zeros(1, 1), &one, &one).unwrap();
    assert!((sol.p[(0, 0)] - 0.5).abs() < 1e-13);
}

#[test]
fn care_errors() {
    let one = DMatrix::from_element(1, 1, 1.0);
    // Uncontrollable unstable mode.
    let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -2.0]);
    let b = DMatrix::from_column_slice(2, 1, &[0.0, 1.0]);
    let e = care(&a, &b, &DMatrix::identity(2, 2), &one).unwrap_err();
    println!("uncontrollable: {e}");
    assert!(matches!(e, LqrError::NoStabilizingSolution(_)));
    // Unstable, B = 0, Q = 0.
    assert!(matches!(
        care(&one, &DMatrix::zeros(1, 1), &DMatrix::zeros(1, 1), &one),
        Err(LqrError::NoStabilizingSolution(_))
    ));
    // Undamped oscillator, uncontrollable, unobservable: Hamiltonian eigenvalues on the axis.
    let osc = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
    let e = care(&osc, &DMatrix::zeros(2, 1), &DMatrix::zeros(2, 2), &one).unwrap_err();
    println!("imaginary axis: {e}");
    assert!(matches!(e, LqrError::NoStabilizingSolution(_)));
    // Shapes, R, non-finite, asymmetric Q.
    assert!(matches!(
        care(&a, &one, &DMatrix::identity(2, 2), &one),
        Err(LqrError::DimensionMismatch(_))
    ));
    assert!(matches!(
        care(&a, &b, &DMatrix::identity(2, 2), &(-&one)),
        Err(LqrError::RNotPositiveDefinite)
    ));
    let mut qn = DMatrix::identity(2, 2);
    qn[(0, 0)] = f64::NAN;
    assert!(matches!(
        care(&a, &b, &qn, &one),
        Err(LqrError::NonFinite("Q"))
    ));
    let mut qa = DMatrix::identity(2, 2);
    qa[(0, 1)] = 1.0;
    assert!(matches!(
        care(&a, &b, &qa, &one),
        Err(LqrError::NotSymmetric("Q"))
    ));
    assert!(matches!(
        care(
            &DMatrix::zeros(0, 0),
            &DMatrix::zeros(0, 1),
            &DMatrix::zeros(0, 0),
            &one
        ),
        Err(LqrError::DimensionMismatch(_))
    ));
}
