//! A sparse SQP solver for `min f(z) s.t. c(z) = 0, lo ≤ z ≤ hi` with QP sub-problems by
//! an active-set method and by clarabel.
//!
//! Each iteration at z_k with multipliers λ_k (`driver.rs`):
//!
//! 1. f, ∇f, c, the sparse Jacobian J = ∂c/∂z and a positive semi-definite approximation
//!    H of the Lagrangian Hessian `∇²f + Σ λ_i ∇²c_i` (exact and convexified by the
//!    problem, see [`Nlp::derivatives`]) at (z_k, λ_k).
//! 2. QP (`direction.rs`): `min ½pᵀHp + ∇fᵀp  s.t.  c + Jp = 0,  lo − z ≤ p ≤ hi − z`
//!    (fixed variables, lo = hi, are not QP variables). If it is infeasible, the
//!    *elastic* QP (Fletcher's Sℓ1QP, feasibility restoration) is solved instead:
//!    `min ½pᵀHp + ∇fᵀp + ν Σ(s⁺ + s⁻)  s.t.  c + Jp = s⁺ − s⁻,  s± ≥ 0`, with ν raised
//!    (steering) while the linearised infeasibility is not reduced.
//! 3. Convergence test at z_k with the QP multipliers: primal `‖c‖∞ ≤ tol_primal`, dual
//!    `‖∇f + Jᵀλ + μ‖∞ ≤ tol_dual·max(1, ‖λ‖∞)` (μ the bound multipliers), complementarity
//!    `max |μ_i|·dist(z_i, bound) ≤ tol_dual·max(1, ‖λ‖∞)`.
//! 4. Backtracking line search (`search.rs`), by default the filter of Wächter & Biegler
//!    (2006) on (θ = ‖c‖₁, f) with their switching condition ([`Globalisation::Filter`]);
//!    if no step length passes, the Armijo test on the ℓ1 merit `φ = f + ν‖c‖₁` (with the
//!    QP's predicted directional derivative, ν ≥ 1.1‖λ‖∞) is tried on the same direction
//!    ([`Globalisation::Merit`] uses only that). One second-order correction when the
//!    full step is rejected and the constraints are nearly satisfied (Maratos effect). The
//!    filter is the default because the merit test cuts the bang-bang steps of the
//!    minimum-time problems to tiny lengths (docs/planning.md).
//!
//! Exact-Hessian steps (when the problem supplies the exact Hessian): the Hessian is
//! evaluated at least-squares multipliers `λ = argmin ‖∇f + Jᵀλ‖` (active bounds
//! absorbing their residual) rather than the last QP's, which breaks the feedback
//! regularisation → large QP multipliers → larger indefinite Hessian; after a full step
//! at a nearly feasible point the QP's multipliers are kept (Newton's local convergence).
//! Inertia correction as in IPOPT: the smallest δ of the schedule 0, 1e-4·100^k (or last
//! δ/3·8^k) for which the KKT matrix `[H + δI, Jᵀ; J, −εI]` (active bounds as a large
//! diagonal) has inertia (n, m), i.e. the reduced Hessian is positive definite (LDLᵀ by
//! clarabel's QDLDL, `kkt.rs`). The multipliers move with the step,
//! λ ← λ + α(λ_QP − λ). After a step cut below α = 1/16 at a nearly feasible point, δ
//! gets a floor (1e-3, ×10 per further cut, at most 1; ÷10 after each full step), a
//! Levenberg–Marquardt-like trust region for the large bang-bang steps of R = 0. Without
//! an exact Hessian (or if no δ works) the problem's convexified Hessian is used.
//!
//! QP solves: with the exact Hessian each QP is first solved by a primal-dual active-set
//! method (Hintermüller, Ito & Kunisch 2002, `active_set.rs`) warm-started from the last
//! QP's active bounds: one LDLᵀ of the KKT matrix `[H + δI, Jᵀ; J, 0]` per working-set
//! pass (working-set variables fixed at their bounds, QDLDL refactoring the values of one
//! symbolic factorisation, refined against the unregularised matrix). A pass whose added
//! bounds make the linearised constraints inconsistent is redone with the more violated
//! half of them. It ends when the working set repeats, the KKT matrix then having inertia
//! (nf, m), i.e. the step is the QP's strict local solution. A working set with the wrong
//! inertia (its reduced Hessian indefinite) is solved again with 10δ, at most twice. If
//! it does not settle in 30 passes, the inertia stays wrong, or the working set stays
//! inconsistent (the QP may be infeasible), clarabel (`qp.rs`) solves the QP: it needs a
//! convex P, so it gets `P = H + δI + ρ(JᵀJ + Σ_active e_ieᵢᵀ)` (the same solution on the
//! linearised constraints; positive definite for ρ large enough, checked by LDLᵀ;
//! ρ ≤ 100·[`SqpOptions::augmented_rho`], past that δ grows). The ρ term of a bound that
//! was active at the last QP is only exact while the bound stays active: a QP that
//! leaves such a bound is solved again without it. The elastic QP is solved only by
//! clarabel. docs/planning.md has the measurements behind these choices.
//!
//! Never panics on bad data: non-finite values, QP failures and an exhausted line search
//! are reported as [`SqpStatus`].

