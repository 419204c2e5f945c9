//! Acceptance tests of the deadbeat design on the linear augmented model
//! (issue 6, "What it must show", first bullet, and the bad-input bullet).

use nalgebra::{DMatrix, DVector, RowDVector};
use pendulum_deadbeat::design::{continuous_error, paper_poles, AUG_DIM};
use pendulum_deadbeat::{Augmented, DeadbeatError, DesignParams, Weights};
use pendulum_model::integrate::{dopri5_at, Dopri5Options};
use pendulum_model::{RotaryPendulum, RotaryRig};

fn plant() -> (DMatrix<f64>, DMatrix<f64>) {
    RotaryPendulum::new(&RotaryRig::qube2())
        .unwrap()
        .linearize(0.0)
        .unwrap()
}

fn params(period: f64) -> DesignParams {
    DesignParams {
        poles: paper_poles(),
        omega_n: 20.0,
        zeta: 0.9,
        period,
    }
}

fn designs() -> Vec<(&'static str, Augmented)> {
    let (a, b) = plant();
    vec![
        (
            "continuous T=0.1",
            Augmented::new(&a, &b, &params(0.1)).unwrap(),
        ),
        (
            "continuous T=0.05",
            Augmented::new(&a, &b, &params(0.05)).unwrap(),
        ),
        (
            "digital 1 kHz T=0.05",
            Augmented::new_digital(&a, &b, &params(0.05), 1e-3).unwrap(),
        ),
    ]
}

/// A representative initial error: the paper's x0 = [0, 0.01, 0, 0] scaled
/// up, plus an arm offset and a filter state.
fn e0() -> DVector<f64> {
    DVector::from_vec(vec![0.02, 0.05, -0.1, 0.2, 0.3, -0.1])
}

/// det(sI − (A − BK)) equals (s+10)²(s²+4s+16) at several s (LU
/// determinants, independent of the Ackermann formula), to 1e-9 relative.
#[test]
fn pre_stabilising_poles_are_placed() {
    let (a, b) = plant();
    let aug = Augmented::new(&a, &b, &params(0.05)).unwrap();
    let acl = &a - &b * &aug.k;
    for s in [0.0, 1.0, -3.0, 7.5, -20.0] {
        let det = (DMatrix::identity(4, 4) * s - &acl).determinant();
        let want = (s + 10.0f64).powi(2) * (s * s + 4.0 * s + 16.0);
        assert!(
            (det - want).abs() <= 1e-9 * want.abs().max(1.0),
            "s={s}: {det} vs {want}"
        );
    }
    // The paper's polynomial coefficients.
    let c = pendulum_deadbeat::design::characteristic_polynomial(&paper_poles()).unwrap();
    let want = [1.0, 24.0, 196.0, 720.0, 1600.0];
    for (x, w) in c.iter().zip(want) {
        assert!((x - w).abs() < 1e-9 * w, "{c:?}");
    }
}

/// N = n+2 = 6: J is square and non-singular, the solution meets e_6 = 0,
/// equals an independent SVD solve of J v = −Φ⁶e0, and does not change with
/// the weights (it is unique).
#[test]
fn minimum_horizon_gives_the_unique_solution() {
    for (name, mut aug) in designs() {
        let e = e0();
        let s = aug.solve(&e, 6, 0.0, &Weights::default(), None).unwrap();
        assert_eq!(s.u.len(), 6);
        // Independent: build J from Φ, Γ and solve by SVD.
        let mut j = DMatrix::zeros(6, 6);
        let mut p = DMatrix::identity(6, 6);
        for col in (0..6).rev() {
            j.set_column(col, &(&p * &aug.gamma));
            p = &aug.phi * p;
        }
        let rhs = -(&p * &e);
        let sv = j.clone().svd(true, true);
        assert!(
            sv.singular_values.min() > 1e-12 * sv.singular_values.max(),
            "{name}"
        );
        let v = sv.solve(&rhs, 0.0).unwrap();
        let d = (DVector::from_vec(s.u.clone()) - &v).norm() / v.norm();
        assert!(d < 1e-8, "{name}: relative difference {d:e}");
        // Other weights, same answer.
        let w = Weights {
            q: vec![1.0, 10.0, 0.1, 0.1, 0.01, 0.01],
            r: 7.0,
        };
        let s2 = aug.solve(&e, 6, 0.0, &w, None).unwrap();
        let d2 = (DVector::from_vec(s2.u) - &v).norm() / v.norm();
        assert!(d2 < 1e-8, "{name}: weighted differs by {d2:e}");
        assert!(s.terminal_error < 1e-9 * rhs.norm(), "{name}");
    }
}

