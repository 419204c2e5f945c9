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
//!
//! The linearisation A is the model's exact Jacobian (forward-mode dual numbers,
//! [`CartPendulum::accel_gradient`]), and the covariance algebra runs on fixed-size matrices
//! of the rig's link count (2N+2 states, N+1 measurements), so a step allocates nothing.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use pendulum_model::{CartPendulum, Rig};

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

/// The filter at N links: M = 2N+2 states, K = N+1 measured positions.
struct Fixed<const N: usize, const M: usize, const K: usize> {
    z: SVector<f64, M>,
    p: SMatrix<f64, M, M>,
    q: SMatrix<f64, M, M>,
    r: SMatrix<f64, K, K>,
}

/// The fixed-size filter of the rig's link count.
enum Filter {
    L1(Box<Fixed<1, 4, 2>>),
    L2(Box<Fixed<2, 6, 3>>),
    L3(Box<Fixed<3, 8, 4>>),
    L4(Box<Fixed<4, 10, 5>>),
    L5(Box<Fixed<5, 12, 6>>),
}

/// Evaluates `$e` with `$f` bound to the fixed-size filter, whatever its size.
macro_rules! with_filter {
    ($filter:expr, $f:ident => $e:expr) => {
        match $filter {
            Filter::L1($f) => $e,
            Filter::L2($f) => $e,
            Filter::L3($f) => $e,
            Filter::L4($f) => $e,
            Filter::L5($f) => $e,
        }
    };
}

impl Filter {
    /// The filter for `n` links (1..=5) with process noise `q` (2N+2 square) and measurement
    /// noise `r` (N+1 square); None for another link count.
    fn new(n: usize, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Option<Self> {
        Some(match n {
            1 => Filter::L1(Box::new(Fixed::new(q, r))),
            2 => Filter::L2(Box::new(Fixed::new(q, r))),
            3 => Filter::L3(Box::new(Fixed::new(q, r))),
            4 => Filter::L4(Box::new(Fixed::new(q, r))),
            5 => Filter::L5(Box::new(Fixed::new(q, r))),
            _ => return None,
        })
    }
}

/// Scratch of the prediction's RK4 step (state with ∫y appended, length 2N+3).
struct Rk4Scratch {
    full: Vec<f64>,
    next: Vec<f64>,
}

impl<const N: usize, const M: usize, const K: usize> Fixed<N, M, K> {
    fn new(q: &DMatrix<f64>, r: &DMatrix<f64>) -> Self {
        Fixed {
            z: SVector::zeros(),
            p: SMatrix::identity(),
            q: SMatrix::from_fn(|i, j| q[(i, j)]),
            r: SMatrix::from_fn(|i, j| r[(i, j)]),
        }
    }

    /// At the measurement, at rest: uncertain in the rates, certain to a count in the
    /// positions.
    fn initialise(&mut self, meas: &[f64]) {
        self.z.fill(0.0);
        for (i, &v) in meas.iter().enumerate().take(K) {
            self.z[i] = v;
        }
        self.p.fill(0.0);
        for i in 0..K {
            self.p[(i, i)] = self.r[(i, i)];
            self.p[(N + 1 + i, N + 1 + i)] = 1.0;
        }
    }

    /// A = ∂ż/∂z at the estimate with input u: the position rows are the rates, the ÿ row
    /// zero (u is an input), the θ̈ rows the model's exact gradient (zero if the model
    /// refuses the state).
    fn jacobian(&self, model: &CartPendulum, u: f64) -> SMatrix<f64, M, M> {
        let mut a = SMatrix::<f64, M, M>::zeros();
        for i in 0..K {
            a[(i, N + 1 + i)] = 1.0;
        }
        let zs = self.z.as_slice();
        if let Ok(g) = model.accel_state_gradient(&zs[1..N + 1], &zs[N + 2..], u) {
            for i in 0..N {
                for j in 0..N {
                    a[(N + 2 + i, 1 + j)] = g.grad[i][j];
                    a[(N + 2 + i, N + 2 + j)] = g.grad[i][N + j];
                }
            }
        }
        a
    }