mod active_set;
mod direction;
mod driver;
mod kkt;
mod qp;
mod search;
mod sparse;

pub use driver::solve;

/// A smooth NLP `min f(z) s.t. c(z) = 0, lo ≤ z ≤ hi` with sparse derivatives.
pub trait Nlp {
    /// Number of variables n.
    fn n(&self) -> usize;
    /// Number of equality constraints m.
    fn m(&self) -> usize;
    /// Lower and upper bounds (length n each, ±∞ allowed; lo = hi fixes a variable).
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// f(z).
    fn objective(&self, z: &[f64]) -> f64;
    /// c(z) into `c` (length m).
    fn constraints(&self, z: &[f64], c: &mut [f64]);
    /// Sparsity of J: (row, col) pairs; duplicates are summed.
    fn jacobian_pattern(&self) -> Vec<(usize, usize)>;
    /// Sparsity of H, upper triangle (row ≤ col); duplicates are summed.
    fn hessian_pattern(&self) -> Vec<(usize, usize)>;
    /// At z with multipliers λ (length m): ∇f into `grad` (n), the values of J in
    /// [`Self::jacobian_pattern`] order into `jac`, and the values of a positive
    /// semi-definite approximation of `∇²f + Σ λ_i ∇²c_i` in [`Self::hessian_pattern`]
    /// order into `hess`; if `exact` is given, also the exact (possibly indefinite)
    /// Lagrangian Hessian in the same order. Returns whether `exact` was filled.
    fn derivatives(
        &self,
        z: &[f64],
        lambda: &[f64],
        grad: &mut [f64],
        jac: &mut [f64],
        hess: &mut [f64],
        exact: Option<&mut [f64]>,
    ) -> bool;
    /// Human-readable name of the bound `z_col ≤ hi` (`upper`) or `lo ≤ z_col`, used to
    /// name the constraint that makes a problem infeasible. Bounds with the same name are
    /// counted together.
    fn bound_name(&self, col: usize, upper: bool) -> String;
    /// Human-readable name of equality constraint `row`.
    fn constraint_name(&self, row: usize) -> String;
    /// Largest |p_col| of one QP step at z (a box trust region on that variable); ∞ by
    /// default. The planner limits the relative change of the final time this way.
    fn step_limit(&self, _z: &[f64], _col: usize) -> f64 {
        f64::INFINITY
    }
}

/// Settings of [`solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpOptions {
    /// Major iteration limit.
    pub max_iter: usize,
    /// Primal tolerance on ‖c‖∞ (constraint units).
    pub tol_primal: f64,
    /// Dual (stationarity and complementarity) tolerance, relative to max(1, ‖λ‖∞).
    pub tol_dual: f64,
    /// Acceptable dual tolerance: when no step makes progress any more (the line search
    /// fails) at a point that meets `tol_primal` and this dual tolerance, the run ends as
    /// [`SqpStatus::Acceptable`] (IPOPT's "solved to acceptable level") instead of
    /// [`SqpStatus::LineSearchFailed`].
    pub tol_dual_acceptable: f64,
    /// Initial ℓ1 merit penalty ν.
    pub merit_penalty: f64,
    /// Largest elastic penalty ν before the problem is declared locally infeasible.
    pub max_penalty: f64,
    /// Armijo constant of the line search.
    pub armijo: f64,
    /// Smallest step length before [`SqpStatus::LineSearchFailed`].
    pub min_step: f64,
    /// Interior-point iteration limit of each QP.
    pub qp_max_iter: u32,
    /// How steps are accepted (see [`Globalisation`]).
    pub globalisation: Globalisation,
    /// Initial ρ of the augmented exact-Hessian QP `P = H_exact + δI + ρJᵀJ` (0 disables
    /// exact-Hessian steps and uses the convexified Hessian only).
    pub augmented_rho: f64,
}

