//! Direct collocation of the free-final-time transition problem (Kelly 2017; paper 1
//! eq. 4–6), as an [`Nlp`] for the SQP solver.
//!
//! # Decision vector
//!
//! Collocation points j = 0..P−1, each with the state x_j (2N+3: `[y, θ, ẏ, θ̇, ∫y]`, SI)
//! and input u_j [m/s^2], then the final time T \[s\] last:
//! `z = [x_0, u_0, x_1, u_1, …, x_{P−1}, u_{P−1}, T]`, length P(2N+4)+1.
//!
//! * Trapezoidal: P = K+1 knots (K intervals).
//! * Hermite–Simpson, separated form: P = 2K+1; even j are knots, odd j the interval
//!   midpoints.
//!
//! Interval k has the length h_k = σ_k T with fixed mesh fractions σ_k (Σσ_k = 1; uniform
//! σ_k = 1/K from [`Transcription::new`], any positive fractions from
//! [`Transcription::with_mesh`], which the planner's mesh refinement uses).
//!
//! # Constraints (defects, `m = blocks × (2N+3)`)
//!
//! Every defect block of interval k is `Σ_j a_j x_j + h_k Σ_j b_j f(x_j, u_j) = 0`:
//!
//! * trapezoidal, interval k: `x_{k+1} − x_k − h/2 (f_k + f_{k+1})`;
//! * Hermite–Simpson, interval k (points a, m, b): Simpson
//!   `x_b − x_a − h/6 (f_a + 4f_m + f_b)` and Hermite `x_m − (x_a + x_b)/2 − h/8 (f_a − f_b)`.
//!
//! Bounds: x_0 and x_{P−1} fixed to the boundary states (∫y = 0 at both ends), |y| ≤ y_max,
//! |ẏ| ≤ v_max, |u| ≤ u_max at every point, T ∈ [T_min, T_max].
//!
//! Objective `∫(1 + R u²) dt ≈ T + R T Σ_j W_j u_j²` with the scheme's quadrature weights
//! (trapezoid; Simpson with 1/6, 4/6, 1/6) times the mesh fractions, summed per point
//! (`W_j = Σ_k σ_k w_kj`).
//!
//! # Derivatives
//!
//! Exact: the dynamics' Jacobian and Hessians come from forward-mode AD through the model
//! ([`CartPendulum::accel_derivatives`]). The Lagrangian Hessian is block-diagonal per
//! point plus the coupling with T, i.e. a sum over points of blocks in (x_j, u_j, T).
//! Each block's negative eigenvalues λ are replaced by max(β|λ|, ε) ([`NEG_CURV_FACTOR`],
//! ε = 1e-6), so the sum is positive semi-definite, exact where the Lagrangian is convex.
//! The exact (indefinite) Hessian is returned too, for the SQP's exact-Hessian steps.

use crate::sqp::Nlp;
use nalgebra::{DMatrix, SymmetricEigen};
use pendulum_model::{CartLimits, CartPendulum};

pub use pendulum_model::Scheme;

/// One defect block: `Σ a x_j + h_k Σ b f_j` over its points (point, a, b), h_k = σ T.
#[derive(Debug, Clone)]
struct Block {
    terms: Vec<(usize, f64, f64)>,
    /// Mesh fraction σ_k of the block's interval.
    frac: f64,
}

/// The transcribed problem (implements [`Nlp`]).
#[derive(Debug, Clone)]
pub struct Transcription {
    model: CartPendulum,
    scheme: Scheme,
    intervals: usize,
    points: usize,
    nx: usize,
    x_start: Vec<f64>,
    x_end: Vec<f64>,
    limits: CartLimits,
    r_weight: f64,
    t_bounds: (f64, f64),
    /// Mesh fractions σ_k (K, sum 1).
    fractions: Vec<f64>,
    /// Normalised time of every point (P, from 0 to 1).
    taus: Vec<f64>,
    /// Quadrature weight W_j of every point, times T gives ∫ dt weights.
    weights: Vec<f64>,
    blocks: Vec<Block>,
    /// Structural nonzeros (row i, column c) of ∂f/∂(x, u) at a point (c = nx means u).
    fpat: Vec<(usize, usize)>,
    exact_hessian: bool,
    /// Bound on every |θ̇_i| [rad/s], if set.
    rate_limit: Option<f64>,
}

