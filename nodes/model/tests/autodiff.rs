//! Exact derivatives by forward-mode AD (`accel_derivatives`, `jacobian`) against two
//! independent paths: central differences of the f64 dynamics, and the analytic
//! linearisation at the equilibria.

mod common;

use common::{table2, Rng};
use nalgebra::DVector;
use pendulum_model::{CartPendulum, Equilibrium, Rig};

fn models() -> Vec<CartPendulum> {
    let rig = table2();
    (1..=3)
        .map(|n| {
            let mut r: Rig = rig.clone();
            r.links.truncate(n);
            CartPendulum::new(&r).unwrap()
        })
        .collect()
}

fn random_state(m: &CartPendulum, rng: &mut Rng) -> (DVector<f64>, f64) {
    let d = m.state_dim();
    let n = m.n_links();
    let mut x = DVector::zeros(d);
    x[0] = rng.uniform(-0.5, 0.5);
    for i in 0..n {
        x[1 + i] = rng.uniform(-4.0, 4.0);
        x[n + 2 + i] = rng.uniform(-15.0, 15.0);
    }
    x[n + 1] = rng.uniform(-2.0, 2.0);
    x[2 * n + 2] = rng.uniform(-0.3, 0.3);
    (x, rng.uniform(-30.0, 30.0))
}

#[test]
fn jacobian_matches_finite_differences_at_random_states() {
    let mut rng = Rng::new(7);
    for m in models() {
        let mut worst: f64 = 0.0;
        for _ in 0..50 {
            let (x, u) = random_state(&m, &mut rng);
            let (a, b) = m.jacobian(&x, u).unwrap();
            let (af, bf) = m.jacobian_fd(&x, u).unwrap();
            let scale = 1.0 + af.amax().max(bf.amax());
            worst = worst.max(((&a - &af).amax()).max((&b - &bf).amax()) / scale);
        }
        println!(
            "N = {}: worst relative |J_ad - J_fd| = {worst:.2e}",
            m.n_links()
        );
        // Central differences with h ~ 1e-5 (1 + |v|): truncation h² |f'''| plus rounding.
        assert!(worst < 1e-6, "N = {}: {worst:e}", m.n_links());
    }
}

#[test]
fn jacobian_matches_analytic_linearisation_at_equilibria() {
    for m in models() {
        for eq in Equilibrium::all(m.n_links()) {
            let (a, b) = m.jacobian(&eq.state(), 0.0).unwrap();
            let (al, bl) = m.linearize(&eq).unwrap();
            let err = (&a - &al).amax().max((&b - &bl).amax());
            assert!(err < 1e-10 * (1.0 + al.amax()), "{eq}: {err:e}");
        }
    }
}

#[test]
fn accel_hessian_matches_differences_of_exact_gradient() {
    let mut rng = Rng::new(11);
    for m in models() {
        let n = m.n_links();
        let nv = 2 * n + 1;
        for _ in 0..20 {
            let (x, u) = random_state(&m, &mut rng);
            let w0: Vec<f64> = x.as_slice()[1..n + 1]
                .iter()
                .chain(&x.as_slice()[n + 2..2 * n + 2])
                .copied()
                .chain([u])
                .collect();
            let eval = |w: &[f64]| {
                m.accel_derivatives(&w[..n], &w[n..2 * n], w[2 * n])
                    .unwrap()
            };
            let d0 = eval(&w0);
            // value agrees with the f64 path
            let acc = m.accelerations(&w0[..n], &w0[n..2 * n], u).unwrap();
            for i in 0..n {
                assert!((acc[i] - d0.accel[i]).abs() <= 1e-12 * (1.0 + acc[i].abs()));
            }
            for b in 0..nv {
                let h = 1e-6 * (1.0 + w0[b].abs());
                let mut wp = w0.clone();
                wp[b] += h;
                let mut wm = w0.clone();
                wm[b] -= h;
                let (dp, dm) = (eval(&wp), eval(&wm));
                for i in 0..n {
                    for a in 0..nv {
                        let fd = (dp.grad[i][a] - dm.grad[i][a]) / (2.0 * h);
                        let ex = d0.hess[i][a][b];
                        assert!(
                            (fd - ex).abs() < 1e-5 * (1.0 + ex.abs()),
                            "N={n} i={i} a={a} b={b}: ad {ex} fd {fd}"
                        );
                        assert!(
                            (d0.hess[i][a][b] - d0.hess[i][b][a]).abs() <= 1e-12 * (1.0 + ex.abs())
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn first_order_gradient_is_the_gradient_of_the_second_order_evaluation() {
    // The first-order dual (`accel_gradient`, what `jacobian` uses, and
    // `accel_state_gradient` without u) repeats the first-order part of `Dual2`'s arithmetic
    // operation for operation: the same numbers to the bit.
    let mut rng = Rng::new(5);
    for m in models() {
        let n = m.n_links();
        for _ in 0..50 {
            let (x, u) = random_state(&m, &mut rng);
            let (th, thd) = (&x.as_slice()[1..n + 1], &x.as_slice()[n + 2..2 * n + 2]);
            let g = m.accel_gradient(th, thd, u).unwrap();
            let d = m.accel_derivatives(th, thd, u).unwrap();
            let s = m.accel_state_gradient(th, thd, u).unwrap();
            assert_eq!(g.n, n);
            for i in 0..n {
                assert_eq!(g.accel[i].to_bits(), d.accel[i].to_bits());
                assert_eq!(s.accel[i].to_bits(), d.accel[i].to_bits());
                for a in 0..2 * n + 1 {
                    assert_eq!(g.grad[i][a].to_bits(), d.grad[i][a].to_bits(), "N={n}");
                }
                for a in 0..2 * n {
                    assert_eq!(s.grad[i][a].to_bits(), d.grad[i][a].to_bits(), "N={n}");
                }
                assert_eq!(s.grad[i][2 * n], 0.0);
            }
        }
        assert!(m.accel_gradient(&[0.0; 6], &[0.0; 6], 0.0).is_err());
    }
}
