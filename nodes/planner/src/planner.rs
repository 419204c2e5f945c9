//! The transition planner: boundary states, initial guesses and the global strategy
//! around the SQP (multi-start over swing directions and durations, homotopy in R, mesh
//! refinement from a coarse grid).
//!
//! # Target angles
//!
//! Equilibrium states use relative angles in {0, −π} ([`Equilibrium::relative_angles`]).
//! A link whose relative angle changes by ±π between start and target can turn either
//! way; the two choices are different optimal control problems. By the mirror symmetry
//! of the rig (y → −y, θ → −θ) reversing *all* turns gives the same cost, so the first
//! turning link always turns by +π and the others are tried both ways (2^(c−1) direction
//! patterns for c turning links). A link whose relative angle does not change ends where
//! it started (no full revolutions). The target state keeps y = 0, at rest, ∫y = 0.
//!
//! # Strategy (deterministic for a given seed)
//!
//! For every direction pattern and every duration guess in
//! [`PlanRequest::duration_guesses`] (plus seeded random perturbations of the guess):
//!
//! 1. solve on a coarse grid ([`PlanRequest::coarse_intervals`]) with
//!    R₀ = max(R, [`PlanRequest::homotopy_r`]) from a smooth-interpolation guess;
//! 2. if R < R₀, continue in R (R₀ → R₀/10 → … → R, each warm-started);
//! 3. keep the converged coarse solution of lowest cost, interpolate it onto the fine grid
//!    ([`PlanRequest::intervals`]) and solve again (mesh refinement).
//!
//! The result names the start (pattern, guess) that won and lists every start's outcome.

use pendulum_model::{CartLimits, CartPendulum, Equilibrium, Rig, SplitMix64};
use serde::{Deserialize, Serialize};

use nalgebra::DVector;
use pendulum_model::{dopri5, Dopri5Options};

use crate::collocation::{Scheme, Transcription};
use crate::sqp::{self, Globalisation, Nlp, SqpOptions, SqpResult, SqpStatus};

/// Errors before any optimisation runs (bad requests and rigs). A solver that does not
/// converge is not an error: see [`SqpStatus`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The model rejected the rig.
    #[error("rig rejected: {0}")]
    Model(#[from] pendulum_model::ModelError),
    /// The link mass matrix is singular or too ill-conditioned to plan with.
    #[error("rig rejected: the link mass matrix is numerically singular (condition number {condition:.3e} at θ = {theta:?}); check the masses and inertias")]
    SingularMassMatrix {
        /// Condition number found.
        condition: f64,
        /// Relative angles where it was found \[rad\].
        theta: Vec<f64>,
    },
    /// The request is malformed (message names the field).
    #[error("bad plan request: {0}")]
    BadRequest(String),
}