/// Largest relative change of T in one SQP step (box trust region on T).
pub const T_STEP: f64 = 0.1;

/// Negative eigenvalues λ of the per-point blocks become `NEG_CURV_FACTOR·|λ|` in the
/// convexified Hessian. Measured on the single-pendulum swing-up (R = 0.1, 30 intervals,
/// HS): factor 1 (mirroring) needed 675 SQP iterations, 0.3 → 507, 0.1 → 471,
/// 0.03 → 476; the true curvature (2Rhw on u) is orders of magnitude below the mirrored
/// dynamics terms, so any full-space convexification is slow, and the solver switches
/// to exact-Hessian steps where they are accepted (see [`crate::sqp`]).
pub const NEG_CURV_FACTOR: f64 = 0.1;

/// Eigenvalue floor of the convexified per-point Hessian blocks.
const EPS_CURV: f64 = 1e-6;

impl Transcription {
    /// A transcription with `intervals` intervals (≥ 1) between the boundary states
    /// `x_start`, `x_end` (length 2N+3), cart limits, input weight R [s^4/m^2 · 1/s, i.e.
    /// the weight of u² against 1 in the integrand] and T ∈ `t_bounds` \[s\].
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: CartPendulum,
        scheme: Scheme,
        intervals: usize,
        x_start: Vec<f64>,
        x_end: Vec<f64>,
        limits: CartLimits,
        r_weight: f64,
        t_bounds: (f64, f64),
    ) -> Self {
        let k = intervals.max(1);
        let fractions = vec![1.0 / k as f64; k];
        Self::with_mesh(
            model, scheme, &fractions, x_start, x_end, limits, r_weight, t_bounds,
        )
    }

    /// A transcription on a non-uniform mesh: interval k has the length σ_k T, σ =
    /// `fractions` normalised to sum 1 (non-positive or non-finite entries are replaced
    /// by the mean, an empty slice means one interval). Otherwise as [`Self::new`].
    #[allow(clippy::too_many_arguments)]
    pub fn with_mesh(
        model: CartPendulum,
        scheme: Scheme,
        fractions: &[f64],
        x_start: Vec<f64>,
        x_end: Vec<f64>,
        limits: CartLimits,
        r_weight: f64,
        t_bounds: (f64, f64),
    ) -> Self {
        let fractions = normalise_fractions(fractions);
        let k = fractions.len();
        let nx = model.state_dim();
        let points = match scheme {
            Scheme::Trapezoidal => k + 1,
            Scheme::HermiteSimpson => 2 * k + 1,
        };
        let mut weights = vec![0.0; points];
        let mut taus = vec![0.0; points];
        let mut blocks = Vec::new();
        let mut start = 0.0;
        for (i, &sg) in fractions.iter().enumerate() {
            let end = if i + 1 == k { 1.0 } else { start + sg };
            match scheme {
                Scheme::Trapezoidal => {
                    weights[i] += 0.5 * sg;
                    weights[i + 1] += 0.5 * sg;
                    taus[i + 1] = end;
                    blocks.push(Block {
                        terms: vec![(i, -1.0, -0.5), (i + 1, 1.0, -0.5)],
                        frac: sg,
                    });
                }
                Scheme::HermiteSimpson => {
                    let (a, m, b) = (2 * i, 2 * i + 1, 2 * i + 2);
                    weights[a] += sg / 6.0;
                    weights[m] += 4.0 * sg / 6.0;
                    weights[b] += sg / 6.0;
                    taus[m] = 0.5 * (start + end);
                    taus[b] = end;
                    blocks.push(Block {
                        terms: vec![
                            (a, -1.0, -1.0 / 6.0),
                            (m, 0.0, -4.0 / 6.0),
                            (b, 1.0, -1.0 / 6.0),
                        ],
                        frac: sg,
                    });
                    blocks.push(Block {
                        terms: vec![(a, -0.5, -0.125), (m, 1.0, 0.0), (b, -0.5, 0.125)],
                        frac: sg,
                    });
                }
            }
            start = end;
        }
        let n = model.n_links();
        let mut fpat = Vec::new();
        for i in 0..=n {
            fpat.push((i, n + 1 + i)); // position rates
        }
        fpat.push((n + 1, nx)); // ÿ = u
        for i in 0..n {
            for c in 0..n {
                fpat.push((n + 2 + i, 1 + c));
            }
            for c in 0..n {
                fpat.push((n + 2 + i, n + 2 + c));
            }
            fpat.push((n + 2 + i, nx));
        }
        fpat.push((2 * n + 2, 0)); // d∫y/dt = y
        Self {
            model,
            scheme,
            intervals: k,
            points,
            nx,
            x_start,
            x_end,
            limits,
            r_weight,
            t_bounds,
            fractions,
            taus,
            weights,
            blocks,
            fpat,
            exact_hessian: false,
            rate_limit: None,
        }
    }

    /// Exact (not convexified) Lagrangian Hessian, for tests: switches off the PSD
    /// modification of [`Nlp::derivatives`].
    pub fn set_exact_hessian(&mut self, exact: bool) {
        self.exact_hessian = exact;
    }

    /// Bounds every joint rate, |θ̇_i| ≤ `limit` [rad/s] at every point (`None`: free).
    /// Keeps the optimiser from fast "whip" motions that a coarse mesh cannot resolve and
    /// that an estimator and a real drive track badly.
    pub fn set_rate_limit(&mut self, limit: Option<f64>) {
        self.rate_limit = limit.filter(|v| *v > 0.0);
    }

    /// Collocation scheme.
    pub fn scheme(&self) -> Scheme {
        self.scheme
    }
    /// Number of intervals K.
    pub fn intervals(&self) -> usize {
        self.intervals
    }
    /// Number of collocation points P.
    pub fn points(&self) -> usize {
        self.points
    }
    /// State dimension 2N+3.
    pub fn state_dim(&self) -> usize {
        self.nx
    }
    /// The model.
    pub fn model(&self) -> &CartPendulum {
        &self.model
    }
    /// Index of T in z.
    pub fn idx_t(&self) -> usize {
        self.points * (self.nx + 1)
    }
    /// Index of state component `i` of point `j` in z.
    pub fn idx_x(&self, j: usize, i: usize) -> usize {
        j * (self.nx + 1) + i
    }
    /// Index of u at point `j` in z.
    pub fn idx_u(&self, j: usize) -> usize {
        j * (self.nx + 1) + self.nx
    }
    /// Normalised time of point j in [0, 1] (multiply by T for seconds).
    pub fn tau(&self, j: usize) -> f64 {
        self.taus[j]
    }
    /// Mesh fractions σ_k of the K intervals (sum 1).
    pub fn fractions(&self) -> &[f64] {
        &self.fractions
    }
    /// Input weight R.
    pub fn r_weight(&self) -> f64 {
        self.r_weight
    }
    /// Boundary states.
    pub fn boundary(&self) -> (&[f64], &[f64]) {
        (&self.x_start, &self.x_end)
    }
    /// Cart limits.
    pub fn limits(&self) -> CartLimits {
        self.limits
    }

    /// `∫u² dt` by the scheme's quadrature at z \[m²/s³\].
    pub fn input_energy(&self, z: &[f64]) -> f64 {
        (0..self.points)
            .map(|j| self.weights[j] * z[self.idx_u(j)].powi(2))
            .sum::<f64>()
            * z[self.idx_t()]
    }

    /// ẋ = f(x_j, u_j) at point j of z.
    fn f_at(&self, z: &[f64], j: usize, out: &mut [f64]) {
        let b = j * (self.nx + 1);
        if self
            .model
            .derivative_into(&z[b..b + self.nx], z[b + self.nx], out)
            .is_err()
        {
            out.iter_mut().for_each(|v| *v = f64::NAN);
        }
    }

    /// A point z sampled from a given state/input trajectory at the normalised times
    /// [`Self::tau`], with final time `t`.
    pub fn pack(&self, t: f64, traj: impl Fn(f64) -> (Vec<f64>, f64)) -> Vec<f64> {
        let mut z = vec![0.0; self.idx_t() + 1];
        for j in 0..self.points {
            let (x, u) = traj(self.tau(j));
            for i in 0..self.nx {
                z[self.idx_x(j, i)] = x[i];
            }
            z[self.idx_u(j)] = u;
        }
        z[self.idx_t()] = t;
        z
    }

    /// (x_j, u_j) of every point.
    pub fn unpack(&self, z: &[f64]) -> (Vec<Vec<f64>>, Vec<f64>) {
        let xs = (0..self.points)
            .map(|j| z[self.idx_x(j, 0)..self.idx_x(j, 0) + self.nx].to_vec())
            .collect();
        let us = (0..self.points).map(|j| z[self.idx_u(j)]).collect();
        (xs, us)
    }
}

