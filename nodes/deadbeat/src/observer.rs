//! Model-based state observer of the rotary pendulum for the controller: the
//! deadbeat sequences are re-solved from the state, and their gains on a rate
//! error are high, so the rates are estimated here from the measured angles
//! with the plant model and the known applied voltage, instead of taken from
//! the model-free kinematic observer of the estimator node (measured in
//! `tests/loop.rs`: with the estimator's rates the deadbeat does not settle).
//!
//! Prediction: the nonlinear model ([`RotaryPendulum::rk4_step`]) over the
//! elapsed time with the voltage that was applied. Correction: a constant gain
//! L (4×2), the steady-state Kalman gain of the model linearised at upright and
//! sampled at the unit tick, for process noise of std `accel_noise` [rad/s²] on
//! both joint accelerations (white, piecewise constant over a tick) and
//! measurement noise of std `meas_noise` \[rad\] on both angles. The pendulum's
//! innovation is wrapped to (−π, π], so α may be given modulo 2π.

use nalgebra::{DMatrix, Matrix2, SMatrix, Vector2};
use pendulum_model::rotary::RotaryPendulum;
use pendulum_model::wrap_pi;

use crate::expm::zoh;
use crate::DeadbeatError;

/// The observer.
#[derive(Debug, Clone)]
pub struct StateObserver {
    model: RotaryPendulum,
    gain: SMatrix<f64, 4, 2>,
    x: Option<[f64; 4]>,
    t: f64,
    v: f64,
}

impl StateObserver {
    /// An observer for `model` at tick `tick` \[s\] with the noise levels above (> 0).
    pub fn new(
        model: &RotaryPendulum,
        tick: f64,
        accel_noise: f64,
        meas_noise: f64,
    ) -> Result<Self, DeadbeatError> {
        for (n, v) in [
            ("tick", tick),
            ("accel_noise", accel_noise),
            ("meas_noise", meas_noise),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(DeadbeatError::Config(format!(
                    "observer {n} = {v}: must be > 0"
                )));
            }
        }
        let (a, b) = model
            .linearize(0.0)
            .map_err(|e| DeadbeatError::Model(e.to_string()))?;
        let (phi, _) = zoh(&a, &b, tick)?;
        let h = tick;
        // Process noise: an acceleration impulse per joint, held over the tick.
        let mut g = DMatrix::zeros(4, 2);
        g[(0, 0)] = 0.5 * h * h;
        g[(2, 0)] = h;
        g[(1, 1)] = 0.5 * h * h;
        g[(3, 1)] = h;
        let q = &g * g.transpose() * (accel_noise * accel_noise);
        let mut c = DMatrix::zeros(2, 4);
        c[(0, 0)] = 1.0;
        c[(1, 1)] = 1.0;
        let r = DMatrix::identity(2, 2) * (meas_noise * meas_noise);
        // Steady-state Kalman gain by iterating the Riccati recursion.
        let mut p = q.clone() * 10.0;
        let mut k = DMatrix::zeros(4, 2);
        let mut converged = false;
        for _ in 0..200_000 {
            let pm = &phi * &p * phi.transpose() + &q;
            let s = &c * &pm * c.transpose() + &r;
            let si = s
                .try_inverse()
                .ok_or_else(|| DeadbeatError::Numerical("observer: singular S".into()))?;
            let k_new = &pm * c.transpose() * si;
            let p_new = (DMatrix::identity(4, 4) - &k_new * &c) * &pm;
            let dk = (&k_new - &k).abs().max();
            k = k_new;
            p = (&p_new + p_new.transpose()) * 0.5;
            if dk < 1e-13 * k.abs().max().max(1e-300) {
                converged = true;
                break;
            }
        }
        if !converged || k.iter().any(|v| !v.is_finite()) {
            return Err(DeadbeatError::Numerical(
                "observer: the Kalman recursion did not converge".into(),
            ));
        }
        Ok(StateObserver {
            model: model.clone(),
            gain: SMatrix::<f64, 4, 2>::from_fn(|i, j| k[(i, j)]),
            x: None,
            t: 0.0,
            v: 0.0,
        })
    }

    /// The gain L (4×2: rows θ, α, θ̇, α̇; columns θ, α).
    pub fn gain(&self) -> &SMatrix<f64, 4, 2> {
        &self.gain
    }

    /// Forgets the state (the next update initialises at the measurement, at rest).
    pub fn reset(&mut self) {
        self.x = None;
    }

    /// The estimate `[θ, α, θ̇, α̇]` at time `t` \[s\] after measuring the
    /// angles `y = [θ, α]` \[rad\]: predicted from the last estimate over the
    /// elapsed time with the voltage set by [`Self::applied`], then corrected.
    /// A time that goes back, or a gap over 1 s, re-initialises.
    pub fn update(&mut self, y: [f64; 2], t: f64) -> Result<[f64; 4], DeadbeatError> {
        let x = match self.x {
            Some(x) if t >= self.t && t - self.t <= 1.0 => {
                let dt = t - self.t;
                let n = ((dt / 2.5e-4).ceil() as usize).max(1);
                let mut xp = x;
                if dt > 0.0 {
                    for _ in 0..n {
                        xp = self
                            .model
                            .rk4_step(&xp, self.v, dt / n as f64)
                            .map_err(|e| DeadbeatError::Model(e.to_string()))?;
                    }
                }
                let innov = Vector2::new(y[0] - xp[0], wrap_pi(y[1] - xp[1]));
                let corr = self.gain * innov;
                [
                    xp[0] + corr[0],
                    xp[1] + corr[1],
                    xp[2] + corr[2],
                    xp[3] + corr[3],
                ]
            }
            _ => [y[0], y[1], 0.0, 0.0],
        };
        self.x = Some(x);
        self.t = t;
        Ok(x)
    }

    /// The voltage \[V\] applied from the last update's time on.
    pub fn applied(&mut self, v: f64) {
        if v.is_finite() {
            self.v = v;
        }
    }
}

