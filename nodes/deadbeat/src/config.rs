//! Configuration of the deadbeat controller (`pendulum-deadbeat --config FILE`),
//! YAML, every field optional (defaults below), unknown fields rejected.
//! The shipped file is `nodes/deadbeat/config/deadbeat.yaml`.

use serde::{Deserialize, Serialize};

use crate::design::{paper_poles, DesignParams, Pole, Weights, AUG_DIM, MAX_HORIZON};
use crate::DeadbeatError;

/// Swing-up (Åström–Furuta energy control) settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwingUpConfig {
    /// k_E: arm acceleration per joule of missing pendulum energy
    /// [(rad/s²)/J], > 0.
    pub energy_gain: f64,
    /// Largest commanded arm acceleration [rad/s²], > 0.
    pub max_accel: f64,
    /// Arm position gain [(rad/s²)/rad], ≥ 0: keeps the arm near its set-point.
    pub arm_gain: f64,
    /// Arm rate gain [(rad/s²)/(rad/s)], ≥ 0.
    pub arm_rate_gain: f64,
    /// Hand over to the balance controller when |α| (wrapped) is below this \[deg\], (0, 45].
    pub catch_angle_deg: f64,
    /// Target pendulum energy relative to upright at rest [J] (0 = exactly
    /// upright; a small positive value compensates damping).
    pub energy_offset: f64,
}

impl Default for SwingUpConfig {
    fn default() -> Self {
        SwingUpConfig {
            energy_gain: 20000.0,
            max_accel: 40.0,
            arm_gain: 20.0,
            arm_rate_gain: 4.0,
            catch_angle_deg: 15.0,
            energy_offset: 0.0005,
        }
    }
}

/// Which controller balances after the catch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BalanceMode {
    /// The shrinking-horizon deadbeat controller (paper 2).
    Deadbeat,
    /// Infinite-horizon LQR of the linearised plant (the comparison).
    Lq,
}

/// Where the controller's state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObserverKind {
    /// The controller's model-based observer on the measured angles
    /// ([`crate::observer`]).
    Model,
    /// The joint state as received (angles and rates).
    None,
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeadbeatConfig {
    /// N: samples to settle, ≥ n+2 = 6 (the minimum; 6 gives the unique
    /// solution), ≤ 400.
    pub horizon: usize,
    /// T: deadbeat sample period \[s\]; an integer multiple of the unit's tick
    /// `1/unit_rate_hz` within [0.5 ms, 1 s].
    pub period_s: f64,
    /// ωn of the smoothing element [rad/s], > 0.
    pub omega_n: f64,
    /// ζ of the smoothing element, in (0, 10].
    pub zeta: f64,
    /// The unit's sample rate [Hz], 1..=2000 (the controller runs once per
    /// unit sample; the deadbeat re-solves every T).
    pub unit_rate_hz: f64,
    /// Ticks between the sample a command answers and the tick it acts from
    /// (0..=5; 1 for the unit and the simulator: applied at the next tick).
    pub actuation_delay_ticks: u32,
    /// Pre-stabilising poles `[re, im]` [rad/s] (4, conjugate pairs, Re < 0);
    /// default the paper's (s+10)²(s²+4s+16).
    pub poles: Vec<[f64; 2]>,
    /// r: weight on v_k² (N > 6), > 0.
    pub input_weight: f64,
    /// Diagonal of Q on the augmented error e_1…e_N (6 numbers ≥ 0; order
    /// θ, α, θ̇, α̇, w, ẇ/ωn); zeros give the minimum-norm solution.
    pub state_weights: Vec<f64>,
    /// Shrinking horizon: the remaining horizon is re-solved from the measured
    /// state while at least this many samples remain (clamped to 6..=N); the
    /// last samples follow the plan of the last solve. The last few re-solves
    /// are the ones with the highest gain on measurement noise.
    pub resolve_min_horizon: usize,
    /// Re-solve the tail (fewer than 6 samples left) by least squares instead
    /// of following the plan (only where `resolve_min_horizon` ≤ 6).
    pub resolve_tail: bool,
    /// Bound on the deadbeat input |u_k| \[V\] (solved by clarabel when
    /// active); `null` for none.
    pub input_limit_v: Option<f64>,
    /// Clamp on the motor voltage \[V\], > 0 (the rig's amplifier limit
    /// applies as well).
    pub voltage_limit_v: f64,
    /// A new deadbeat episode starts at a sample after settling when the
    /// weighted error `max(|Δθ|, |α|, s·|θ̇|, s·|α̇|)` [rad] exceeds this, > 0.
    pub disturbance_threshold: f64,
    /// s of the weighted error \[s\], ≥ 0: how much a rate error counts. The
    /// estimated rates carry the encoder quantisation amplified by the
    /// observer's bandwidth, so a small weight keeps noise from starting
    /// episodes.
    pub disturbance_rate_weight_s: f64,
    /// Balance falls back to swing-up when |α| exceeds this \[deg\], > catch angle.
    pub fall_angle_deg: f64,
    /// Balance controller after the catch.
    pub balance: BalanceMode,
    /// State source (see [`ObserverKind`]).
    pub observer: ObserverKind,
    /// Observer: std of the unmodelled joint accelerations [rad/s²], > 0.
    pub observer_accel_noise: f64,
    /// Observer: std of the angle measurement \[rad\], > 0.
    pub observer_meas_noise: f64,
    /// LQ weights (diagonal of Q on x = [θ, α, θ̇, α̇]) for `balance: lq`.
    pub lq_q: Vec<f64>,
    /// LQ input weight R for `balance: lq`, > 0.
    pub lq_r: f64,
    /// Swing-up.
    pub swing_up: SwingUpConfig,
}