/// N = n+1 = 5 cannot reach a generic error: reported infeasible with the
/// least-squares residual (far from zero), never a wrong sequence.
#[test]
fn horizon_n_plus_1_is_infeasible() {
    for (name, mut aug) in designs() {
        match aug.solve(&e0(), 5, 0.0, &Weights::default(), None) {
            Err(DeadbeatError::Infeasible {
                horizon: 5,
                minimum: 6,
                residual,
            }) => {
                assert!(residual > 1e-4, "{name}: residual {residual:e}");
            }
            other => panic!("{name}: {other:?}"),
        }
    }
}

/// The continuous-time error, evaluated at 10 points per sample (and for the
/// digital design at every 1/10 of a tick... at least 10 points per sample)
/// by the exact exponential, is below 1e-9·‖e0‖ for t ≥ N·T, for N = 6, 8,
/// 16; and it is not small before (the test can fail).
#[test]
fn continuous_error_is_zero_after_n_samples_between_samples_too() {
    for (name, mut aug) in designs() {
        for n in [6usize, 8, 16] {
            let e = e0();
            let s = aug.solve(&e, n, 0.0, &Weights::default(), None).unwrap();
            let t = aug.params.period;
            let ce = continuous_error(&aug, &e, &s, n + 5, 10).unwrap();
            let mut worst_after: f64 = 0.0;
            let mut worst_before: f64 = 0.0;
            for (tt, err) in &ce {
                if *tt >= n as f64 * t - 1e-12 {
                    worst_after = worst_after.max(err / e.norm());
                } else {
                    worst_before = worst_before.max(err / e.norm());
                }
            }
            assert!(worst_after < 1e-9, "{name} N={n}: {worst_after:e}");
            assert!(
                worst_before > 0.5,
                "{name} N={n}: transient {worst_before:e}"
            );
            println!("{name} N={n}: max ‖e(t)‖/‖e0‖ for t ≥ NT: {worst_after:.2e}");
        }
    }
}

/// The same property checked by an independent integrator: dopri5 (rtol
/// 1e-12) of ξ̇ = Fξ + Gv with v piecewise constant, at 10 points per sample
/// over N + 5 samples, continuous design. Tolerance 1e-9·‖e0‖ (integrator
/// error included).
#[test]
fn continuous_error_checked_by_dopri5() {
    let (a, b) = plant();
    let mut aug = Augmented::new(&a, &b, &params(0.1)).unwrap();
    let n = 8;
    let e = e0();
    let s = aug.solve(&e, n, 0.0, &Weights::default(), None).unwrap();
    let t = aug.params.period;
    let opts = Dopri5Options {
        rtol: 1e-12,
        atol: 1e-15,
        ..Dopri5Options::default()
    };
    let mut x = e.clone();
    let mut worst: f64 = 0.0;
    for k in 0..n + 5 {
        let v = s.u.get(k).copied().unwrap_or(0.0);
        let times: Vec<f64> = (1..=10)
            .map(|i| k as f64 * t + i as f64 * t / 10.0)
            .collect();
        let f = &aug.f;
        let g = aug.g.column(0).into_owned();
        let out = dopri5_at(|_, x| f * x + &g * v, k as f64 * t, &x, &times, &opts).unwrap();
        if k >= n {
            for st in &out.states {
                worst = worst.max(st.norm() / e.norm());
            }
        }
        x = out.states.last().unwrap().clone();
    }
    assert!(worst < 1e-9, "dopri5: {worst:e}");
    println!("dopri5 check, N={n}: max ‖e(t)‖/‖e0‖ for t ≥ NT: {worst:.2e}");
}