/// What to plan. Units SI; see the field docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRequest {
    /// Start equilibrium, e.g. `down-down-down`.
    pub from: String,
    /// Target equilibrium, e.g. `up-up-up`.
    pub to: String,
    /// Input weight R of the objective ∫(1 + R u²) dt (R = 0: minimum time) [s^4/m^2].
    pub r_weight: f64,
    /// Collocation scheme.
    pub scheme: Scheme,
    /// Intervals of the final grid.
    pub intervals: usize,
    /// Cart limits |y| [m], |ẏ| [m/s], |u| [m/s^2].
    pub limits: CartLimits,
    /// Bounds on the duration T \[s\].
    pub t_bounds: (f64, f64),
    /// Intervals of the coarse grid of the multi-start stage.
    pub coarse_intervals: usize,
    /// Duration guesses of the multi-start \[s\].
    pub duration_guesses: Vec<f64>,
    /// Extra randomly perturbed starts per (pattern, guess).
    pub random_starts: usize,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Smallest R of the coarse stage (homotopy start) [s^4/m^2].
    pub homotopy_r: f64,
    /// Only the given direction pattern (+1/−1 per link that turns, first is +1), if set.
    pub directions: Option<Vec<i8>>,
    /// Iteration limit of each SQP run.
    pub max_iter: usize,
    /// Mesh refinement: largest accepted local error of an interval (see
    /// [`local_errors`]; 0 switches refinement off).
    #[serde(default = "default_mesh_tolerance")]
    pub mesh_tolerance: f64,
    /// Mesh refinement: most refinement rounds after the fine solve.
    #[serde(default = "default_max_refinements")]
    pub max_refinements: usize,
    /// Mesh refinement: most intervals of a refined mesh.
    #[serde(default = "default_max_intervals")]
    pub max_intervals: usize,
    /// Bound on every joint rate |θ̇_i| [rad/s] (None: free).
    #[serde(default)]
    pub max_joint_rate: Option<f64>,
    /// Accuracy rounds: most extra refinements of a converged plan that its caller's check
    /// (the re-simulation of [`crate::plan::make_plan`]) rejects, each with the tolerance
    /// tightened to a tenth of the mesh's largest local error (0: no such rounds).
    #[serde(default = "default_accuracy_rounds")]
    pub accuracy_rounds: usize,
    /// Step acceptance of the SQP line search (filter by default).
    #[serde(default)]
    pub globalisation: Globalisation,
}

/// Joint-rate bound [rad/s] the planner node and `pendulum plan` use by default. Without
/// it the triple swing-up's optimum "whips" links at up to 48 rad/s inside single
/// intervals (local errors up to 0.8 at 100 intervals) and the 2-DOF controller
/// cannot track the plan even on the exact model; with 20 rad/s the local error is 0.05
/// and the tracking error on the exact model stays below 2° (measured, triple swing-up,
/// R = 0.1, 100 intervals).
pub const SWINGUP_MAX_JOINT_RATE: f64 = 20.0;

fn default_mesh_tolerance() -> f64 {
    1e-4
}
/// Off by default: each finer mesh finds a faster swing-up, which the 2-DOF controller
/// balances less often than the plan on the default mesh (docs/planning.md, "Mesh
/// refinement").
fn default_max_refinements() -> usize {
    0
}
fn default_max_intervals() -> usize {
    600
}
/// Rounds of [`PlanRequest::accuracy_rounds`] by default.
fn default_accuracy_rounds() -> usize {
    4
}

impl PlanRequest {
    /// Defaults for a transition on `rig`: R = 0, Hermite–Simpson with 60 intervals,
    /// the rig's limits, T ∈ [0.2, 15] s, coarse grid 30, one duration guess of 2.5 s, no
    /// random starts, seed 1, homotopy from R = 0.1, 1000 SQP iterations per solve, filter
    /// line search; no joint-rate bound; mesh refinement off (0 rounds; tolerance 1e-4, 600 intervals
    /// when switched on).
    pub fn new(rig: &Rig, from: &str, to: &str) -> Self {
        Self {
            from: from.into(),
            to: to.into(),
            r_weight: 0.0,
            scheme: Scheme::HermiteSimpson,
            intervals: 60,
            limits: rig.limits,
            t_bounds: (0.2, 15.0),
            coarse_intervals: 30,
            duration_guesses: vec![2.5],
            random_starts: 0,
            seed: 1,
            homotopy_r: 0.1,
            directions: None,
            max_iter: 1000,
            mesh_tolerance: default_mesh_tolerance(),
            max_refinements: default_max_refinements(),
            max_intervals: default_max_intervals(),
            max_joint_rate: None,
            globalisation: Globalisation::default(),
            accuracy_rounds: default_accuracy_rounds(),
        }
    }
}

/// One start of the multi-start (for the report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartReport {
    /// Direction pattern (+1/−1 per turning link).
    pub directions: Vec<i8>,
    /// Duration guess \[s\].
    pub t_guess: f64,
    /// Random perturbation index (0 = unperturbed).
    pub perturbation: usize,
    /// Outcome on the coarse grid.
    pub status: SqpStatus,
    /// Coarse objective (NaN if not converged).
    pub objective: f64,
    /// Coarse T \[s\].
    pub duration: f64,
    /// SQP iterations over the homotopy.
    pub iterations: usize,
}

