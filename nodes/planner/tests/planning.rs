//! End-to-end planning on small problems, each checked through an independent path:
//! the plan is re-simulated with the adaptive integrator (not the collocation
//! equations), the gains come from a backward Riccati integration whose terminal value
//! is the CARE solution, and bad inputs come back as typed errors or statuses.

#![allow(clippy::needless_range_loop)] // index-heavy numerical checks

use pendulum_model::{rig::builtin, CartPendulum, Rig};
use pendulum_planner::collocation::Scheme;
use pendulum_planner::plan::{cache_key, make_plan, to_msg};
use pendulum_planner::planner::{plan, PlanError, PlanRequest};
use pendulum_planner::sqp::SqpStatus;
use pendulum_planner::tvlqr::LqWeights;
use pendulum_planner::verify::{input_at, VerifyOptions};

fn single() -> (Rig, PlanRequest) {
    let rig = Rig::from_yaml_str(builtin::SINGLE).unwrap();
    let mut req = PlanRequest::new(&rig, "down", "up");
    req.r_weight = 0.1;
    req.intervals = 30;
    req.coarse_intervals = 30;
    req.duration_guesses = vec![1.5];
    (rig, req)
}

#[test]
fn single_swing_up_converges_and_resimulates() {
    let (rig, req) = single();
    let p = make_plan(
        builtin::SINGLE,
        &rig,
        &req,
        &VerifyOptions {
            window: 0.5,
            tolerance: 1e-2,
        },
        &LqWeights::default_for(1),
    )
    .unwrap();
    println!(
        "single R=0.1 K=30: {:?} T={:.5} s, int u^2 {:.3}, iterations {}, resim err (0.5 s) {:.2e}, P min eig {:.3e}",
        p.status,
        p.duration,
        p.input_energy,
        p.total_iterations,
        p.verification.as_ref().unwrap().max_error_in_window,
        p.gains.as_ref().unwrap().p_min_eigenvalue
    );
    assert!(p.status.converged(), "{:?}", p.status);
    assert!(p.primal_residual <= 1e-8 && p.bound_violation <= 1e-9);
    // every bound holds at the points
    for (x, u) in p.states.iter().zip(&p.inputs) {
        assert!(x[0].abs() <= 0.5 + 1e-9 && x[2].abs() <= 2.0 + 1e-9 && u.abs() <= 30.0 + 1e-9);
    }
    // boundary states exactly as requested (θ1 from −π to 0, at rest, ∫y = 0)
    let last = p.states.last().unwrap();
    assert!(last.iter().all(|v| v.abs() < 1e-12), "{last:?}");
    assert!((p.states[0][1] + std::f64::consts::PI).abs() < 1e-12);
    let v = p.verification.as_ref().unwrap();
    // Re-simulation by DOPRI5 agrees with the collocation states early on (30 HS
    // intervals; the error is the discretisation error, then instability amplifies it).
    assert!(v.max_error_in_window < 1e-2, "{}", v.max_error_in_window);
    let g = p.gains.as_ref().unwrap();
    assert!(g.positive_definite && g.k.len() == p.times.len());
    // K(T) equals the CARE gain at the target within the Riccati integration tolerance.
    let kt = g.k.last().unwrap();
    for (a, b) in kt.iter().zip(&g.k_final) {
        assert!(
            (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
            "{kt:?} vs {:?}",
            g.k_final
        );
    }
    // message form: flattened arrays with the stated dimensions
    let m = to_msg(&p, Default::default());
    assert_eq!(m.states.len(), m.times.len() * m.state_dim as usize);
    assert_eq!(m.gains.len(), m.times.len() * m.state_dim as usize);
}

/// Minimum time (R = 0) on the single and double rigs: the input has no weight, the
/// optimum is bang-bang. Checked: converged with the constraints to 1e-6 and the bounds
/// exact; faster than the R = 0.1 plan of the same problem (which is feasible for it, so a
/// minimum-time answer slower than it would be no minimum); the input rides its bound;
/// and the closed-loop re-simulation with the plan's gains stays on the plan (the
/// open-loop replay of a bang-bang input through the scheme's interpolation is not the
/// check here: the interpolant leaves the bound between the knots).
#[test]
fn minimum_time_swing_ups_converge() {
    for (yaml, from, to, guess, links) in [
        (builtin::SINGLE, "down", "up", 1.5, 1),
        (builtin::DOUBLE, "down-down", "up-up", 1.5, 2),
    ] {
        let rig = Rig::from_yaml_str(yaml).unwrap();
        let mut req = PlanRequest::new(&rig, from, to);
        req.intervals = 30;
        req.coarse_intervals = 30;
        req.duration_guesses = vec![guess];
        // the planner's default tolerance (0.05 in the first 0.5 s)
        let verify = VerifyOptions::default();
        let weights = LqWeights::default_for(links);
        req.r_weight = 0.0;
        let fast = make_plan(yaml, &rig, &req, &verify, &weights).unwrap();
        req.r_weight = 0.1;
        let smooth = make_plan(yaml, &rig, &req, &verify, &weights).unwrap();
        println!(
            "{}: R = 0 {} T = {:.4} s ({} iterations), R = 0.1 T = {:.4} s; closed loop {:?}",
            rig.name,
            fast.status,
            fast.duration,
            fast.total_iterations,
            smooth.duration,
            fast.closed_loop.as_ref().map(|c| c.max_error)
        );
        assert_eq!(fast.status, SqpStatus::Converged, "{}", rig.name);
        assert!(smooth.status.converged(), "{}: {}", rig.name, smooth.status);
        assert!(fast.primal_residual <= 1e-6 && fast.bound_violation <= 1e-9);
        assert!(fast.duration < 0.9 * smooth.duration, "{}", rig.name);
        assert!(
            (fast.max_abs_input - 30.0).abs() < 1e-6,
            "{}",
            fast.max_abs_input
        );
        let cl = fast.closed_loop.as_ref().expect("closed-loop check ran");
        assert!(cl.accurate, "{}: closed loop {}", rig.name, cl.max_error);
    }
}

#[test]
fn deterministic_for_the_same_seed() {
    let (rig, mut req) = single();
    req.max_iter = 40;
    let model = CartPendulum::new(&rig).unwrap();
    let a = plan(&model, &req).unwrap();
    let b = plan(&model, &req).unwrap();
    assert_eq!(a.states, b.states);
    assert_eq!(a.inputs, b.inputs);
}

#[test]
fn tight_acceleration_limit_is_infeasible_and_named() {
    let (rig, mut req) = single();
    req.limits.acceleration = 1.0;
    req.r_weight = 0.1;
    req.t_bounds = (0.2, 3.0);
    let model = CartPendulum::new(&rig).unwrap();
    let s = plan(&model, &req).unwrap();
    println!(
        "|u| <= 1: {:?} after {} iterations",
        s.status, s.total_iterations
    );
    match &s.status {
        SqpStatus::Infeasible { constraint, .. } => {
            assert!(
                constraint.contains("|u|") || constraint.contains("T <="),
                "{constraint}"
            )
        }
        other => panic!("expected Infeasible, got {other:?}"),
    }
}

#[test]
fn singular_mass_matrix_is_rejected() {
    let mut rig = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    // a top link of negligible mass and inertia: M_θ is singular to working precision
    rig.links[1].mass = 1e-30;
    rig.links[1].inertia = 1e-30;
    let model = CartPendulum::new(&rig).unwrap();
    let req = PlanRequest::new(&rig, "down-down", "up-up");
    match plan(&model, &req) {
        Err(e @ PlanError::SingularMassMatrix { .. }) => {
            assert!(e.to_string().contains("singular"), "{e}")
        }
        other => panic!("expected SingularMassMatrix, got {other:?}"),
    }
}

#[test]
fn bad_requests_are_errors() {
    let (rig, req) = single();
    let model = CartPendulum::new(&rig).unwrap();
    let mut r = req.clone();
    r.to = "down".into();
    assert!(matches!(plan(&model, &r), Err(PlanError::BadRequest(_))));
    let mut r = req.clone();
    r.to = "up-up".into();
    assert!(matches!(plan(&model, &r), Err(PlanError::Model(_))));
    let mut r = req;
    r.r_weight = f64::NAN;
    assert!(matches!(plan(&model, &r), Err(PlanError::BadRequest(_))));
}

#[test]
fn input_interpolation_matches_the_schemes() {
    let t = [0.0, 0.5, 1.0];
    let u = [1.0, 3.0, 2.0];
    // quadratic through the three points
    assert!((input_at(Scheme::HermiteSimpson, &t, &u, 0.5) - 3.0).abs() < 1e-15);
    let q = |s: f64| {
        1.0 * 2.0 * (s - 0.5) * (s - 1.0) - 3.0 * 4.0 * s * (s - 1.0) + 2.0 * 2.0 * s * (s - 0.5)
    };
    assert!((input_at(Scheme::HermiteSimpson, &t, &u, 0.25) - q(0.25)).abs() < 1e-15);
    assert!((input_at(Scheme::Trapezoidal, &t, &u, 0.25) - 2.0).abs() < 1e-15);
}

#[test]
fn cache_key_depends_on_rig_and_problem() {
    let (_, req) = single();
    let w = LqWeights::default_for(1);
    let k = cache_key(builtin::SINGLE, &req, &w);
    assert_eq!(k, cache_key(builtin::SINGLE, &req, &w));
    assert_ne!(k, cache_key(builtin::DOUBLE, &req, &w));
    let mut r2 = req.clone();
    r2.r_weight = 0.2;
    assert_ne!(k, cache_key(builtin::SINGLE, &r2, &w));
}

/// The closed-loop re-simulation with the plan's own gains, on a transition that starts at
/// the unstable upright equilibrium (single pendulum, up → down; for the triple's
/// up-up-up → up-up-down the open-loop error in 0.5 s is 0.35 and this check's 0.034, see
/// the issue notes): it passes on the plan (errors of the order of the collocation error)
/// and fails when u* is spoiled by 2 m/s² for 0.1 s in the middle.
#[test]
fn closed_loop_check_verifies_plans_from_an_unstable_start() {
    use pendulum_planner::verify::resimulate_closed_loop;
    let rig = Rig::from_yaml_str(builtin::SINGLE).unwrap();
    let mut req = PlanRequest::new(&rig, "up", "down");
    req.r_weight = 0.1;
    req.intervals = 30;
    req.coarse_intervals = 30;
    req.duration_guesses = vec![1.5];
    let vopts = VerifyOptions::default();
    let p = make_plan(
        builtin::SINGLE,
        &rig,
        &req,
        &vopts,
        &LqWeights::default_for(1),
    )
    .unwrap();
    assert!(p.status.converged(), "{:?}", p.status);
    let ol = p.verification.as_ref().unwrap();
    let cl = p
        .closed_loop
        .as_ref()
        .expect("closed-loop check with gains");
    println!(
        "single up->down: T = {:.3} s, open-loop error in 0.5 s {:.2e}, closed-loop max {:.2e}",
        p.duration, ol.max_error_in_window, cl.max_error
    );
    assert!(cl.accurate && cl.max_error < 0.01, "{}", cl.max_error);
    assert!(p.verified() && p.usable());

    let model = CartPendulum::new(&rig).unwrap();
    let mut bad = p.inputs.clone();
    let mid = p.duration / 2.0;
    for (u, &t) in bad.iter_mut().zip(&p.times) {
        if (t - mid).abs() < 0.05 {
            *u += 2.0;
        }
    }
    let k = &p.gains.as_ref().unwrap().k;
    let spoiled =
        resimulate_closed_loop(&model, p.scheme, &p.times, &p.states, &bad, k, 0.01).unwrap();
    println!("spoiled u*: closed-loop max {:.2e}", spoiled.max_error);
    assert!(spoiled.max_error > 10.0 * cl.max_error && !spoiled.accurate);
}

/// Every interval above the tolerance is cut into ⌈(e/tol)^(1/4)⌉ parts (2 to 8), the
/// others are kept; the fractions still sum to 1.
#[test]
fn refine_mesh_cuts_only_the_inaccurate_intervals() {
    use pendulum_planner::planner::refine_mesh;
    let fr = refine_mesh(&[0.25; 4], &[1e-5, 1e-2, 1e-4, f64::INFINITY], 1e-4);
    // 1e-2/1e-4 = 100: 100^(1/4) = 3.16 → 4 parts; at the tolerance: kept; ∞: 8 parts
    let mut want = vec![0.25];
    want.extend([0.0625; 4]);
    want.push(0.25);
    want.extend([0.03125; 8]);
    assert_eq!(fr, want);
    assert!((fr.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    // barely above: 2 parts, never 1
    assert_eq!(refine_mesh(&[1.0], &[1.0001e-4], 1e-4), vec![0.5, 0.5]);
}

/// Mesh refinement on the single swing-up reaches its tolerance, each round on more
/// intervals, and the refined plan is closer to the adaptive integrator's re-simulation
/// than the plan on the first mesh (an independent check of the local error estimate).
#[test]
fn mesh_refinement_reaches_its_tolerance_and_improves_the_resimulation() {
    let (rig, mut req) = single();
    let verify = VerifyOptions {
        window: 0.5,
        tolerance: 1e-2,
    };
    let weights = LqWeights::default_for(1);
    let coarse = make_plan(builtin::SINGLE, &rig, &req, &verify, &weights).unwrap();
    req.mesh_tolerance = 1e-5;
    req.max_refinements = 10;
    let model = CartPendulum::new(&rig).unwrap();
    let sol = plan(&model, &req).unwrap();
    assert!(sol.status.converged(), "{:?}", sol.status);
    let rounds: Vec<(usize, Option<f64>)> = sol
        .mesh
        .iter()
        .map(|m| (m.intervals, m.max_local_error))
        .collect();
    println!("single R=0.1 from 30 intervals, tolerance 1e-5: {rounds:?}");
    assert!(rounds.len() >= 2, "{rounds:?}");
    assert!(rounds[0].1.unwrap() > 1e-5, "{rounds:?}");
    assert!(rounds.windows(2).all(|w| w[1].0 > w[0].0), "{rounds:?}");
    let last = rounds.last().unwrap();
    assert!(last.1.unwrap() <= 1e-5, "{rounds:?}");
    assert_eq!(sol.max_local_error, last.1);
    let fine = make_plan(builtin::SINGLE, &rig, &req, &verify, &weights).unwrap();
    assert!(fine.status.converged());
    assert_eq!(
        fine.times.len(),
        2 * last.0 + 1,
        "Hermite–Simpson points of the last mesh"
    );
    let (ec, ef) = (
        coarse.verification.as_ref().unwrap().max_error_in_window,
        fine.verification.as_ref().unwrap().max_error_in_window,
    );
    println!("re-simulation error in the first 0.5 s: {ec:.2e} on 30 intervals, {ef:.2e} refined");
    assert!(ef < 0.5 * ec, "refined {ef:.2e} vs {ec:.2e}");
}