impl Default for SqpOptions {
    /// 200 iterations, tol_primal 1e-8, tol_dual 1e-6 (acceptable 1e-4), ν₀ = 10,
    /// ν_max = 1e5, Armijo 1e-4, min step 1e-8, 200 QP iterations, augmented ρ = 1e3,
    /// filter line search.
    fn default() -> Self {
        Self {
            max_iter: 200,
            tol_primal: 1e-8,
            tol_dual: 1e-6,
            tol_dual_acceptable: 1e-4,
            merit_penalty: 10.0,
            max_penalty: 1e5,
            armijo: 1e-4,
            min_step: 1e-8,
            qp_max_iter: 200,
            augmented_rho: 1e3,
            globalisation: Globalisation::Filter,
        }
    }
}

/// Step acceptance of the line search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Globalisation {
    /// Armijo decrease of the ℓ1 merit function `f + ν‖c‖₁`.
    Merit,
    /// Filter line search (Wächter & Biegler 2006): a step is accepted if it is not
    /// dominated in (‖c‖₁, f) by the filter and reduces the infeasibility or the objective
    /// enough; nearly feasible steps need Armijo decrease of f (f-type). When no step
    /// length passes, the merit test is tried on the same direction before the line
    /// search fails.
    #[default]
    Filter,
}

/// How an SQP run ended.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SqpStatus {
    /// Primal, dual and complementarity tolerances met.
    Converged,
    /// The primal tolerance and the acceptable dual tolerance
    /// ([`SqpOptions::tol_dual_acceptable`]) met, the strict dual tolerance not, and no
    /// step makes progress any more (the merit function is flat to rounding).
    Acceptable {
        /// Dual residual at the end (relative).
        dual: f64,
    },
    /// A stationary point of the constraint violation with ‖c‖ > 0: no feasible point
    /// nearby. `constraint` names the bound family (or constraint) with the largest
    /// multiplier mass in the feasibility problem, i.e. the one that blocks feasibility.
    Infeasible {
        /// The blocking constraint, e.g. `|u| <= 1 m/s^2`.
        constraint: String,
        /// ‖c‖∞ at the end.
        violation: f64,
    },
    /// [`SqpOptions::max_iter`] iterations without convergence.
    IterationLimit,
    /// No acceptable step along the QP direction.
    LineSearchFailed,
    /// Clarabel could not solve a QP sub-problem (numerical failure); the reason.
    QpFailed(String),
    /// The problem produced NaN or infinite values at the start point.
    NonFinite,
}

impl SqpStatus {
    /// True for [`SqpStatus::Converged`] and [`SqpStatus::Acceptable`].
    pub fn converged(&self) -> bool {
        matches!(self, SqpStatus::Converged | SqpStatus::Acceptable { .. })
    }
}

impl std::fmt::Display for SqpStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SqpStatus::Converged => write!(f, "converged"),
            SqpStatus::Acceptable { dual } => {
                write!(f, "converged to the acceptable level (dual {dual:.1e})")
            }
            SqpStatus::Infeasible {
                constraint,
                violation,
            } => write!(f, "infeasible ({constraint}; |c| = {violation:.2e})"),
            SqpStatus::IterationLimit => write!(f, "iteration limit"),
            SqpStatus::LineSearchFailed => write!(f, "line search failed"),
            SqpStatus::QpFailed(r) => write!(f, "QP failed: {r}"),
            SqpStatus::NonFinite => write!(f, "non-finite values"),
        }
    }
}

/// One major iteration (for logs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IterLog {
    /// f(z_k).
    pub objective: f64,
    /// ‖c(z_k)‖∞.
    pub primal: f64,
    /// Dual residual at z_k with the QP multipliers (relative, see [`SqpOptions::tol_dual`]).
    pub dual: f64,
    /// Step length taken.
    pub step: f64,
    /// ‖p‖∞ of the QP step.
    pub step_norm: f64,
    /// Merit penalty ν.
    pub penalty: f64,
    /// Interior-point iterations of the QP(s) of this iteration.
    pub qp_iterations: u32,
    /// LDLᵀ solves of the active-set QP method in this iteration (successful or not).
    #[serde(default)]
    pub active_set_solves: u32,
    /// The step came from the active-set solve (not from clarabel).
    #[serde(default)]
    pub active_set: bool,
    /// The elastic (restoration) QP was used.
    pub elastic: bool,
    /// The step came from the exact-Hessian (augmented) QP.
    pub exact: bool,
    /// δ of the inertia correction of the exact Hessian (0: none needed).
    pub delta: f64,
}