/// The solved transition on the collocation grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Status of the final (fine-grid) SQP.
    pub status: SqpStatus,
    /// Duration T \[s\].
    pub duration: f64,
    /// Objective ∫(1 + R u²) dt \[s\].
    pub objective: f64,
    /// ∫u² dt [m²/s³].
    pub input_energy: f64,
    /// Point times \[s\], length P.
    pub times: Vec<f64>,
    /// States at the points (P × (2N+3)).
    pub states: Vec<Vec<f64>>,
    /// Inputs at the points [m/s^2].
    pub inputs: Vec<f64>,
    /// Target state used (angles with the chosen turn directions).
    pub target: Vec<f64>,
    /// Start state.
    pub start: Vec<f64>,
    /// Final residuals and counters of the fine-grid SQP.
    pub primal_residual: f64,
    /// Relative dual residual of the fine-grid SQP.
    pub dual_residual: f64,
    /// Largest bound violation of the solution.
    pub bound_violation: f64,
    /// Fine-grid SQP iterations.
    pub iterations: usize,
    /// All SQP iterations (all starts, homotopy, refinement).
    pub total_iterations: usize,
    /// Interior-point iterations of all clarabel QPs.
    pub qp_iterations: u64,
    /// LDLᵀ solves of the active-set QP method (all starts).
    pub active_set_solves: u64,
    /// Which start won, in words.
    pub chosen: String,
    /// Every start.
    pub starts: Vec<StartReport>,
    /// Scheme and grid of the solution.
    pub scheme: Scheme,
    /// Intervals of the solution grid.
    pub intervals: usize,
    /// The meshes solved after the coarse stage, in order (the last is the result's).
    pub mesh: Vec<MeshRound>,
    /// Largest local error of an interval of the result's mesh ([`local_errors`]; None
    /// if not computed or not finite).
    pub max_local_error: Option<f64>,
}

/// One mesh of the refinement (for the report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeshRound {
    /// Intervals of the mesh.
    pub intervals: usize,
    /// Shortest interval \[s\].
    pub h_min: f64,
    /// Longest interval \[s\].
    pub h_max: f64,
    /// Status of its solve.
    pub status: SqpStatus,
    /// SQP iterations of its solve.
    pub iterations: usize,
    /// T of its solution \[s\].
    pub duration: f64,
    /// Largest local error of its intervals ([`local_errors`]; m, rad; None if its solve
    /// failed or an interval could not be integrated).
    pub max_local_error: Option<f64>,
}

/// Checks the mass matrix at the start and target angles and at a few others:
/// condition number ≤ 1e10, else [`PlanError::SingularMassMatrix`].
pub fn check_mass_matrix(model: &CartPendulum) -> Result<(), PlanError> {
    let n = model.n_links();
    let mut probes: Vec<Vec<f64>> = Equilibrium::all(n)
        .iter()
        .map(|e| e.relative_angles())
        .collect();
    probes.push((0..n).map(|i| 0.7 * (i as f64 + 1.0)).collect());
    for th in probes {
        let m = model.mass_matrix(&th)?;
        let eig = m.symmetric_eigenvalues();
        let (lo, hi) = eig.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &v| {
            (a.min(v), b.max(v.abs()))
        });
        let cond = if lo > 0.0 { hi / lo } else { f64::INFINITY };
        if cond.is_nan() || cond > 1e10 {
            return Err(PlanError::SingularMassMatrix {
                condition: cond,
                theta: th,
            });
        }
    }
    Ok(())
}