/// Innovation covariance check helper for tests: the 2×2 C P Cᵀ + R is not
/// exposed; this returns the gain's position block (how much of an angle
/// innovation is taken at once).
pub fn position_gain(o: &StateObserver) -> Matrix2<f64> {
    o.gain().fixed_view::<2, 2>(0, 0).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_model::rotary::RotaryRig;

    /// On the nonlinear model with exact angles, the observer's rates converge
    /// to the true rates (within 1e-3 rad/s after 0.5 s) from a wrong start.
    #[test]
    fn rates_converge_on_the_model() {
        let m = RotaryPendulum::new(&RotaryRig::qube2()).unwrap();
        let mut o = StateObserver::new(&m, 1e-3, 5.0, 1e-3).unwrap();
        let mut x = [0.0, 0.05, 0.3, -0.5];
        let mut est = [0.0; 4];
        for k in 0..500 {
            let t = k as f64 * 1e-3;
            let v = 0.5 * (3.0 * t).sin();
            est = o.update([x[0], x[1]], t).unwrap();
            o.applied(v);
            for _ in 0..10 {
                x = m.rk4_step(&x, v, 1e-4).unwrap();
            }
        }
        // est is at t = 0.499 s, x one tick later: compare with the previous
        // true state by stepping est forward once.
        let est_next = m
            .rk4_step(&est, 0.5 * (3.0f64 * 0.499).sin(), 1e-3)
            .unwrap();
        for i in 0..4 {
            assert!(
                (est_next[i] - x[i]).abs() < 1e-3,
                "{i}: {est_next:?} vs {x:?}"
            );
        }
        let l = position_gain(&o);
        assert!(l[(0, 0)] > 0.0 && l[(0, 0)] < 1.0 && l[(1, 1)] > 0.0 && l[(1, 1)] < 1.0);
    }

    #[test]
    fn bad_settings() {
        let m = RotaryPendulum::new(&RotaryRig::qube2()).unwrap();
        assert!(StateObserver::new(&m, 1e-3, -1.0, 1e-3).is_err());
        assert!(StateObserver::new(&m, 0.0, 1.0, 1e-3).is_err());
        assert!(StateObserver::new(&m, 1e-3, 1.0, f64::NAN).is_err());
    }
}
