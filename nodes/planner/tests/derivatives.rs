//! The transcription's exact derivatives (forward-mode AD through the model) against
//! central differences of its own f64 objective and constraints: an independent path.

#![allow(clippy::needless_range_loop)] // index-heavy numerical checks

use pendulum_model::{rig::builtin, CartPendulum, Equilibrium, Rig};
use pendulum_planner::collocation::{Scheme, Transcription};
use pendulum_planner::planner::boundary_states;
use pendulum_planner::sqp::Nlp;

fn transcription(rig: &str, scheme: Scheme, fractions: &[f64]) -> Transcription {
    let rig = Rig::from_yaml_str(rig).unwrap();
    let n = rig.links.len();
    let (a, b) = boundary_states(
        &Equilibrium::hanging(n),
        &Equilibrium::upright(n),
        &[1, -1, 1],
    );
    let mut tr = Transcription::with_mesh(
        CartPendulum::new(&rig).unwrap(),
        scheme,
        fractions,
        a,
        b,
        rig.limits,
        0.3,
        (0.2, 15.0),
    );
    tr.set_exact_hessian(true);
    tr
}

/// Deterministic pseudo-random point.
fn point(tr: &Transcription) -> (Vec<f64>, Vec<f64>) {
    let mut rng = pendulum_model::SplitMix64::new(12345);
    let mut r = || rng.uniform() - 0.5;
    let mut z: Vec<f64> = (0..tr.n()).map(|_| 2.0 * r()).collect();
    z[tr.idx_t()] = 1.7;
    for j in 0..tr.points() {
        z[tr.idx_u(j)] *= 20.0;
    }
    let lam = (0..tr.m()).map(|_| r()).collect();
    (z, lam)
}

fn dense(pat: &[(usize, usize)], vals: &[f64], rows: usize, cols: usize) -> Vec<Vec<f64>> {
    let mut m = vec![vec![0.0; cols]; rows];
    for (&(r, c), v) in pat.iter().zip(vals) {
        m[r][c] += v;
    }
    m
}

fn check(tr: &Transcription) {
    let (n, m) = (tr.n(), tr.m());
    let (z, lam) = point(tr);
    let jp = tr.jacobian_pattern();
    let hp = tr.hessian_pattern();
    let (mut g, mut jv, mut hv) = (vec![0.0; n], vec![0.0; jp.len()], vec![0.0; hp.len()]);
    tr.derivatives(&z, &lam, &mut g, &mut jv, &mut hv, None);
    let jd = dense(&jp, &jv, m, n);
    let mut hd = dense(&hp, &hv, n, n);
    for r in 0..n {
        for c in 0..r {
            hd[r][c] = hd[c][r];
        }
    }
    // Lagrangian gradient by the exact path at z ± h e_k → Hessian column k.
    let lag_grad = |z: &[f64]| {
        let (mut g, mut jv, mut hv) = (vec![0.0; n], vec![0.0; jp.len()], vec![0.0; hp.len()]);
        tr.derivatives(z, &lam, &mut g, &mut jv, &mut hv, None);
        for (&(r, c), v) in jp.iter().zip(&jv) {
            g[c] += lam[r] * v;
        }
        g
    };
    let (mut worst_j, mut worst_g, mut worst_h) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..n {
        let h = 1e-6 * (1.0 + z[k].abs());
        let mut zp = z.clone();
        zp[k] += h;
        let mut zm = z.clone();
        zm[k] -= h;
        let (mut cp, mut cm) = (vec![0.0; m], vec![0.0; m]);
        tr.constraints(&zp, &mut cp);
        tr.constraints(&zm, &mut cm);
        for r in 0..m {
            let fd = (cp[r] - cm[r]) / (2.0 * h);
            worst_j = worst_j.max((fd - jd[r][k]).abs() / (1.0 + fd.abs()));
        }
        let fd = (tr.objective(&zp) - tr.objective(&zm)) / (2.0 * h);
        worst_g = worst_g.max((fd - g[k]).abs() / (1.0 + fd.abs()));
        let (gp, gm) = (lag_grad(&zp), lag_grad(&zm));
        for r in 0..n {
            let fd = (gp[r] - gm[r]) / (2.0 * h);
            worst_h = worst_h.max((fd - hd[r][k]).abs() / (1.0 + fd.abs()));
        }
    }
    println!(
        "{:?} N={}: worst relative error J {worst_j:.1e}, grad {worst_g:.1e}, Hessian {worst_h:.1e}",
        tr.scheme(),
        tr.model().n_links()
    );
    assert!(worst_j < 1e-6, "Jacobian {worst_j:e}");
    assert!(worst_g < 1e-6, "gradient {worst_g:e}");
    assert!(worst_h < 1e-5, "Hessian {worst_h:e}");
}

#[test]
fn derivatives_match_finite_differences() {
    for rig in [builtin::SINGLE, builtin::DOUBLE, builtin::TRIPLE_TABLE2] {
        for scheme in [Scheme::HermiteSimpson, Scheme::Trapezoidal] {
            check(&transcription(rig, scheme, &[1.0; 4]));
        }
    }
}

/// The same on a non-uniform mesh (the planner's refined meshes): interval lengths
/// 0.1 : 0.4 : 0.2 : 0.3 of T.
#[test]
fn derivatives_match_finite_differences_on_a_non_uniform_mesh() {
    for scheme in [Scheme::HermiteSimpson, Scheme::Trapezoidal] {
        let tr = transcription(builtin::TRIPLE_TABLE2, scheme, &[0.1, 0.4, 0.2, 0.3]);
        assert_eq!(tr.intervals(), 4);
        let fr = tr.fractions();
        assert!((fr.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        // knots at the cumulative fractions, midpoints halfway (Hermite–Simpson)
        let knot = |k: usize| match scheme {
            Scheme::HermiteSimpson => 2 * k,
            Scheme::Trapezoidal => k,
        };
        for (k, want) in [(1, 0.1), (2, 0.5), (3, 0.7), (4, 1.0)] {
            assert!((tr.tau(knot(k)) - want).abs() < 1e-15, "knot {k}");
        }
        if scheme == Scheme::HermiteSimpson {
            assert!((tr.tau(3) - 0.3).abs() < 1e-15);
        }
        check(&tr);
    }
}