/// ‖u‖₂ of the minimum-norm solution (Q = 0, r = 1) does not increase with
/// N = 6…24 (a feasible N sequence padded with a zero is feasible for N+1).
/// Tolerance 1e-9 relative.
#[test]
fn input_norm_does_not_increase_with_n() {
    for (name, mut aug) in designs() {
        let mut last = f64::INFINITY;
        let mut norms = vec![];
        for n in 6..=24 {
            let s = aug.solve(&e0(), n, 0.0, &Weights::default(), None).unwrap();
            let norm = s.u.iter().map(|u| u * u).sum::<f64>().sqrt();
            assert!(norm <= last * (1.0 + 1e-9), "{name} N={n}: {norm} > {last}");
            norms.push(norm);
            last = norm;
        }
        assert!(norms[0] > 2.0 * norms[norms.len() - 1], "{name}: {norms:?}");
    }
}

/// With an input bound: the bounded solution respects it (1e-9) and still
/// settles (terminal error ≤ 1e-6 relative); a horizon too short for the
/// bound is reported as such.
#[test]
fn input_bounds_are_respected_or_reported() {
    let (a, b) = plant();
    let mut aug = Augmented::new_digital(&a, &b, &params(0.05), 1e-3).unwrap();
    let e = e0();
    let free = aug.solve(&e, 10, 0.0, &Weights::default(), None).unwrap();
    let peak = free.u.iter().fold(0.0f64, |m, u| m.max(u.abs()));
    let lim = 0.8 * peak;
    let s = aug
        .solve(&e, 10, 0.0, &Weights::default(), Some(lim))
        .unwrap();
    assert!(s.bounded);
    assert!(
        s.u.iter().all(|u| u.abs() <= lim + 1e-9),
        "{:?} vs {lim}",
        s.u
    );
    let scale = e.norm();
    let ce = continuous_error(&aug, &e, &s, 15, 10).unwrap();
    let after = ce
        .iter()
        .filter(|(t, _)| *t >= 0.5 - 1e-12)
        .fold(0.0f64, |m, (_, x)| m.max(*x / scale));
    assert!(after < 1e-6, "bounded: residual {after:e}");
    // An unbounded solution within the bound is returned unchanged.
    let s = aug
        .solve(&e, 10, 0.0, &Weights::default(), Some(2.0 * peak))
        .unwrap();
    assert!(!s.bounded);
    assert_eq!(s.u, free.u);
    // N = 6 cannot do it within a tenth of its own peak.
    let six = aug.solve(&e, 6, 0.0, &Weights::default(), None).unwrap();
    let peak6 = six.u.iter().fold(0.0f64, |m, u| m.max(u.abs()));
    match aug.solve(&e, 6, 0.0, &Weights::default(), Some(0.1 * peak6)) {
        Err(DeadbeatError::HorizonTooShort(m)) => println!("reported: {m}"),
        other => panic!("{other:?}"),
    }
    println!("bound {lim:.3} V (0.8 of the free peak {peak:.3} V): settled to {after:.1e}");
}

