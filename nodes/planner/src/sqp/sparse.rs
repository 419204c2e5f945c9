//! Sparse building blocks of the SQP solver: a column-compressed matrix assembled from a
//! fixed triplet pattern, vector norms, and the inertia count of an LDLᵀ.

use clarabel::algebra::CscMatrix;
use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};

/// Column-compressed matrix assembled from a fixed triplet pattern: `map[k]` is the
/// position of triplet k in `nzval` (duplicates share a position).
pub(super) struct Assembly {
    pub(super) colptr: Vec<usize>,
    pub(super) rowval: Vec<usize>,
    map: Vec<usize>,
    pub(super) rows: usize,
    pub(super) cols: usize,
}

impl Assembly {
    /// The pattern of a `rows × cols` matrix with entries at `trip` (row, col).
    pub(super) fn new(rows: usize, cols: usize, trip: &[(usize, usize)]) -> Self {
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
    pub(super) fn values(&self, vals: &[f64]) -> Vec<f64> {
        let mut nz = vec![0.0; self.rowval.len()];
        for (k, &v) in vals.iter().enumerate() {
            nz[self.map[k]] += v;
        }
        nz
    }

    /// The matrix with triplet values `vals`.
    pub(super) fn matrix(&self, vals: &[f64]) -> CscMatrix<f64> {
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

/// ‖v‖∞.
pub(super) fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, &b| a.max(b.abs()))
}

/// ‖v‖₁.
pub(super) fn l1_norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x.abs()).sum()
}

/// Number of positive pivots of an LDLᵀ (no regularisation) of the upper-triangular
/// `a`, or None if it fails or has a zero or non-finite pivot. `perm` caches the ordering.
pub(super) fn positive_count(a: &CscMatrix<f64>, perm: &mut Option<Vec<usize>>) -> Option<usize> {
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
