//! Validation on a held-out run: the model replays the recorded input open loop from the
//! recorded start and is compared with the recorded angles — paper 1's measure (how long the
//! feedforward-only run follows the computation).

use pendulum_model::{Dual, Scalar, MAX_LINKS};
use serde::Serialize;

use crate::combos::{Combos, CombosS, LinkDynamics};
use crate::data::Experiment;
use crate::IdentError;

/// Result of [`validate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValidationReport {
    /// Experiment name.
    pub name: String,
    /// Sample times t_k = k·dt \[s\].
    pub t: Vec<f64>,
    /// Simulated angles θ_sim \[rad\], `theta_sim[i][k]` for link i (N rows of K).
    pub theta_sim: Vec<Vec<f64>>,
    /// Recorded angles \[rad\], same layout.
    pub theta_meas: Vec<Vec<f64>>,
    /// The parting threshold \[rad\].
    pub threshold_rad: f64,
    /// First time \[s\] at which some |θ_sim,i − θ_meas,i| exceeds the threshold (`None`: never
    /// within the run).
    pub parted_at_s: Option<f64>,
    /// Which link parted first (0-based), if any.
    pub parted_link: Option<usize>,
    /// RMS of θ_sim − θ_meas per link over the first `rms_window_s` \[rad\].
    pub rms_rad: Vec<f64>,
    /// The window of `rms_rad` \[s\].
    pub rms_window_s: f64,
    /// The estimated initial state [θ (rad), θ̇ (rad/s)], length 2N.
    pub x0: Vec<f64>,
}

/// Replays `ex` on the model `combos`: the initial state [θ, θ̇] is estimated by a
/// Gauss–Newton fit of the first `init_window_s` seconds (the model's parameters fixed), then
/// the model runs open loop on the recorded inputs over the whole run (RK4, one step per
/// sample). `threshold_rad` is the parting threshold, `rms_window_s` the RMS window.
pub fn validate(
    ex: &Experiment,
    combos: &Combos,
    threshold_rad: f64,
    init_window_s: f64,
    rms_window_s: f64,
) -> Result<ValidationReport, IdentError> {
    let n = combos.n_links();
    if ex.n_links() != n {
        return Err(IdentError::BadData {
            experiment: ex.name.clone(),
            why: format!("{} links recorded, the rig has {n}", ex.n_links()),
        });
    }
    if ex.len() < 10
        || ex
            .theta
            .iter()
            .flatten()
            .chain(&ex.u)
            .any(|v| !v.is_finite())
    {
        return Err(IdentError::BadData {
            experiment: ex.name.clone(),
            why: "fewer than 10 samples or non-finite data".into(),
        });
    }
    if !(threshold_rad > 0.0 && init_window_s > 0.0 && rms_window_s > 0.0) {
        return Err(IdentError::Options(
            "threshold and windows must be > 0".into(),
        ));
    }
    let cs = CombosS::<f64>::from_combos(combos);
    let kw = ((init_window_s / ex.dt) as usize).clamp(5, ex.len() - 1);
    // Initial state: angles from the data, rates by a difference, then Gauss–Newton.
    let mut x0 = vec![0.0; 2 * n];
    let b = 5.min(ex.len() - 1);
    for i in 0..n {
        x0[i] = ex.theta[0][i];
        x0[n + i] = (ex.theta[b][i] - ex.theta[0][i]) / (b as f64 * ex.dt);
    }
    let csd = CombosS::<Dual<{ 2 * MAX_LINKS }>>::from_combos(combos);
    for _ in 0..8 {
        let mut x = [Dual::<{ 2 * MAX_LINKS }>::cst(0.0); 2 * MAX_LINKS];
        for i in 0..2 * n {
            x[i] = Dual::var(x0[i], i);
        }
        let mut jtj = nalgebra::DMatrix::<f64>::zeros(2 * n, 2 * n);
        let mut jtr = nalgebra::DVector::<f64>::zeros(2 * n);
        for k in 0..=kw {
            for i in 0..n {
                let r = x[i].v - ex.theta[k][i];
                for a in 0..2 * n {
                    jtr[a] += x[i].g[a] * r;
                    for c in 0..2 * n {
                        jtj[(a, c)] += x[i].g[a] * x[i].g[c];
                    }
                }
            }
            if k < kw && !csd.rk4(&mut x, ex.u[k], ex.dt) {
                return Err(IdentError::Simulation(format!(
                    "{}: the model failed in the initial-state fit",
                    ex.name
                )));
            }
        }
        for a in 0..2 * n {
            jtj[(a, a)] *= 1.0 + 1e-9;
            jtj[(a, a)] += 1e-15;
        }
        let Some(ch) = jtj.cholesky() else { break };
        let d = ch.solve(&jtr);
        for a in 0..2 * n {
            x0[a] -= d[a];
        }
        if d.norm() < 1e-12 {
            break;
        }
    }
    // Open-loop replay.
    let mut x = [0.0; 2 * MAX_LINKS];
    x[..2 * n].copy_from_slice(&x0);
    let mut sim = vec![Vec::with_capacity(ex.len()); n];
    let mut failed_at = None;
    for k in 0..ex.len() {
        for i in 0..n {
            sim[i].push(if failed_at.is_some() { f64::NAN } else { x[i] });
        }
        if k + 1 < ex.len() && failed_at.is_none() && !cs.rk4(&mut x, ex.u[k], ex.dt) {
            failed_at = Some(k);
        }
    }
    let meas: Vec<Vec<f64>> = (0..n)
        .map(|i| ex.theta.iter().map(|r| r[i]).collect())
        .collect();
    let mut parted = None;
    'outer: for k in 0..ex.len() {
        for i in 0..n {
            let e = sim[i][k] - meas[i][k];
            if e.is_nan() || e.abs() > threshold_rad {
                parted = Some((k, i));
                break 'outer;
            }
        }
    }
    let kr = ((rms_window_s / ex.dt) as usize).clamp(1, ex.len());
    let rms = (0..n)
        .map(|i| {
            let s: f64 = (0..kr).map(|k| (sim[i][k] - meas[i][k]).powi(2)).sum();
            (s / kr as f64).sqrt()
        })
        .collect();
    Ok(ValidationReport {
        name: ex.name.clone(),
        t: (0..ex.len()).map(|k| k as f64 * ex.dt).collect(),
        theta_sim: sim,
        theta_meas: meas,
        threshold_rad,
        parted_at_s: parted.map(|(k, _)| k as f64 * ex.dt),
        parted_link: parted.map(|(_, i)| i),
        rms_rad: rms,
        rms_window_s,
        x0,
    })
}
