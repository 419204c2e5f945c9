//! The primal-dual active-set QP method (Hintermüller, Ito & Kunisch 2002) on the KKT
//! structure of `kkt.rs`: one LDLᵀ refactorisation per working-set pass.

use super::kkt::PStructure;
use super::qp::QpSol;
use super::sparse::{inf_norm, l1_norm};

/// Relative accuracy of the active-set solve's stationarity and constraint residuals
/// (clarabel's default feasibility tolerance).
const EQP_TOL: f64 = 1e-8;
/// Largest number of working-set passes of [`PStructure::active_set_qp`].
const EQP_MAX_SOLVES: usize = 30;
/// −ε of the KKT matrix's constraint block in the active-set solve (refined away).
const EQP_EPS: f64 = 1e-9;
/// Iterative-refinement passes against the matrix without the −εI block.
const REFINEMENT_PASSES: usize = 3;

/// Why [`PStructure::active_set_qp`] gave up, with the LDLᵀ solves it spent.
#[derive(Debug, Clone, Copy)]
pub(super) enum EqpFail {
    /// A working set's KKT matrix has the wrong inertia: the reduced Hessian of `H + δI`
    /// on its null space is not positive definite (δ was chosen for the bounds active at
    /// the current point, and this working set fixes fewer variables).
    Inertia(usize),
    /// Not settled, singular, inaccurate, or linearised constraints inconsistent.
    Other(usize),
}

impl EqpFail {
    /// LDLᵀ solves spent before giving up.
    pub(super) fn solves(self) -> usize {
        match self {
            Self::Inertia(k) | Self::Other(k) => k,
        }
    }
}

/// Inputs of [`PStructure::active_set_qp`]; vectors over the free variables unless said.
pub(super) struct EqpData<'a> {
    /// Hessian pattern (all n variables, upper triangle) and its values.
    pub(super) hpat: &'a [(usize, usize)],
    pub(super) hess: &'a [f64],
    /// Jacobian values in the problem's pattern order.
    pub(super) jac: &'a [f64],
    pub(super) grad_free: &'a [f64],
    /// Constraint values (length m).
    pub(super) c: &'a [f64],
    /// Step bounds `lb ≤ p ≤ ub` (±∞ where none).
    pub(super) lb: &'a [f64],
    pub(super) ub: &'a [f64],
    /// Position of each of the n variables among the free ones.
    pub(super) pos: &'a [Option<usize>],
    pub(super) delta: f64,
}

/// Solution of [`PStructure::active_set_qp`] in the free variables.
pub(super) struct EqpSol {
    pub(super) p: Vec<f64>,
    pub(super) lambda: Vec<f64>,
    /// Net bound multiplier (upper − lower) per free variable.
    pub(super) nu: Vec<f64>,
    pub(super) lin_infeas: f64,
    pub(super) solves: usize,
}