/// Start and target states for a direction pattern (see the module docs).
pub fn boundary_states(
    from: &Equilibrium,
    to: &Equilibrium,
    directions: &[i8],
) -> (Vec<f64>, Vec<f64>) {
    let a = from.state();
    let mut b = a.clone();
    let ta = from.relative_angles();
    let tb = to.relative_angles();
    let mut k = 0;
    for i in 0..ta.len() {
        if ta[i] != tb[i] {
            let s = directions.get(k).copied().unwrap_or(1) as f64;
            b[1 + i] = ta[i] + s * std::f64::consts::PI;
            k += 1;
        }
    }
    (a.as_slice().to_vec(), b.as_slice().to_vec())
}

/// Number of links whose relative angle changes.
pub fn turning_links(from: &Equilibrium, to: &Equilibrium) -> usize {
    from.relative_angles()
        .iter()
        .zip(to.relative_angles())
        .filter(|(a, b)| **a != *b)
        .count()
}

/// The direction patterns tried: first turning link +1, the others ±1.
pub fn direction_patterns(turning: usize) -> Vec<Vec<i8>> {
    if turning == 0 {
        return vec![vec![]];
    }
    (0..1usize << (turning - 1))
        .map(|k| {
            let mut d = vec![1i8];
            for i in 0..turning - 1 {
                d.push(if k >> i & 1 == 1 { -1 } else { 1 });
            }
            d
        })
        .collect()
}

/// Smooth initial guess: angles by a cosine blend from start to target (with rates
/// consistent with it), a cart that does not move, u = 0. With `rng`, each link gets a
/// random sinusoidal detour (amplitude up to 1 rad) and the cart a random excursion.
fn initial_guess(tr: &Transcription, t: f64, rng: Option<&mut SplitMix64>) -> Vec<f64> {
    let (a, b) = tr.boundary();
    let (a, b) = (a.to_vec(), b.to_vec());
    let n = tr.model().n_links();
    let (amp, yamp) = match rng {
        Some(r) => (
            (0..n).map(|_| r.uniform_in(-1.0, 1.0)).collect::<Vec<_>>(),
            0.3 * r.uniform_in(-1.0, 1.0) * tr.limits().position,
        ),
        None => (vec![0.0; n], 0.0),
    };
    tr.pack(t, |tau| {
        let pi = std::f64::consts::PI;
        let s = 0.5 * (1.0 - (pi * tau).cos());
        let sd = 0.5 * pi * (pi * tau).sin() / t;
        let bump = (pi * tau).sin().powi(2) * (2.0 * pi * tau).sin();
        let bumpd = (pi
            * (2.0 * (pi * tau).sin() * (pi * tau).cos() * (2.0 * pi * tau).sin()
                + 2.0 * (pi * tau).sin().powi(2) * (2.0 * pi * tau).cos()))
            / t;
        let mut x = vec![0.0; a.len()];
        for i in 0..n {
            x[1 + i] = a[1 + i] + (b[1 + i] - a[1 + i]) * s + amp[i] * bump;
            x[n + 2 + i] = (b[1 + i] - a[1 + i]) * sd + amp[i] * bumpd;
        }
        x[0] = yamp * (pi * tau).sin().powi(2);
        x[n + 1] = yamp * 2.0 * pi * (pi * tau).sin() * (pi * tau).cos() / t;
        (x, 0.0)
    })
}

/// Interpolates a solution of `from` onto the grid of `to` (same T), as the scheme of
/// `from` interpolates it ([`Scheme::state_into`], [`Scheme::input_at`]), for mesh
/// refinement. Both meshes may be non-uniform.
pub fn interpolate(from: &Transcription, z: &[f64], to: &Transcription) -> Vec<f64> {
    let (xs, us) = from.unpack(z);
    let t = z[from.idx_t()];
    let times: Vec<f64> = (0..from.points()).map(|j| from.tau(j) * t).collect();
    let derivs = point_derivatives(from.model(), &xs, &us);
    let scheme = from.scheme();
    let nx = from.state_dim();
    to.pack(t, |tau| {
        let mut x = vec![0.0; nx];
        scheme.state_into(&times, &xs, &derivs, tau * t, &mut x);
        (x, scheme.input_at(&times, &us, tau * t))
    })
}

