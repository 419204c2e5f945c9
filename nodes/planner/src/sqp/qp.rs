//! The clarabel adapter: one SQP sub-problem `min ½pᵀPp + qᵀp  s.t.  c + Jp = 0,
//! lb ≤ p ≤ ub` (optionally elastic, Fletcher's Sℓ1QP) as a clarabel conic problem —
//! equalities in a zero cone, bounds and slack signs in a non-negative cone — and its
//! solution back in all n variables.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolution, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::sparse::{l1_norm, Assembly};
use super::{Globalisation, SqpOptions};

/// Largest |multiplier × slack| of a bound in a stalled QP whose solution is used.
const STALLED_QP_COMPLEMENTARITY: f64 = 1e-6;
/// Gap and feasibility tolerance of clarabel on the elastic QP (a restoration step, solved
/// loosely: clarabel's default 1e-8 costs it 70–130 interior-point iterations on the
/// triple's QPs; docs/planning.md has the measurement).
const ELASTIC_QP_TOL: f64 = 1e-6;
/// Gap and feasibility tolerance of clarabel on the other QPs (its default).
const QP_TOL: f64 = 1e-8;

/// The QP at one iterate, in the free variables.
#[derive(Clone, Copy)]
pub(super) struct QpData<'a> {
    /// Largest |p_i| per variable (the problem's step limit).
    pub(super) limit: &'a [f64],
    /// The free variables (lo < hi) and each variable's position among them.
    pub(super) free: &'a [usize],
    pub(super) pos: &'a [Option<usize>],
    /// The iterate and the bounds (length n).
    pub(super) z: &'a [f64],
    pub(super) lo: &'a [f64],
    pub(super) hi: &'a [f64],
    /// ∇f (n) and c (m).
    pub(super) grad: &'a [f64],
    pub(super) c: &'a [f64],
    /// Jacobian pattern and values.
    pub(super) jpat: &'a [(usize, usize)],
    pub(super) jac: &'a [f64],
    /// Hessian pattern (upper triangle) and values.
    pub(super) hpat: &'a [(usize, usize)],
    pub(super) hess: &'a [f64],
    /// ρ of the augmented term ½ρ‖c + Jp‖² (0: none).
    pub(super) aug: f64,
    /// Variables whose bound was active in the last QP: (variable, bound value).
    pub(super) active: &'a [(usize, f64)],
    /// The Jacobian entries (indices into `jpat`) per row.
    pub(super) jrows: &'a [Vec<usize>],
    /// A precomputed objective (P upper triangle and q, in the free variables) that
    /// replaces the one built from `hess` and `aug` (the inertia-corrected exact Hessian).
    pub(super) pq: Option<&'a (CscMatrix<f64>, Vec<f64>)>,
}

/// Solution of one QP.
pub(super) struct QpSol {
    /// The step, length n (0 on fixed variables).
    pub(super) p: Vec<f64>,
    /// Equality multipliers (m).
    pub(super) lambda: Vec<f64>,
    /// Net bound multiplier per variable (upper − lower), and each side's.
    pub(super) mu: Vec<f64>,
    pub(super) mu_lo: Vec<f64>,
    pub(super) mu_hi: Vec<f64>,
    /// ‖c + Jp‖₁.
    pub(super) lin_infeas: f64,
    /// Interior-point iterations.
    pub(super) iterations: u32,
}

/// How a QP solve ended.
pub(super) enum QpOutcome {
    Solved(QpSol),
    /// Certified infeasible after that many interior-point iterations.
    Infeasible(u32),
    /// Numerical failure; the reason.
    Failed(String),
}

