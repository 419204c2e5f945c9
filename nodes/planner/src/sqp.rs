//! A sparse SQP solver for `min f(z) s.t. c(z) = 0, lo ≤ z ≤ hi` with QP sub-problems in
//! clarabel.
//!
//! Each iteration at z_k with multipliers λ_k:
//!
//! 1. f, ∇f, c, the sparse Jacobian J = ∂c/∂z and a positive semi-definite approximation
//!    H of the Lagrangian Hessian `∇²f + Σ λ_i ∇²c_i` (exact and convexified by the
//!    problem, see [`Nlp::derivatives`]) at (z_k, λ_k).
//! 2. QP: `min ½pᵀHp + ∇fᵀp  s.t.  c + Jp = 0,  lo − z ≤ p ≤ hi − z` (fixed variables,
//!    lo = hi, are not QP variables). If clarabel finds it infeasible, the *elastic* QP
//!    (Fletcher's Sℓ1QP, feasibility restoration) is solved instead:
//!    `min ½pᵀHp + ∇fᵀp + ν Σ(s⁺ + s⁻)  s.t.  c + Jp = s⁺ − s⁻,  s± ≥ 0`, with ν raised
//!    (steering) while the linearised infeasibility is not reduced.
//! 3. Convergence test at z_k with the QP multipliers: primal `‖c‖∞ ≤ tol_primal`, dual
//!    `‖∇f + Jᵀλ + μ‖∞ ≤ tol_dual·max(1, ‖λ‖∞)` (μ the bound multipliers), complementarity
//!    `max |μ_i|·dist(z_i, bound) ≤ tol_dual·max(1, ‖λ‖∞)`.
//! 4. Backtracking line search, by default the filter of Wächter & Biegler (2006) on
//!    (θ = ‖c‖₁, f) with their switching condition ([`Globalisation::Filter`]); if no
//!    step length passes, the Armijo test on the ℓ1 merit `φ = f + ν‖c‖₁` (with the QP's
//!    predicted directional derivative, ν ≥ 1.1‖λ‖∞) is tried on the same direction
//!    ([`Globalisation::Merit`] uses only that). One second-order correction when the
//!    full step is rejected and the constraints are nearly satisfied (Maratos effect).
//!    Measured (triple swing-up, R = 0, Hermite–Simpson 30, homotopy from R = 1e-3): the
//!    merit line search cut most steps near the optimum to α ≈ 1e-3 and failed; the
//!    filter converged (T = 2.144 s, 359 iterations).
//!
//! Exact-Hessian steps (when the problem supplies the exact Hessian): the Hessian is
//! evaluated at least-squares multipliers `λ = argmin ‖∇f + Jᵀλ‖` (active bounds
//! absorbing their residual) rather than the last QP's, which breaks the feedback
//! regularisation → large QP multipliers → larger indefinite Hessian. Inertia correction
//! as in IPOPT: the smallest δ of the schedule 0, 1e-4·100^k (or last δ/3·8^k) for which
//! the KKT matrix `[H + δI, Jᵀ; J, −εI]` (active bounds as a large diagonal) has inertia
//! (n, m), i.e. the reduced Hessian is positive definite (LDLᵀ by clarabel's QDLDL).
//! Clarabel needs a convex P, so the QP uses `P = H + δI + ρ(JᵀJ + Σ_active e_ieᵢᵀ)`
//! (same solution on the linearised constraints; positive definite for ρ large enough,
//! checked by LDLᵀ; ρ ≤ 100·[`SqpOptions::augmented_rho`], past that δ grows). The step
//! is line-searched with the second-order correction, and the multipliers move with the
//! step, λ ← λ + α(λ_QP − λ). The ρ term of a bound that was active at the last QP is only
//! exact while the bound stays active: a QP that leaves such a bound is solved again
//! without it (the biased step had gone uphill on the merit function). After a step cut
//! below α = 1/16 at a nearly feasible point, δ gets a floor (1e-3, ×10 per further cut,
//! at most 1; ÷10 after each full step), a Levenberg–Marquardt-like trust region for the
//! large bang-bang steps of R = 0. Without an exact Hessian (or if
//! no δ works) the problem's convexified Hessian is used as before. Measured (triple
//! swing-up, R = 0.1, HS 30, from the smooth guess): 50 iterations, 0.8 s, against 382
//! iterations with the convexified Hessian.
//!
//! QP solves: with the exact Hessian each QP is first solved by a primal-dual active-set
//! method (Hintermüller, Ito & Kunisch 2002) warm-started from the last QP's active bounds:
//! one LDLᵀ of the KKT matrix `[H + δI, Jᵀ; J, 0]` per working-set pass (working-set
//! variables fixed at their bounds, QDLDL refactoring the values of one symbolic
//! factorisation, refined against the unregularised matrix). A pass whose added bounds make
//! the linearised constraints inconsistent is redone with the more violated half of them.
//! It ends when the working set repeats, the KKT matrix then having inertia (nf, m), i.e.
//! the step is the QP's strict local solution. A working set with the wrong inertia (its
//! reduced Hessian indefinite) is solved again with 10δ, at most twice. If it does not
//! settle in 30 passes, the inertia stays wrong, or the working set stays inconsistent (the
//! QP may be infeasible), clarabel solves the QP as described above (the elastic QP only in
//! clarabel). After a
//! full step at ‖c‖∞ < 1e-2 the Hessian keeps the QP multipliers (the least-squares ones,
//! inconsistent with the step, made the last phase creep). Measured (triple swing-up,
//! R = 0, 100 intervals, homotopy from R = 1e-3, the 2.0 s guess; same optimum T =
//! 1.4208 s): 55 SQP iterations, 237 clarabel interior-point iterations and 341
//! active-set solves in 1.72 s, against 374 SQP and 12 067 interior-point iterations in
//! 52 s with clarabel alone; with the inertia retries 51 SQP iterations in 1.04 s.
//!
//! Never panics on bad data: non-finite values, QP failures and an exhausted line search
//! are reported as [`SqpStatus`].

use clarabel::algebra::CscMatrix;
use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// First δ of the inertia correction.
const DELTA_0: f64 = 1e-4;
/// Filter margins γ_θ and γ_f and switching-condition constants δ, s_θ, s_φ of
/// Wächter & Biegler (2006), IPOPT's values.
const FILTER_GAMMA_THETA: f64 = 1e-5;
const FILTER_GAMMA_F: f64 = 1e-5;
const FILTER_DELTA: f64 = 1.0;
const FILTER_S_THETA: f64 = 1.1;
const FILTER_S_PHI: f64 = 2.3;
/// First proximal floor of δ after a strongly cut step.
const PROX_0: f64 = 1e-3;
/// Largest proximal floor.
const PROX_MAX: f64 = 1.0;
/// Largest |multiplier × slack| of a bound in a stalled QP whose solution is used.
const STALLED_QP_COMPLEMENTARITY: f64 = 1e-6;
/// Smallest remembered δ.
const DELTA_MIN: f64 = 1e-20;
/// Largest growth of the augmented-Lagrangian ρ over [`SqpOptions::augmented_rho`].
const RHO_GROWTH: f64 = 1e2;
/// Gap and feasibility tolerance of clarabel on the elastic QP (1e-8 on the others).
/// Measured (triple swing-up, R = 0, 100 intervals, four guesses 1.5–3 s, multipliers
/// kept below ‖c‖∞ = 1e-4): 40 s in all and the best T 1.2541 s, against 56 s and
/// 1.4208 s at 1e-8.
const ELASTIC_QP_TOL: f64 = 1e-6;
/// ‖c‖∞ below which, after a full step, the QP multipliers are kept for the Hessian.
/// Measured (the four-guess benchmark above): 26 s in all at 1e-2, 27 s at 1e-1, 38 s
/// at 1e-4, 70 s when always kept (best T 1.2541 s at all but the last); the 56
/// transitions at R = 0.1 are the same at 1e-2 and 1e-4.
const NEWTON_PRIMAL: f64 = 1e-2;
/// Largest δ before the exact Hessian is given up for the iteration.
const DELTA_MAX: f64 = 1e10;

/// Number of positive pivots of an LDLᵀ (no regularisation) of the upper-triangular
/// `a`, or None if it fails or has a zero or non-finite pivot. `perm` caches the ordering.
fn positive_count(a: &CscMatrix<f64>, perm: &mut Option<Vec<usize>>) -> Option<usize> {
    let mut b = QDLDLSettingsBuilder::default();
    b.regularize_enable(false);
    if let Some(p) = perm.as_ref() {
        b.perm(p.clone());
    }
    let settings = b.build().ok()?;
    let f = QDLDLFactorisation::new(a, Some(settings)).ok()?;
    if perm.is_none() {
        *perm = Some(f.perm.clone());
    }
    if f.D.iter().any(|d| !d.is_finite() || *d == 0.0) {
        return None;
    }
    Some(f.D.iter().filter(|d| **d > 0.0).count())
}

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