/// A step target on the pendulum angle (zero DC gain, paper eq. 17) is
/// impossible: both the equilibrium solve and the paper's J_0 say so. The arm
/// angle works, and the paper's J_0 solution equals the state-space one.
#[test]
fn impossible_target_is_reported_and_paper_form_agrees() {
    for (name, mut aug) in designs() {
        let mut c_alpha = RowDVector::zeros(AUG_DIM);
        c_alpha[1] = 1.0;
        assert!(
            matches!(
                aug.target_for_output(&c_alpha, 0.1),
                Err(DeadbeatError::ImpossibleTarget(_))
            ),
            "{name}"
        );
        assert!(
            matches!(
                aug.paper_step_sequence(&c_alpha, 6),
                Err(DeadbeatError::ImpossibleTarget(_))
            ),
            "{name}"
        );
        assert!(matches!(
            aug.paper_step_sequence(&c_alpha, 5),
            Err(DeadbeatError::Infeasible { .. })
        ));
        // The arm: a unit step from rest.
        let mut c_arm = RowDVector::zeros(AUG_DIM);
        c_arm[0] = 1.0;
        let paper = aug.paper_step_sequence(&c_arm, 6).unwrap();
        let target = aug.arm_target(1.0).unwrap();
        let e = -&target.xi;
        let s = aug
            .solve(&e, 6, target.u_ss, &Weights::default(), None)
            .unwrap();
        assert_eq!(paper.len(), 7);
        // The output form loses about log10 cond(J_0) digits (docs/deadbeat.md):
        // tolerance 10·cond·ε relative.
        let cond = aug.paper_j_condition(&c_arm, 6);
        let tol = 10.0 * cond * f64::EPSILON;
        println!("{name}: cond(J_0) of the arm output = {cond:.2e}");
        assert!(tol < 1e-4, "{name}: J_0 condition {cond:e}");
        for (k, (p, u)) in paper.iter().zip(&s.u).enumerate() {
            assert!(
                (p - u).abs() < tol * p.abs().max(1.0),
                "{name} k={k}: {p} vs {u}"
            );
        }
        assert!((paper[6] - target.u_ss).abs() < tol * target.u_ss.abs().max(1.0));
        // The target is an equilibrium: F ξ* + G u_ss = 0, θ* = 1.
        let r = &aug.f * &target.xi + aug.g.column(0) * target.u_ss;
        assert!(r.norm() < 1e-12 && (target.xi[0] - 1.0).abs() < 1e-12);
    }
}

/// Bad input is an error, never a panic or garbage.
#[test]
fn bad_input_is_an_error() {
    let (a, b) = plant();
    let mut aug = Augmented::new(&a, &b, &params(0.05)).unwrap();
    let w = Weights::default();
    let mut nan = e0();
    nan[2] = f64::NAN;
    assert!(matches!(
        aug.solve(&nan, 8, 0.0, &w, None),
        Err(DeadbeatError::Config(_))
    ));
    assert!(aug.solve(&e0(), 0, 0.0, &w, None).is_err());
    assert!(aug.solve(&DVector::zeros(5), 8, 0.0, &w, None).is_err());
    assert!(aug
        .solve(
            &e0(),
            8,
            0.0,
            &Weights {
                r: 0.0,
                ..w.clone()
            },
            None
        )
        .is_err());
    assert!(aug.solve(&e0(), 8, 0.0, &w, Some(-1.0)).is_err());
    for p in [
        DesignParams {
            omega_n: -20.0,
            ..params(0.05)
        },
        DesignParams {
            zeta: 0.0,
            ..params(0.05)
        },
        DesignParams {
            period: f64::NAN,
            ..params(0.05)
        },
        DesignParams {
            poles: paper_poles()[..3].to_vec(),
            ..params(0.05)
        },
    ] {
        assert!(Augmented::new(&a, &b, &p).is_err(), "{p:?}");
    }
    assert!(Augmented::new_digital(&a, &b, &params(0.05), 0.003).is_err());
    // An uncontrollable plant (input does not reach the pendulum or arm).
    let b0 = DMatrix::zeros(4, 1);
    assert!(matches!(
        Augmented::new(&a, &b0, &params(0.05)),
        Err(DeadbeatError::Uncontrollable(_))
    ));
    // Zero error: zero deviation input, no division by zero.
    let s = aug.solve(&DVector::zeros(6), 8, 0.0, &w, None).unwrap();
    assert!(s.u.iter().all(|u| *u == 0.0));
}