/// f(x_j, u_j) at every point (NaN rows where the model refuses the state).
fn point_derivatives(model: &CartPendulum, xs: &[Vec<f64>], us: &[f64]) -> Vec<Vec<f64>> {
    xs.iter()
        .zip(us)
        .map(|(x, &u)| {
            let mut f = vec![0.0; x.len()];
            if model.derivative_into(x, u, &mut f).is_err() {
                f.iter_mut().for_each(|v| *v = f64::NAN);
            }
            f
        })
        .collect()
}

/// Time scale \[s\] by which rate errors are weighted against position errors in
/// [`local_errors`]: an error of 1 rad/s counts as 0.1 rad.
pub const RATE_ERROR_WEIGHT: f64 = 0.1;

/// Local error of every interval of a solution (length K): the state at the interval's
/// end knot minus the state reached by integrating the dynamics from its start knot with
/// the scheme's input interpolant (Dormand–Prince, rtol 1e-10), as
/// `max(|δy|, |δθ_i|, |δ∫y|, 0.1 s·|δẏ|, 0.1 s·|δθ̇_i|)` (m, rad). This is the error the
/// transcription makes in one interval; the re-simulation of the whole plan compounds it
/// by the open-loop instability. An interval the integrator cannot cross counts as ∞.
pub fn local_errors(tr: &Transcription, z: &[f64]) -> Vec<f64> {
    let (xs, us) = tr.unpack(z);
    let t = z[tr.idx_t()];
    let times: Vec<f64> = (0..tr.points()).map(|j| tr.tau(j) * t).collect();
    let scheme = tr.scheme();
    let step = scheme.step();
    let n = tr.model().n_links();
    let opts = Dopri5Options {
        rtol: 1e-10,
        atol: 1e-12,
        ..Default::default()
    };
    (0..tr.intervals())
        .map(|k| {
            let (a, b) = (k * step, k * step + step);
            let x0 = DVector::from_column_slice(&xs[a]);
            let u = |tt: f64| scheme.input_at(&times, &us, tt);
            match dopri5(
                |tt, x: &DVector<f64>| tr.model().derivative(x, u(tt)),
                times[a],
                &x0,
                times[b],
                &opts,
            ) {
                Ok((x1, _)) => (0..x1.len())
                    .map(|i| {
                        let d = (x1[i] - xs[b][i]).abs();
                        let rate = i > n && i <= 2 * n + 1;
                        if rate {
                            RATE_ERROR_WEIGHT * d
                        } else {
                            d
                        }
                    })
                    .fold(0.0, f64::max),
                Err(_) => f64::INFINITY,
            }
        })
        .map(|e| if e.is_nan() { f64::INFINITY } else { e })
        .collect()
}

/// The refined mesh fractions: every interval whose local error e exceeds `tol` is cut
/// into ⌈(e/tol)^(1/4)⌉ (at most 8) equal parts (the Hermite–Simpson local error falls
/// as h⁵ for smooth solutions, h⁴ is the cautious assumption); the others are kept.
pub fn refine_mesh(fractions: &[f64], errors: &[f64], tol: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(fractions.len() * 2);
    for (&f, &e) in fractions.iter().zip(errors) {
        let parts = if e > tol {
            let r = if e.is_finite() {
                (e / tol).powf(0.25)
            } else {
                8.0
            };
            (r.ceil() as usize).clamp(2, 8)
        } else {
            1
        };
        out.extend(std::iter::repeat_n(f / parts as f64, parts));
    }
    out
}

fn sqp_options(req: &PlanRequest) -> SqpOptions {
    SqpOptions {
        max_iter: req.max_iter,
        globalisation: req.globalisation,
        ..SqpOptions::default()
    }
}

