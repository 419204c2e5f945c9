//! SQP iteration log of one swing-up solve (development tool): `hist LINKS R INTERVALS T0 [trap]`;
//! env FIXT=1 fixes T, EXACT=1 uses the unconvexified Hessian, RHO/MAXIT set the SQP options.

#![allow(clippy::needless_range_loop)]
use pendulum_model::{rig::builtin, CartPendulum, Equilibrium, Rig};
use pendulum_planner::collocation::{Scheme, Transcription};
use pendulum_planner::planner::boundary_states;
use pendulum_planner::sqp::{solve, SqpOptions};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rig_txt = match a[1].as_str() {
        "1" => builtin::SINGLE,
        "2" => builtin::DOUBLE,
        _ => builtin::TRIPLE_TABLE2,
    };
    let rig = Rig::from_yaml_str(rig_txt).unwrap();
    let n = rig.links.len();
    let model = CartPendulum::new(&rig).unwrap();
    let r: f64 = a[2].parse().unwrap();
    let k: usize = a[3].parse().unwrap();
    let t0: f64 = a[4].parse().unwrap();
    let scheme = if a.len() > 5 && a[5] == "trap" {
        Scheme::Trapezoidal
    } else {
        Scheme::HermiteSimpson
    };
    let (xa, xb) = boundary_states(&Equilibrium::hanging(n), &Equilibrium::upright(n), &[1]);
    let tb: (f64, f64) = if std::env::var("FIXT").is_ok() {
        (t0, t0)
    } else {
        (0.2, 15.0)
    };
    let mut tr = Transcription::new(model, scheme, k, xa.clone(), xb.clone(), rig.limits, r, tb);
    if std::env::var("EXACT").is_ok() {
        tr.set_exact_hessian(true);
    }
    let z0 = tr.pack(t0, |tau| {
        let pi = std::f64::consts::PI;
        let s = 0.5 * (1.0 - (pi * tau).cos());
        let mut x = vec![0.0; xa.len()];
        for i in 0..n {
            x[1 + i] = xa[1 + i] + (xb[1 + i] - xa[1 + i]) * s;
            x[n + 2 + i] = (xb[1 + i] - xa[1 + i]) * 0.5 * pi * (pi * tau).sin() / t0;
        }
        (x, 0.0)
    });
    let t = std::time::Instant::now();
    let rho: f64 = std::env::var("RHO")
        .ok()
        .map(|v| v.parse().unwrap())
        .unwrap_or(1e3);
    let res = solve(
        &tr,
        &z0,
        None,
        &SqpOptions {
            max_iter: std::env::var("MAXIT")
                .ok()
                .map(|v| v.parse().unwrap())
                .unwrap_or(100),
            augmented_rho: rho,
            ..Default::default()
        },
    );
    for (i, h) in res.history.iter().enumerate() {
        println!(
            "{i:3} f={:.6} pr={:.2e} du={:.2e} a={:.3} |p|={:.2e} nu={:.1e} qp={} el={} ex={} d={:.1e}",
            h.objective,
            h.primal,
            h.dual,
            h.step,
            h.step_norm,
            h.penalty,
            h.qp_iterations,
            h.elastic,
            h.exact,
            h.delta
        );
    }
    println!(
        "{:?} T={} {:.3}s",
        res.status,
        res.z[tr.idx_t()],
        t.elapsed().as_secs_f64()
    );
    if std::env::var("RESOLVE").is_ok() {
        for rho in [1e1, 1e3] {
            eprintln!("rho {rho}");
            let r2 = solve(
                &tr,
                &res.z,
                Some(&res.lambda),
                &SqpOptions {
                    max_iter: 15,
                    augmented_rho: rho,
                    tol_dual: 1e-12,
                    ..Default::default()
                },
            );
            for (i, h) in r2.history.iter().enumerate() {
                eprintln!(
                    "{i:3} f={:.9} pr={:.2e} du={:.2e} a={:.3} |p|={:.2e} ex={}",
                    h.objective, h.primal, h.dual, h.step, h.step_norm, h.exact
                );
            }
            eprintln!("T = {}", r2.z[tr.idx_t()]);
        }
    }
}
#[allow(dead_code)]
fn _unused() {}
