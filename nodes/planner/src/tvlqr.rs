//! Time-varying LQ gains along a plan (docs/planning.md): linearise along (x*(t), u*(t)) with the
//! exact Jacobian ([`CartPendulum::jacobian`], forward-mode AD), integrate the Riccati
//! differential equation `−Ṗ = AᵀP + PA − P B R⁻¹ Bᵀ P + Q` backwards from
//! P(T) = the infinite-horizon LQR solution at the target equilibrium with the adaptive
//! Dormand–Prince integrator on the upper triangle of the symmetric P, and output
//! `K(t) = R⁻¹ B(t)ᵀ P(t)` (1×(2N+3)) on the plan's time grid. The feedback is
//! `u = u*(t) − K(t)(x − x*(t))` until T, then the constant LQR gain.
//!
//! Between plan points x*(t) is the scheme's state interpolant (cubic Hermite from the
//! knot states and derivatives for Hermite–Simpson, the quadratic of the trapezoidal
//! rule) and u*(t) the scheme's input interpolant ([`crate::verify::input_at`]).

use nalgebra::{DMatrix, DVector};
use pendulum_model::{dopri5_at, lqr, CartPendulum, Dopri5Options, Equilibrium};
use serde::{Deserialize, Serialize};

use crate::collocation::Scheme;
use crate::verify::input_at;

/// Errors of [`tvlqr`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TvlqrError {
    /// The LQR at the target failed.
    #[error("terminal LQR: {0}")]
    Lqr(#[from] pendulum_model::LqrError),
    /// The backward integration failed.
    #[error("Riccati integration: {0}")]
    Integrate(#[from] pendulum_model::IntegrateError),
    /// Bad weights or plan (message says which).
    #[error("{0}")]
    Bad(String),
}

/// Weights of the LQ problem: Q = diag(q) (length 2N+3), scalar R.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LqWeights {
    /// Diagonal of Q (state units⁻²).
    pub q: Vec<f64>,
    /// R ((m/s²)⁻²).
    pub r: f64,
}

impl LqWeights {
    /// The weights with Q's diagonal from `q_text` (comma-separated, 2N+3 values) and/or
    /// R from `r`, the others from [`Self::default_for`]; the message names what is wrong.
    pub fn from_options(
        n_links: usize,
        q_text: Option<&str>,
        r: Option<f64>,
    ) -> Result<Self, String> {
        let mut w = Self::default_for(n_links);
        if let Some(t) = q_text {
            w.q = t
                .split(',')
                .map(|v| v.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| format!("Q diagonal {t:?}: {e}"))?;
            if w.q.len() != 2 * n_links + 3 {
                return Err(format!(
                    "Q diagonal {t:?}: {} values, the rig needs {}",
                    w.q.len(),
                    2 * n_links + 3
                ));
            }
        }
        if let Some(r) = r {
            w.r = r;
        }
        if w.r.is_nan() || w.r <= 0.0 || w.q.iter().any(|q| q.is_nan() || *q < 0.0) {
            return Err(format!("weights: need Q >= 0 and R > 0, got R = {}", w.r));
        }
        Ok(w)
    }

    /// The shipped weights for an N-link rig: 200 on y and the angles, 1 on the rates, 10 on
    /// ∫y; R = 0.1 — the best success rate of a `pendulum sweep` at ±5 % parameter error
    /// among the weights tried (docs/planning.md lists them with the sweep that measured
    /// them).
    pub fn default_for(n_links: usize) -> Self {
        let mut q = vec![200.0; n_links + 1];
        q.extend(vec![1.0; n_links + 1]);
        q.push(10.0);
        Self { q, r: 0.1 }
    }
}

/// Gains along a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// K(t_j), one row of length 2N+3 per plan point.
    pub k: Vec<Vec<f64>>,
    /// Constant LQR gain at the target (used after T).
    pub k_final: Vec<f64>,
    /// Smallest eigenvalue of P(t_j) over the grid (> 0: positive definite).
    pub p_min_eigenvalue: f64,
    /// Largest eigenvalue of P(t_j) over the grid.
    pub p_max_eigenvalue: f64,
    /// Largest |P − Pᵀ| entry before symmetrisation (0 by construction here; kept as a check).
    pub p_asymmetry: f64,
    /// P(t) symmetric positive definite at every grid point.
    pub positive_definite: bool,
    /// Right-hand-side evaluations of the backward integration.
    pub evaluations: usize,
}