/// Column-compressed matrix assembled from a fixed triplet pattern: `map[k]` is the
/// position of triplet k in `nzval` (duplicates share a position).
struct Assembly {
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    map: Vec<usize>,
    rows: usize,
    cols: usize,
}

impl Assembly {
    fn new(rows: usize, cols: usize, trip: &[(usize, usize)]) -> Self {
        let mut order: Vec<usize> = (0..trip.len()).collect();
        order.sort_by_key(|&k| (trip[k].1, trip[k].0));
        let mut colptr = vec![0usize; cols + 1];
        let mut rowval = Vec::with_capacity(trip.len());
        let mut map = vec![0usize; trip.len()];
        let mut last: Option<(usize, usize)> = None;
        for &k in &order {
            let (r, c) = trip[k];
            if last != Some((r, c)) {
                rowval.push(r);
                colptr[c + 1] += 1;
                last = Some((r, c));
            }
            map[k] = rowval.len() - 1;
        }
        for c in 0..cols {
            colptr[c + 1] += colptr[c];
        }
        Self {
            colptr,
            rowval,
            map,
            rows,
            cols,
        }
    }

    /// nzval of the matrix with triplet values `vals` (duplicates summed).
    fn values(&self, vals: &[f64]) -> Vec<f64> {
        let mut nz = vec![0.0; self.rowval.len()];
        for (k, &v) in vals.iter().enumerate() {
            nz[self.map[k]] += v;
        }
        nz
    }

    fn matrix(&self, vals: &[f64]) -> CscMatrix<f64> {
        let nz = self.values(vals);
        CscMatrix::new(
            self.rows,
            self.cols,
            self.colptr.clone(),
            self.rowval.clone(),
            nz,
        )
    }
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, &b| a.max(b.abs()))
}

fn l1_norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x.abs()).sum()
}

/// The QP at one iterate, in the free variables.
#[derive(Clone, Copy)]
struct QpData<'a> {
    limit: &'a [f64],
    free: &'a [usize],
    pos: &'a [Option<usize>],
    z: &'a [f64],
    lo: &'a [f64],
    hi: &'a [f64],
    grad: &'a [f64],
    c: &'a [f64],
    jpat: &'a [(usize, usize)],
    jac: &'a [f64],
    hpat: &'a [(usize, usize)],
    hess: &'a [f64],
    /// ρ of the augmented term ½ρ‖c + Jp‖² (0: none), and the Jacobian entries per row.
    aug: f64,
    /// Variables whose bound was active in the last QP: (variable, bound value).
    active: &'a [(usize, f64)],
    jrows: &'a [Vec<usize>],
    /// A precomputed objective (P upper triangle and q, in the free variables) that
    /// replaces the one built from `hess` and `aug` (the inertia-corrected exact Hessian).
    pq: Option<&'a (CscMatrix<f64>, Vec<f64>)>,
}

/// Fixed sparsity of the inertia-corrected QP Hessian in the free variables,
/// `P = H + δI + ρ(JᵀJ + Σ_active e_ie_iᵀ)`, assembled once per solve.
struct PStructure {
    asm: Assembly,
    /// hpat index of each kept Hessian triplet (both ends free), in triplet order.
    hess_idx: Vec<usize>,
    /// Unique free Jacobian entries: (row, free column) and the jpat indices summed.
    jentries: Vec<(usize, usize, Vec<usize>)>,
    /// Pairs (entry a, entry b) of one row (a ≤ b) whose product enters JᵀJ.
    pairs: Vec<(usize, usize)>,
    nf: usize,
    /// AMD ordering found at the first factorisation (the pattern never changes).
    perm: Option<Vec<usize>>,
    /// KKT matrix `[H + δI, Jᵀ; J, −εI]` (upper triangle): hess triplets, then the free
    /// Jacobian entries, then the nf + m diagonal.
    kkt: Assembly,
    /// LDLᵀ of the KKT matrix, kept across iterations: the pattern never changes, so
    /// later factorisations only refactor the values (no ordering, no symbolic step).
    kkt_fact: Option<QDLDLFactorisation<f64>>,
    /// 0..nnz, the positions of all KKT values (for `update_values`).
    kkt_idx: Vec<usize>,
    m: usize,
}

impl PStructure {
    fn new(
        nf: usize,
        m: usize,
        pos: &[Option<usize>],
        hpat: &[(usize, usize)],
        jpat: &[(usize, usize)],
    ) -> Self {
        let mut trip = Vec::new();
        let mut hess_idx = Vec::new();
        for (k, &(r, c)) in hpat.iter().enumerate() {
            if let (Some(a), Some(b)) = (pos[r], pos[c]) {
                trip.push((a.min(b), a.max(b)));
                hess_idx.push(k);
            }
        }
        let mut by_row: Vec<Vec<(usize, usize)>> = vec![Vec::new(); m];
        for (k, &(r, c)) in jpat.iter().enumerate() {
            if let Some(pc) = pos[c] {
                by_row[r].push((pc, k));
            }
        }
        let mut jentries: Vec<(usize, usize, Vec<usize>)> = Vec::new();
        let mut pairs = Vec::new();
        for (r, row) in by_row.iter_mut().enumerate() {
            row.sort_unstable();
            let first = jentries.len();
            for &(pc, k) in row.iter() {
                let n_row = jentries.len() - first;
                match jentries.last_mut() {
                    Some(e) if n_row > 0 && e.1 == pc => e.2.push(k),
                    _ => jentries.push((r, pc, vec![k])),
                }
            }
            for a in first..jentries.len() {
                for b in a..jentries.len() {
                    let (pa, pb) = (jentries[a].1, jentries[b].1);
                    trip.push((pa.min(pb), pa.max(pb)));
                    pairs.push((a, b));
                }
            }
        }
        for i in 0..nf {
            trip.push((i, i));
        }
        let mut ktrip: Vec<(usize, usize)> = hess_idx
            .iter()
            .map(|&k| {
                let (a, b) = (pos[hpat[k].0].unwrap_or(0), pos[hpat[k].1].unwrap_or(0));
                (a.min(b), a.max(b))
            })
            .collect();
        ktrip.extend(jentries.iter().map(|e| (e.1, nf + e.0)));
        ktrip.extend((0..nf + m).map(|i| (i, i)));
        Self {
            kkt: Assembly::new(nf + m, nf + m, &ktrip),
            kkt_fact: None,
            kkt_idx: Vec::new(),
            m,
            asm: Assembly::new(nf, nf, &trip),
            hess_idx,
            jentries,
            pairs,
            nf,
            perm: None,
        }
    }

    /// P and q of the augmented exact-Hessian QP for a given δ.
    #[allow(clippy::too_many_arguments)]
    fn build(
        &self,
        hess: &[f64],
        jac: &[f64],
        grad: &[f64],
        c: &[f64],
        z: &[f64],
        free: &[usize],
        active: &[(usize, f64)],
        pos: &[Option<usize>],
        rho: f64,
        delta: f64,
    ) -> (CscMatrix<f64>, Vec<f64>) {
        let jv: Vec<f64> = self
            .jentries
            .iter()
            .map(|e| e.2.iter().map(|&k| jac[k]).sum())
            .collect();
        let mut vals = Vec::with_capacity(self.hess_idx.len() + self.pairs.len() + self.nf);
        vals.extend(self.hess_idx.iter().map(|&k| hess[k]));
        vals.extend(self.pairs.iter().map(|&(a, b)| rho * jv[a] * jv[b]));
        let mut diag = vec![delta; self.nf];
        let mut q: Vec<f64> = free.iter().map(|&i| grad[i]).collect();
        for (e, &(r, pc, _)) in self.jentries.iter().enumerate() {
            q[pc] += rho * c[r] * jv[e];
        }
        for &(i, bound) in active {
            if let Some(pi) = pos[i] {
                diag[pi] += rho;
                q[pi] -= rho * (bound - z[i]);
            }
        }
        vals.extend(diag);
        (self.asm.matrix(&vals), q)
    }

    /// Whether the upper-triangular `p` is positive definite (LDLᵀ without
    /// regularisation, all pivots positive).
    fn positive_definite(&mut self, p: &CscMatrix<f64>) -> bool {
        let n = self.nf;
        positive_count(p, &mut self.perm).is_some_and(|k| k == n)
    }

    /// Solves `[I, Jᵀ; J, −εI] [x; λ] = rhs` (rhs = [−(∇f + μ); 0]) for the least-squares
    /// multipliers λ; None if the factorisation fails.
    fn least_squares_multipliers(
        &mut self,
        jac: &[f64],
        active: &[(usize, f64)],
        pos: &[Option<usize>],
        rhs: &mut [f64],
    ) -> Option<Vec<f64>> {
        let mut vals = vec![0.0; self.hess_idx.len()];
        vals.extend(
            self.jentries
                .iter()
                .map(|e| e.2.iter().map(|&k| jac[k]).sum::<f64>()),
        );
        let mut diag = vec![1.0; self.nf];
        for &(i, _) in active {
            if let Some(pi) = pos[i] {
                diag[pi] = 1e-8; // an active bound absorbs its residual (its multiplier)
            }
        }
        vals.extend(diag);
        vals.extend(std::iter::repeat_n(-1e-10, self.m));
        let f = self.kkt_factor(&vals)?;
        f.solve(rhs);
        let l = rhs[self.nf..].to_vec();
        l.iter().all(|v| v.is_finite()).then_some(l)
    }

