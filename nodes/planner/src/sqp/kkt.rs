//! The KKT structure of the exact-Hessian QP in the free variables: the pattern of
//! `P = H + δI + ρ(JᵀJ + Σ_active e_ie_iᵀ)` and of the KKT matrix `[H + δI, Jᵀ; J, −εI]`,
//! assembled once per solve, with one symbolic LDLᵀ (QDLDL) whose values are refactored
//! for the inertia test, the least-squares multipliers and the active-set QP
//! (`active_set.rs`).

use clarabel::algebra::CscMatrix;
use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};

use super::sparse::{positive_count, Assembly};

/// Fixed sparsity of the inertia-corrected QP Hessian in the free variables,
/// `P = H + δI + ρ(JᵀJ + Σ_active e_ie_iᵀ)`, assembled once per solve.
pub(super) struct PStructure {
    pub(super) asm: Assembly,
    /// hpat index of each kept Hessian triplet (both ends free), in triplet order.
    pub(super) hess_idx: Vec<usize>,
    /// Unique free Jacobian entries: (row, free column) and the jpat indices summed.
    pub(super) jentries: Vec<(usize, usize, Vec<usize>)>,
    /// Pairs (entry a, entry b) of one row (a ≤ b) whose product enters JᵀJ.
    pairs: Vec<(usize, usize)>,
    pub(super) nf: usize,
    /// AMD ordering found at the first factorisation (the pattern never changes).
    perm: Option<Vec<usize>>,
    /// KKT matrix `[H + δI, Jᵀ; J, −εI]` (upper triangle): hess triplets, then the free
    /// Jacobian entries, then the nf + m diagonal.
    pub(super) kkt: Assembly,
    /// LDLᵀ of the KKT matrix, kept across iterations: the pattern never changes, so
    /// later factorisations only refactor the values (no ordering, no symbolic step).
    pub(super) kkt_fact: Option<QDLDLFactorisation<f64>>,
    /// 0..nnz, the positions of all KKT values (for `update_values`).
    kkt_idx: Vec<usize>,
    pub(super) m: usize,
}

impl PStructure {
    pub(super) fn new(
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
    pub(super) fn build(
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
        let jv = self.free_jacobian(jac);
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

    /// The Jacobian's values at the unique free entries [`Self::jentries`] (duplicates of
    /// the pattern summed), from `jac` in the problem's pattern order.
    pub(super) fn free_jacobian(&self, jac: &[f64]) -> Vec<f64> {
        self.jentries
            .iter()
            .map(|e| e.2.iter().map(|&k| jac[k]).sum())
            .collect()
    }

    /// Whether the upper-triangular `p` is positive definite (LDLᵀ without
    /// regularisation, all pivots positive).
    pub(super) fn positive_definite(&mut self, p: &CscMatrix<f64>) -> bool {
        let n = self.nf;
        positive_count(p, &mut self.perm).is_some_and(|k| k == n)
    }

    /// Solves `[I, Jᵀ; J, −εI] [x; λ] = rhs` (rhs = [−(∇f + μ); 0]) for the least-squares
    /// multipliers λ; None if the factorisation fails.
    pub(super) fn least_squares_multipliers(
        &mut self,
        jac: &[f64],
        active: &[(usize, f64)],
        pos: &[Option<usize>],
        rhs: &mut [f64],
    ) -> Option<Vec<f64>> {
        let mut vals = vec![0.0; self.hess_idx.len()];
        vals.extend(self.free_jacobian(jac));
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
    pub(super) fn reduced_positive_definite(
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
        vals.extend(self.free_jacobian(jac));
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
    pub(super) fn kkt_factor(&mut self, vals: &[f64]) -> Option<&mut QDLDLFactorisation<f64>> {
        let nz = self.kkt.values(vals);
        self.kkt_refactor(&nz)
    }

    /// As [`Self::kkt_factor`] from the KKT matrix's nzval.
    pub(super) fn kkt_refactor(&mut self, nz: &[f64]) -> Option<&mut QDLDLFactorisation<f64>> {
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
}