/// Runs the homotopy in R on one transcription family from `z0`; returns the final
/// transcription, result and total iterations.
fn solve_homotopy(
    make: &dyn Fn(f64) -> Transcription,
    r_target: f64,
    r_start: f64,
    z0: Vec<f64>,
    opts: &SqpOptions,
) -> (Transcription, SqpResult, usize) {
    let mut r = r_start.max(r_target);
    let mut z = z0;
    let mut lam: Option<Vec<f64>> = None;
    let mut total = 0;
    let (mut qp, mut eqp) = (0, 0);
    loop {
        let tr = make(r);
        let mut res = sqp::solve(&tr, &z, lam.as_deref(), opts);
        total += res.iterations;
        qp += res.qp_iterations;
        eqp += res.active_set_solves;
        if !res.status.converged() || r <= r_target {
            // the QP counters of the returned result cover every homotopy step
            res.qp_iterations = qp;
            res.active_set_solves = eqp;
            return (tr, res, total);
        }
        z = res.z.clone();
        lam = Some(res.lambda.clone());
        r = if r / 10.0 < r_target.max(1e-4) {
            r_target
        } else {
            r / 10.0
        };
    }
}

/// Plans the transition `req` on `model` with the strategy of the module docs.
pub fn plan(model: &CartPendulum, req: &PlanRequest) -> Result<Solution, PlanError> {
    plan_checked(model, req, &mut |_| true)
}