    /// Whether the reduced Hessian of `H + δI` on the null space of J and of the active
    /// bounds is positive definite: the KKT matrix `[H + δI + κΣ_active, Jᵀ; J, −εI]` has
    /// inertia (nf, m) (IPOPT's test; κ = 1e8 stands for the active bounds' rows).
    #[allow(clippy::too_many_arguments)]
    fn reduced_positive_definite(
        &mut self,
        hess: &[f64],
        jac: &[f64],
        active: &[(usize, f64)],
        pos: &[Option<usize>],
        delta: f64,
    ) -> bool {
        let mut vals =
            Vec::with_capacity(self.hess_idx.len() + self.jentries.len() + self.nf + self.m);
        vals.extend(self.hess_idx.iter().map(|&k| hess[k]));
        vals.extend(
            self.jentries
                .iter()
                .map(|e| e.2.iter().map(|&k| jac[k]).sum::<f64>()),
        );
        let mut diag = vec![delta; self.nf];
        for &(i, _) in active {
            if let Some(pi) = pos[i] {
                diag[pi] += 1e8;
            }
        }
        vals.extend(diag);
        vals.extend(std::iter::repeat_n(-1e-9, self.m));
        let n = self.nf;
        self.kkt_factor(&vals)
            .is_some_and(|f| f.D.iter().filter(|d| **d > 0.0).count() == n)
    }

    /// LDLᵀ (no regularisation) of the KKT matrix with triplet values `vals`; None if a
    /// pivot is zero or not finite. The first call orders and factors, later calls
    /// refactor the values only.
    fn kkt_factor(&mut self, vals: &[f64]) -> Option<&mut QDLDLFactorisation<f64>> {
        let nz = self.kkt.values(vals);
        self.kkt_refactor(&nz)
    }

    /// As [`Self::kkt_factor`] from the KKT matrix's nzval.
    fn kkt_refactor(&mut self, nz: &[f64]) -> Option<&mut QDLDLFactorisation<f64>> {
        if self.kkt_fact.is_none() {
            // symbolic factorisation of the pattern (values only matter from refactor on)
            let k = CscMatrix::new(
                self.kkt.rows,
                self.kkt.cols,
                self.kkt.colptr.clone(),
                self.kkt.rowval.clone(),
                nz.to_vec(),
            );
            let mut b = QDLDLSettingsBuilder::default();
            b.regularize_enable(false).logical(true);
            self.kkt_fact = b
                .build()
                .ok()
                .and_then(|st| QDLDLFactorisation::new(&k, Some(st)).ok());
        }
        if self.kkt_idx.len() != nz.len() {
            self.kkt_idx = (0..nz.len()).collect();
        }
        let f = self.kkt_fact.as_mut()?;
        f.update_values(&self.kkt_idx, nz);
        let ok = f.refactor().is_ok();
        (ok && f.D.iter().all(|d| d.is_finite() && *d != 0.0)).then_some(f)
    }

    /// The QP `min ½pᵀ(H + δI)p + ∇fᵀp  s.t.  c + Jp = 0,  lb ≤ p ≤ ub` (free variables)
    /// by a primal-dual active-set method (Hintermüller, Ito & Kunisch 2002) from the
    /// working set `side` (+1 at the upper bound, −1 at the lower, 0 free; updated in
    /// place). Each pass solves the equality-constrained QP of the working set with one
    /// LDLᵀ of the KKT matrix (the working-set variables fixed at their bounds), refined
    /// against the unregularised matrix; then bounds whose multiplier has the wrong sign
    /// leave the set and violated bounds enter it. It ends when the set repeats: the KKT
    /// conditions of the QP hold, and the inertia (nf, m) of that KKT matrix makes the
    /// reduced Hessian positive definite, so p is the QP's strict local solution (the
    /// one clarabel finds from the convexified problem).
    ///
    /// Fails (wrong inertia, singular matrix, inaccurate solve — also when the working
    /// set's linearised constraints are inconsistent —, or [`EQP_MAX_SOLVES`] passes
    /// without settling) with the reason and the number of LDLᵀ solves spent; the caller
    /// then raises δ (wrong inertia) or solves the QP with clarabel.
    fn active_set_qp(&mut self, d: &EqpData, side: &mut [i8]) -> Result<EqpSol, EqpFail> {
        let nf = self.nf;
        let m = self.m;
        let gscale = 1.0 + d.grad_free.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let cscale = 1.0 + inf_norm(d.c);
        let jv: Vec<f64> = self
            .jentries
            .iter()
            .map(|e| e.2.iter().map(|&k| d.jac[k]).sum())
            .collect();
        // The working set before the last additions (with the last releases) and the
        // additions (variable, side, violation), most violated first.
        let mut prev_side = side.to_vec();
        let mut added: Vec<(usize, i8, f64)> = Vec::new();
        for solves in 1..=EQP_MAX_SOLVES {
            let t: Vec<f64> = (0..nf)
                .map(|i| match side[i] {
                    1 => d.ub[i],
                    -1 => d.lb[i],
                    _ => 0.0,
                })
                .collect();
            if t.iter().any(|v| !v.is_finite()) {
                return Err(EqpFail::Other(solves - 1));
            }
            let mut vals = Vec::with_capacity(self.hess_idx.len() + self.jentries.len() + nf + m);
            let mut rhs: Vec<f64> = (0..nf)
                .map(|i| if side[i] != 0 { t[i] } else { -d.grad_free[i] })
                .collect();
            rhs.extend(d.c.iter().map(|v| -v));
            for &k in &self.hess_idx {
                let (a, b) = (d.hpat[k].0, d.hpat[k].1);
                let (pa, pb) = (d.pos[a].unwrap_or(0), d.pos[b].unwrap_or(0));
                let h = d.hess[k];
                match (side[pa] != 0, side[pb] != 0) {
                    (false, false) => vals.push(h),
                    (true, false) => {
                        vals.push(0.0);
                        rhs[pb] -= h * t[pa];
                    }
                    (false, true) => {
                        vals.push(0.0);
                        rhs[pa] -= h * t[pb];
                    }
                    (true, true) => vals.push(0.0),
                }
            }
            for (e, &j) in self.jentries.iter().zip(&jv) {
                if side[e.1] != 0 {
                    vals.push(0.0);
                    rhs[nf + e.0] -= j * t[e.1];
                } else {
                    vals.push(j);
                }
            }
            vals.extend((0..nf).map(|i| if side[i] != 0 { 1.0 } else { d.delta }));
            vals.extend(std::iter::repeat_n(-EQP_EPS, m));
            let nz = self.kkt.values(&vals);
            let Some(f) = self.kkt_refactor(&nz) else {
                return Err(EqpFail::Other(solves));
            };
            if f.D.iter().filter(|v| **v > 0.0).count() != nf {
                return Err(EqpFail::Inertia(solves));
            }
            let mut x = rhs.clone();
            f.solve(&mut x);
            // Iterative refinement against the matrix without the −εI block.
            let (colptr, rowval) = (&self.kkt.colptr, &self.kkt.rowval);
            for _ in 0..3 {
                let mut r = rhs.clone();
                for col in 0..nf + m {
                    for idx in colptr[col]..colptr[col + 1] {
                        let row = rowval[idx];
                        let mut v = nz[idx];
                        if row == col && row >= nf {
                            v = 0.0;
                        }
                        r[row] -= v * x[col];
                        if row != col {
                            r[col] -= v * x[row];
                        }
                    }
                }
                if inf_norm(&r) <= 1e-14 * (gscale + cscale) {
                    break;
                }
                let Some(f) = self.kkt_fact.as_mut() else {
                    return Err(EqpFail::Other(solves));
                };
                f.solve(&mut r);
                for (xi, ri) in x.iter_mut().zip(&r) {
                    *xi += ri;
                }
            }
            if x.iter().any(|v| !v.is_finite()) {
                return Err(EqpFail::Other(solves));
            }
            let mut p = x[..nf].to_vec();
            for i in 0..nf {
                if side[i] != 0 {
                    p[i] = t[i];
                }
            }
            let lambda = x[nf..].to_vec();
            // Stationarity g + (H + δI)p + Jᵀλ on every free variable: 0 off the working
            // set, minus the bound multiplier on it.
            let mut st: Vec<f64> = (0..nf).map(|i| d.grad_free[i] + d.delta * p[i]).collect();
            for &k in &self.hess_idx {
                let (Some(pa), Some(pb)) = (d.pos[d.hpat[k].0], d.pos[d.hpat[k].1]) else {
                    continue;
                };
                let h = d.hess[k];
                st[pa] += h * p[pb];
                if pa != pb {
                    st[pb] += h * p[pa];
                }
            }
            let mut lin = d.c.to_vec();
            for (e, &j) in self.jentries.iter().zip(&jv) {
                st[e.1] += j * lambda[e.0];
                lin[e.0] += j * p[e.1];
            }
            let free_res = (0..nf)
                .filter(|&i| side[i] == 0)
                .fold(0.0f64, |a, i| a.max(st[i].abs()));
            let con_res = inf_norm(&lin);
            if con_res > EQP_TOL * cscale && added.len() > 1 {
                // The bounds added last made the working set's equalities inconsistent
                // (fixing too many variables): back to the last set with only the more
                // violated half of them (the releases stay).
                added.truncate(added.len() / 2);
                side.copy_from_slice(&prev_side);
                for &(i, s, _) in &added {
                    side[i] = s;
                }
                continue;
            }
            if free_res > EQP_TOL * gscale || con_res > EQP_TOL * cscale {
                return Err(EqpFail::Other(solves));
            }
            let nu: Vec<f64> = (0..nf)
                .map(|i| if side[i] != 0 { -st[i] } else { 0.0 })
                .collect();
            let tol_mu = 1e-10 * gscale;
            added.clear();
            let mut changed = false;
            for i in 0..nf {
                let new = match side[i] {
                    1 if nu[i] < -tol_mu => 0,
                    -1 if nu[i] > tol_mu => 0,
                    0 if p[i] > d.ub[i] + 1e-10 * (1.0 + d.ub[i].abs()) => {
                        added.push((i, 1, p[i] - d.ub[i]));
                        0
                    }
                    0 if p[i] < d.lb[i] - 1e-10 * (1.0 + d.lb[i].abs()) => {
                        added.push((i, -1, d.lb[i] - p[i]));
                        0
                    }
                    s => s,
                };
                if new != side[i] {
                    side[i] = new;
                    changed = true;
                }
            }
            // side now has the releases; prev_side is the set they apply to
            prev_side.copy_from_slice(side);
            added.sort_by(|a, b| b.2.total_cmp(&a.2).then(a.0.cmp(&b.0)));
            for &(i, s, _) in &added {
                side[i] = s;
                changed = true;
            }
            if !changed {
                return Ok(EqpSol {
                    p,
                    lambda,
                    nu,
                    lin_infeas: l1_norm(&lin),
                    solves,
                });
            }
        }
        Err(EqpFail::Other(EQP_MAX_SOLVES))
    }
}