/// The digital design (K applied once per 1 ms tick, V held): an independent
/// simulation — classic RK4 at 20 steps per tick of the linear plant and the
/// filter, with V = −K x_k + w_k held over each tick — of the N = 8 sequence
/// stays below 1e-9·‖e0‖ at every RK4 step from N·T on (0.05 ms resolution).
#[test]
fn digital_design_checked_by_rk4_between_ticks() {
    let (a, b) = plant();
    let mut aug = Augmented::new_digital(&a, &b, &params(0.05), 1e-3).unwrap();
    let n = 8;
    let e = e0();
    let s = aug.solve(&e, n, 0.0, &Weights::default(), None).unwrap();
    let (wn, z) = (aug.params.omega_n, aug.params.zeta);
    // ẋ = A x + B V (V held), ẇ = ωn r, ṙ = ωn(u − w) − 2ζωn r (r = ẇ/ωn).
    let f = |x: &DVector<f64>, v: f64, u: f64| -> DVector<f64> {
        let mut d = DVector::zeros(6);
        let xp = x.rows(0, 4).into_owned();
        let dp = &a * &xp + b.column(0) * v;
        d.rows_mut(0, 4).copy_from(&dp);
        d[4] = wn * x[5];
        d[5] = wn * (u - x[4]) - 2.0 * z * wn * x[5];
        d
    };
    let mut x = e.clone();
    let h = 1e-3 / 20.0;
    let mut worst: f64 = 0.0;
    for tick in 0..(n + 4) * 50 {
        let k = tick / 50;
        let u = s.u.get(k).copied().unwrap_or(0.0);
        let v = -(aug.k.columns(0, 4) * x.rows(0, 4))[0] + x[4];
        for _ in 0..20 {
            let x0: [f64; 6] = std::array::from_fn(|i| x[i]);
            let mut x1 = x0;
            pendulum_model::integrate::rk4(
                |xs: &[f64; 6], k: &mut [f64; 6]| -> Result<(), ()> {
                    let d = f(&DVector::from_column_slice(xs), v, u);
                    k.copy_from_slice(d.as_slice());
                    Ok(())
                },
                &x0,
                6,
                h,
                &mut x1,
            )
            .unwrap();
            x.copy_from_slice(&x1);
            if tick >= n * 50 {
                worst = worst.max(x.norm() / e.norm());
            }
        }
    }
    println!("digital design, RK4 check, N={n}: max ‖e(t)‖/‖e0‖ for t ≥ NT: {worst:.2e}");
    assert!(worst < 1e-9, "{worst:e}");
}

/// N > n+2 with state weights: the KKT solution meets the terminal condition
/// and its weighted cost is no larger than that of the minimum-norm sequence
/// (which is feasible for the same problem), evaluated independently by
/// simulating e_k.
#[test]
fn weighted_solution_is_optimal_among_feasible_ones() {
    let (a, b) = plant();
    let mut aug = Augmented::new_digital(&a, &b, &params(0.05), 1e-3).unwrap();
    let e = e0();
    let w = Weights {
        q: vec![10.0, 100.0, 1.0, 1.0, 0.1, 0.1],
        r: 0.5,
    };
    let cost = |aug: &Augmented, u: &[f64]| -> (f64, f64) {
        let mut x = e.clone();
        let mut c = 0.0;
        for &uk in u {
            x = &aug.phi * &x + &aug.gamma * uk;
            c += 0.5
                * (x.iter().zip(&w.q).map(|(xi, qi)| qi * xi * xi).sum::<f64>() + w.r * uk * uk);
        }
        (c, x.norm())
    };
    for n in [8usize, 12, 20] {
        let weighted = aug.solve(&e, n, 0.0, &w, None).unwrap();
        let plain = aug.solve(&e, n, 0.0, &Weights::default(), None).unwrap();
        let (cw, tw) = cost(&aug, &weighted.u);
        let (cp, tp) = cost(&aug, &plain.u);
        assert!(
            tw < 1e-9 * e.norm() && tp < 1e-9 * e.norm(),
            "terminal {tw:e} {tp:e}"
        );
        assert!(
            cw <= cp * (1.0 + 1e-9),
            "N={n}: weighted {cw} > min-norm {cp}"
        );
        println!("N={n}: weighted cost {cw:.4e} vs min-norm sequence's {cp:.4e}");
    }
}