/// The scheme's state interpolant at t ([`Scheme::state_into`] with the knot derivatives
/// evaluated here; for many evaluations precompute them instead).
pub fn state_at(
    model: &CartPendulum,
    scheme: Scheme,
    times: &[f64],
    states: &[Vec<f64>],
    inputs: &[f64],
    t: f64,
) -> DVector<f64> {
    let (a, b, _) = scheme.interval(times, t);
    let f = |j: usize| {
        model
            .derivative(&DVector::from_column_slice(&states[j]), inputs[j])
            .iter()
            .copied()
            .collect::<Vec<f64>>()
    };
    let mut derivs = vec![Vec::new(); times.len()];
    derivs[a] = f(a);
    derivs[b] = f(b);
    let mut out = vec![0.0; states[a].len()];
    scheme.state_into(times, states, &derivs, t, &mut out);
    DVector::from_vec(out)
}

fn pack(p: &DMatrix<f64>) -> DVector<f64> {
    let n = p.nrows();
    let mut v = DVector::zeros(n * (n + 1) / 2);
    let mut k = 0;
    for i in 0..n {
        for j in i..n {
            v[k] = p[(i, j)];
            k += 1;
        }
    }
    v
}

fn unpack(v: &DVector<f64>, n: usize) -> DMatrix<f64> {
    let mut p = DMatrix::zeros(n, n);
    let mut k = 0;
    for i in 0..n {
        for j in i..n {
            p[(i, j)] = v[k];
            p[(j, i)] = v[k];
            k += 1;
        }
    }
    p
}

/// TVLQR gains along the plan (`times`, `states`, `inputs` on the collocation grid of
/// `scheme`), terminal LQR at `target`.
pub fn tvlqr(
    model: &CartPendulum,
    scheme: Scheme,
    times: &[f64],
    states: &[Vec<f64>],
    inputs: &[f64],
    target: &Equilibrium,
    w: &LqWeights,
) -> Result<Gains, TvlqrError> {
    let n = model.state_dim();
    let bad_r = w.r.is_nan() || w.r <= 0.0;
    if w.q.len() != n || bad_r || w.q.iter().any(|q| q.is_nan() || *q < 0.0) {
        return Err(TvlqrError::Bad(format!(
            "weights: need {n} non-negative q and r > 0, got {} q and r = {}",
            w.q.len(),
            w.r
        )));
    }
    if times.len() < 3 || states.len() != times.len() || inputs.len() != times.len() {
        return Err(TvlqrError::Bad("plan too short or inconsistent".into()));
    }
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(&w.q));
    let rm = DMatrix::from_element(1, 1, w.r);
    let (a_t, b_t) = model
        .linearize(target)
        .map_err(|e| TvlqrError::Bad(e.to_string()))?;
    let terminal = lqr(&a_t, &b_t, &q, &rm)?;
    let rhs = |t: f64, v: &DVector<f64>| -> DVector<f64> {
        let x = state_at(model, scheme, times, states, inputs, t);
        let u = input_at(scheme, times, inputs, t);
        let (a, b) = match model.jacobian(&x, u) {
            Ok(ab) => ab,
            Err(_) => return DVector::from_element(v.len(), f64::NAN),
        };
        let p = unpack(v, n);
        let pb = &p * &b;
        // Ṗ = −(AᵀP + PA − PBR⁻¹BᵀP + Q)
        let dp = -(a.transpose() * &p + &p * &a - &pb * pb.transpose() / w.r + &q);
        pack(&dp)
    };
    let t_end = *times.last().unwrap_or(&0.0);
    let back: Vec<f64> = times.iter().rev().skip(1).copied().collect();
    let opts = Dopri5Options {
        rtol: 1e-8,
        atol: 1e-8,
        ..Default::default()
    };
    let out = dopri5_at(rhs, t_end, &pack(&terminal.p), &back, &opts)?;
    let mut ps: Vec<DMatrix<f64>> = vec![terminal.p.clone()];
    ps.extend(out.states.iter().map(|v| unpack(v, n)));
    ps.reverse();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut k = Vec::with_capacity(times.len());
    for (j, p) in ps.iter().enumerate() {
        let eig = p.clone().symmetric_eigenvalues();
        lo = lo.min(eig.min());
        hi = hi.max(eig.max());
        let x = DVector::from_column_slice(&states[j]);
        let (_, b) = model
            .jacobian(&x, inputs[j])
            .map_err(|e| TvlqrError::Bad(e.to_string()))?;
        let kj = b.transpose() * p / w.r;
        k.push(kj.iter().copied().collect());
    }
    Ok(Gains {
        k,
        k_final: terminal.k.iter().copied().collect(),
        p_min_eigenvalue: lo,
        p_max_eigenvalue: hi,
        p_asymmetry: 0.0,
        positive_definite: lo > 0.0 && lo.is_finite(),
        evaluations: out.stats.evaluations,
    })
}
