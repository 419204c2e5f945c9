//! A model-based estimator: an extended Kalman filter on the nonlinear cart-pendulum model,
//! driven by the applied cart acceleration and corrected by the encoder positions.
//!
//! State z = [y, θ1…θN, ẏ, θ̇1…θ̇N] (2N+2). Prediction: one RK4 step of the model over the
//! sample period with the applied u held (as the unit holds it), covariance through
//! F = I + A Ts + A² Ts²/2 with A the model Jacobian at the current estimate. Process noise:
//! white accelerations, std `accel_noise` on the cart (the drive does not deliver exactly the
//! commanded u) and `joint_accel_noise` on each joint (model error, friction). Measurement:
//! the N+1 positions with the quantisation variance q²/12 of one count plus `extra_counts`²
//! of additive noise.
//!
//! Against the kinematic observers the model supplies the accelerations, so the rates need no
//! differentiation of quantised positions: see `tests/rates.rs` for the measured errors.

use nalgebra::{DMatrix, DVector};
use pendulum_model::{CartPendulum, Rig, Rk4Workspace};

use crate::EstimatorError;

/// Noise settings of the EKF.
#[derive(Debug, Clone, PartialEq)]
pub struct EkfConfig {
    /// Sample period [s].
    pub ts: f64,
    /// Std of the cart acceleration the drive adds to the command [m/s²].
    pub accel_noise: f64,
    /// Std of unmodelled joint accelerations [rad/s²].
    pub joint_accel_noise: f64,
    /// Std of encoder noise beyond quantisation [counts].
    pub extra_counts: f64,
}

impl EkfConfig {
    /// Defaults at sample period `ts`: 2 m/s² on the cart, 1 rad/s² on the joints, no extra
    /// encoder noise.
    pub fn new(ts: f64) -> Self {
        EkfConfig {
            ts,
            accel_noise: 2.0,
            joint_accel_noise: 1.0,
            extra_counts: 0.0,
        }
    }
}

/// The EKF of one rig.
pub struct Ekf {
    model: CartPendulum,
    cfg: EkfConfig,
    n: usize,
    z: DVector<f64>,
    p: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    ws: Rk4Workspace,
    full: Vec<f64>,
    next: Vec<f64>,
    initialised: bool,
}

impl Ekf {
    /// An EKF for `rig` (its encoder resolutions set the measurement noise).
    pub fn new(rig: &Rig, cfg: EkfConfig) -> Result<Self, EstimatorError> {
        let model = CartPendulum::new(rig).map_err(|e| EstimatorError::Config(e.to_string()))?;
        let n = model.n_links();
        let m = 2 * n + 2;
        for (what, v) in [
            ("ts", cfg.ts),
            ("accel_noise", cfg.accel_noise),
            ("joint_accel_noise", cfg.joint_accel_noise),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(EstimatorError::Config(format!(
                    "EKF {what} = {v}: must be > 0"
                )));
            }
        }
        if !(cfg.extra_counts.is_finite() && cfg.extra_counts >= 0.0) {
            return Err(EstimatorError::Config(format!(
                "EKF extra_counts = {}: must be >= 0",
                cfg.extra_counts
            )));
        }
        // Process noise: white acceleration a on each velocity state, discretised
        // (position ts³/3, cross ts²/2, velocity ts).
        let ts = cfg.ts;
        let mut q = DMatrix::zeros(m, m);
        for i in 0..=n {
            let s2 = if i == 0 {
                cfg.accel_noise.powi(2)
            } else {
                cfg.joint_accel_noise.powi(2)
            };
            let (pi, vi) = (i, n + 1 + i);
            q[(pi, pi)] = s2 * ts.powi(3) / 3.0;
            q[(pi, vi)] = s2 * ts.powi(2) / 2.0;
            q[(vi, pi)] = s2 * ts.powi(2) / 2.0;
            q[(vi, vi)] = s2 * ts;
        }
        let mut r = DMatrix::zeros(n + 1, n + 1);
        let var = |per_count: f64| per_count.powi(2) * (1.0 / 12.0 + cfg.extra_counts.powi(2));
        r[(0, 0)] = var(1.0 / rig.sensors.cart_counts_per_metre);
        for i in 0..n {
            r[(i + 1, i + 1)] =
                var(std::f64::consts::TAU / rig.sensors.link_counts_per_rev[i] as f64);
        }
        Ok(Ekf {
            ws: Rk4Workspace::new(model.state_dim()),
            full: vec![0.0; model.state_dim()],
            next: vec![0.0; model.state_dim()],
            model,
            cfg,
            n,
            z: DVector::zeros(m),
            p: DMatrix::identity(m, m),
            q,
            r,
            initialised: false,
        })
    }

    /// The estimate z = [y, θ…, ẏ, θ̇…].
    pub fn state(&self) -> &DVector<f64> {
        &self.z
    }

    /// The covariance of the estimate (2N+2 square).
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// Predicts over `steps` periods with the applied acceleration `u` [m/s²], then corrects
    /// with the measured positions `meas` = [y, θ1…θN]. The first call initialises at the
    /// measurement, at rest. Returns the estimate.
    pub fn update(&mut self, meas: &[f64], u: f64, steps: u32) -> &DVector<f64> {
        let n = self.n;
        let m = 2 * n + 2;
        if !self.initialised {
            self.z.fill(0.0);
            for (i, &v) in meas.iter().enumerate().take(n + 1) {
                self.z[i] = v;
            }
            // Start uncertain in the rates, certain to a count in the positions.
            self.p = DMatrix::zeros(m, m);
            for i in 0..=n {
                self.p[(i, i)] = self.r[(i, i)];
                self.p[(n + 1 + i, n + 1 + i)] = 1.0;
            }
            self.initialised = true;
            return &self.z;
        }
        let ts = self.cfg.ts;
        for _ in 0..steps.max(1) {
            // Jacobian at the current estimate (∫y appended and dropped).
            let mut x = DVector::zeros(m + 1);
            x.rows_mut(0, m).copy_from(&self.z);
            let a = match self.model.jacobian_fd(&x, u) {
                Ok((a, _)) => a.view((0, 0), (m, m)).into_owned(),
                Err(_) => DMatrix::zeros(m, m),
            };
            let f = DMatrix::identity(m, m) + &a * ts + &a * &a * (0.5 * ts * ts);
            self.full[..m].copy_from_slice(self.z.as_slice());
            self.full[m] = 0.0;
            if pendulum_model::rk4_step_into(
                &self.model,
                &self.full,
                u,
                ts,
                &mut self.ws,
                &mut self.next,
            )
            .is_ok()
                && self.next.iter().all(|v| v.is_finite())
            {
                self.z.copy_from_slice(&self.next[..m]);
            }
            self.p = &f * &self.p * f.transpose() + &self.q;
        }
        // Correction with H = [I 0].
        let s = self.p.view((0, 0), (n + 1, n + 1)).into_owned() + &self.r;
        let Some(s_inv) = s.try_inverse() else {
            return &self.z;
        };
        let pht = self.p.columns(0, n + 1).into_owned();
        let k = &pht * s_inv;
        let innovation = DVector::from_iterator(n + 1, (0..=n).map(|i| meas[i] - self.z[i]));
        self.z += &k * innovation;
        let kh_p = &k * self.p.rows(0, n + 1);
        self.p -= kh_p;
        // Keep P symmetric against round-off.
        self.p = (&self.p + self.p.transpose()) * 0.5;
        &self.z
    }
}