/// Relative accuracy of the active-set solve's stationarity and constraint residuals
/// (clarabel's default feasibility tolerance).
const EQP_TOL: f64 = 1e-8;

/// Largest number of working-set passes of [`PStructure::active_set_qp`].
const EQP_MAX_SOLVES: usize = 30;
/// Retries of the active-set solve with 10δ after a working set with the wrong inertia.
/// Measured (triple, R = 0, 100 intervals, guesses 1.5, 2, 2.5, 3 s one by one): 21.1 s
/// in all with 2 retries, 24.1 s without (clarabel took those QPs), same four optima.
const EQP_INERTIA_RETRIES: usize = 2;
/// −ε of the KKT matrix's constraint block in the active-set solve (refined away).
const EQP_EPS: f64 = 1e-9;

/// Why [`PStructure::active_set_qp`] gave up, with the LDLᵀ solves it spent.
#[derive(Debug, Clone, Copy)]
enum EqpFail {
    /// A working set's KKT matrix has the wrong inertia: the reduced Hessian of `H + δI`
    /// on its null space is not positive definite (δ was chosen for the bounds active at
    /// the current point, and this working set fixes fewer variables).
    Inertia(usize),
    /// Not settled, singular, inaccurate, or linearised constraints inconsistent.
    Other(usize),
}

impl EqpFail {
    fn solves(self) -> usize {
        match self {
            Self::Inertia(k) | Self::Other(k) => k,
        }
    }
}

/// Inputs of [`PStructure::active_set_qp`]; vectors over the free variables unless said.
struct EqpData<'a> {
    hpat: &'a [(usize, usize)],
    hess: &'a [f64],
    jac: &'a [f64],
    grad_free: &'a [f64],
    /// Constraint values (length m).
    c: &'a [f64],
    /// Step bounds `lb ≤ p ≤ ub` (±∞ where none).
    lb: &'a [f64],
    ub: &'a [f64],
    pos: &'a [Option<usize>],
    delta: f64,
}

/// The QP solution (in all n variables) of an active-set solve with final working set
/// `side`.
fn eqp_solution(e: EqpSol, free: &[usize], side: &[i8], n: usize) -> QpSol {
    let mut p = vec![0.0; n];
    let mut mu = vec![0.0; n];
    let mut mu_lo = vec![0.0; n];
    let mut mu_hi = vec![0.0; n];
    for (fi, &i) in free.iter().enumerate() {
        p[i] = e.p[fi];
        match side[fi] {
            1 => mu_hi[i] = e.nu[fi].max(0.0),
            -1 => mu_lo[i] = (-e.nu[fi]).max(0.0),
            _ => {}
        }
        mu[i] = mu_hi[i] - mu_lo[i];
    }
    QpSol {
        p,
        lambda: e.lambda,
        mu,
        mu_lo,
        mu_hi,
        lin_infeas: e.lin_infeas,
        iterations: 0,
    }
}

/// Solution of [`PStructure::active_set_qp`] in the free variables.
struct EqpSol {
    p: Vec<f64>,
    lambda: Vec<f64>,
    /// Net bound multiplier (upper − lower) per free variable.
    nu: Vec<f64>,
    lin_infeas: f64,
    solves: usize,
}

/// Solution of one QP.
struct QpSol {
    p: Vec<f64>, // length n (0 on fixed variables)
    lambda: Vec<f64>,
    mu: Vec<f64>, // net bound multiplier per variable (upper − lower)
    mu_lo: Vec<f64>,
    mu_hi: Vec<f64>,
    lin_infeas: f64, // ‖c + Jp‖₁
    iterations: u32,
}

enum QpOutcome {
    Solved(QpSol),
    Infeasible(u32),
    Failed(String),
}

fn solve_qp(d: &QpData, elastic: Option<f64>, opts: &SqpOptions) -> QpOutcome {
    let nf = d.free.len();
    let m = d.c.len();
    let ns = if elastic.is_some() { 2 * m } else { 0 };
    let nv = nf + ns;
    let (pm, mut q) = match d.pq {
        Some((p, q)) if ns == 0 => (p.clone(), q.clone()),
        Some((p, q)) => {
            let mut colptr = p.colptr.clone();
            let last = *colptr.last().unwrap_or(&0);
            colptr.extend(std::iter::repeat_n(last, ns));
            (
                CscMatrix::new(nv, nv, colptr, p.rowval.clone(), p.nzval.clone()),
                q.clone(),
            )
        }
        None => objective_terms(d, nv),
    };
    qp_with_objective(d, elastic, opts, pm, &mut q)
}

/// P (upper triangle, nv × nv) and q of the QP from `hess` and the augmented terms.
fn objective_terms(d: &QpData, nv: usize) -> (CscMatrix<f64>, Vec<f64>) {
    // P (upper triangle) in free variables
    let mut ptrip = Vec::with_capacity(d.hpat.len());
    let mut pvals = Vec::with_capacity(d.hpat.len());
    for (k, &(r, c)) in d.hpat.iter().enumerate() {
        if let (Some(pr), Some(pc)) = (d.pos[r], d.pos[c]) {
            let (a, b) = if pr <= pc { (pr, pc) } else { (pc, pr) };
            ptrip.push((a, b));
            pvals.push(d.hess[k]);
        }
    }
    let mut q: Vec<f64> = d.free.iter().map(|&i| d.grad[i]).collect();
    if d.aug > 0.0 {
        // ½ρ‖c + Jp‖² = ½ρ pᵀJᵀJp + ρ cᵀJp + const: same QP solution on Jp = −c.
        for (r, row) in d.jrows.iter().enumerate() {
            for (a, &ka) in row.iter().enumerate() {
                let Some(pa) = d.pos[d.jpat[ka].1] else {
                    continue;
                };
                q[pa] += d.aug * d.c[r] * d.jac[ka];
                for &kb in &row[a..] {
                    let Some(pb) = d.pos[d.jpat[kb].1] else {
                        continue;
                    };
                    let v = d.aug * d.jac[ka] * d.jac[kb];
                    let (x, y) = if pa <= pb { (pa, pb) } else { (pb, pa) };
                    ptrip.push((x, y));
                    // off-diagonal pairs appear once here for (ka, kb) and once for (kb, ka)
                    pvals.push(if ka == kb {
                        v
                    } else if pa == pb {
                        2.0 * v
                    } else {
                        v
                    });
                }
            }
        }
    }
    if d.aug > 0.0 {
        // ½ρ(p_i − (b_i − z_i))² for bounds active at the last QP solution.
        for &(i, bound) in d.active {
            if let Some(pi) = d.pos[i] {
                ptrip.push((pi, pi));
                pvals.push(d.aug);
                q[pi] -= d.aug * (bound - d.z[i]);
            }
        }
    }
    (Assembly::new(nv, nv, &ptrip).matrix(&pvals), q)
}