/// The QP solution (in all n variables) of an active-set solve with final working set
/// `side`.
pub(super) fn eqp_solution(e: EqpSol, free: &[usize], side: &[i8], n: usize) -> QpSol {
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

/// The working set's last additions, for the repair of an inconsistent set: the set before
/// them (with the last releases) and the additions (variable, side, violation), most
/// violated first.
struct Additions {
    before: Vec<i8>,
    added: Vec<(usize, i8, f64)>,
}

impl PStructure {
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
    pub(super) fn active_set_qp(
        &mut self,
        d: &EqpData,
        side: &mut [i8],
    ) -> Result<EqpSol, EqpFail> {
        let nf = self.nf;
        let gscale = 1.0 + d.grad_free.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let cscale = 1.0 + inf_norm(d.c);
        let jv = self.free_jacobian(d.jac);
        let mut last = Additions {
            before: side.to_vec(),
            added: Vec::new(),
        };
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
            let (vals, rhs) = self.working_set_system(d, side, &t, &jv);
            let x = self.refined_solve(&vals, &rhs, 1e-14 * (gscale + cscale), solves)?;
            let mut p = x[..nf].to_vec();
            for i in 0..nf {
                if side[i] != 0 {
                    p[i] = t[i];
                }
            }
            let lambda = x[nf..].to_vec();
            let (st, lin) = self.residuals(d, &jv, &p, &lambda);
            let free_res = (0..nf)
                .filter(|&i| side[i] == 0)
                .fold(0.0f64, |a, i| a.max(st[i].abs()));
            let con_res = inf_norm(&lin);
            if con_res > EQP_TOL * cscale && last.added.len() > 1 {
                // The bounds added last made the working set's equalities inconsistent
                // (fixing too many variables): back to the last set with only the more
                // violated half of them (the releases stay).
                last.added.truncate(last.added.len() / 2);
                side.copy_from_slice(&last.before);
                for &(i, s, _) in &last.added {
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
            if !update_working_set(side, &mut last, &p, &nu, d, 1e-10 * gscale) {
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

    /// KKT values (in the KKT triplet order) and right-hand side of the equality QP of the
    /// working set `side`: its variables fixed at their bound values `t` (unit rows, their
    /// columns moved to the right-hand side), the others with `H + δI`.
    fn working_set_system(
        &self,
        d: &EqpData,
        side: &[i8],
        t: &[f64],
        jv: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let (nf, m) = (self.nf, self.m);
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
        for (e, &j) in self.jentries.iter().zip(jv) {
            if side[e.1] != 0 {
                vals.push(0.0);
                rhs[nf + e.0] -= j * t[e.1];
            } else {
                vals.push(j);
            }
        }
        vals.extend((0..nf).map(|i| if side[i] != 0 { 1.0 } else { d.delta }));
        vals.extend(std::iter::repeat_n(-EQP_EPS, m));
        (vals, rhs)
    }

    /// Solves the KKT system with values `vals` for `rhs`: LDLᵀ with the −εI block, then
    /// iterative refinement against the matrix without it until the residual is below
    /// `tol`. Fails with the solves spent (`solves`) if the matrix is singular, has the
    /// wrong inertia (not nf positive pivots) or the solution is not finite.
    fn refined_solve(
        &mut self,
        vals: &[f64],
        rhs: &[f64],
        tol: f64,
        solves: usize,
    ) -> Result<Vec<f64>, EqpFail> {
        let (nf, m) = (self.nf, self.m);
        let nz = self.kkt.values(vals);
        let Some(f) = self.kkt_refactor(&nz) else {
            return Err(EqpFail::Other(solves));
        };
        if f.D.iter().filter(|v| **v > 0.0).count() != nf {
            return Err(EqpFail::Inertia(solves));
        }
        let mut x = rhs.to_vec();
        f.solve(&mut x);
        let (colptr, rowval) = (&self.kkt.colptr, &self.kkt.rowval);
        for _ in 0..REFINEMENT_PASSES {
            let mut r = rhs.to_vec();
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
            if inf_norm(&r) <= tol {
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
        Ok(x)
    }

    /// Stationarity `g + (H + δI)p + Jᵀλ` per free variable (0 off the working set at a
    /// solution, minus the bound multiplier on it) and the linearised constraints
    /// `c + Jp`.
    fn residuals(
        &self,
        d: &EqpData,
        jv: &[f64],
        p: &[f64],
        lambda: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let mut st: Vec<f64> = (0..self.nf)
            .map(|i| d.grad_free[i] + d.delta * p[i])
            .collect();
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
        for (e, &j) in self.jentries.iter().zip(jv) {
            st[e.1] += j * lambda[e.0];
            lin[e.0] += j * p[e.1];
        }
        (st, lin)
    }
}

/// One working-set update of the active-set method: bounds whose multiplier `nu` has the
/// wrong sign (beyond `tol_mu`) leave, violated bounds enter (recorded in `last`, most
/// violated first, with the set they apply to). Returns whether the set changed.
fn update_working_set(
    side: &mut [i8],
    last: &mut Additions,
    p: &[f64],
    nu: &[f64],
    d: &EqpData,
    tol_mu: f64,
) -> bool {
    last.added.clear();
    let mut changed = false;
    for i in 0..side.len() {
        let new = match side[i] {
            1 if nu[i] < -tol_mu => 0,
            -1 if nu[i] > tol_mu => 0,
            0 if p[i] > d.ub[i] + 1e-10 * (1.0 + d.ub[i].abs()) => {
                last.added.push((i, 1, p[i] - d.ub[i]));
                0
            }
            0 if p[i] < d.lb[i] - 1e-10 * (1.0 + d.lb[i].abs()) => {
                last.added.push((i, -1, d.lb[i] - p[i]));
                0
            }
            s => s,
        };
        if new != side[i] {
            side[i] = new;
            changed = true;
        }
    }
    // side now has the releases; `before` is the set they apply to
    last.before.copy_from_slice(side);
    last.added
        .sort_by(|a, b| b.2.total_cmp(&a.2).then(a.0.cmp(&b.0)));
    for &(i, s, _) in &last.added {
        side[i] = s;
        changed = true;
    }
    changed
}