/// [`plan`], and while `accept` rejects the converged solution (e.g. its re-simulation
/// fails), up to [`PlanRequest::accuracy_rounds`] further mesh refinements, each cutting the
/// intervals whose local error exceeds a tenth of the largest (within
/// [`PlanRequest::max_intervals`]). Returns the last solution that converged; `accept` sees
/// every converged one.
pub fn plan_checked(
    model: &CartPendulum,
    req: &PlanRequest,
    accept: &mut dyn FnMut(&Solution) -> bool,
) -> Result<Solution, PlanError> {
    let n = model.n_links();
    let from = Equilibrium::parse_for(&req.from, n)?;
    let to = Equilibrium::parse_for(&req.to, n)?;
    if from == to {
        return Err(PlanError::BadRequest(format!(
            "from and to are the same equilibrium ({from})"
        )));
    }
    if !(req.r_weight >= 0.0 && req.r_weight.is_finite()) {
        return Err(PlanError::BadRequest(format!(
            "r_weight = {}: must be finite and >= 0",
            req.r_weight
        )));
    }
    if req.intervals < 2 || req.coarse_intervals < 2 {
        return Err(PlanError::BadRequest("intervals must be >= 2".into()));
    }
    if !(req.t_bounds.0 > 0.0 && req.t_bounds.1 > req.t_bounds.0 && req.t_bounds.1.is_finite()) {
        return Err(PlanError::BadRequest(format!(
            "t_bounds = {:?}: need 0 < min < max < inf",
            req.t_bounds
        )));
    }
    for (name, v) in [
        ("limits.position", req.limits.position),
        ("limits.velocity", req.limits.velocity),
        ("limits.acceleration", req.limits.acceleration),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(PlanError::BadRequest(format!("{name} = {v}: must be > 0")));
        }
    }
    if req.duration_guesses.is_empty() {
        return Err(PlanError::BadRequest("duration_guesses is empty".into()));
    }
    check_mass_matrix(model)?;
    let opts = sqp_options(req);
    let patterns = match &req.directions {
        Some(d) => vec![d.clone()],
        None => direction_patterns(turning_links(&from, &to)),
    };
    let mut rng = SplitMix64::new(req.seed);
    let mut starts = Vec::new();
    let mut best: Option<(usize, Transcription, SqpResult, Vec<i8>)> = None;
    let mut total_iter = 0usize;
    let mut qp_iter = 0u64;
    let mut eqp_iter = 0u64;
    let mut last_failure: Option<SqpResult> = None;
    for dirs in &patterns {
        let (xa, xb) = boundary_states(&from, &to, dirs);
        let make = |k: usize, r: f64| {
            let mut tr = Transcription::new(
                model.clone(),
                req.scheme,
                k,
                xa.clone(),
                xb.clone(),
                req.limits,
                r,
                req.t_bounds,
            );
            tr.set_rate_limit(req.max_joint_rate);
            tr
        };
        for &tg in &req.duration_guesses {
            for pert in 0..=req.random_starts {
                let tr0 = make(req.coarse_intervals, req.r_weight);
                let z0 = if pert == 0 {
                    initial_guess(&tr0, tg, None)
                } else {
                    initial_guess(&tr0, tg, Some(&mut rng))
                };
                let mk = |r: f64| make(req.coarse_intervals, r);
                let (tr, res, it) = solve_homotopy(&mk, req.r_weight, req.homotopy_r, z0, &opts);
                total_iter += it;
                qp_iter += res.qp_iterations;
                eqp_iter += res.active_set_solves;
                let ok = res.status.converged();
                starts.push(StartReport {
                    directions: dirs.clone(),
                    t_guess: tg,
                    perturbation: pert,
                    status: res.status.clone(),
                    objective: if ok { res.objective } else { f64::NAN },
                    duration: res.z[tr.idx_t()],
                    iterations: it,
                });
                if ok {
                    if best.as_ref().is_none_or(|b| res.objective < b.2.objective) {
                        best = Some((starts.len() - 1, tr, res, dirs.clone()));
                    }
                } else if last_failure.is_none()
                    || matches!(res.status, SqpStatus::Infeasible { .. })
                {
                    last_failure = Some(res);
                }
            }
        }
    }
    let Some((idx, coarse_tr, coarse, dirs)) = best else {
        // Nothing converged: report the most telling failure on the coarse grid.
        let res = last_failure.expect("at least one start ran");
        let (xa, xb) = boundary_states(&from, &to, &patterns[0]);
        let tr = Transcription::new(
            model.clone(),
            req.scheme,
            req.coarse_intervals,
            xa,
            xb,
            req.limits,
            req.r_weight,
            req.t_bounds,
        );
        return Ok(solution_from(
            &tr,
            &res,
            total_iter,
            (qp_iter, eqp_iter),
            "no start converged".into(),
            starts,
        ));
    };
    let (xa, xb) = boundary_states(&from, &to, &dirs);
    let mut fine = Transcription::new(
        model.clone(),
        req.scheme,
        req.intervals,
        xa,
        xb,
        req.limits,
        req.r_weight,
        req.t_bounds,
    );
    fine.set_rate_limit(req.max_joint_rate);
    let (mut final_tr, mut final_res) = if req.intervals == req.coarse_intervals {
        (coarse_tr, coarse)
    } else {
        let z0 = interpolate(&coarse_tr, &coarse.z, &fine);
        let res = sqp::solve(&fine, &z0, None, &opts);
        total_iter += res.iterations;
        qp_iter += res.qp_iterations;
        eqp_iter += res.active_set_solves;
        (fine, res)
    };
    // Mesh refinement: cut the intervals whose local error is too large and solve again,
    // warm-started from the interpolated solution, until every interval is accurate, the
    // rounds or intervals run out, or a solve fails (then the last good mesh is kept).
    let mut errors = local_errors(&final_tr, &final_res.z);
    let mut mesh = vec![mesh_round(&final_tr, &final_res, &errors)];
    let mut round = 0;
    let mut accuracy_round = 0;
    let chosen = {
        let s = &starts[idx];
        format!(
            "lowest coarse-grid cost of {} starts: directions {:?}, T guess {} s, perturbation {} (coarse T = {:.4} s, cost {:.5})",
            starts.len(),
            s.directions,
            s.t_guess,
            s.perturbation,
            s.duration,
            s.objective
        )
    };
    let finish =
        |tr: &Transcription, res: &SqpResult, errors: &[f64], mesh: &[MeshRound], it, qp| {
            let mut sol = solution_from(tr, res, it, qp, chosen.clone(), starts.clone());
            sol.max_local_error = max_finite(errors);
            sol.mesh = mesh.to_vec();
            sol
        };
    loop {
        if !final_res.status.converged() {
            break;
        }
        let worst = errors.iter().fold(0.0, |a: f64, &b| a.max(b));
        let tol = if req.mesh_tolerance > 0.0
            && round < req.max_refinements
            && worst > req.mesh_tolerance
        {
            round += 1;
            req.mesh_tolerance
        } else if accuracy_round < req.accuracy_rounds
            && worst.is_finite()
            && worst > 0.0
            && !accept(&finish(
                &final_tr,
                &final_res,
                &errors,
                &mesh,
                total_iter,
                (qp_iter, eqp_iter),
            ))
        {
            accuracy_round += 1;
            worst / 10.0
        } else {
            break;
        };
        let fr = refine_mesh(final_tr.fractions(), &errors, tol);
        if fr.len() > req.max_intervals {
            break;
        }
        let (xa, xb) = final_tr.boundary();
        let mut tr = Transcription::with_mesh(
            model.clone(),
            req.scheme,
            &fr,
            xa.to_vec(),
            xb.to_vec(),
            req.limits,
            req.r_weight,
            req.t_bounds,
        );
        tr.set_rate_limit(req.max_joint_rate);
        let z0 = interpolate(&final_tr, &final_res.z, &tr);
        let res = sqp::solve(&tr, &z0, None, &opts);
        total_iter += res.iterations;
        qp_iter += res.qp_iterations;
        eqp_iter += res.active_set_solves;
        let e = if res.status.converged() {
            local_errors(&tr, &res.z)
        } else {
            vec![f64::INFINITY; tr.intervals()]
        };
        mesh.push(mesh_round(&tr, &res, &e));
        if !res.status.converged() {
            break;
        }
        (final_tr, final_res, errors) = (tr, res, e);
    }
    Ok(finish(
        &final_tr,
        &final_res,
        &errors,
        &mesh,
        total_iter,
        (qp_iter, eqp_iter),
    ))
}