fn qp_with_objective(
    d: &QpData,
    elastic: Option<f64>,
    opts: &SqpOptions,
    pm: CscMatrix<f64>,
    q: &mut Vec<f64>,
) -> QpOutcome {
    let nf = d.free.len();
    let m = d.c.len();
    let ns = if elastic.is_some() { 2 * m } else { 0 };
    let nv = nf + ns;
    let curvature = {
        // pᵀPp of the solution, to reject saddle steps of a non-convex P
        let pm2 = &pm;
        move |x: &[f64]| -> f64 {
            let mut acc = 0.0;
            for col in 0..pm2.n {
                for idx in pm2.colptr[col]..pm2.colptr[col + 1] {
                    let r = pm2.rowval[idx];
                    let v = pm2.nzval[idx] * x[r] * x[col];
                    acc += if r == col { v } else { 2.0 * v };
                }
            }
            acc
        }
    };
    if let Some(nu) = elastic {
        q.extend(std::iter::repeat_n(nu, ns));
    }
    // A rows: m equalities, then bounds (upper, lower per free variable with finite bound),
    // then the slack sign constraints.
    let mut atrip = Vec::with_capacity(d.jpat.len() + 2 * nf + 3 * ns);
    let mut avals = Vec::with_capacity(atrip.capacity());
    let mut b = Vec::with_capacity(m + 2 * nf + ns);
    for (k, &(r, c)) in d.jpat.iter().enumerate() {
        if let Some(pc) = d.pos[c] {
            atrip.push((r, pc));
            avals.push(d.jac[k]);
        }
    }
    b.extend(d.c.iter().map(|v| -v));
    if elastic.is_some() {
        for r in 0..m {
            atrip.push((r, nf + r));
            avals.push(-1.0);
            atrip.push((r, nf + m + r));
            avals.push(1.0);
        }
    }
    let mut row = m;
    let mut bound_rows: Vec<(usize, bool)> = Vec::new(); // (free index, upper)
    for (fi, &i) in d.free.iter().enumerate() {
        let ub = (d.hi[i] - d.z[i]).min(d.limit[i]);
        let lb = (d.z[i] - d.lo[i]).min(d.limit[i]);
        if ub.is_finite() {
            atrip.push((row, fi));
            avals.push(1.0);
            b.push(ub);
            bound_rows.push((fi, true));
            row += 1;
        }
        if lb.is_finite() {
            atrip.push((row, fi));
            avals.push(-1.0);
            b.push(lb);
            bound_rows.push((fi, false));
            row += 1;
        }
    }
    for s in 0..ns {
        atrip.push((row, nf + s));
        avals.push(-1.0);
        b.push(0.0);
        row += 1;
    }
    let am = Assembly::new(row, nv, &atrip).matrix(&avals);
    let cones = [
        SupportedConeT::ZeroConeT(m),
        SupportedConeT::NonnegativeConeT(row - m),
    ];
    // The elastic QP is a restoration step: clarabel's default 1e-8 gap and feasibility
    // tolerances cost it 70–130 interior-point iterations on the triple's QPs.
    let tol = if elastic.is_some() {
        ELASTIC_QP_TOL
    } else {
        1e-8
    };
    let settings = match DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(opts.qp_max_iter)
        .presolve_enable(false)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_feas(tol)
        .build()
    {
        Ok(s) => s,
        Err(e) => return QpOutcome::Failed(format!("settings: {e}")),
    };
    let mut solver = match DefaultSolver::new(&pm, q, &am, &b, &cones, settings) {
        Ok(s) => s,
        Err(e) => return QpOutcome::Failed(format!("setup: {e}")),
    };
    solver.solve();
    let sol = &solver.solution;
    let it = sol.iterations;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            return QpOutcome::Infeasible(it)
        }
        s => {
            // A QP that stalled close to a solution is still usable if finite and primal
            // feasible; with the filter line search also only if complementary. Measured:
            // a stalled QP with r_prim 3e-8 had a bound multiplier 0.12 on a bound 0.2
            // away; its step went uphill on the merit function and ended the triple
            // minimum-time solve in a line-search failure, as did accepting such QPs when
            // they were first-order descent directions of f. The merit line search keeps
            // the looser rule: with the strict one it did not solve the single swing-up
            // (R = 0.1) within 1000 iterations, with the loose one in 108.
            let compl = sol.z[m..]
                .iter()
                .zip(&sol.s[m..])
                .fold(0.0f64, |a, (y, s)| a.max((y * s).abs()));
            let complementary =
                compl <= STALLED_QP_COMPLEMENTARITY || opts.globalisation == Globalisation::Merit;
            if !(matches!(
                s,
                SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
            ) && sol.x.iter().all(|v| v.is_finite())
                && sol.r_prim.is_finite()
                && sol.r_prim < 1e-5
                && complementary)
            {
                return QpOutcome::Failed(format!("{s:?} after {it} iterations"));
            }
        }
    }
    let curv = curvature(&sol.x);
    if d.aug > 0.0 && (curv.is_nan() || curv <= 0.0) {
        return QpOutcome::Failed("non-positive curvature along the step".into());
    }
    let n = d.z.len();
    let mut p = vec![0.0; n];
    for (fi, &i) in d.free.iter().enumerate() {
        p[i] = sol.x[fi];
    }
    let lambda = sol.z[..m].to_vec();
    let mut mu = vec![0.0; n];
    let mut mu_lo = vec![0.0; n];
    let mut mu_hi = vec![0.0; n];
    for (k, &(fi, upper)) in bound_rows.iter().enumerate() {
        let v = sol.z[m + k];
        let i = d.free[fi];
        if upper {
            mu[i] += v;
            mu_hi[i] = v;
        } else {
            mu[i] -= v;
            mu_lo[i] = v;
        }
    }
    // linearised infeasibility ‖c + Jp‖₁
    let mut r = d.c.to_vec();
    for (k, &(rr, cc)) in d.jpat.iter().enumerate() {
        r[rr] += d.jac[k] * p[cc];
    }
    QpOutcome::Solved(QpSol {
        p,
        lambda,
        mu,
        mu_lo,
        mu_hi,
        lin_infeas: l1_norm(&r),
        iterations: it,
    })
}