impl Nlp for Transcription {
    fn n(&self) -> usize {
        self.idx_t() + 1
    }

    fn m(&self) -> usize {
        self.blocks.len() * self.nx
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.n();
        let nl = self.model.n_links();
        let mut lo = vec![f64::NEG_INFINITY; n];
        let mut hi = vec![f64::INFINITY; n];
        for j in 0..self.points {
            let y = self.idx_x(j, 0);
            let yd = self.idx_x(j, nl + 1);
            let u = self.idx_u(j);
            lo[y] = -self.limits.position;
            hi[y] = self.limits.position;
            lo[yd] = -self.limits.velocity;
            hi[yd] = self.limits.velocity;
            lo[u] = -self.limits.acceleration;
            hi[u] = self.limits.acceleration;
            if let Some(w) = self.rate_limit {
                for i in 0..nl {
                    let c = self.idx_x(j, nl + 2 + i);
                    lo[c] = -w;
                    hi[c] = w;
                }
            }
        }
        for (j, x) in [(0, &self.x_start), (self.points - 1, &self.x_end)] {
            for i in 0..self.nx {
                lo[self.idx_x(j, i)] = x[i];
                hi[self.idx_x(j, i)] = x[i];
            }
        }
        lo[self.idx_t()] = self.t_bounds.0;
        hi[self.idx_t()] = self.t_bounds.1;
        (lo, hi)
    }