impl Default for DeadbeatConfig {
    fn default() -> Self {
        DeadbeatConfig {
            horizon: 16,
            period_s: 0.05,
            omega_n: 20.0,
            zeta: 0.9,
            unit_rate_hz: 1000.0,
            actuation_delay_ticks: 1,
            poles: paper_poles().iter().map(|p| [p.re, p.im]).collect(),
            input_weight: 1.0,
            state_weights: vec![0.0; AUG_DIM],
            resolve_min_horizon: 6,
            resolve_tail: true,
            input_limit_v: Some(10.0),
            voltage_limit_v: 10.0,
            disturbance_threshold: 0.02,
            disturbance_rate_weight_s: 0.1,
            fall_angle_deg: 40.0,
            balance: BalanceMode::Deadbeat,
            observer: ObserverKind::Model,
            observer_accel_noise: 2.0,
            observer_meas_noise: 3e-3,
            lq_q: vec![5.0, 50.0, 0.5, 0.5],
            lq_r: 1.0,
            swing_up: SwingUpConfig::default(),
        }
    }
}

impl DeadbeatConfig {
    /// Parses and validates YAML.
    pub fn from_yaml_str(text: &str) -> Result<Self, DeadbeatError> {
        let c: DeadbeatConfig =
            serde_yaml_ng::from_str(text).map_err(|e| DeadbeatError::ConfigFile {
                path: "<string>".into(),
                message: e.to_string(),
            })?;
        c.validate()?;
        Ok(c)
    }

    /// Reads, parses and validates a config file.
    pub fn load(path: &str) -> Result<Self, DeadbeatError> {
        let text = std::fs::read_to_string(path).map_err(|e| DeadbeatError::ConfigFile {
            path: path.into(),
            message: e.to_string(),
        })?;
        Self::from_yaml_str(&text).map_err(|e| match e {
            DeadbeatError::ConfigFile { message, .. } => DeadbeatError::ConfigFile {
                path: path.into(),
                message,
            },
            other => other,
        })
    }

    /// The unit's tick \[s\].
    pub fn tick_s(&self) -> f64 {
        1.0 / self.unit_rate_hz
    }

    /// Unit ticks per deadbeat period (T / tick, an integer after validation).
    pub fn ticks_per_period(&self) -> u32 {
        (self.period_s * self.unit_rate_hz).round() as u32
    }

