//! Simulation output-error fit by multiple shooting and Levenberg–Marquardt.
//!
//! # Problem
//!
//! Each experiment e (K_e samples at period dt) is cut into segments of
//! [`FitOptions::segment_s`]; segment j starts at sample k_j with its own link state
//! `s_j = [θ, θ̇]` (2N unknowns). From s_j the model (RK4, one step per sample, the recorded
//! u_k held over each interval) predicts the angles of the segment's samples. The unknowns are
//! every s_j and the free parameters p (log values of the combinations, [`crate::combos`]).
//! Residuals:
//!
//! * data: `(θ_sim,i(t_k) − θ_meas,i(t_k)) / σ_i` for every sample and link, with
//!   `σ_i = q_i √(1/12 + n²)` (q_i the encoder step, n [`FitOptions::noise_counts`]);
//! * continuity: `w (x_end(s_j, p) − s_{j+1}) / σ` at every segment boundary (σ_i for angles,
//!   σ_i / segment_s for rates), `w` = [`FitOptions::continuity_weight`]: a heavily weighted
//!   penalty, so that at the optimum the segments join into one trajectory per experiment
//!   (the largest defect is reported) while the early iterations may leave them apart — which
//!   is what keeps multiple shooting out of the local minima of single shooting.
//!
//! Jacobians are exact derivatives of the discrete RK4 predictions: the whole segment is
//! integrated in forward-mode dual numbers ([`pendulum_model::Dual`]) seeded on s_j and p.
//! Levenberg–Marquardt with Marquardt's diagonal scaling and Nielsen's damping update solves
//! the normal equations densely (Cholesky).
//!
//! # Uncertainty and identifiability
//!
//! At the optimum the parameter information is the Schur complement `F = H_pp − H_ps H_ss⁻¹
//! H_sp` of `H = JᵀJ` (the states eliminated), the variance factor
//! `s² = Σ r_data² / (m − n_p − 2N·E)`, and the covariance of the log parameters `s² F⁻¹`
//! (eigen-decomposition; a direction with no information gives an infinite standard error). The
//! standard error of a log parameter is its relative standard error; the 95 % interval is
//! `p·exp(±1.96 se)`. The same per experiment (its own rows only) says which experiment
//! identifies which parameter. A parameter whose relative standard error exceeds
//! [`FitOptions::max_rel_se`] is **not identified**: the least determined one (and every one
//! without any information) is fixed at the start value and the others are refitted, until the
//! rest are identified; if none is, [`IdentError::TooLittleExcitation`]. The estimates of the
//! others are then conditional on the fixed values ([`FitReport::fixed`]).

use nalgebra::{DMatrix, DVector};
use pendulum_model::{Dual, Scalar, MAX_LINKS};
use serde::Serialize;

use crate::combos::{Combos, CombosS, LinkDynamics, ParamKind};
use crate::data::Experiment;
use crate::IdentError;

/// Settings of [`identify`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Multiple-shooting segment length \[s\] (default 0.25).
    pub segment_s: f64,
    /// Most Levenberg–Marquardt iterations per fit (default 60).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction (default 1e-9).
    pub tolerance: f64,
    /// A parameter with a larger relative standard error is not identified (default 0.01: its
    /// 95 % interval is then within about ±2 %).
    pub max_rel_se: f64,
    /// Encoder noise assumed on top of quantisation, std \[counts\] (default 0): weights only.
    pub noise_counts: f64,
    /// Weight of the continuity defects relative to the data (default 100).
    pub continuity_weight: f64,
    /// An experiment whose links all move by fewer counts than this is refused (default 20).
    pub min_motion_counts: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            segment_s: 0.25,
            max_iterations: 60,
            tolerance: 1e-9,
            max_rel_se: 0.01,
            noise_counts: 0.0,
            continuity_weight: 100.0,
            min_motion_counts: 20.0,
        }
    }
}