    /// A² for A of [`Self::jacobian`]'s shape, by blocks: with q = [y, θ], v = [ẏ, θ̇] and
    /// A = [[0, I], [G, H]], A² = [[G, H], [H G, G + H H]] (two K×K products instead of
    /// one M×M). The same numbers as the dense product (its other terms are exact zeros,
    /// and it sums the rest in the same order).
    fn square(a: &SMatrix<f64, M, M>) -> SMatrix<f64, M, M> {
        let mut s = SMatrix::<f64, M, M>::zeros();
        for j in 0..K {
            for i in 0..K {
                s[(i, j)] = a[(K + i, j)];
                s[(i, K + j)] = a[(K + i, K + j)];
                // (H G)_ij and G_ij + (H H)_ij, summed over k in order as the dense product.
                let mut hg = a[(K + i, K)] * a[(K, j)];
                let mut gh = a[(K + i, j)] + a[(K + i, K)] * a[(K, K + j)];
                for k in 1..K {
                    hg += a[(K + i, K + k)] * a[(K + k, j)];
                    gh += a[(K + i, K + k)] * a[(K + k, K + j)];
                }
                s[(K + i, j)] = hg;
                s[(K + i, K + j)] = gh;
            }
        }
        s
    }

    /// One prediction over `ts` with u held: the state by one RK4 step of the model (kept
    /// if finite), the covariance through F = I + A ts + A² ts²/2.
    fn predict(&mut self, model: &CartPendulum, u: f64, ts: f64, rk: &mut Rk4Scratch) {
        let a = self.jacobian(model, u);
        let f = SMatrix::<f64, M, M>::identity() + a * ts + Self::square(&a) * (0.5 * ts * ts);
        rk.full[..M].copy_from_slice(self.z.as_slice());
        rk.full[M] = 0.0;
        if pendulum_model::rk4_step_into(model, &rk.full, u, ts, &mut rk.next).is_ok()
            && rk.next.iter().all(|v| v.is_finite())
        {
            self.z.copy_from_slice(&rk.next[..M]);
        }
        self.p = f * self.p * f.transpose() + self.q;
    }