/// Result of [`solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct SqpResult {
    /// How it ended.
    pub status: SqpStatus,
    /// Final point (length n).
    pub z: Vec<f64>,
    /// Equality multipliers λ (length m), Lagrangian `f + λᵀc`.
    pub lambda: Vec<f64>,
    /// f(z).
    pub objective: f64,
    /// ‖c(z)‖∞.
    pub primal_residual: f64,
    /// Relative dual residual (see [`SqpOptions::tol_dual`]) at the last QP.
    pub dual_residual: f64,
    /// Largest bound violation of z (0 if the bounds hold).
    pub bound_violation: f64,
    /// Major iterations.
    pub iterations: usize,
    /// Interior-point iterations of all clarabel QPs.
    pub qp_iterations: u64,
    /// LDLᵀ solves of the active-set QP method (each about the cost of one
    /// interior-point iteration on a smaller matrix).
    pub active_set_solves: u64,
    /// Per-iteration log.
    pub history: Vec<IterLog>,
}

#[cfg(test)]
mod tests {
    use super::active_set::{EqpData, EqpFail};
    use super::kkt::PStructure;
    use super::qp::{solve_qp, QpData, QpOutcome};
    use super::*;

    /// min (z0 − 1)² + (z1 − 2)² s.t. z0² + z1² = 1, z0 ≥ 0: the answer is the unit
    /// vector towards (1, 2), known in closed form.
    struct Circle {
        lo0: f64,
    }