/// One progress report (after every Levenberg–Marquardt iteration).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Progress {
    /// Which fit: 1 for the first, +1 per refit after fixing unidentified parameters.
    pub pass: usize,
    /// Iteration within the pass.
    pub iteration: usize,
    /// Half the weighted sum of squares (data and continuity) \[-\].
    pub cost: f64,
    /// RMS of the data residuals in encoder counts.
    pub rms_counts: f64,
    /// Largest continuity defect in units of its σ.
    pub max_defect: f64,
    /// Damping λ.
    pub lambda: f64,
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamEstimate {
    /// Name (`a11`, `b2`, `c3`, `L1`, …; see [`Combos::param_info`]).
    pub name: String,
    /// Kind.
    pub kind: ParamKind,
    /// Value at the optimum (natural unit of its kind; the start value if not identified).
    pub value: f64,
    /// Start value.
    pub start: f64,
    /// Relative standard error (∞ if the data carry no information on it).
    pub rel_std_error: f64,
    /// 95 % interval (natural unit).
    pub ci95: (f64, f64),
    /// Whether it is identified (relative standard error ≤ [`FitOptions::max_rel_se`]).
    pub identified: bool,
    /// Relative standard error from each experiment alone (same order as the experiments).
    pub rel_std_error_by_experiment: Vec<f64>,
    /// Experiments that identify it on their own.
    pub identified_by: Vec<String>,
    /// Why it is not identified (`None` if it is).
    pub why_not: Option<String>,
}

/// Fit quality of one experiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentFit {
    /// Name.
    pub name: String,
    /// Samples.
    pub samples: usize,
    /// Segments.
    pub segments: usize,
    /// RMS of θ_sim − θ_meas per link \[counts\] at the optimum.
    pub rms_counts: Vec<f64>,
    /// How far each link moved (max − min) \[counts\].
    pub motion_counts: Vec<f64>,
}

/// Result of [`identify`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitReport {
    /// The identified combinations (b_1 fixed at the start value: the scale convention).
    pub combos: Combos,
    /// The start combinations.
    pub start: Combos,
    /// Every fitted parameter.
    pub params: Vec<ParamEstimate>,
    /// Per experiment.
    pub experiments: Vec<ExperimentFit>,
    /// Levenberg–Marquardt iterations over all passes.
    pub iterations: usize,
    /// Whether the last pass met the tolerance (rather than the iteration limit).
    pub converged: bool,
    /// Variance factor s (1 = residuals exactly as large as the assumed encoder noise).
    pub sigma_factor: f64,
    /// Largest continuity defect at the optimum in units of its σ (should be ≪ 1).
    pub max_defect: f64,
    /// Parameters that were not identified and are fixed at their start values. The
    /// estimates and standard errors of the others are conditional on those values: if a
    /// fixed value is wrong, they absorb part of its effect (a bias the standard errors do not
    /// show).
    pub fixed: Vec<String>,
}

/// Segments of one experiment: start sample indices; segment j spans `[starts[j], ends[j]]`.
struct Layout {
    starts: Vec<usize>,
    ends: Vec<usize>,
}

impl Layout {
    fn new(len: usize, seg: usize) -> Layout {
        let mut starts = Vec::new();
        let mut ends = Vec::new();
        let mut k = 0;
        while k + 1 < len {
            let e = (k + seg).min(len - 1);
            // Avoid a tiny last segment: merge it into the previous one.
            let e = if len - 1 - e < seg / 2 { len - 1 } else { e };
            starts.push(k);
            ends.push(e);
            k = e;
        }
        Layout { starts, ends }
    }
}

/// The least-squares problem.
struct Problem<'a> {
    n: usize,
    exps: &'a [Experiment],
    layouts: Vec<Layout>,
    /// Variable offset of each experiment's first segment state.
    offsets: Vec<usize>,
    n_state_vars: usize,
    /// Fitted-parameter index of each free variable.
    free: Vec<usize>,
    /// Full log-parameter vector (fixed ones at their values).
    z_all: Vec<f64>,
    b1: f64,
    base: Combos,
    sigma: Vec<f64>,
    seg_s: f64,
    w: f64,
}

/// Normal equations: H = JᵀJ (all variables), g = Jᵀr, and each experiment's own H over
/// (its states, the parameters).
type Normal = (DMatrix<f64>, DVector<f64>, Vec<DMatrix<f64>>);

/// Sparse residual row: value and (column, derivative) pairs.
type Row = (f64, Vec<(usize, f64)>);

