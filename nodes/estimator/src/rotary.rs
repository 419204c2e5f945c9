//! Rotary (Furuta) pendulum: encoder counts to the joint state `[arm,
//! pendulum]` (angles \[rad\], rates [rad/s]; the pendulum angle from upright,
//! continuous — not wrapped), with the same third-order kinematic observer per
//! joint as the cart rigs ([`crate::KinematicObserver`]), counter unwrapping
//! and gap bridging. Channels and zero angles from a
//! [`RotaryChannelMap`]; resolutions from the [`RotaryRig`].

use pendulum_model::rotary::RotaryRig;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::{JointState, RcpSample};

use crate::{EstimatorConfig, EstimatorError, KinematicObserver};

/// Joint names published, in order.
pub const NAMES: [&str; 2] = ["arm", "pendulum"];

/// The estimator of a rotary rig.
pub struct RotaryEstimator {
    map: RotaryChannelMap,
    counts_per_rev: [f64; 2],
    period_us: f64,
    last_counts: Option<[i32; 2]>,
    unwrapped: [i64; 2],
    last_unit_time_us: Option<u64>,
    observers: [KinematicObserver; 2],
    /// Samples whose unit time did not advance by a whole number of periods ≥ 1.
    pub irregular_samples: u64,
    /// Sample periods bridged by prediction (missing samples).
    pub bridged_periods: u64,
}

impl RotaryEstimator {
    /// An estimator for `rig` wired as `map` (kinematic observers at
    /// `cfg.bandwidth_hz`; `cfg.filter` must be the kinematic one).
    pub fn new(
        rig: &RotaryRig,
        map: RotaryChannelMap,
        cfg: &EstimatorConfig,
    ) -> Result<Self, EstimatorError> {
        map.validate().map_err(EstimatorError::Config)?;
        rig.validate().map_err(EstimatorError::Config)?;
        if cfg.filter != crate::FilterKind::Kinematic {
            return Err(EstimatorError::Config(
                "the rotary rig has only the kinematic filter".into(),
            ));
        }
        if !(cfg.rate_hz > 0.0 && cfg.rate_hz <= 2000.0) {
            return Err(EstimatorError::Config(format!(
                "rate {} Hz: must be in (0, 2000]",
                cfg.rate_hz
            )));
        }
        if !(cfg.bandwidth_hz > 0.0 && cfg.bandwidth_hz < cfg.rate_hz / 4.0) {
            return Err(EstimatorError::Config(format!(
                "observer bandwidth {} Hz: must be in (0, rate/4)",
                cfg.bandwidth_hz
            )));
        }
        let ts = 1.0 / cfg.rate_hz;
        let omega = std::f64::consts::TAU * cfg.bandwidth_hz;
        Ok(RotaryEstimator {
            counts_per_rev: [
                rig.sensors.arm_counts_per_rev as f64,
                rig.sensors.pendulum_counts_per_rev as f64,
            ],
            period_us: 1e6 * ts,
            last_counts: None,
            unwrapped: [0; 2],
            last_unit_time_us: None,
            observers: [
                KinematicObserver::new(ts, omega),
                KinematicObserver::new(ts, omega),
            ],
            irregular_samples: 0,
            bridged_periods: 0,
            map,
        })
    }

    /// One sample in, one joint state out (header copied from the sample).
    pub fn step(&mut self, sample: &RcpSample) -> JointState {
        let counts = [
            sample.encoder[self.map.arm_encoder],
            sample.encoder[self.map.pendulum_encoder],
        ];
        crate::unwrap_counts(
            &mut self.unwrapped,
            self.last_counts.as_ref().map(|c| &c[..]),
            &counts,
        );
        self.last_counts = Some(counts);
        let steps = crate::periods_since(
            self.last_unit_time_us,
            sample.unit_time_us,
            self.period_us,
            &mut self.irregular_samples,
            &mut self.bridged_periods,
        );
        self.last_unit_time_us = Some(sample.unit_time_us);
        let tau = std::f64::consts::TAU;
        let zeros = [self.map.arm_zero_rad, self.map.pendulum_zero_rad];
        let mut position = Vec::with_capacity(2);
        let mut velocity = Vec::with_capacity(2);
        for (((obs, zero), u), cpr) in self
            .observers
            .iter_mut()
            .zip(zeros)
            .zip(self.unwrapped)
            .zip(self.counts_per_rev)
        {
            let z = zero + u as f64 * tau / cpr;
            let (p, v) = obs.update(z, steps);
            position.push(p);
            velocity.push(v);
        }
        JointState {
            header: sample.header.clone(),
            name: NAMES.iter().map(|s| s.to_string()).collect(),
            position,
            velocity,
            effort: vec![],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u32, arm: i32, pend: i32) -> RcpSample {
        let mut s = RcpSample {
            sequence: seq,
            unit_time_us: seq as u64 * 1000,
            ..RcpSample::default()
        };
        s.encoder[0] = arm;
        s.encoder[1] = pend;
        s
    }

    /// Counts to angles with the rig's resolutions and the hanging zero; a
    /// constant-rate ramp gives its rate (observer converged); a 32-bit counter
    /// wrap is harmless.
    #[test]
    fn counts_to_joint_states() {
        let rig = RotaryRig::qube2();
        let cfg = EstimatorConfig::default();
        let mut e = RotaryEstimator::new(&rig, RotaryChannelMap::default(), &cfg).unwrap();
        let js = e.step(&sample(1, 2000, -2048));
        assert_eq!(js.name, vec!["arm", "pendulum"]);
        assert!((js.position[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(js.position[1].abs() < 1e-12, "upright: {}", js.position[1]);
        // Arm at 8 counts/ms = 1 rev/s = 2π rad/s, across the i32 wrap.
        let mut e = RotaryEstimator::new(&rig, RotaryChannelMap::default(), &cfg).unwrap();
        let start = i32::MAX - 4000;
        let mut js = e.step(&sample(1, start, 0));
        for k in 2..1000u32 {
            js = e.step(&sample(k, start.wrapping_add(8 * (k as i32 - 1)), 0));
        }
        assert!(
            (js.velocity[0] - std::f64::consts::TAU).abs() < 1e-6,
            "{:?}",
            js.velocity
        );
        let want = 8.0 * 998.0 * std::f64::consts::TAU / 8000.0;
        let got = js.position[0] - (start as f64) * std::f64::consts::TAU / 8000.0;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        assert_eq!(e.irregular_samples, 0);
    }

    #[test]
    fn bad_config() {
        let rig = RotaryRig::qube2();
        let cfg = EstimatorConfig {
            bandwidth_hz: 400.0,
            ..EstimatorConfig::default()
        };
        assert!(RotaryEstimator::new(&rig, RotaryChannelMap::default(), &cfg).is_err());
        let cfg = EstimatorConfig {
            filter: crate::FilterKind::Ekf,
            ..EstimatorConfig::default()
        };
        assert!(RotaryEstimator::new(&rig, RotaryChannelMap::default(), &cfg).is_err());
    }
}