/// Solves the NLP from `z0` (projected onto the bounds) with multipliers `lambda0`
/// (zeros if `None`). Deterministic.
pub fn solve(nlp: &dyn Nlp, z0: &[f64], lambda0: Option<&[f64]>, opts: &SqpOptions) -> SqpResult {
    let n = nlp.n();
    let m = nlp.m();
    let (lo, hi) = nlp.bounds();
    let mut z: Vec<f64> = (0..n)
        .map(|i| {
            z0.get(i)
                .copied()
                .unwrap_or(0.0)
                .clamp(lo[i].min(hi[i]), hi[i].max(lo[i]))
        })
        .collect();
    let mut lambda: Vec<f64> = match lambda0 {
        Some(l) if l.len() == m => l.to_vec(),
        _ => vec![0.0; m],
    };
    let free: Vec<usize> = (0..n).filter(|&i| lo[i] < hi[i]).collect();
    let mut pos = vec![None; n];
    for (k, &i) in free.iter().enumerate() {
        pos[i] = Some(k);
    }
    let jpat = nlp.jacobian_pattern();
    let hpat = nlp.hessian_pattern();
    let mut grad = vec![0.0; n];
    let mut jac = vec![0.0; jpat.len()];
    let mut hess = vec![0.0; hpat.len()];
    let mut hess_exact = vec![0.0; hpat.len()];
    let mut jrows: Vec<Vec<usize>> = vec![Vec::new(); m];
    for (k, &(r, _)) in jpat.iter().enumerate() {
        jrows[r].push(k);
    }
    let mut c = vec![0.0; m];
    let mut c_trial = vec![0.0; m];
    let mut nu = opts.merit_penalty;
    let mut history = Vec::new();
    let mut qp_total: u64 = 0;
    let mut elastic_next = false;
    let mut elastic_nu = opts.merit_penalty;
    let mut infeasible_streak = 0usize;
    let mut active: Vec<(usize, f64)> = Vec::new();

    let mut last_mu_lo = vec![0.0; n];
    let mut last_mu_hi = vec![0.0; n];
    let mut last_mu = vec![0.0; n];
    let mut pstruct = PStructure::new(free.len(), m, &pos, &hpat, &jpat);
    let mut last_delta = 0.0f64;
    let mut rho_aug = opts.augmented_rho;
    // Proximal floor of δ (a Levenberg–Marquardt-like trust region on the exact-Hessian
    // step): raised after a step the line search had to cut below 1/16, lowered after a
    // full step. With R = 0 the input has no curvature of its own and the QP steps run
    // from bound to bound, so that most of them were cut to α ≈ 1e-3.
    let mut prox = 0.0f64;
    // Working set of the active-set QP solve (per free variable: +1 upper, −1 lower bound,
    // 0 free), from the last QP solution.
    let mut side = vec![0i8; free.len()];
    let mut eqp_total: u64 = 0;
    // The last step was a full, non-elastic one.
    let mut last_full_step = false;

    nlp.constraints(&z, &mut c);
    let mut f = nlp.objective(&z);
    let mut dual_res = f64::INFINITY;
    // Filter (Wächter & Biegler 2006) of (θ, f) pairs a trial point must not be dominated
    // by; θ = ‖c‖₁. θ_max bounds the infeasibility, below θ_min steps are f-type.
    let mut filter: Vec<(f64, f64)> = Vec::new();
    let theta_start = l1_norm(&c).max(1.0);
    let theta_max = 1e4 * theta_start;
    let theta_min = 1e-4 * theta_start;

    let bound_violation =
        |z: &[f64]| (0..n).fold(0.0f64, |a, i| a.max(lo[i] - z[i]).max(z[i] - hi[i]));
    let finish = |status: SqpStatus,
                  z: Vec<f64>,
                  lambda: Vec<f64>,
                  f: f64,
                  c: &[f64],
                  dual: f64,
                  it: usize,
                  (qp, eqp): (u64, u64),
                  history: Vec<IterLog>| {
        let bv = bound_violation(&z);
        SqpResult {
            status,
            objective: f,
            primal_residual: inf_norm(c),
            dual_residual: dual,
            bound_violation: bv,
            z,
            lambda,
            iterations: it,
            qp_iterations: qp,
            active_set_solves: eqp,
            history,
        }
    };
    if !f.is_finite() || c.iter().any(|v| !v.is_finite()) {
        return finish(
            SqpStatus::NonFinite,
            z,
            lambda,
            f,
            &c,
            dual_res,
            0,
            (0, 0),
            history,
        );
    }

    for it in 0..opts.max_iter {
        let want_exact = opts.augmented_rho > 0.0;
        let have_exact = nlp.derivatives(
            &z,
            &lambda,
            &mut grad,
            &mut jac,
            &mut hess,
            if want_exact {
                Some(&mut hess_exact)
            } else {
                None
            },
        ) && want_exact;
        if grad.iter().chain(&jac).chain(&hess).any(|v| !v.is_finite()) {
            return finish(
                SqpStatus::NonFinite,
                z,
                lambda,
                f,
                &c,
                dual_res,
                it,
                (qp_total, eqp_total),
                history,
            );
        }
        // Least-squares multipliers λ = argmin ‖∇f + μ + Jᵀλ‖ (μ of the last QP) for the
        // Hessian: independent of the last QP's regularisation, which otherwise feeds back
        // (large δ → large QP multipliers → larger indefinite Hessian → larger δ).
        // Once the last step was a full one at a nearly feasible point, the multipliers
        // the step carried (the QP's) are kept instead: Newton's method on the KKT
        // conditions needs them for its fast local convergence. Measured (triple, R = 0,
        // 100 intervals, 2.0 s guess, threshold 1e-4): 74 SQP iterations in all instead of
        // 293, where the least-squares estimate, inconsistent with the step, made the last
        // phase creep.
        let keep_qp_multipliers = last_full_step && inf_norm(&c) < NEWTON_PRIMAL;
        if have_exact && it > 0 && !keep_qp_multipliers {
            let mut rhs: Vec<f64> = free.iter().map(|&i| -grad[i]).collect();
            rhs.extend(std::iter::repeat_n(0.0, m));
            let ls = pstruct.least_squares_multipliers(&jac, &active, &pos, &mut rhs);
            if let Some(l) = ls {
                lambda = l;
                nlp.derivatives(
                    &z,
                    &lambda,
                    &mut grad,
                    &mut jac,
                    &mut hess,
                    Some(&mut hess_exact),
                );
            }
        }
        let limit: Vec<f64> = (0..n).map(|i| nlp.step_limit(&z, i)).collect();
        let active_prev = active.clone();
        let data = QpData {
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
            active: &active_prev,
            jrows: &jrows,
            pq: None,
        };
        let mut qp_it = 0u32;
        let mut eqp_it = 0u32;
        let mut eqp_used = false;
        let grad_free: Vec<f64> = free.iter().map(|&i| grad[i]).collect();
        let ub_step: Vec<f64> = free.iter().map(|&i| (hi[i] - z[i]).min(limit[i])).collect();
        let lb_step: Vec<f64> = free
            .iter()
            .map(|&i| -(z[i] - lo[i]).min(limit[i]))
            .collect();
        let c1 = l1_norm(&c);
        // With the exact Hessian the regular QP is tried first every iteration
        // (restoration only when needed); otherwise restoration continues until the
        // linearised constraints are consistent again.
        let mut elastic = elastic_next && !have_exact;
        let mut sol = None;
        let mut exact_used = false;
        let mut pq_exact: Option<(CscMatrix<f64>, Vec<f64>)> = None;
        // The bounds of the augmented term: those active at the last QP solution. A bound
        // that this QP leaves again biases its solution (½ρ(p_i − d_i)² is not zero off the
        // bound, and the step need not be a descent direction of the merit), so such
        // bounds are dropped and the QP is solved again (at most three passes).
        let mut act = active_prev.clone();
        let mut pass = 0;
        while have_exact && sol.is_none() && !elastic && pass < 3 {
            pass += 1;
            // Inertia correction (IPOPT-style): the smallest δ of the schedule for which
            // P = H + δI + ρ(JᵀJ + Σ_active) is positive definite; δ is remembered.
            let mut delta = prox;
            let mut trials = 0;
            let mut ok = false;
            loop {
                if pstruct.reduced_positive_definite(&hess_exact, &jac, &act, &pos, delta) {
                    ok = true;
                    last_delta = delta;
                    break;
                }
                trials += 1;
                delta = if delta == 0.0 {
                    if last_delta == 0.0 {
                        DELTA_0
                    } else {
                        (last_delta / 3.0).max(DELTA_MIN)
                    }
                } else if last_delta == 0.0 {
                    100.0 * delta
                } else {
                    8.0 * delta
                };
                if delta > DELTA_MAX || trials > 40 {
                    break;
                }
            }
            // The QP by the active-set method from the last working set: one LDLᵀ per
            // pass instead of clarabel's interior-point iterations (15–40 on these QPs).
            if ok && pass == 1 {
                // A working set whose reduced Hessian is indefinite (it fixes fewer
                // variables than the bounds δ was chosen for) is retried with 10δ, as
                // IPOPT's inertia correction would, before clarabel's convexified QP.
                let mut eqp_delta = delta;
                for attempt in 0..=EQP_INERTIA_RETRIES {
                    let eqp_in = EqpData {
                        hpat: &hpat,
                        hess: &hess_exact,
                        jac: &jac,
                        grad_free: &grad_free,
                        c: &c,
                        lb: &lb_step,
                        ub: &ub_step,
                        pos: &pos,
                        delta: eqp_delta,
                    };
                    let mut trial_side = side.clone();
                    match pstruct.active_set_qp(&eqp_in, &mut trial_side) {
                        Ok(e) => {
                            eqp_it += e.solves as u32;
                            side = trial_side;
                            sol = Some(eqp_solution(e, &free, &side, n));
                            exact_used = true;
                            eqp_used = true;
                            if attempt > 0 {
                                last_delta = eqp_delta;
                            }
                            break;
                        }
                        Err(EqpFail::Inertia(k)) => {
                            eqp_it += k as u32;
                            eqp_delta = (10.0 * eqp_delta).max(DELTA_0);
                        }
                        // Not settled, or a working set whose linearised constraints are
                        // inconsistent (then the QP may be infeasible and need the elastic
                        // QP): clarabel. Measured: an elastic variant of the active-set
                        // method (rows relaxed at |λ_r| > ν) cycled on these QPs, and a
                        // quadratic-penalty restoration step ended one start of the
                        // R = 0 swing-up as falsely infeasible.
                        Err(EqpFail::Other(k)) => {
                            eqp_it += k as u32;
                            break;
                        }
                    }
                }
                if sol.is_some() {
                    break;
                }
            }
            // ρ of the augmented term: raised until P is positive definite (Finsler),
            // lowered again when it is not needed.
            if ok {
                // ρ ≤ ρ₀·10³ keeps the QP well conditioned; past that, δ grows instead.
                rho_aug = (rho_aug / 10.0).max(opts.augmented_rho);
                for _ in 0..12 {
                    let (pm, q) = pstruct.build(
                        &hess_exact,
                        &jac,
                        &grad,
                        &c,
                        &z,
                        &free,
                        &act,
                        &pos,
                        rho_aug,
                        delta,
                    );
                    if pstruct.positive_definite(&pm) {
                        pq_exact = Some((pm, q));
                        last_delta = delta;
                        break;
                    }
                    if rho_aug < RHO_GROWTH * opts.augmented_rho {
                        rho_aug *= 10.0;
                    } else {
                        delta = (8.0 * delta).max(DELTA_0);
                        if delta > DELTA_MAX {
                            break;
                        }
                    }
                }
            }
            let rho = rho_aug;
            if let Some(pq) = &pq_exact {
                let de = QpData {
                    aug: rho,
                    pq: Some(pq),
                    ..data
                };
                match solve_qp(&de, None, opts) {
                    QpOutcome::Solved(s) => {
                        qp_it += s.iterations;
                        let before = act.len();
                        act.retain(|&(i, b)| (z[i] + s.p[i] - b).abs() <= 1e-7 * (1.0 + b.abs()));
                        if act.len() == before {
                            sol = Some(s);
                            exact_used = true;
                        } else {
                            pq_exact = None;
                        }
                    }
                    QpOutcome::Infeasible(k) => {
                        qp_it += k;
                        elastic = true;
                    }
                    QpOutcome::Failed(_) => break,
                }
            } else {
                break;
            }
        }
        if !elastic && sol.is_none() {
            match solve_qp(&data, None, opts) {
                QpOutcome::Solved(s) => {
                    qp_it += s.iterations;
                    sol = Some(s);
                }
                QpOutcome::Infeasible(k) => {
                    qp_it += k;
                    elastic = true;
                }
                // clarabel may stall instead of certifying infeasibility: restore
                QpOutcome::Failed(_) => elastic = true,
            }
        }
        if elastic {
            elastic_nu = elastic_nu.max(nu);
            loop {
                let de = match &pq_exact {
                    Some(pq) => QpData {
                        aug: rho_aug,
                        pq: Some(pq),
                        ..data
                    },
                    None => data,
                };
                // Measured and dropped: a primal-dual interior-point solve of this QP on
                // the active-set method's KKT matrix (ρ‖v − w‖² in place of ρJᵀJ; 3–4
                // times cheaper per QP, same p and λ as clarabel on random QPs). On the
                // triple's restoration QPs (objective ~1e6, so clarabel's 1e-6 gap leaves
                // p off by ~20 along weakly curved directions) its exact solutions took
                // other steps: the 1.5 s start of the R = 0 swing-up 8.9 s instead of
                // 12.8 s, the 2.5 s start 9.0 s instead of 3.9 s, the 3.0 s start ended
                // falsely infeasible.
                match solve_qp(&de, Some(elastic_nu), opts) {
                    QpOutcome::Solved(s) => {
                        qp_it += s.iterations;
                        // Steering: raise ν while the linearised infeasibility is not reduced.
                        let poor = s.lin_infeas > 0.5 * c1 + 1e-12;
                        if poor && elastic_nu < opts.max_penalty {
                            elastic_nu = (elastic_nu * 10.0).min(opts.max_penalty);
                            sol = Some(s);
                            continue;
                        }
                        sol = Some(s);
                        break;
                    }
                    QpOutcome::Infeasible(_) => {
                        return finish(
                            SqpStatus::QpFailed("elastic QP reported infeasible".into()),
                            z,
                            lambda,
                            f,
                            &c,
                            dual_res,
                            it,
                            (qp_total, eqp_total),
                            history,
                        )
                    }
                    QpOutcome::Failed(r) => {
                        if elastic_nu > opts.merit_penalty && sol.is_some() {
                            // the last penalty that solved is kept
                            break;
                        }
                        if elastic_nu >= opts.max_penalty && inf_norm(&c) > opts.tol_primal {
                            // clarabel stalls at the infeasible stationary point (p = 0)
                            let constraint = blocking_bound(nlp, &free, &last_mu_lo, &last_mu_hi)
                                .unwrap_or_else(|| "dynamics defects".into());
                            let violation = inf_norm(&c);
                            return finish(
                                SqpStatus::Infeasible {
                                    constraint,
                                    violation,
                                },
                                z,
                                lambda,
                                f,
                                &c,
                                dual_res,
                                it,
                                (qp_total, eqp_total),
                                history,
                            );
                        }
                        return finish(
                            SqpStatus::QpFailed(r),
                            z,
                            lambda,
                            f,
                            &c,
                            dual_res,
                            it,
                            (qp_total, eqp_total),
                            history,
                        );
                    }
                }
            }
        }
        let Some(sol) = sol else {
            return finish(
                SqpStatus::QpFailed("no QP solution".into()),
                z,
                lambda,
                f,
                &c,
                dual_res,
                it,
                (qp_total, eqp_total),
                history,
            );
        };
        qp_total += qp_it as u64;
        eqp_total += eqp_it as u64;
        if !eqp_used {
            for (fi, &i) in free.iter().enumerate() {
                let tol = 1e-7 * (1.0 + (z[i] + sol.p[i]).abs());
                side[fi] = if sol.mu_hi[i] > 1e-9 && (ub_step[fi] - sol.p[i]).abs() <= tol {
                    1
                } else if sol.mu_lo[i] > 1e-9 && (sol.p[i] - lb_step[fi]).abs() <= tol {
                    -1
                } else {
                    0
                };
            }
        }
        last_mu.clone_from(&sol.mu);
        last_mu_lo.clone_from(&sol.mu_lo);
        last_mu_hi.clone_from(&sol.mu_hi);
        active.clear();
        for &i in &free {
            let zn = z[i] + sol.p[i];
            let tol = 1e-7 * (1.0 + zn.abs());
            if sol.mu_hi[i] > 1e-9 && (hi[i] - zn).abs() <= tol {
                active.push((i, hi[i]));
            } else if sol.mu_lo[i] > 1e-9 && (zn - lo[i]).abs() <= tol {
                active.push((i, lo[i]));
            }
        }

        // Convergence test at z with the QP multipliers.
        let lam_scale = inf_norm(&sol.lambda).max(1.0);
        let mut stat = grad.clone();
        for (k, &(r, cc)) in jpat.iter().enumerate() {
            stat[cc] += jac[k] * sol.lambda[r];
        }
        let mut dres: f64 = 0.0;
        let mut compl: f64 = 0.0;
        for &i in &free {
            dres = dres.max((stat[i] + sol.mu[i]).abs());
            if hi[i].is_finite() {
                compl = compl.max(sol.mu_hi[i].abs() * (hi[i] - z[i]).abs());
            }
            if lo[i].is_finite() {
                compl = compl.max(sol.mu_lo[i].abs() * (z[i] - lo[i]).abs());
            }
        }
        dual_res = dres.max(compl) / lam_scale;
        let primal = inf_norm(&c);
        let pnorm = inf_norm(&sol.p);
        let mut log = IterLog {
            objective: f,
            primal,
            dual: dual_res,
            step: 0.0,
            step_norm: pnorm,
            penalty: if elastic { elastic_nu } else { nu },
            qp_iterations: qp_it,
            active_set_solves: eqp_it,
            active_set: eqp_used,
            elastic,
            exact: exact_used,
            delta: last_delta,
        };
        if primal <= opts.tol_primal && dual_res <= opts.tol_dual {
            history.push(log);
            return finish(
                SqpStatus::Converged,
                z,
                sol.lambda,
                f,
                &c,
                dual_res,
                it,
                (qp_total, eqp_total),
                history,
            );
        }
        // Local infeasibility: the elastic QP at the largest penalty cannot reduce ‖c‖.
        if elastic && elastic_nu >= opts.max_penalty && sol.lin_infeas > 0.9 * c1 {
            infeasible_streak += 1;
        } else {
            infeasible_streak = 0;
        }
        if infeasible_streak >= 3 || (elastic && pnorm < 1e-10 && primal > opts.tol_primal) {
            history.push(log);
            let constraint =
                blocking_bound(nlp, &free, &last_mu_lo, &last_mu_hi).unwrap_or_else(|| {
                    let (r, _) = c.iter().enumerate().fold((0, 0.0), |a, (i, v)| {
                        if v.abs() > a.1 {
                            (i, v.abs())
                        } else {
                            a
                        }
                    });
                    nlp.constraint_name(r)
                });
            return finish(
                SqpStatus::Infeasible {
                    constraint,
                    violation: primal,
                },
                z,
                sol.lambda,
                f,
                &c,
                dual_res,
                it,
                (qp_total, eqp_total),
                history,
            );
        }
        elastic_next = elastic && sol.lin_infeas > 1e-9 * (1.0 + c1);

        // Merit penalty and predicted directional derivative.
        // ν ≥ 1.1‖λ‖∞ for descent; allowed to fall by half per iteration so that a
        // restoration phase (large elastic ν) does not freeze the line search afterwards.
        let lam_inf = inf_norm(&sol.lambda);
        let nu_req = 1.1 * lam_inf + 1e-3;
        nu = if nu < nu_req {
            nu_req.max(2.0 * nu).min(if elastic {
                elastic_nu.max(nu_req)
            } else {
                f64::INFINITY
            })
        } else {
            nu_req.max(0.5 * nu).max(opts.merit_penalty.min(nu))
        };
        if !elastic {
            elastic_nu = opts.merit_penalty.max(nu);
        }
        let gp: f64 = grad.iter().zip(&sol.p).map(|(a, b)| a * b).sum();
        let dphi = gp - nu * (c1 - sol.lin_infeas);
        let phi0 = f + nu * c1;
        let mut alpha = 1.0;
        let mut z_trial = vec![0.0; n];
        let mut accepted = false;
        let theta0 = c1;
        let f0 = f;
        // Acceptance of a trial point (f_t, θ_t = ‖c‖₁) at step length a, by the merit
        // test (`merit`) or the filter: None if rejected, Some(true) if accepted and the
        // filter is to be augmented with the current point.
        let test = |merit: bool, f_t: f64, th_t: f64, a: f64| -> Option<bool> {
            if !(f_t.is_finite() && th_t.is_finite()) {
                return None;
            }
            // A rounding allowance: near a solution f and φ change by less than their
            // rounding error and an exact comparison rejects every step.
            let roundoff = 10.0 * f64::EPSILON * (1.0 + phi0.abs());
            if merit {
                let phi = f_t + nu * th_t;
                // In filter mode (the fallback) the point left is added to the filter, so
                // that later steps cannot return to it.
                return (phi <= phi0 + opts.armijo * a * dphi.min(0.0) + roundoff)
                    .then_some(opts.globalisation == Globalisation::Filter);
            }
            if th_t >= theta_max || filter.iter().any(|&(th, fj)| th_t >= th && f_t >= fj) {
                return None;
            }
            let switching = gp < 0.0
                && a * (-gp).powf(FILTER_S_PHI) > FILTER_DELTA * theta0.powf(FILTER_S_THETA);
            let armijo = f_t <= f0 + opts.armijo * a * gp + roundoff;
            if switching && theta0 <= theta_min {
                return armijo.then_some(false);
            }
            let decrease = th_t <= (1.0 - FILTER_GAMMA_THETA) * theta0
                || f_t <= f0 - FILTER_GAMMA_F * theta0 + roundoff;
            decrease.then_some(!(switching && armijo))
        };
        let modes: &[bool] = match opts.globalisation {
            Globalisation::Filter => &[false, true],
            Globalisation::Merit => &[true],
        };
        let mut augment = false;
        'modes: for &merit in modes {
            alpha = 1.0;
            let mut soc_tried = false;
            while alpha >= opts.min_step {
                for i in 0..n {
                    z_trial[i] =
                        (z[i] + alpha * sol.p[i]).clamp(lo[i].min(hi[i]), hi[i].max(lo[i]));
                }
                nlp.constraints(&z_trial, &mut c_trial);
                let f_trial = nlp.objective(&z_trial);
                let th_trial = l1_norm(&c_trial);
                if let Some(a) = test(merit, f_trial, th_trial, alpha) {
                    z.clone_from(&z_trial);
                    c.clone_from(&c_trial);
                    f = f_trial;
                    accepted = true;
                    augment = a;
                    break 'modes;
                }
                // Second-order correction (once): re-solve the QP with c(z+p) − Jp.
                if alpha == 1.0
                    && !soc_tried
                    && primal < 1e-3
                    && !elastic
                    && (merit || th_trial >= theta0)
                {
                    soc_tried = true;
                    let mut c_soc = c_trial.clone();
                    for (k, &(r, cc)) in jpat.iter().enumerate() {
                        c_soc[r] -= jac[k] * sol.p[cc];
                    }
                    let soc = if eqp_used {
                        // same matrix, new right-hand side, from the step's working set
                        let eqp_in = EqpData {
                            hpat: &hpat,
                            hess: &hess_exact,
                            jac: &jac,
                            grad_free: &grad_free,
                            c: &c_soc,
                            lb: &lb_step,
                            ub: &ub_step,
                            pos: &pos,
                            delta: last_delta,
                        };
                        let mut soc_side = side.clone();
                        match pstruct.active_set_qp(&eqp_in, &mut soc_side) {
                            Ok(e) => {
                                eqp_total += e.solves as u64;
                                Some(eqp_solution(e, &free, &soc_side, n))
                            }
                            Err(k) => {
                                eqp_total += k.solves() as u64;
                                None
                            }
                        }
                    } else {
                        let pq_soc = exact_used.then(|| {
                            pstruct.build(
                                &hess_exact,
                                &jac,
                                &grad,
                                &c_soc,
                                &z,
                                &free,
                                &act,
                                &pos,
                                rho_aug,
                                last_delta,
                            )
                        });
                        let d2 = match &pq_soc {
                            Some(pq) => QpData {
                                c: &c_soc,
                                aug: rho_aug,
                                pq: Some(pq),
                                ..data
                            },
                            None => QpData { c: &c_soc, ..data },
                        };
                        match solve_qp(&d2, None, opts) {
                            QpOutcome::Solved(s2) => {
                                qp_total += s2.iterations as u64;
                                Some(s2)
                            }
                            _ => None,
                        }
                    };
                    if let Some(s2) = soc {
                        let mut zs = vec![0.0; n];
                        for i in 0..n {
                            zs[i] = (z[i] + s2.p[i]).clamp(lo[i].min(hi[i]), hi[i].max(lo[i]));
                        }
                        let mut cs = vec![0.0; m];
                        nlp.constraints(&zs, &mut cs);
                        let fs = nlp.objective(&zs);
                        if let Some(a) = test(merit, fs, l1_norm(&cs), 1.0) {
                            z = zs;
                            c = cs;
                            f = fs;
                            accepted = true;
                            augment = a;
                            break 'modes;
                        }
                    }
                }
                alpha *= 0.5;
            }
        }
        if augment {
            filter.push((
                (1.0 - FILTER_GAMMA_THETA) * theta0,
                f0 - FILTER_GAMMA_F * theta0,
            ));
        }
        if !accepted {
            history.push(log);
            let status = if primal <= opts.tol_primal && dual_res <= opts.tol_dual_acceptable {
                SqpStatus::Acceptable { dual: dual_res }
            } else {
                SqpStatus::LineSearchFailed
            };
            return finish(
                status,
                z,
                lambda,
                f,
                &c,
                dual_res,
                it + 1,
                (qp_total, eqp_total),
                history,
            );
        }
        log.step = alpha;
        last_full_step = alpha >= 1.0 && !elastic;
        if exact_used {
            if alpha >= 1.0 {
                prox = if prox > 1e-8 { prox / 10.0 } else { 0.0 };
            } else if alpha <= 1.0 / 16.0 && primal < 1e-3 {
                prox = (10.0 * prox).clamp(PROX_0, PROX_MAX);
            }
        }
        history.push(log);
        // Only bounds the accepted point actually sits on stay active for the next QP's
        // augmented term (a shortened step leaves the others).
        active.retain(|&(i, b)| (z[i] - b).abs() <= 1e-9 * (1.0 + b.abs()));
        // Multipliers move with the step (λ ← λ + α(λ_QP − λ)).
        // (the convexified path takes the QP multipliers as they are).
        if exact_used {
            for (l, s) in lambda.iter_mut().zip(&sol.lambda) {
                *l += alpha * (s - *l);
            }
        } else {
            lambda = sol.lambda;
        }
    }
    let it = opts.max_iter;
    finish(
        SqpStatus::IterationLimit,
        z,
        lambda,
        f,
        &c,
        dual_res,
        it,
        (qp_total, eqp_total),
        history,
    )
}

/// The bound family with the largest total multiplier in the last QP, if any is active.
fn blocking_bound(nlp: &dyn Nlp, free: &[usize], mu_lo: &[f64], mu_hi: &[f64]) -> Option<String> {
    let mut totals: Vec<(String, f64, usize)> = Vec::new();
    for &i in free {
        for (upper, v) in [(true, mu_hi[i]), (false, mu_lo[i])] {
            if v.abs() > 1e-9 {
                let name = nlp.bound_name(i, upper);
                match totals.iter_mut().find(|t| t.0 == name) {
                    Some(t) => {
                        t.1 += v.abs();
                        t.2 += 1;
                    }
                    None => totals.push((name, v.abs(), 1)),
                }
            }
        }
    }
    totals
        .into_iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(name, _, count)| format!("{name} (active at {count} points)"))
}

#[cfg(test)]
mod tests {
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
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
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
                assert!(
                    (sol.nu[i] - reference.mu[i]).abs() < 1e-5 * (1.0 + reference.mu[i].abs()),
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