fn mesh_round(tr: &Transcription, res: &SqpResult, errors: &[f64]) -> MeshRound {
    let t = res.z[tr.idx_t()];
    let fr = tr.fractions();
    MeshRound {
        intervals: tr.intervals(),
        h_min: fr.iter().fold(f64::INFINITY, |a, &b| a.min(b)) * t,
        h_max: fr.iter().fold(0.0, |a: f64, &b| a.max(b)) * t,
        status: res.status.clone(),
        iterations: res.iterations,
        duration: t,
        max_local_error: max_finite(errors),
    }
}

/// The largest entry, if every entry is finite.
fn max_finite(v: &[f64]) -> Option<f64> {
    v.iter()
        .all(|e| e.is_finite())
        .then(|| v.iter().fold(0.0, |a: f64, &b| a.max(b)))
}

fn solution_from(
    tr: &Transcription,
    res: &SqpResult,
    total_iter: usize,
    (qp_iter, eqp_iter): (u64, u64),
    chosen: String,
    starts: Vec<StartReport>,
) -> Solution {
    let t = res.z[tr.idx_t()];
    let (states, inputs) = tr.unpack(&res.z);
    let (a, b) = tr.boundary();
    Solution {
        status: res.status.clone(),
        duration: t,
        objective: tr.objective(&res.z),
        input_energy: tr.input_energy(&res.z),
        times: (0..tr.points()).map(|j| tr.tau(j) * t).collect(),
        states,
        inputs,
        target: b.to_vec(),
        start: a.to_vec(),
        primal_residual: res.primal_residual,
        dual_residual: res.dual_residual,
        bound_violation: res.bound_violation,
        iterations: res.iterations,
        total_iterations: total_iter,
        qp_iterations: qp_iter,
        active_set_solves: eqp_iter,
        chosen,
        starts,
        scheme: tr.scheme(),
        intervals: tr.intervals(),
        mesh: Vec::new(),
        max_local_error: None,
    }
}