    /// The poles as [`Pole`]s.
    pub fn pole_list(&self) -> Vec<Pole> {
        self.poles
            .iter()
            .map(|p| Pole { re: p[0], im: p[1] })
            .collect()
    }

    /// The design parameters.
    pub fn design_params(&self) -> DesignParams {
        DesignParams {
            poles: self.pole_list(),
            omega_n: self.omega_n,
            zeta: self.zeta,
            period: self.period_s,
        }
    }

    /// The N > 6 weights.
    pub fn weights(&self) -> Weights {
        Weights {
            q: self.state_weights.clone(),
            r: self.input_weight,
        }
    }

    /// Checks every field; the message names the field and the allowed range.
    pub fn validate(&self) -> Result<(), DeadbeatError> {
        let bad = |m: String| Err(DeadbeatError::Config(m));
        if self.horizon < AUG_DIM {
            return bad(format!(
                "horizon N = {}: below the minimum n+2 = {AUG_DIM} (4 plant states + 2 filter states)",
                self.horizon
            ));
        }
        if self.horizon > MAX_HORIZON {
            return bad(format!(
                "horizon N = {}: at most {MAX_HORIZON}",
                self.horizon
            ));
        }
        if !(self.omega_n.is_finite() && self.omega_n > 0.0) {
            return bad(format!(
                "omega_n = {}: must be finite and > 0 rad/s",
                self.omega_n
            ));
        }
        if !(self.zeta.is_finite() && self.zeta > 0.0 && self.zeta <= 10.0) {
            return bad(format!("zeta = {}: must be in (0, 10]", self.zeta));
        }
        if !(self.unit_rate_hz.is_finite() && (1.0..=2000.0).contains(&self.unit_rate_hz)) {
            return bad(format!(
                "unit_rate_hz = {}: the unit samples at 1..=2000 Hz",
                self.unit_rate_hz
            ));
        }
        if !(self.period_s.is_finite() && (0.5e-3..=1.0).contains(&self.period_s)) {
            return bad(format!(
                "period_s = {}: the unit can do T in [0.5 ms, 1 s] (1..2 kHz ticks, at most 1 s)",
                self.period_s
            ));
        }
        let ticks = self.period_s * self.unit_rate_hz;
        if !(ticks.round() >= 1.0 && (ticks - ticks.round()).abs() < 1e-6) {
            return bad(format!(
                "period_s = {} is not a whole number of unit ticks (1/{} s): the unit cannot do it",
                self.period_s, self.unit_rate_hz
            ));
        }
        if self.actuation_delay_ticks > 5 {
            return bad(format!(
                "actuation_delay_ticks = {}: at most 5",
                self.actuation_delay_ticks
            ));
        }
        if self.poles.len() != 4 {
            return bad(format!(
                "poles: 4 needed (plant order), got {}",
                self.poles.len()
            ));
        }
        crate::design::characteristic_polynomial(&self.pole_list())?;
        if !(self.input_weight.is_finite() && self.input_weight > 0.0) {
            return bad(format!("input_weight = {}: must be > 0", self.input_weight));
        }
        if self.state_weights.len() != AUG_DIM
            || self
                .state_weights
                .iter()
                .any(|q| !(q.is_finite() && *q >= 0.0))
        {
            return bad("state_weights: 6 finite numbers >= 0".into());
        }
        if let Some(l) = self.input_limit_v {
            if !(l.is_finite() && l > 0.0) {
                return bad(format!("input_limit_v = {l}: must be > 0 (or null)"));
            }
        }
        if !(self.voltage_limit_v.is_finite() && self.voltage_limit_v > 0.0) {
            return bad(format!(
                "voltage_limit_v = {}: must be > 0",
                self.voltage_limit_v
            ));
        }
        if !(self.disturbance_threshold.is_finite() && self.disturbance_threshold > 0.0) {
            return bad(format!(
                "disturbance_threshold = {}: must be > 0",
                self.disturbance_threshold
            ));
        }
        if !(self.disturbance_rate_weight_s.is_finite() && self.disturbance_rate_weight_s >= 0.0) {
            return bad(format!(
                "disturbance_rate_weight_s = {}: must be >= 0",
                self.disturbance_rate_weight_s
            ));
        }
        for (n, v) in [
            ("observer_accel_noise", self.observer_accel_noise),
            ("observer_meas_noise", self.observer_meas_noise),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{n} = {v}: must be > 0"));
            }
        }
        if self.lq_q.len() != 4 || self.lq_q.iter().any(|q| !(q.is_finite() && *q >= 0.0)) {
            return bad("lq_q: 4 finite numbers >= 0".into());
        }
        if !(self.lq_r.is_finite() && self.lq_r > 0.0) {
            return bad(format!("lq_r = {}: must be > 0", self.lq_r));
        }
        let s = &self.swing_up;
        for (n, v) in [
            ("swing_up.energy_gain", s.energy_gain),
            ("swing_up.max_accel", s.max_accel),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{n} = {v}: must be > 0"));
            }
        }
        for (n, v) in [
            ("swing_up.arm_gain", s.arm_gain),
            ("swing_up.arm_rate_gain", s.arm_rate_gain),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{n} = {v}: must be >= 0"));
            }
        }
        if !s.energy_offset.is_finite() {
            return bad("swing_up.energy_offset must be finite".into());
        }
        if !(s.catch_angle_deg > 0.0 && s.catch_angle_deg <= 45.0) {
            return bad(format!(
                "swing_up.catch_angle_deg = {}: must be in (0, 45]",
                s.catch_angle_deg
            ));
        }
        if !(self.fall_angle_deg > s.catch_angle_deg && self.fall_angle_deg <= 180.0) {
            return bad(format!(
                "fall_angle_deg = {}: must be in (catch angle, 180]",
                self.fall_angle_deg
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_and_default_are_valid_and_equal() {
        let text = include_str!("../config/deadbeat.yaml");
        let c = DeadbeatConfig::from_yaml_str(text).unwrap();
        assert_eq!(c, DeadbeatConfig::default());
    }

    fn err_of(yaml: &str) -> String {
        DeadbeatConfig::from_yaml_str(yaml).unwrap_err().to_string()
    }

    /// The bad inputs: N below the minimum, negative ωn, a sample
    /// period the unit cannot do; each gets an error naming the field.
    #[test]
    fn bad_configs_get_clear_errors() {
        let e = err_of("horizon: 5");
        assert!(
            e.contains("horizon N = 5") && e.contains("minimum n+2 = 6"),
            "{e}"
        );
        let e = err_of("omega_n: -3");
        assert!(e.contains("omega_n = -3"), "{e}");
        let e = err_of("period_s: 0.0001");
        assert!(
            e.contains("period_s = 0.0001") && e.contains("0.5 ms"),
            "{e}"
        );
        let e = err_of("period_s: 2.0");
        assert!(e.contains("period_s = 2"), "{e}");
        let e = err_of("period_s: 0.0505");
        assert!(e.contains("not a whole number of unit ticks"), "{e}");
        let e = err_of("unit_rate_hz: 5000");
        assert!(e.contains("1..=2000 Hz"), "{e}");
        let e = err_of("zeta: .nan");
        assert!(e.contains("zeta"), "{e}");
        let e = err_of("poles: [[-1, 0], [-2, 0], [1, 0], [-3, 0]]");
        assert!(e.contains("left half plane"), "{e}");
        let e = err_of("poles: [[-1, 1], [-2, 0], [-2, 0], [-3, 0]]");
        assert!(e.contains("conjugate"), "{e}");
        let e = err_of("horizon: 8\nwobble: 1");
        assert!(e.contains("wobble"), "{e}");
        let e = err_of("input_limit_v: 0");
        assert!(e.contains("input_limit_v"), "{e}");
        // A 2 kHz unit can do 0.5 ms.
        assert!(DeadbeatConfig::from_yaml_str("unit_rate_hz: 2000\nperiod_s: 0.0005").is_ok());
    }
}
