//! Online tracking of the joint friction coefficients during a run (slow drift, e.g. with
//! temperature): a sliding-window output-error estimate fused recursively with forgetting.
//!
//! Every window of W samples, the model (the rig's combinations, friction at the running
//! estimate ĉ) is fitted to the window's encoder angles by Gauss–Newton in the unknowns
//! `[θ(t_0), θ̇(t_0), c]` (the window's initial state is a nuisance, estimated afresh), with the
//! prior `λ·I_prev` on c: the recursive least-squares update with exponential forgetting λ per
//! window. The new information on c is the Schur complement of the window's normal matrix with
//! the states eliminated, so an unexcited window (the pendulum at rest) adds nothing and the
//! estimate only forgets; its standard error then grows, which the published figures show.
//! Friction is kept ≥ 0.

use nalgebra::{DMatrix, DVector};
use pendulum_model::{Dual, Scalar, MAX_LINKS};
use serde::Serialize;

use crate::combos::{Combos, CombosS, LinkDynamics};
use crate::IdentError;

/// Seeds: θ0, θ̇0 and c for up to [`MAX_LINKS`] links.
const D: usize = 3 * MAX_LINKS;

/// The running friction estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrictionEstimate {
    /// c_i \[N m s/rad\], length N (the rig's scale).
    pub c: Vec<f64>,
    /// Standard error of each c_i \[N m s/rad\] (∞ while there is no information).
    pub std_error: Vec<f64>,
    /// Windows processed.
    pub windows: u64,
    /// RMS of the last window's angle residual \[rad\].
    pub rms_rad: f64,
}

/// Sliding-window recursive friction estimator (see the module docs). Pure: feed it samples.
#[derive(Debug, Clone)]
pub struct FrictionTracker {
    combos: Combos,
    dt: f64,
    window: usize,
    forgetting: f64,
    sigma: Vec<f64>,
    info: DMatrix<f64>,
    theta: Vec<Vec<f64>>,
    u: Vec<f64>,
    windows: u64,
    last_rms: f64,
}