/// Solves the QP of `d` with clarabel; `elastic` = Some(ν) solves the elastic QP with
/// penalty ν on the slacks of `c + Jp = s⁺ − s⁻`.
pub(super) fn solve_qp(d: &QpData, elastic: Option<f64>, opts: &SqpOptions) -> QpOutcome {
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

/// The constraint rows of the QP in clarabel's form `A v + s = b`: the m equalities
/// (with the elastic slacks' columns), then an upper and a lower row per free variable
/// with a finite step bound, then the slacks' signs. Also the (free index, upper) of each
/// bound row, in order.
struct Rows {
    a: CscMatrix<f64>,
    b: Vec<f64>,
    bound_rows: Vec<(usize, bool)>,
}

fn constraint_rows(d: &QpData, ns: usize) -> Rows {
    let nf = d.free.len();
    let m = d.c.len();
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
    if ns > 0 {
        for r in 0..m {
            atrip.push((r, nf + r));
            avals.push(-1.0);
            atrip.push((r, nf + m + r));
            avals.push(1.0);
        }
    }
    let mut row = m;
    let mut bound_rows: Vec<(usize, bool)> = Vec::new();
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
    Rows {
        a: Assembly::new(row, nf + ns, &atrip).matrix(&avals),
        b,
        bound_rows,
    }
}

/// pᵀPp of the upper-triangular `pm` (the curvature along a step).
fn curvature(pm: &CscMatrix<f64>, x: &[f64]) -> f64 {
    let mut acc = 0.0;
    for col in 0..pm.n {
        for idx in pm.colptr[col]..pm.colptr[col + 1] {
            let r = pm.rowval[idx];
            let v = pm.nzval[idx] * x[r] * x[col];
            acc += if r == col { v } else { 2.0 * v };
        }
    }
    acc
}

/// The QP of `d` with objective (`pm`, `q`) by clarabel.
fn qp_with_objective(
    d: &QpData,
    elastic: Option<f64>,
    opts: &SqpOptions,
    pm: CscMatrix<f64>,
    q: &mut Vec<f64>,
) -> QpOutcome {
    let m = d.c.len();
    let ns = if elastic.is_some() { 2 * m } else { 0 };
    if let Some(nu) = elastic {
        q.extend(std::iter::repeat_n(nu, ns));
    }
    let rows = constraint_rows(d, ns);
    let cones = [
        SupportedConeT::ZeroConeT(m),
        SupportedConeT::NonnegativeConeT(rows.b.len() - m),
    ];
    let tol = if elastic.is_some() {
        ELASTIC_QP_TOL
    } else {
        QP_TOL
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
    let mut solver = match DefaultSolver::new(&pm, q, &rows.a, &rows.b, &cones, settings) {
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
        s if stalled_but_usable(s, sol, m, opts) => {}
        s => return QpOutcome::Failed(format!("{s:?} after {it} iterations")),
    }
    let curv = curvature(&pm, &sol.x);
    if d.aug > 0.0 && (curv.is_nan() || curv <= 0.0) {
        // a saddle step of a non-convex P
        return QpOutcome::Failed("non-positive curvature along the step".into());
    }
    QpOutcome::Solved(qp_solution(d, sol, &rows.bound_rows))
}

/// Whether a QP that stopped with status `s` (neither solved nor infeasible) is close
/// enough to a solution to use: stalled (iteration limit or insufficient progress),
/// finite, primal feasible to 1e-5 and — with the filter line search — complementary to
/// [`STALLED_QP_COMPLEMENTARITY`]. A stalled QP with a bound multiplier far from its bound
/// can go uphill on the merit function; the merit line search keeps the looser rule
/// (docs/planning.md has the measurements behind both).
fn stalled_but_usable(
    s: SolverStatus,
    sol: &DefaultSolution<f64>,
    m: usize,
    opts: &SqpOptions,
) -> bool {
    let compl = sol.z[m..]
        .iter()
        .zip(&sol.s[m..])
        .fold(0.0f64, |a, (y, s)| a.max((y * s).abs()));
    let complementary =
        compl <= STALLED_QP_COMPLEMENTARITY || opts.globalisation == Globalisation::Merit;
    matches!(
        s,
        SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
    ) && sol.x.iter().all(|v| v.is_finite())
        && sol.r_prim.is_finite()
        && sol.r_prim < 1e-5
        && complementary
}

/// clarabel's solution in all n variables: the step, the equality multipliers and the
/// bound multipliers of each bound row, and the linearised infeasibility ‖c + Jp‖₁.
fn qp_solution(d: &QpData, sol: &DefaultSolution<f64>, bound_rows: &[(usize, bool)]) -> QpSol {
    let m = d.c.len();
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
    let mut r = d.c.to_vec();
    for (k, &(rr, cc)) in d.jpat.iter().enumerate() {
        r[rr] += d.jac[k] * p[cc];
    }
    QpSol {
        p,
        lambda,
        mu,
        mu_lo,
        mu_hi,
        lin_infeas: l1_norm(&r),
        iterations: sol.iterations,
    }
}
