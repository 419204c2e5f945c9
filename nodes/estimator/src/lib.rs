//! # pendulum_estimator — encoder counts to joint states
//!
//! Turns each [`RcpSample`] into a `sensor_msgs/JointState` in the paper's coordinates: cart
//! position y [m] and joint angles θ1 (absolute, from the upward vertical), θ2, θ3 (relative to
//! the link below) [rad], with their rates [m/s, rad/s].
//!
//! Counts become positions through the rig's encoder resolutions and the [`ChannelMap`]'s zero
//! offsets (counters are unwrapped, so a 32-bit wrap is harmless). Rates come from one
//! third-order kinematic observer per joint (position, rate, acceleration; a constant-jerk-free
//! model), a *current* estimator `x⁺ = x⁻ + K (z − C x⁻)` whose error dynamics
//! `(I − K C) F` have a triple pole at `exp(−ω Ts)`, ω = 2π·`bandwidth_hz`. It needs no plant
//! model, so it is unaffected by model error, and it tracks a constant acceleration without
//! lag. The published position is the observer's (smoothed, not lagged); the quantisation of a
//! 4000-count encoder is 1.6 mrad. Missing samples (a jump in `unit_time_us`) are bridged by
//! predicting over the gap.
//!
//! Measured (test `tests/rates.rs`: hanging Table 2 rig shaken by a 2–5 Hz, ±4 m/s² cart
//! sweep, joint rates up to 13 rad/s, 1 kHz, 10 000 counts/rev, 100 000 counts/m, no added
//! noise, 30 Hz): RMS rate error 0.080 / 0.149 / 0.120 rad/s for θ1/θ2/θ3 (about 1 % of the
//! peak rates), 0.015 m/s for the cart; RMS position error 1.6–2.4e-4 rad and 1.9e-5 m. With
//! 2 counts (std) of encoder noise the rate errors grow to 0.15–0.20 rad/s. Bandwidth: on that
//! sweep 15 / 20 / 30 / 40 / 60 Hz give a θ2 rate error of 0.54 / 0.32 / 0.15 / 0.09 / 0.06
//! rad/s (lag dominates), but in the closed balance loop, where quantisation noise is fed back
//! through the LQ gain, 25–30 Hz balance best (`nodes/controller/tests/lockstep_balance.rs`),
//! hence the default of 30 Hz.
//!
//! ## Node `pendulum-estimator`
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub | 1–2 kHz | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | sub (the applied acceleration, for the EKF) | one per sample | same |
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` | pub | one per sample | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz | reliable, volatile, keep-last 10 |
//!
//! The JointState's header is the sample's (same stamp, `frame_id`), names `cart`, `theta1`, …
//!
//! With a rotary rig (`--rig nodes/model/rigs/rotary-qube2.yaml`) the node publishes
//! `/rotary_pendulum/joint_states` (same type, rate and QoS) with names `arm`, `pendulum`
//! (angles rad, the pendulum from upright and not wrapped; rates rad/s), from the kinematic
//! observers ([`rotary`]); the commands are then ignored (no model-based filter).
//!
//! ROS parameters (all read-only: the filter is built at start): `rate_hz`, `filter`,
//! `bandwidth_hz`, `ekf_accel_noise`, `ekf_joint_noise`, `ekf_encoder_noise`,
//! `await_commands`, `use_sim_time`.

use std::collections::VecDeque;

use nalgebra::{Matrix3, RowVector3, Vector3};
use pendulum_model::{Rig, Sensors, MAX_LINKS};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{JointState, RcpCommand, RcpSample};

#[cfg(feature = "cli")]
pub mod cli;
pub mod ekf;
pub mod node;
pub mod rotary;

pub use ekf::{Ekf, EkfConfig};

/// Errors of setting up the estimator.
#[derive(Debug, thiserror::Error)]
pub enum EstimatorError {
    /// The channel map does not fit the rig.
    #[error("channel map: {0}")]
    Channels(#[from] pendulum_msgs::io::ChannelMapError),
    /// A setting is out of range.
    #[error("{0}")]
    Config(String),
}

/// Which filter turns positions into rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterKind {
    /// One third-order kinematic observer per joint (no model).
    Kinematic,
    /// The extended Kalman filter on the rig's model, driven by the applied acceleration
    /// (module [`ekf`]).
    Ekf,
}

impl std::str::FromStr for FilterKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "kinematic" => Ok(FilterKind::Kinematic),
            "ekf" => Ok(FilterKind::Ekf),
            _ => Err(format!("filter {s:?}: expected kinematic or ekf")),
        }
    }
}

impl std::fmt::Display for FilterKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FilterKind::Kinematic => "kinematic",
            FilterKind::Ekf => "ekf",
        })
    }
}

/// Estimator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorConfig {
    /// Nominal sample rate of the unit [Hz].
    pub rate_hz: f64,
    /// Kinematic observer bandwidth [Hz]: the triple pole of the error dynamics is at
    /// 2π·bandwidth.
    pub bandwidth_hz: f64,
    /// The filter.
    pub filter: FilterKind,
    /// EKF: std of the cart acceleration error [m/s²].
    pub ekf_accel_noise: f64,
    /// EKF: std of unmodelled joint accelerations [rad/s²]. Smaller trusts the model more:
    /// on the exact model 0.5 / 1 / 2 / 5 / 20 rad/s² give θ rate errors of 0.017 / 0.029 /
    /// 0.048 / 0.092 / 0.23 rad/s in `tests/rates.rs`.
    pub ekf_joint_accel_noise: f64,
    /// EKF: std of the encoder noise beyond quantisation [counts] (the measurement noise is
    /// one count's quantisation variance q²/12 plus this squared, q the resolution).
    pub ekf_extra_counts: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            rate_hz: 1000.0,
            bandwidth_hz: 30.0,
            filter: FilterKind::Kinematic,
            ekf_accel_noise: 2.0,
            ekf_joint_accel_noise: 1.0,
            ekf_extra_counts: 0.0,
        }
    }
}

/// Third-order kinematic observer of one joint: state [position, rate, acceleration].
#[derive(Debug, Clone)]
pub struct KinematicObserver {
    f: Matrix3<f64>,
    k: Vector3<f64>,
    x: Vector3<f64>,
    initialised: bool,
}

impl KinematicObserver {
    /// Observer for sample period `ts` [s] with error poles at `exp(−ω ts)`, ω [rad/s].
    pub fn new(ts: f64, omega: f64) -> Self {
        let f = Matrix3::new(1.0, ts, 0.5 * ts * ts, 0.0, 1.0, ts, 0.0, 0.0, 1.0);
        let c = RowVector3::new(1.0, 0.0, 0.0);
        // Current estimator: error dynamics (I − K C) F. Place its poles with Ackermann's
        // formula on the pair (F, C F): K = φ(F) O⁻¹ e3, O = [C F; C F²; C F³].
        let r = (-omega * ts).exp();
        let cf = c * f;
        let obs = Matrix3::from_rows(&[cf, cf * f, cf * f * f]);
        let phi = (f - Matrix3::identity() * r).pow(3);
        let k = match obs.try_inverse() {
            Some(oi) => phi * oi * Vector3::new(0.0, 0.0, 1.0),
            None => Vector3::new(1.0, 0.0, 0.0),
        };
        KinematicObserver {
            f,
            k,
            x: Vector3::zeros(),
            initialised: false,
        }
    }

    /// Gain K (position, rate, acceleration rows).
    pub fn gain(&self) -> Vector3<f64> {
        self.k
    }

    /// Eigenvalues' magnitudes would all be `exp(−ω ts)`; this returns the error-dynamics
    /// matrix (I − K C) F for checking.
    pub fn error_dynamics(&self) -> Matrix3<f64> {
        let c = RowVector3::new(1.0, 0.0, 0.0);
        (Matrix3::identity() - self.k * c) * self.f
    }

    /// Predicts over `steps` sample periods (≥ 1 when a sample was missed), then corrects with
    /// the measured position `z`. The first call initialises at `z` at rest.
    pub fn update(&mut self, z: f64, steps: u32) -> (f64, f64) {
        if !self.initialised {
            self.x = Vector3::new(z, 0.0, 0.0);
            self.initialised = true;
            return (z, 0.0);
        }
        for _ in 0..steps.max(1) {
            self.x = self.f * self.x;
        }
        let e = z - self.x[0];
        self.x += self.k * e;
        (self.x[0], self.x[1])
    }
}

/// The estimator of one rig.
pub struct Estimator {
    map: ChannelMap,
    sensors: Sensors,
    period_us: f64,
    last_counts: Option<Vec<i32>>,
    unwrapped: Vec<i64>,
    last_unit_time_us: Option<u64>,
    observers: Vec<KinematicObserver>,
    ekf: Option<Ekf>,
    /// Recent commands: (sequence, applied acceleration [m/s²]).
    commands: VecDeque<(u32, f64)>,
    /// `last_command_sequence` of the previous sample: the command that acted since then.
    acting_command: u32,
    last_u: f64,
    names: Vec<String>,
    /// Samples whose unit time did not advance by a whole number of periods ≥ 1.
    pub irregular_samples: u64,
    /// Sample periods bridged by prediction (missing samples).
    pub bridged_periods: u64,
    /// Samples whose applied command had not been seen (the previous acceleration was used).
    pub unknown_commands: u64,
}

/// How many recent commands the estimator remembers.
const COMMAND_HISTORY: usize = 64;

impl Estimator {
    /// An estimator for `rig` with channel map `map`.
    pub fn new(rig: &Rig, map: ChannelMap, cfg: &EstimatorConfig) -> Result<Self, EstimatorError> {
        let n = rig.links.len();
        if n == 0 || n > MAX_LINKS {
            return Err(EstimatorError::Config(format!(
                "{n} links: the estimator handles 1..={MAX_LINKS}"
            )));
        }
        map.validate(n)?;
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
        if rig.sensors.link_counts_per_rev.len() != n {
            return Err(EstimatorError::Config(format!(
                "rig has {n} links but {} link encoders",
                rig.sensors.link_counts_per_rev.len()
            )));
        }
        let ts = 1.0 / cfg.rate_hz;
        let omega = std::f64::consts::TAU * cfg.bandwidth_hz;
        let mut names = vec!["cart".to_string()];
        names.extend((1..=n).map(|i| format!("theta{i}")));
        let ekf = match cfg.filter {
            FilterKind::Kinematic => None,
            FilterKind::Ekf => Some(Ekf::new(
                rig,
                EkfConfig {
                    accel_noise: cfg.ekf_accel_noise,
                    joint_accel_noise: cfg.ekf_joint_accel_noise,
                    extra_counts: cfg.ekf_extra_counts,
                    ..EkfConfig::new(ts)
                },
            )?),
        };
        Ok(Estimator {
            sensors: rig.sensors.clone(),
            period_us: 1e6 * ts,
            last_counts: None,
            unwrapped: vec![0; n + 1],
            last_unit_time_us: None,
            observers: (0..=n).map(|_| KinematicObserver::new(ts, omega)).collect(),
            ekf,
            commands: VecDeque::with_capacity(COMMAND_HISTORY),
            acting_command: 0,
            last_u: 0.0,
            names,
            irregular_samples: 0,
            bridged_periods: 0,
            unknown_commands: 0,
            map,
        })
    }

    /// Joint names in publishing order: `cart`, `theta1`, …
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Measured (quantised, unfiltered) positions of a sample into `p`: [y m, θ1 rad, …],
    /// given the unwrapped counts.
    fn positions_into(&self, p: &mut [f64]) {
        p[0] = self
            .sensors
            .cart_position(self.unwrapped[0] as f64, self.map.cart_zero_m);
        for (i, (&c, p)) in self.unwrapped[1..].iter().zip(&mut p[1..]).enumerate() {
            *p = self
                .sensors
                .link_angle(i, c as f64, self.map.link_zero_rad[i]);
        }
    }

    /// Whether the filter is driven by the applied commands (the EKF).
    pub fn uses_commands(&self) -> bool {
        self.ekf.is_some()
    }

    /// Whether command `sequence` has been recorded (0, "none yet", always counts as known).
    pub fn knows_command(&self, sequence: u32) -> bool {
        sequence == 0 || self.commands.iter().any(|(q, _)| *q == sequence)
    }

    /// Records a command sent to the unit, so that the model-based filter knows the
    /// acceleration it applies (ideal drive: the channel map's DAC channel, 0 when disarmed).
    pub fn command(&mut self, cmd: &RcpCommand) {
        let u = if cmd.flags & RcpCommand::FLAG_ARM != 0 {
            self.map.volts_to_accel(cmd.dac[self.map.accel_dac])
        } else {
            0.0
        };
        if self.commands.len() == COMMAND_HISTORY {
            self.commands.pop_front();
        }
        self.commands
            .push_back((cmd.sequence, if u.is_finite() { u } else { 0.0 }));
    }

    /// The acceleration that acted since the previous sample: the command that sample
    /// reported applied (the last one known if it has not been seen).
    fn acting_acceleration(&mut self) -> f64 {
        if self.acting_command == 0 {
            return 0.0;
        }
        if let Some(&(_, u)) = self
            .commands
            .iter()
            .rev()
            .find(|(q, _)| *q == self.acting_command)
        {
            self.last_u = u;
        } else {
            self.unknown_commands += 1;
        }
        self.last_u
    }

    /// One sample in, one joint state out (header copied from the sample).
    pub fn step(&mut self, sample: &RcpSample) -> JointState {
        // The joints' counters, cart first (the channel map is validated for the rig).
        let k = self.unwrapped.len();
        let mut counts = [0i32; MAX_LINKS + 1];
        counts[0] = sample.encoder[self.map.cart_encoder];
        for (c, &ch) in counts[1..k].iter_mut().zip(&self.map.link_encoders) {
            *c = sample.encoder[ch];
        }
        let counts = &counts[..k];
        unwrap_counts(&mut self.unwrapped, self.last_counts.as_deref(), counts);
        match &mut self.last_counts {
            Some(l) => l.copy_from_slice(counts),
            None => self.last_counts = Some(counts.to_vec()),
        }
        let steps = periods_since(
            self.last_unit_time_us,
            sample.unit_time_us,
            self.period_us,
            &mut self.irregular_samples,
            &mut self.bridged_periods,
        );
        self.last_unit_time_us = Some(sample.unit_time_us);
        let mut z = [0.0; MAX_LINKS + 1];
        let z = &mut z[..k];
        self.positions_into(z);
        let z = &*z;
        let u = self.acting_acceleration();
        self.acting_command = sample.last_command_sequence;
        let (position, velocity) = match &mut self.ekf {
            Some(ekf) => {
                let est = ekf.update(z, u, steps).as_slice();
                (est[..k].to_vec(), est[k..2 * k].to_vec())
            }
            None => {
                let mut position = Vec::with_capacity(k);
                let mut velocity = Vec::with_capacity(k);
                for (obs, &zi) in self.observers.iter_mut().zip(z) {
                    let (p, v) = obs.update(zi, steps);
                    position.push(p);
                    velocity.push(v);
                }
                (position, velocity)
            }
        };
        JointState {
            header: sample.header.clone(),
            name: self.names.clone(),
            position,
            velocity,
            effort: vec![],
        }
    }
}

/// Accumulates 32-bit encoder counts into unwrapped 64-bit positions [counts]: the first
/// sample (`last` None) sets them, later ones add the wrapping difference.
pub(crate) fn unwrap_counts(unwrapped: &mut [i64], last: Option<&[i32]>, counts: &[i32]) {
    match last {
        None => {
            for (u, &c) in unwrapped.iter_mut().zip(counts) {
                *u = c as i64;
            }
        }
        Some(last) => {
            for ((u, &c), &l) in unwrapped.iter_mut().zip(counts).zip(last) {
                *u += c.wrapping_sub(l) as i64;
            }
        }
    }
}

/// Sample periods since the last sample from the unit's µs clock (wrapping u64): 1 for the first
/// sample or an irregular gap (counted in `irregular`: less than one period, more than 10⁴,
/// or more than a quarter period off the grid); k > 1 when k − 1 samples are missing
/// (counted in `bridged`).
pub(crate) fn periods_since(
    last_us: Option<u64>,
    now_us: u64,
    period_us: f64,
    irregular: &mut u64,
    bridged: &mut u64,
) -> u32 {
    let Some(last) = last_us else {
        return 1;
    };
    let dt = now_us.wrapping_sub(last) as f64;
    let k = (dt / period_us).round();
    if k < 1.0 || (dt - k * period_us).abs() > 0.25 * period_us || k > 1e4 {
        *irregular += 1;
        1
    } else {
        *bridged += k as u64 - 1;
        k as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observer_poles_are_placed() {
        let ts = 1e-3;
        let omega = std::f64::consts::TAU * 25.0;
        let o = KinematicObserver::new(ts, omega);
        // Characteristic polynomial of (I − KC)F must be (z − r)³: check via trace,
        // sum of principal minors and determinant.
        let m = o.error_dynamics();
        let r = (-omega * ts).exp();
        let tr = m.trace();
        let minors = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)]
            - m[(0, 2)] * m[(2, 0)]
            + m[(1, 1)] * m[(2, 2)]
            - m[(1, 2)] * m[(2, 1)];
        assert!((tr - 3.0 * r).abs() < 1e-9, "trace {tr}");
        assert!((minors - 3.0 * r * r).abs() < 1e-9, "minors {minors}");
        assert!((m.determinant() - r.powi(3)).abs() < 1e-9);
    }

    #[test]
    fn observer_tracks_a_ramp_and_a_parabola_without_lag() {
        let ts = 1e-3;
        let mut o = KinematicObserver::new(ts, std::f64::consts::TAU * 25.0);
        let (mut p, mut v) = (0.0, 0.0);
        for k in 0..2000 {
            let t = k as f64 * ts;
            (p, v) = o.update(0.3 * t * t + 2.0 * t, 1);
        }
        let t = 1999.0 * ts;
        assert!((p - (0.3 * t * t + 2.0 * t)).abs() < 1e-9, "p {p}");
        assert!((v - (0.6 * t + 2.0)).abs() < 1e-6, "v {v}");
    }
}