    /// The correction with the measured positions `meas` (H = [I 0]); skipped if there are
    /// fewer than N+1 of them or the innovation covariance is singular.
    fn correct(&mut self, meas: &[f64]) {
        let Some(meas) = meas.first_chunk::<K>() else {
            return;
        };
        let s = self.p.fixed_view::<K, K>(0, 0) + self.r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k = self.p.fixed_view::<M, K>(0, 0) * s_inv;
        let innovation = SVector::<f64, K>::from_fn(|i, _| meas[i] - self.z[i]);
        self.z += k * innovation;
        let kh_p = k * self.p.fixed_view::<K, M>(0, 0);
        self.p -= kh_p;
        // Keep P symmetric against round-off.
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

/// The EKF of one rig.
pub struct Ekf {
    model: CartPendulum,
    cfg: EkfConfig,
    filter: Filter,
    rk: Rk4Scratch,
    /// The estimate and its covariance as returned by [`Self::state`] and
    /// [`Self::covariance`] (copies of the fixed-size filter's, after each update).
    z: DVector<f64>,
    p: DMatrix<f64>,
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
        if rig.sensors.link_counts_per_rev.len() != n {
            return Err(EstimatorError::Config(format!(
                "rig has {n} links but {} link encoders",
                rig.sensors.link_counts_per_rev.len()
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
            r[(i + 1, i + 1)] = var(rig.sensors.link_resolution(i));
        }
        let filter = Filter::new(n, &q, &r)
            .ok_or_else(|| EstimatorError::Config(format!("EKF for {n} links: 1..=5")))?;
        Ok(Ekf {
            rk: Rk4Scratch {
                full: vec![0.0; model.state_dim()],
                next: vec![0.0; model.state_dim()],
            },
            model,
            cfg,
            filter,
            z: DVector::zeros(m),
            p: DMatrix::identity(m, m),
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
        let (model, ts, rk) = (&self.model, self.cfg.ts, &mut self.rk);
        let first = !self.initialised;
        with_filter!(&mut self.filter, f => {
            if first {
                f.initialise(meas);
            } else {
                for _ in 0..steps.max(1) {
                    f.predict(model, u, ts, rk);
                }
                f.correct(meas);
            }
            self.z.copy_from_slice(f.z.as_slice());
            self.p.copy_from_slice(f.p.as_slice());
        });
        self.initialised = true;
        &self.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_model::rig::builtin;

    /// The filter's A (its exact Jacobian) against central differences of the model
    /// (`jacobian_fd`, the model's own linearisation by differences) at random states of the
    /// 1-, 2- and 3-link rigs: within 1e-6 relative to the largest entry, the accuracy of the
    /// differences (the model's own test measures the same bound).
    #[test]
    fn exact_jacobian_matches_finite_differences() {
        let mut rng = pendulum_model::SplitMix64::new(99);
        let mut uniform = |lo: f64, hi: f64| rng.uniform_in(lo, hi);
        for text in [builtin::SINGLE, builtin::DOUBLE, builtin::TRIPLE_TABLE2] {
            let rig = Rig::from_yaml_str(text).unwrap();
            let mut ekf = Ekf::new(&rig, EkfConfig::new(1e-3)).unwrap();
            let n = rig.links.len();
            let m = 2 * n + 2;
            let mut worst = 0.0f64;
            for _ in 0..50 {
                let z: Vec<f64> = (0..m)
                    .map(|i| {
                        if i <= n {
                            uniform(-4.0, 4.0)
                        } else {
                            uniform(-15.0, 15.0)
                        }
                    })
                    .collect();
                let u = uniform(-30.0, 30.0);
                let a = with_filter!(&mut ekf.filter, f => {
                    f.z.copy_from_slice(&z);
                    let a = f.jacobian(&ekf.model, u);
                    DMatrix::from_column_slice(m, m, a.as_slice())
                });
                let mut x = DVector::zeros(m + 1);
                x.rows_mut(0, m).copy_from_slice(&z);
                let (af, _) = ekf.model.jacobian_fd(&x, u).unwrap();
                let af = af.view((0, 0), (m, m)).into_owned();
                worst = worst.max((&a - &af).amax() / (1.0 + af.amax()));
            }
            println!("N = {n}: worst |A - A_fd| / (1 + max |A_fd|) = {worst:.1e}");
            assert!(worst < 1e-6, "N = {n}: {worst:e}");
        }
    }

    fn squares_agree<const N: usize, const M: usize, const K: usize>(
        f: &Fixed<N, M, K>,
        model: &CartPendulum,
        u: f64,
    ) -> bool {
        let a = f.jacobian(model, u);
        let (dense, block) = (a * a, Fixed::<N, M, K>::square(&a));
        dense.iter().zip(block.iter()).all(|(x, y)| x == y)
    }

    /// A² by blocks gives the dense product's numbers (compared as values: an exact zero
    /// may differ in sign) at random states of the 1-, 2- and 3-link rigs.
    #[test]
    fn block_square_is_the_dense_square() {
        let mut rng = pendulum_model::SplitMix64::new(5);
        let mut uniform = |lo: f64, hi: f64| rng.uniform_in(lo, hi);
        for text in [builtin::SINGLE, builtin::DOUBLE, builtin::TRIPLE_TABLE2] {
            let rig = Rig::from_yaml_str(text).unwrap();
            let mut ekf = Ekf::new(&rig, EkfConfig::new(1e-3)).unwrap();
            let m = 2 * rig.links.len() + 2;
            for _ in 0..500 {
                let z: Vec<f64> = (0..m).map(|_| uniform(-10.0, 10.0)).collect();
                let u = uniform(-30.0, 30.0);
                with_filter!(&mut ekf.filter, f => {
                    f.z.copy_from_slice(&z);
                    assert!(squares_agree(f, &ekf.model, u));
                });
            }
        }
    }

    /// Too few measurements are not a panic: the update only predicts.
    #[test]
    fn short_measurements_only_predict() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let mut ekf = Ekf::new(&rig, EkfConfig::new(1e-3)).unwrap();
        ekf.update(&[0.0, -std::f64::consts::PI, 0.0, 0.0], 0.0, 1);
        let before = ekf.state().clone();
        let after = ekf.update(&[0.1], 0.0, 1).clone();
        // Predicted only: hanging at rest stays at rest.
        assert!((&after - &before).amax() < 1e-9, "{after}");
        assert!(ekf.covariance().iter().all(|v| v.is_finite()));
    }
}