impl Problem<'_> {
    fn n_vars(&self) -> usize {
        self.n_state_vars + self.free.len()
    }

    /// Rows of experiment e (data then continuity), with Jacobians when `jac`.
    /// Returns (rows, data SSR per link, data count, max defect/σ).
    fn rows(&self, z: &[f64], e: usize, jac: bool) -> Result<(Vec<Row>, Vec<f64>, usize, f64), ()> {
        if !jac {
            // Values only: the 1-seed dual carries (almost) no derivative work.
            return self.rows_d::<1>(z, e, false);
        }
        match self.n {
            1 => self.rows_d::<4>(z, e, jac),
            2 => self.rows_d::<10>(z, e, jac),
            3 => self.rows_d::<16>(z, e, jac),
            4 => self.rows_d::<22>(z, e, jac),
            _ => self.rows_d::<28>(z, e, jac),
        }
    }

    fn rows_d<const D: usize>(
        &self,
        z: &[f64],
        e: usize,
        jac: bool,
    ) -> Result<(Vec<Row>, Vec<f64>, usize, f64), ()> {
        let n = self.n;
        let nx = 2 * n;
        let ex = &self.exps[e];
        let lay = &self.layouts[e];
        let p_full = self.base.n_params();
        // Parameters as duals seeded after the 2N state seeds.
        let mut zz = self.z_all.clone();
        for (j, &k) in self.free.iter().enumerate() {
            zz[k] = z[self.n_state_vars + j];
        }
        let col_of_param: Vec<Option<usize>> = (0..p_full)
            .map(|k| {
                self.free
                    .iter()
                    .position(|&f| f == k)
                    .map(|j| self.n_state_vars + j)
            })
            .collect();
        let pd: Vec<Dual<D>> = (0..p_full)
            .map(|k| {
                let v = zz[k].exp();
                let mut d = Dual::<D>::cst(v);
                if jac && col_of_param[k].is_some() {
                    d.g[nx + k] = v;
                }
                d
            })
            .collect();
        let cs = self.dual_combos(&pd);
        let mut rows = Vec::new();
        let mut ssr = vec![0.0; n];
        let mut count = 0;
        let mut max_def: f64 = 0.0;
        for (j, (&k0, &k1)) in lay.starts.iter().zip(&lay.ends).enumerate() {
            let off = self.offsets[e] + j * nx;
            let mut x = [Dual::<D>::cst(0.0); 2 * MAX_LINKS];
            for i in 0..nx {
                x[i] = if jac {
                    Dual::var(z[off + i], i)
                } else {
                    Dual::cst(z[off + i])
                };
            }
            let last = j + 1 == lay.starts.len();
            let mut push = |x: &[Dual<D>; 2 * MAX_LINKS], k: usize, rows: &mut Vec<Row>| {
                for i in 0..n {
                    let r = (x[i].v - ex.theta[k][i]) / self.sigma[i];
                    ssr[i] += r * r;
                    let mut g = Vec::new();
                    if jac {
                        for a in 0..nx {
                            g.push((off + a, x[i].g[a] / self.sigma[i]));
                        }
                        for (kk, c) in col_of_param.iter().enumerate() {
                            if let Some(c) = c {
                                g.push((*c, x[i].g[nx + kk] / self.sigma[i]));
                            }
                        }
                    }
                    rows.push((r, g));
                }
            };
            for k in k0..k1 {
                push(&x, k, &mut rows);
                count += 1;
                if !cs.rk4(&mut x, ex.u[k], ex.dt) {
                    return Err(());
                }
            }
            if last {
                push(&x, k1, &mut rows);
                count += 1;
            } else {
                let next = off + nx;
                for i in 0..nx {
                    let sig = if i < n {
                        self.sigma[i]
                    } else {
                        self.sigma[i - n] / self.seg_s
                    };
                    let s = self.w / sig;
                    let r = (x[i].v - z[next + i]) * s;
                    max_def = max_def.max(r.abs() / self.w);
                    let mut g = Vec::new();
                    if jac {
                        for a in 0..nx {
                            g.push((off + a, x[i].g[a] * s));
                        }
                        g.push((next + i, -s));
                        for (kk, c) in col_of_param.iter().enumerate() {
                            if let Some(c) = c {
                                g.push((*c, x[i].g[nx + kk] * s));
                            }
                        }
                    }
                    rows.push((r, g));
                }
            }
        }
        if rows.iter().any(|r| !r.0.is_finite()) {
            return Err(());
        }
        Ok((rows, ssr, count, max_def))
    }

    fn dual_combos<S: Scalar>(&self, p: &[S]) -> CombosS<S> {
        let n = self.n;
        let mut a = vec![S::cst(0.0); n];
        let mut b = vec![S::cst(self.b1); n];
        let mut c = vec![S::cst(0.0); n];
        let mut l = vec![S::cst(0.0); n.saturating_sub(1)];
        for (k, &v) in p.iter().enumerate() {
            let (_, kind, i) = self.base.param_info(k);
            match kind {
                ParamKind::Inertia => a[i] = v,
                ParamKind::Moment => b[i] = v,
                ParamKind::Friction => c[i] = v,
                ParamKind::Length => l[i] = v,
            }
        }
        CombosS::from_combinations(&a, &b, &c, &l, self.base.gravity)
    }

    /// Cost ½Σr², data SSR, data count, max defect (infinite cost if the model fails).
    fn cost(&self, z: &[f64]) -> (f64, f64, usize, f64) {
        let mut cost = 0.0;
        let mut ssr = 0.0;
        let mut m = 0;
        let mut md: f64 = 0.0;
        for e in 0..self.exps.len() {
            match self.rows(z, e, false) {
                Ok((rows, s, c, d)) => {
                    cost += rows.iter().map(|r| 0.5 * r.0 * r.0).sum::<f64>();
                    ssr += s.iter().sum::<f64>();
                    m += c * self.n;
                    md = md.max(d);
                }
                Err(()) => return (f64::INFINITY, f64::INFINITY, 0, f64::INFINITY),
            }
        }
        (cost, ssr, m, md)
    }

    /// Normal equations H = JᵀJ, g = Jᵀr over all experiments, plus each experiment's own
    /// H restricted to (its states, parameters).
    fn normal(&self, z: &[f64]) -> Result<Normal, ()> {
        let nv = self.n_vars();
        let np = self.free.len();
        let mut h = DMatrix::zeros(nv, nv);
        let mut g = DVector::zeros(nv);
        let mut per = Vec::new();
        for e in 0..self.exps.len() {
            let (rows, _, _, _) = self.rows(z, e, true)?;
            let off = self.offsets[e];
            let ns = self.layouts[e].starts.len() * 2 * self.n;
            let loc = |c: usize| {
                if c >= self.n_state_vars {
                    ns + c - self.n_state_vars
                } else {
                    c - off
                }
            };
            let mut he = DMatrix::zeros(ns + np, ns + np);
            for (r, cols) in &rows {
                for &(a, va) in cols {
                    g[a] += va * r;
                    let la = loc(a);
                    for &(b, vb) in cols {
                        h[(a, b)] += va * vb;
                        he[(la, loc(b))] += va * vb;
                    }
                }
            }
            per.push(he);
        }
        Ok((h, g, per))
    }
}