    impl Nlp for Circle {
        fn n(&self) -> usize {
            2
        }
        fn m(&self) -> usize {
            1
        }
        fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
            (vec![self.lo0, f64::NEG_INFINITY], vec![f64::INFINITY; 2])
        }
        fn objective(&self, z: &[f64]) -> f64 {
            (z[0] - 1.0).powi(2) + (z[1] - 2.0).powi(2)
        }
        fn constraints(&self, z: &[f64], c: &mut [f64]) {
            c[0] = z[0] * z[0] + z[1] * z[1] - 1.0;
        }
        fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
            vec![(0, 0), (0, 1)]
        }
        fn hessian_pattern(&self) -> Vec<(usize, usize)> {
            vec![(0, 0), (1, 1)]
        }
        fn derivatives(
            &self,
            z: &[f64],
            l: &[f64],
            g: &mut [f64],
            j: &mut [f64],
            h: &mut [f64],
            _exact: Option<&mut [f64]>,
        ) -> bool {
            g[0] = 2.0 * (z[0] - 1.0);
            g[1] = 2.0 * (z[1] - 2.0);
            j[0] = 2.0 * z[0];
            j[1] = 2.0 * z[1];
            let d = (2.0 + 2.0 * l[0]).max(1e-6);
            h[0] = d;
            h[1] = d;
            false
        }
        fn bound_name(&self, col: usize, upper: bool) -> String {
            format!("z{col} {}", if upper { "upper" } else { "lower" })
        }
        fn constraint_name(&self, _: usize) -> String {
            "circle".into()
        }
    }

    /// The active-set QP method against clarabel on random strictly convex QPs with
    /// equality constraints and bounds (a second code path: interior point on the same
    /// QP). Some bounds bind in every instance, so the working set has to move.
    #[test]
    fn active_set_qp_matches_clarabel() {
        let (n, m) = (12, 4);
        let mut rng = pendulum_model::SplitMix64::new(0x2545_f491_4f6c_dd1d);
        let mut rnd = move || rng.uniform_in(-1.0, 1.0);
        let hpat: Vec<(usize, usize)> = (0..n).flat_map(|a| (a..n).map(move |b| (a, b))).collect();
        let jpat: Vec<(usize, usize)> = (0..m).flat_map(|r| (0..n).map(move |c| (r, c))).collect();
        let pos: Vec<Option<usize>> = (0..n).map(Some).collect();
        let free: Vec<usize> = (0..n).collect();
        let mut total_active = 0;
        let mut gave_up = 0;
        for instance in 0..20 {
            // H = BᵀB + 0.1 I, upper triangle in hpat order
            let b: Vec<f64> = (0..n * n).map(|_| rnd()).collect();
            let hess: Vec<f64> = hpat
                .iter()
                .map(|&(r, c)| {
                    (0..n).map(|k| b[k * n + r] * b[k * n + c]).sum::<f64>()
                        + if r == c { 0.1 } else { 0.0 }
                })
                .collect();
            let jac: Vec<f64> = jpat.iter().map(|_| rnd()).collect();
            // from a few binding bounds to half of them binding
            let gscale = 2.0 + instance as f64;
            let grad: Vec<f64> = (0..n).map(|_| gscale * rnd()).collect();
            let c: Vec<f64> = (0..m).map(|_| 0.3 * rnd()).collect();
            let z = vec![0.0; n];
            let (lo, hi) = (vec![-1.0; n], vec![1.0; n]);
            let limit = vec![f64::INFINITY; n];
            let mut jrows: Vec<Vec<usize>> = vec![Vec::new(); m];
            for (k, &(r, _)) in jpat.iter().enumerate() {
                jrows[r].push(k);
            }
            let d = QpData {
                limit: &limit,
                free: &free,
                pos: &pos,
                z: &z,
                lo: &lo,
                hi: &hi,
                grad: &grad,
                c: &c,
                jpat: &jpat,
                jac: &jac,
                hpat: &hpat,
                hess: &hess,
                aug: 0.0,
                active: &[],
                jrows: &jrows,
                pq: None,
            };
            let QpOutcome::Solved(reference) = solve_qp(&d, None, &SqpOptions::default()) else {
                panic!("instance {instance}: clarabel did not solve the QP");
            };
            let mut ps = PStructure::new(n, m, &pos, &hpat, &jpat);
            let e = EqpData {
                hpat: &hpat,
                hess: &hess,
                jac: &jac,
                grad_free: &grad,
                c: &c,
                lb: &lo,
                ub: &hi,
                pos: &pos,
                delta: 0.0,
            };
            let mut side = vec![0i8; n];
            // It may give up (then clarabel solves the QP in the SQP), but not often.
            let Ok(sol) = ps.active_set_qp(&e, &mut side) else {
                gave_up += 1;
                continue;
            };
            total_active += side.iter().filter(|s| **s != 0).count();
            for i in 0..n {
                assert!(
                    // clarabel stops 1e-6 inside a bound whose multiplier is ~0
                    (sol.p[i] - reference.p[i]).abs() < 1e-5,
                    "instance {instance}: p[{i}] {} vs clarabel {}",
                    sol.p[i],
                    reference.p[i]
                );
                // clarabel's multipliers at its 1e-8 gap: good to a few 1e-5 here (worst
                // seen 2.3e-5 on a multiplier of 0.008), the active set's to 1e-8.
                assert!(
                    (sol.nu[i] - reference.mu[i]).abs() < 1e-4 * (1.0 + reference.mu[i].abs()),
                    "instance {instance}: bound multiplier {i}: {} vs clarabel {}",
                    sol.nu[i],
                    reference.mu[i]
                );
            }
            for r in 0..m {
                assert!(
                    (sol.lambda[r] - reference.lambda[r]).abs()
                        < 1e-5 * (1.0 + reference.lambda[r].abs()),
                    "instance {instance}: lambda[{r}] {} vs clarabel {}",
                    sol.lambda[r],
                    reference.lambda[r]
                );
            }
            assert!(
                sol.lin_infeas < 1e-9,
                "instance {instance}: ‖c + Jp‖₁ = {}",
                sol.lin_infeas
            );
        }
        assert!(
            gave_up <= 2,
            "the active-set method gave up on {gave_up} of 20 QPs"
        );
        assert!(
            total_active >= 40,
            "too few binding bounds ({total_active}) to test the method"
        );
    }

    /// A QP whose equality constraints contradict its bounds has no solution: the
    /// active-set method must give up (and leave the QP to clarabel), not return a step.
    #[test]
    fn active_set_qp_gives_up_on_an_infeasible_qp() {
        // p0 + p1 = −c = 3 with |p_i| ≤ 1
        let hpat = vec![(0, 0), (1, 1)];
        let jpat = vec![(0, 0), (0, 1)];
        let pos = vec![Some(0), Some(1)];
        let mut ps = PStructure::new(2, 1, &pos, &hpat, &jpat);
        let e = EqpData {
            hpat: &hpat,
            hess: &[1.0, 1.0],
            jac: &[1.0, 1.0],
            grad_free: &[0.0, 0.0],
            c: &[-3.0],
            lb: &[-1.0, -1.0],
            ub: &[1.0, 1.0],
            pos: &pos,
            delta: 0.0,
        };
        let mut side = vec![0i8; 2];
        assert!(ps.active_set_qp(&e, &mut side).is_err());
    }

    #[test]
    fn active_set_qp_reports_wrong_inertia_and_larger_delta_repairs_it() {
        // H = diag(1, 1, −1) on p0 + p1 + p2 = 0: the reduced Hessian is indefinite
        // (w = (1, 1, −2): wᵀHw = −2), so the empty working set has the wrong inertia;
        // with p2 fixed at a bound it is positive definite ((1, −1, 0): 2); and H + 3I is
        // positive definite everywhere.
        let hpat = vec![(0, 0), (1, 1), (2, 2)];
        let jpat = vec![(0, 0), (0, 1), (0, 2)];
        let pos = vec![Some(0), Some(1), Some(2)];
        let mut ps = PStructure::new(3, 1, &pos, &hpat, &jpat);
        let base = EqpData {
            hpat: &hpat,
            hess: &[1.0, 1.0, -1.0],
            jac: &[1.0, 1.0, 1.0],
            grad_free: &[0.0, 0.0, -0.1],
            c: &[0.0],
            lb: &[-1.0, -1.0, -1.0],
            ub: &[1.0, 1.0, 1.0],
            pos: &pos,
            delta: 0.0,
        };
        let mut side = vec![0i8; 3];
        assert!(matches!(
            ps.active_set_qp(&base, &mut side),
            Err(EqpFail::Inertia(1))
        ));
        // from p2 at its upper bound: p = (−½, −½, 1), multiplier λ = ½ on the constraint
        let mut side = vec![0, 0, 1];
        let sol = ps
            .active_set_qp(&base, &mut side)
            .expect("p2 fixed: convex");
        for (a, b) in sol.p.iter().zip([-0.5, -0.5, 1.0]) {
            assert!((a - b).abs() < 1e-12, "{:?}", sol.p);
        }
        assert!((sol.lambda[0] - 0.5).abs() < 1e-9, "{:?}", sol.lambda);
        // the bound multiplier ν = −(g + Hp + Jᵀλ)₂ = −(−0.1 − 1 + 0.5) = 0.6 > 0
        assert!((sol.nu[2] - 0.6).abs() < 1e-9, "{:?}", sol.nu);
        let e = EqpData { delta: 3.0, ..base };
        let mut side = vec![0i8; 3];
        let sol = ps.active_set_qp(&e, &mut side).expect("H + 3I is convex");
        // (4p0, 4p1, 2p2) + λ(1, 1, 1) = (0, 0, 0.1) and Σp = 0: p0 = p1 = −λ/4,
        // p2 = (0.1 − λ)/2, so −λ/2 + (0.1 − λ)/2 = 0 and λ = 0.05 (inside the bounds)
        let lam = 0.05;
        for (a, b) in sol
            .p
            .iter()
            .zip([-lam / 4.0, -lam / 4.0, (0.1 - lam) / 2.0])
        {
            assert!((a - b).abs() < 1e-12, "{:?}", sol.p);
        }
        assert_eq!(side, vec![0, 0, 0]);
    }

    #[test]
    fn circle_known_answer() {
        for globalisation in [Globalisation::Filter, Globalisation::Merit] {
            circle_known_answer_with(globalisation);
        }
    }

    fn circle_known_answer_with(globalisation: Globalisation) {
        let r = solve(
            &Circle { lo0: 0.0 },
            &[2.0, -1.0],
            None,
            &SqpOptions {
                globalisation,
                ..SqpOptions::default()
            },
        );
        assert!(r.status.converged(), "{globalisation:?}: {:?}", r.status);
        let s = 1.0 / 5f64.sqrt();
        assert!(
            (r.z[0] - s).abs() < 1e-7 && (r.z[1] - 2.0 * s).abs() < 1e-7,
            "{:?}",
            r.z
        );
        // λ from stationarity: 2(z − a) + 2λz = 0 → λ = √5 − 1.
        assert!(
            (r.lambda[0] - (5f64.sqrt() - 1.0)).abs() < 1e-6,
            "{:?}",
            r.lambda
        );
    }

    #[test]
    fn infeasible_bound_is_named() {
        // z0 ≥ 2 makes z0² + z1² = 1 impossible; the blocking bound is z0's lower bound.
        let r = solve(
            &Circle { lo0: 2.0 },
            &[2.0, 0.5],
            None,
            &SqpOptions::default(),
        );
        match &r.status {
            SqpStatus::Infeasible { constraint, .. } => {
                assert!(constraint.starts_with("z0 lower"), "{constraint}")
            }
            s => panic!("expected infeasible, got {s:?}"),
        }
    }
}