impl FrictionTracker {
    /// `combos`: the model (its `c` is the start estimate); `dt` \[s\] the sample period;
    /// `window_s` \[s\] the window length (≥ 20 samples); `forgetting` λ in (0, 1] per window;
    /// `sigma_rad` the angle noise per link \[rad\] (length N, > 0).
    pub fn new(
        combos: &Combos,
        dt: f64,
        window_s: f64,
        forgetting: f64,
        sigma_rad: &[f64],
    ) -> Result<FrictionTracker, IdentError> {
        let n = combos.n_links();
        let window = if dt > 0.0 && window_s.is_finite() {
            (window_s / dt).round() as usize
        } else {
            0
        };
        if window < 20 || !(forgetting > 0.0 && forgetting <= 1.0) {
            return Err(IdentError::Options(format!(
                "friction tracker: window {window_s} s at dt {dt} s ({window} samples, >= 20 \
                 needed), forgetting {forgetting} (must be in (0, 1])"
            )));
        }
        if sigma_rad.len() != n || sigma_rad.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return Err(IdentError::Options(format!(
                "friction tracker: {n} positive noise levels needed, got {sigma_rad:?}"
            )));
        }
        Ok(FrictionTracker {
            combos: combos.clone(),
            dt,
            window,
            forgetting,
            sigma: sigma_rad.to_vec(),
            info: DMatrix::zeros(n, n),
            theta: Vec::with_capacity(window + 1),
            u: Vec::with_capacity(window + 1),
            windows: 0,
            last_rms: f64::NAN,
        })
    }

    /// The current estimate.
    pub fn estimate(&self) -> FrictionEstimate {
        let n = self.combos.n_links();
        let se = match self.info.clone().cholesky() {
            Some(ch) => {
                let inv = ch.inverse();
                (0..n).map(|i| inv[(i, i)].max(0.0).sqrt()).collect()
            }
            None => vec![f64::INFINITY; n],
        };
        FrictionEstimate {
            c: self.combos.c.clone(),
            std_error: se,
            windows: self.windows,
            rms_rad: self.last_rms,
        }
    }

    /// One sample: measured angles θ \[rad\] (length N) and the input u \[m/s²\] held until the
    /// next sample. Returns the updated estimate when a window completes (`None` otherwise;
    /// non-finite or wrong-length input restarts the window).
    pub fn push(&mut self, theta: &[f64], u: f64) -> Option<FrictionEstimate> {
        let n = self.combos.n_links();
        if theta.len() != n || theta.iter().any(|v| !v.is_finite()) || !u.is_finite() {
            self.theta.clear();
            self.u.clear();
            return None;
        }
        self.theta.push(theta.to_vec());
        self.u.push(u);
        if self.theta.len() <= self.window {
            return None;
        }
        let ok = self.update();
        // The next window starts where this one ended.
        let last_t = self.theta.pop();
        let last_u = self.u.pop();
        self.theta.clear();
        self.u.clear();
        if let (Some(t), Some(u)) = (last_t, last_u) {
            self.theta.push(t);
            self.u.push(u);
        }
        ok.then(|| self.estimate())
    }

    /// Gauss–Newton on the window; false if the model failed (the estimate is kept).
    fn update(&mut self) -> bool {
        let n = self.combos.n_links();
        let nv = 3 * n;
        let k = self.theta.len();
        let c_prev = self.combos.c.clone();
        let prior = &self.info * self.forgetting;
        let mut x0 = vec![0.0; 2 * n];
        let b = 5.min(k - 1);
        for i in 0..n {
            x0[i] = self.theta[0][i];
            x0[n + i] = (self.theta[b][i] - self.theta[0][i]) / (b as f64 * self.dt);
        }
        let mut c = c_prev.clone();
        let mut h = DMatrix::<f64>::zeros(nv, nv);
        for _ in 0..4 {
            let mut combos = self.combos.clone();
            combos.c = c.clone();
            let base = CombosS::<Dual<D>>::from_combos(&combos);
            let mut cs = base;
            for i in 0..n {
                cs.c[i] = Dual::var(c[i], 2 * n + i);
            }
            let mut x = [Dual::<D>::cst(0.0); 2 * MAX_LINKS];
            for i in 0..2 * n {
                x[i] = Dual::var(x0[i], i);
            }
            h = DMatrix::zeros(nv, nv);
            let mut g = DVector::zeros(nv);
            let mut ssr = 0.0;
            for j in 0..k {
                for i in 0..n {
                    let r = (x[i].v - self.theta[j][i]) / self.sigma[i];
                    ssr += r * r * self.sigma[i] * self.sigma[i];
                    for a in 0..nv {
                        let ga = x[i].g[a] / self.sigma[i];
                        g[a] += ga * r;
                        for bb in 0..nv {
                            h[(a, bb)] += ga * x[i].g[bb] / self.sigma[i];
                        }
                    }
                }
                if j + 1 < k && !cs.rk4(&mut x, self.u[j], self.dt) {
                    return false;
                }
            }
            self.last_rms = (ssr / (k * n) as f64).sqrt();
            // Prior on c (forgotten information of the previous windows).
            let mut a = h.clone();
            for i in 0..n {
                for j in 0..n {
                    a[(2 * n + i, 2 * n + j)] += prior[(i, j)];
                    g[2 * n + i] += prior[(i, j)] * (c[j] - c_prev[j]);
                }
            }
            let scale = a.diagonal().max().max(1e-300);
            for i in 0..nv {
                a[(i, i)] += 1e-12 * scale;
            }
            let Some(ch) = a.cholesky() else { return false };
            let d = ch.solve(&g);
            for i in 0..2 * n {
                x0[i] -= d[i];
            }
            for i in 0..n {
                c[i] = (c[i] - d[2 * n + i]).max(0.0);
            }
        }
        // New information on c: the Schur complement (states eliminated).
        let ns = 2 * n;
        let hss = h.view((0, 0), (ns, ns)).into_owned();
        let hsc = h.view((0, ns), (ns, n)).into_owned();
        let hcc = h.view((ns, ns), (n, n)).into_owned();
        let mut hs = hss.clone();
        let sc = hs.diagonal().max().max(1e-300);
        for i in 0..ns {
            hs[(i, i)] += 1e-12 * sc;
        }
        let Some(chs) = hs.cholesky() else {
            return false;
        };
        let f = &hcc - hsc.transpose() * chs.solve(&hsc);
        self.info = prior + (&f + f.transpose()) * 0.5;
        self.combos.c = c;
        self.windows += 1;
        true
    }
}