/// Relative standard errors of the parameters (the last `np` variables) from an information
/// matrix `h` over (states, parameters), with variance factor `s2`.
fn param_rel_se(h: &DMatrix<f64>, np: usize, s2: f64) -> Vec<f64> {
    let nv = h.nrows();
    let ns = nv - np;
    let hss = h.view((0, 0), (ns, ns)).into_owned();
    let hsp = h.view((0, ns), (ns, np)).into_owned();
    let hpp = h.view((ns, ns), (np, np)).into_owned();
    let f = if ns > 0 {
        let ridge = 1e-12 * hss.diagonal().max().max(1e-300);
        let mut a = hss.clone();
        for i in 0..ns {
            a[(i, i)] += ridge;
        }
        match a.cholesky() {
            Some(ch) => &hpp - hsp.transpose() * ch.solve(&hsp),
            None => return vec![f64::INFINITY; np],
        }
    } else {
        hpp
    };
    let f = (&f + f.transpose()) * 0.5;
    let eig = f.symmetric_eigen();
    let lmax = eig.eigenvalues.max().max(0.0);
    (0..np)
        .map(|i| {
            let mut v = 0.0;
            for k in 0..np {
                let lk = eig.eigenvalues[k];
                let vik = eig.eigenvectors[(i, k)];
                if lk > 1e-13 * lmax && lk > 0.0 {
                    v += vik * vik / lk;
                } else if vik * vik > 1e-12 {
                    return f64::INFINITY;
                }
            }
            (s2 * v).sqrt()
        })
        .collect()
}