    fn objective(&self, z: &[f64]) -> f64 {
        z[self.idx_t()] + self.r_weight * self.input_energy(z)
    }

    fn constraints(&self, z: &[f64], c: &mut [f64]) {
        let nx = self.nx;
        let t = z[self.idx_t()];
        let mut f = vec![vec![0.0; nx]; self.points];
        for (j, fj) in f.iter_mut().enumerate() {
            self.f_at(z, j, fj);
        }
        for (r, blk) in self.blocks.iter().enumerate() {
            let row = &mut c[r * nx..(r + 1) * nx];
            row.iter_mut().for_each(|v| *v = 0.0);
            let h = blk.frac * t;
            for &(j, a, b) in &blk.terms {
                for i in 0..nx {
                    row[i] += a * z[self.idx_x(j, i)] + h * b * f[j][i];
                }
            }
        }
    }

    fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
        let nx = self.nx;
        let mut p = Vec::new();
        for (r, blk) in self.blocks.iter().enumerate() {
            for &(j, _, _) in &blk.terms {
                for i in 0..nx {
                    p.push((r * nx + i, self.idx_x(j, i)));
                }
                for &(i, col) in &self.fpat {
                    p.push((r * nx + i, j * (nx + 1) + col));
                }
            }
            for i in 0..nx {
                p.push((r * nx + i, self.idx_t()));
            }
        }
        p
    }

    fn hessian_pattern(&self) -> Vec<(usize, usize)> {
        let nx = self.nx;
        let nt = self.idx_t();
        let mut p = Vec::new();
        for j in 0..self.points {
            let base = j * (nx + 1);
            for a in 0..=nx {
                for b in a..=nx {
                    p.push((base + a, base + b));
                }
                p.push((base + a, nt));
            }
            p.push((nt, nt));
        }
        p
    }

    fn derivatives(
        &self,
        z: &[f64],
        lambda: &[f64],
        grad: &mut [f64],
        jac: &mut [f64],
        hess: &mut [f64],
        mut exact: Option<&mut [f64]>,
    ) -> bool {
        let nx = self.nx;
        let n = self.model.n_links();
        let nt = self.idx_t();
        let t = z[nt];
        let nloc = 2 * n + 1;
        let loc = local_indices(n);
        // Per point: f, ∂f/∂(x,u) at fpat, second derivatives of θ̈.
        let mut f = vec![vec![0.0; nx]; self.points];
        let mut jf = vec![vec![0.0; self.fpat.len()]; self.points];
        let mut ad = Vec::with_capacity(self.points);
        for j in 0..self.points {
            let b = j * (nx + 1);
            let x = &z[b..b + nx];
            let u = z[b + nx];
            self.f_at(z, j, &mut f[j]);
            let d = self
                .model
                .accel_derivatives(&x[1..n + 1], &x[n + 2..2 * n + 2], u);
            let Ok(d) = d else {
                grad.iter_mut().for_each(|v| *v = f64::NAN);
                return false;
            };
            for (k, &(i, col)) in self.fpat.iter().enumerate() {
                jf[j][k] = if i <= n + 1 || i == 2 * n + 2 {
                    1.0
                } else {
                    let li = i - n - 2;
                    // local variable of column col
                    let a = if col == nx {
                        2 * n
                    } else if col <= n {
                        col - 1
                    } else {
                        n + (col - n - 2)
                    };
                    d.grad[li][a]
                };
            }
            ad.push(d);
        }
        // Gradient of the objective T + R T Σ W u².
        grad.iter_mut().for_each(|v| *v = 0.0);
        let mut usum = 0.0;
        for j in 0..self.points {
            let u = z[self.idx_u(j)];
            grad[self.idx_u(j)] = 2.0 * self.r_weight * t * self.weights[j] * u;
            usum += self.weights[j] * u * u;
        }
        grad[nt] = 1.0 + self.r_weight * usum;
        // Jacobian values in pattern order; Hessian accumulators per point.
        let mut w = vec![vec![0.0; nloc * nloc]; self.points];
        let mut cpl = vec![vec![0.0; nx + 1]; self.points]; // ∂²L/∂z_j∂T
        let mut k = 0;
        for (r, blk) in self.blocks.iter().enumerate() {
            let lam = &lambda[r * nx..(r + 1) * nx];
            let sg = blk.frac;
            let h = sg * t;
            let mut dt = vec![0.0; nx];
            for &(j, a, b) in &blk.terms {
                for _ in 0..nx {
                    jac[k] = a;
                    k += 1;
                }
                for (q, &(i, col)) in self.fpat.iter().enumerate() {
                    jac[k] = h * b * jf[j][q];
                    k += 1;
                    cpl[j][col] += b * sg * jf[j][q] * lam[i];
                }
                for i in 0..nx {
                    dt[i] += b * sg * f[j][i];
                }
                if b != 0.0 {
                    let d = &ad[j];
                    for li in 0..n {
                        let wl = h * b * lam[n + 2 + li];
                        if wl == 0.0 {
                            continue;
                        }
                        for aa in 0..nloc {
                            for bb in 0..nloc {
                                w[j][aa * nloc + bb] += wl * d.hess[li][aa][bb];
                            }
                        }
                    }
                }
            }
            for v in dt {
                jac[k] = v;
                k += 1;
            }
        }
        // Objective Hessian: ∂²/∂u² = 2 R T W_j, ∂²/∂u∂T = 2 R W_j u_j.
        for j in 0..self.points {
            let u = z[self.idx_u(j)];
            w[j][(2 * n) * nloc + 2 * n] += 2.0 * self.r_weight * t * self.weights[j];
            cpl[j][nx] += 2.0 * self.r_weight * self.weights[j] * u;
        }
        // Convexify per point: the block over (x_j, u_j, T) with this point's share of
        // the T coupling, eigenvalues replaced by max(|λ|, ε); the sum over points of
        // PSD blocks is PSD. Written in hessian_pattern order.
        let nb = nx + 2;
        let mut k = 0;
        for j in 0..self.points {
            let mut m = DMatrix::zeros(nb, nb);
            for a in 0..nloc {
                for b in 0..nloc {
                    m[(loc[a], loc[b])] = 0.5 * (w[j][a * nloc + b] + w[j][b * nloc + a]);
                }
            }
            for i in 0..=nx {
                m[(i, nx + 1)] = cpl[j][i];
                m[(nx + 1, i)] = cpl[j][i];
            }
            if let Some(ex) = exact.as_deref_mut() {
                let mut kk = k;
                for a in 0..=nx {
                    for b in a..=nx {
                        ex[kk] = m[(a, b)];
                        kk += 1;
                    }
                    ex[kk] = m[(a, nx + 1)];
                    kk += 1;
                }
                ex[kk] = m[(nx + 1, nx + 1)];
            }
            let hm = if self.exact_hessian {
                m
            } else {
                let eig = SymmetricEigen::new(m);
                let scale = eig.eigenvalues.amax();
                let floor = EPS_CURV.max(1e-10 * scale);
                let vals = eig.eigenvalues.map(|v| {
                    if v < 0.0 {
                        (NEG_CURV_FACTOR * v.abs()).max(floor)
                    } else {
                        v.max(floor)
                    }
                });
                &eig.eigenvectors * DMatrix::from_diagonal(&vals) * eig.eigenvectors.transpose()
            };
            for a in 0..=nx {
                for b in a..=nx {
                    hess[k] = hm[(a, b)];
                    k += 1;
                }
                hess[k] = hm[(a, nx + 1)];
                k += 1;
            }
            hess[k] = hm[(nx + 1, nx + 1)];
            k += 1;
        }
        exact.is_some()
    }

    fn bound_name(&self, col: usize, _upper: bool) -> String {
        let n = self.model.n_links();
        if col == self.idx_t() {
            return format!("{} <= T <= {} s", self.t_bounds.0, self.t_bounds.1);
        }
        let i = col % (self.nx + 1);
        if i == self.nx {
            format!("|u| <= {} m/s^2", self.limits.acceleration)
        } else if i == 0 {
            format!("|y| <= {} m", self.limits.position)
        } else if i == n + 1 {
            format!("|y'| <= {} m/s", self.limits.velocity)
        } else if i > n + 1 && i <= 2 * n + 1 {
            format!(
                "|theta{}'| <= {} rad/s",
                i - n - 1,
                self.rate_limit.unwrap_or(f64::INFINITY)
            )
        } else {
            format!("state {i} bound")
        }
    }

    /// T changes by at most [`T_STEP`] (relative) per SQP step.
    fn step_limit(&self, z: &[f64], col: usize) -> f64 {
        if col == self.idx_t() {
            T_STEP * z[col].abs()
        } else {
            f64::INFINITY
        }
    }

    fn constraint_name(&self, row: usize) -> String {
        let blk = row / self.nx;
        let i = row % self.nx;
        let interval = match self.scheme {
            Scheme::Trapezoidal => blk,
            Scheme::HermiteSimpson => blk / 2,
        };
        format!("dynamics defect of state {i} in interval {interval}")
    }
}

/// σ normalised to sum 1; bad entries become the mean of the good ones.
fn normalise_fractions(fr: &[f64]) -> Vec<f64> {
    if fr.is_empty() {
        return vec![1.0];
    }
    let good: Vec<f64> = fr
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let mean = if good.is_empty() {
        1.0
    } else {
        good.iter().sum::<f64>() / good.len() as f64
    };
    let v: Vec<f64> = fr
        .iter()
        .map(|&x| if x.is_finite() && x > 0.0 { x } else { mean })
        .collect();
    let s: f64 = v.iter().sum();
    v.into_iter().map(|x| x / s).collect()
}

/// Local variables (θ, θ̇, u) of a point, as offsets in its (x, u) block.
fn local_indices(n: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (1..=n).collect();
    v.extend(n + 2..2 * n + 2);
    v.push(2 * n + 3);
    v
}