/// Estimates the identifiable combinations from `experiments`, starting from `start`
/// (whose b_1 fixes the scale and whose values stand in for what is not identified).
/// `progress` is called after every iteration. See the module docs for the method.
pub fn identify(
    experiments: &[Experiment],
    start: &Combos,
    opts: &FitOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<FitReport, IdentError> {
    let n = start.n_links();
    if experiments.is_empty() {
        return Err(IdentError::Options("no experiments given".into()));
    }
    let positive = |v: f64| v > 0.0 && v.is_finite();
    let ok = positive(opts.segment_s)
        && positive(opts.max_rel_se)
        && positive(opts.continuity_weight)
        && opts.noise_counts >= 0.0
        && opts.noise_counts.is_finite();
    if !ok {
        return Err(IdentError::Options(format!("{opts:?}")));
    }
    for ex in experiments {
        if ex.n_links() != n {
            return Err(IdentError::BadData {
                experiment: ex.name.clone(),
                why: format!("{} links recorded, the start rig has {n}", ex.n_links()),
            });
        }
        if ex.len() < 10
            || ex.u.len() != ex.len()
            || ex.theta.iter().any(|r| r.len() != n)
            || !(ex.dt > 0.0 && ex.dt.is_finite())
            || ex.resolution != experiments[0].resolution
        {
            return Err(IdentError::BadData {
                experiment: ex.name.clone(),
                why: format!(
                    "inconsistent experiment: {} samples (>= 10 needed), {} inputs, dt {} s, \
                     encoder resolutions {:?} (all experiments must come from one rig)",
                    ex.len(),
                    ex.u.len(),
                    ex.dt,
                    ex.resolution
                ),
            });
        }
        if ex
            .theta
            .iter()
            .flatten()
            .chain(&ex.u)
            .any(|v| !v.is_finite())
        {
            return Err(IdentError::BadData {
                experiment: ex.name.clone(),
                why: "non-finite angle or input".into(),
            });
        }
        let motion = ex.motion_counts();
        if motion.iter().all(|&m| m < opts.min_motion_counts) {
            return Err(IdentError::TooLittleExcitation(format!(
                "{}: the links hardly move (ranges {} counts, fewer than {}): nothing in it \
                 depends on the parameters",
                ex.name,
                motion
                    .iter()
                    .map(|m| format!("{m:.0}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                opts.min_motion_counts
            )));
        }
    }
    let dt = experiments[0].dt;
    let sigma: Vec<f64> = experiments[0]
        .resolution
        .iter()
        .map(|q| q * (1.0 / 12.0 + opts.noise_counts.powi(2)).sqrt())
        .collect();
    let seg = ((opts.segment_s / dt).round() as usize).max(2);
    let layouts: Vec<Layout> = experiments
        .iter()
        .map(|e| Layout::new(e.len(), ((opts.segment_s / e.dt).round() as usize).max(2)))
        .collect();
    let mut offsets = Vec::new();
    let mut nsv = 0;
    for l in &layouts {
        offsets.push(nsv);
        nsv += l.starts.len() * 2 * n;
    }
    // Start values; a (near) zero friction gets a small floor so that its log can move.
    let mut base = start.clone();
    for i in 0..n {
        base.c[i] = base.c[i].max(1e-4 * base.a_diag[i]);
    }
    let z_start = base.to_log();
    let p_full = base.n_params();
    // Initial segment states from the data: angles, and rates by central differences ±5 samples.
    let mut z0 = vec![0.0; nsv];
    for (e, ex) in experiments.iter().enumerate() {
        for (j, &k) in layouts[e].starts.iter().enumerate() {
            let off = offsets[e] + j * 2 * n;
            let (a, b) = (k.saturating_sub(5), (k + 5).min(ex.len() - 1));
            for i in 0..n {
                z0[off + i] = ex.theta[k][i];
                z0[off + n + i] = (ex.theta[b][i] - ex.theta[a][i]) / ((b - a) as f64 * ex.dt);
            }
        }
    }
    let mut free: Vec<usize> = (0..p_full).collect();
    let mut z_all = z_start.clone();
    let mut states = z0;
    let mut total_iter = 0;
    let mut pass = 0;
    // Parameters fixed because they were not identified: (index, rel. s.e., per experiment).
    let mut dropped: Vec<(usize, f64, Vec<f64>)> = Vec::new();
    loop {
        pass += 1;
        let prob = Problem {
            n,
            exps: experiments,
            layouts: layouts
                .iter()
                .map(|l| Layout {
                    starts: l.starts.clone(),
                    ends: l.ends.clone(),
                })
                .collect(),
            offsets: offsets.clone(),
            n_state_vars: nsv,
            free: free.clone(),
            z_all: z_all.clone(),
            b1: start.b[0],
            base: base.clone(),
            sigma: sigma.clone(),
            seg_s: seg as f64 * dt,
            w: opts.continuity_weight,
        };
        let mut z: Vec<f64> = states.clone();
        z.extend(free.iter().map(|&k| z_all[k]));
        let (iters, converged) = levenberg_marquardt(&prob, &mut z, opts, pass, progress)?;
        total_iter += iters;
        states = z[..nsv].to_vec();
        for (j, &k) in free.iter().enumerate() {
            z_all[k] = z[nsv + j];
        }
        // Uncertainty at the optimum.
        let (h, _, per) = prob
            .normal(&z)
            .map_err(|_| IdentError::Simulation("the model failed at the optimum".into()))?;
        let (_, ssr, m, max_def) = prob.cost(&z);
        let np = free.len();
        let dof = m as f64 - np as f64 - (2 * n * experiments.len()) as f64;
        let s2 = if dof > 0.0 { ssr / dof } else { f64::INFINITY };
        let se = param_rel_se(&h, np, s2);
        let se_by: Vec<Vec<f64>> = per.iter().map(|he| param_rel_se(he, np, s2)).collect();
        let bad: Vec<usize> = (0..np)
            .filter(|&j| se[j].is_nan() || se[j] > opts.max_rel_se)
            .collect();
        if bad.len() == np {
            let list: Vec<String> = free
                .iter()
                .zip(&se)
                .map(|(&k, s)| {
                    format!(
                        "{} (relative standard error {})",
                        base.param_info(k).0,
                        pct(*s)
                    )
                })
                .collect();
            return Err(IdentError::TooLittleExcitation(format!(
                "no parameter is identified to within {}: {}",
                pct(opts.max_rel_se),
                list.join(", ")
            )));
        }
        if !bad.is_empty() {
            // Fix the least determined one (and every one with no information at all) at the
            // start value and refit the others: fixing one can make another identifiable.
            let worst = bad
                .iter()
                .copied()
                .max_by(|&a, &b| se[a].total_cmp(&se[b]))
                .unwrap_or(bad[0]);
            let bad: Vec<usize> = bad
                .into_iter()
                .filter(|&j| j == worst || !se[j].is_finite())
                .collect();
            for &j in &bad {
                let k = free[j];
                z_all[k] = z_start[k];
                dropped.push((k, se[j], se_by.iter().map(|v| v[j]).collect()));
            }
            let fixed: Vec<usize> = bad.iter().map(|&j| free[j]).collect();
            free.retain(|k| !fixed.contains(k));
            continue;
        }
        // Report.
        let combos = base.from_log(&z_all, start.b[0]);
        let mut params = Vec::new();
        for k in 0..p_full {
            let (name, kind, _) = base.param_info(k);
            let value = combos.param(k);
            let start_v = start.param(k);
            let (rse, by, identified) = match free.iter().position(|&f| f == k) {
                Some(j) => (se[j], se_by.iter().map(|v| v[j]).collect::<Vec<_>>(), true),
                None => {
                    let d = dropped.iter().find(|d| d.0 == k).cloned().unwrap_or((
                        k,
                        f64::INFINITY,
                        vec![f64::INFINITY; experiments.len()],
                    ));
                    (d.1, d.2, false)
                }
            };
            let identified_by = experiments
                .iter()
                .zip(&by)
                .filter(|(_, s)| **s <= opts.max_rel_se)
                .map(|(e, _)| e.name.clone())
                .collect();
            let (val, ci95) = if identified {
                let f = (1.96 * rse).exp();
                (value, (value / f, value * f))
            } else {
                (start_v, (0.0, f64::INFINITY))
            };
            params.push(ParamEstimate {
                why_not: (!identified).then(|| {
                    format!(
                        "relative standard error {} > {}: the experiments hardly excite {name}; \
                         kept at the start value {start_v:.4e}",
                        pct(rse),
                        pct(opts.max_rel_se)
                    )
                }),
                name,
                kind,
                value: val,
                start: start_v,
                rel_std_error: rse,
                ci95,
                identified,
                rel_std_error_by_experiment: by,
                identified_by,
            });
        }
        // The fixed ones at their (unfloored) start values.
        let mut final_combos = combos.clone();
        for (k, p) in params.iter().enumerate() {
            if !p.identified {
                let (_, kind, i) = base.param_info(k);
                match kind {
                    ParamKind::Inertia => final_combos.a_diag[i] = p.start,
                    ParamKind::Moment => final_combos.b[i] = p.start,
                    ParamKind::Friction => final_combos.c[i] = p.start,
                    ParamKind::Length => final_combos.lengths[i] = p.start,
                }
            }
        }
        let mut exps = Vec::new();
        for (e, ex) in experiments.iter().enumerate() {
            let (_, ssr_e, cnt, _) = prob
                .rows(&z, e, false)
                .map_err(|_| IdentError::Simulation("the model failed at the optimum".into()))?;
            exps.push(ExperimentFit {
                name: ex.name.clone(),
                samples: ex.len(),
                segments: layouts[e].starts.len(),
                rms_counts: (0..n)
                    .map(|i| (ssr_e[i] / cnt as f64).sqrt() * sigma[i] / ex.resolution[i])
                    .collect(),
                motion_counts: ex.motion_counts(),
            });
        }
        return Ok(FitReport {
            combos: final_combos,
            start: start.clone(),
            params,
            experiments: exps,
            iterations: total_iter,
            converged,
            sigma_factor: s2.sqrt(),
            max_defect: max_def,
            fixed: dropped.iter().map(|d| base.param_info(d.0).0).collect(),
        });
    }
}

/// Levenberg–Marquardt on `prob` from `z` (updated in place). Returns (iterations, converged).
fn levenberg_marquardt(
    prob: &Problem,
    z: &mut Vec<f64>,
    opts: &FitOptions,
    pass: usize,
    progress: &mut dyn FnMut(&Progress),
) -> Result<(usize, bool), IdentError> {
    let nv = prob.n_vars();
    let (mut cost, mut ssr, mut m, mut md) = prob.cost(z);
    if !cost.is_finite() {
        return Err(IdentError::Simulation(
            "the start model cannot be simulated along the data (mass matrix not positive \
             definite or non-finite states)"
                .into(),
        ));
    }
    let mut lambda = 1e-3;
    let mut nu = 2.0;
    let rms = |ssr: f64, m: usize| {
        // in counts: σ_i = q_i·sqrt(1/12 + n²)
        (ssr / m.max(1) as f64).sqrt() * (1.0 / 12.0 + opts.noise_counts.powi(2)).sqrt()
    };
    for it in 1..=opts.max_iterations {
        let (h, g, _) = prob
            .normal(z)
            .map_err(|_| IdentError::Simulation("model failed while linearising".into()))?;
        let dmax = h.diagonal().max().max(1e-300);
        let mut accepted = false;
        let mut rel_drop = 0.0;
        while lambda < 1e12 {
            let mut a = h.clone();
            for i in 0..nv {
                a[(i, i)] += lambda * h[(i, i)].max(1e-9 * dmax);
            }
            let Some(ch) = a.cholesky() else {
                lambda *= nu;
                nu *= 2.0;
                continue;
            };
            let dz = -ch.solve(&g);
            let zn: Vec<f64> = z.iter().zip(dz.iter()).map(|(a, b)| a + b).collect();
            let (cn, sn, mn, mdn) = prob.cost(&zn);
            let pred = -(g.dot(&dz) + 0.5 * dz.dot(&(&h * &dz)));
            let rho = if pred > 0.0 { (cost - cn) / pred } else { -1.0 };
            if cn.is_finite() && rho > 0.0 {
                rel_drop = (cost - cn) / cost.max(1e-300);
                *z = zn;
                cost = cn;
                ssr = sn;
                m = mn;
                md = mdn;
                lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                nu = 2.0;
                accepted = true;
                break;
            }
            lambda *= nu;
            nu *= 2.0;
        }
        progress(&Progress {
            pass,
            iteration: it,
            cost,
            rms_counts: rms(ssr, m),
            max_defect: md,
            lambda,
        });
        if !accepted {
            // No step lowers the cost any more: at the optimum to machine precision.
            return Ok((it, true));
        }
        if rel_drop < opts.tolerance {
            return Ok((it, true));
        }
    }
    Ok((opts.max_iterations, false))
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.3} %", 100.0 * v)
    } else {
        "infinite".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_model::{rig::builtin, Rig};

    /// The dual-number Jacobian of every residual (through the RK4 steps) equals central
    /// differences of the residual values (independent path: f64 evaluation only), to 1e-6
    /// relative to the largest entry of the row, on a triple-pendulum experiment with a varying
    /// input, at a point off the optimum.
    #[test]
    fn jacobian_matches_finite_differences() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let c = Combos::from_rig(&rig).unwrap();
        let n = 3;
        let k = 120;
        let ex = Experiment {
            name: "t".into(),
            dt: 1e-3,
            theta: (0..k)
                .map(|i| {
                    let t = i as f64 * 1e-3;
                    vec![-2.5 + 0.3 * t, 0.4 - t, 0.2 * (10.0 * t).sin()]
                })
                .collect(),
            u: (0..k).map(|i| 5.0 * (i as f64 * 0.05).sin()).collect(),
            resolution: vec![std::f64::consts::TAU / 10000.0; 3],
            cart: vec![],
        };
        let exps = [ex];
        let layout = Layout::new(k, 50);
        let segs = layout.starts.len();
        let nsv = segs * 2 * n;
        let prob = Problem {
            n,
            exps: &exps,
            layouts: vec![layout],
            offsets: vec![0],
            n_state_vars: nsv,
            free: (0..c.n_params()).collect(),
            z_all: c.to_log(),
            b1: c.b[0],
            base: c.clone(),
            sigma: vec![1e-3; 3],
            seg_s: 0.05,
            w: 10.0,
        };
        let mut z: Vec<f64> = (0..nsv).map(|i| 0.1 * (i as f64).sin() - 0.5).collect();
        z.extend(c.to_log().iter().map(|v| v + 0.05));
        let (rows, _, _, _) = prob.rows(&z, 0, true).unwrap();
        let nv = prob.n_vars();
        let mut dense = vec![vec![0.0; nv]; rows.len()];
        for (r, (_, cols)) in rows.iter().enumerate() {
            for &(j, v) in cols {
                dense[r][j] += v;
            }
        }
        for j in 0..nv {
            let h = 1e-6;
            let mut zp = z.clone();
            zp[j] += h;
            let mut zm = z.clone();
            zm[j] -= h;
            let (rp, _, _, _) = prob.rows(&zp, 0, false).unwrap();
            let (rm, _, _, _) = prob.rows(&zm, 0, false).unwrap();
            for r in 0..rows.len() {
                let fd = (rp[r].0 - rm[r].0) / (2.0 * h);
                let scale = dense[r].iter().fold(1e-3f64, |a, v| a.max(v.abs()));
                assert!(
                    (fd - dense[r][j]).abs() <= 1e-6 * scale,
                    "row {r} col {j}: dual {} vs fd {fd}",
                    dense[r][j]
                );
            }
        }
    }
}
