//! The host-side cart drive: the controller's cart acceleration u \[m/s²\] becomes a velocity
//! set-point for a PI loop on the cart encoder, whose output is the BLDC duty (paper 1: the
//! BLDC drive takes PWM + direction and the cart velocity is servoed on the cart encoder).
//!
//! Per sample (period Δt from the unit's time stamps):
//!
//! 1. Velocity measurement: `v_raw = Δcounts / counts_per_metre / Δt`, low-passed (first order,
//!    `velocity_filter_hz`; 0 = none).
//! 2. Set-point: `v_ref += u Δt`, clamped to the rail's velocity limit ±`velocity_limit_m_s`
//!    and to within ±`max_tracking_error_m_s` of the measured velocity (so that when the drive
//!    cannot follow — current limit, end of travel — the reference does not run away: the
//!    commanded acceleration is then relative to the cart's actual motion).
//! 3. Duty: `d = d_ff + Kp e + Ki ∫e`, `e = v_ref − v`, with the model feedforward
//!    `d_ff = (R · m u r / K_t + K_e v_ref / r) / V_bus` (nominal moving mass m, winding R,
//!    K_t = K_e, pulley r, bus V_bus: [`Feedforward`]), clamped to ±`duty_limit`. Anti-windup by
//!    conditional integration: the integrator is frozen while the duty is saturated in the
//!    direction the error pushes.
//!
//! A step without a new sample (lost on the link) predicts the velocity with the previous
//! set-point: `v += u Δt`.
//!
//! Disarmed (or reset), the loop tracks the measured velocity with a zero integrator, so that
//! arming starts bumplessly. [`CartDrive::step`] is pure (no clock, no I/O).

use serde::{Deserialize, Serialize};

/// Nominal drive parameters the feedforward uses (the host's knowledge of the drive; the
/// virtual unit's true values are in [`crate::plant::DriveChain`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Feedforward {
    /// Moving mass: cart + reflected rotor + links \[kg\].
    pub moving_mass_kg: f64,
    /// Bus voltage \[V\].
    pub bus_voltage_v: f64,
    /// Winding resistance \[Ω\].
    pub resistance_ohm: f64,
    /// Torque constant \[N·m/A\].
    pub torque_constant_nm_per_a: f64,
    /// Pulley radius \[m\].
    pub pulley_radius_m: f64,
}

impl Default for Feedforward {
    fn default() -> Self {
        // Nominal values of the 80 W-class drive (see crate::plant): 0.8 kg cart + 0.59 kg of
        // reflected rotor + 0.53 kg of links (triple, Table 2).
        Feedforward {
            moving_mass_kg: 1.9,
            bus_voltage_v: 24.0,
            resistance_ohm: 0.6,
            torque_constant_nm_per_a: 0.07,
            pulley_radius_m: 0.040 / std::f64::consts::TAU,
        }
    }
}

/// Settings of the cart drive (the `drive:` section of the bridge config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// BLDC output (0..2) of the cart motor.
    pub bldc_channel: usize,
    /// Proportional gain \[duty/(m/s)\].
    pub kp: f64,
    /// Integral gain \[duty/m\].
    pub ki: f64,
    /// Rail velocity limit \[m/s\]; 0 = take the rig's `limits.velocity`.
    pub velocity_limit_m_s: f64,
    /// Largest |v_ref − v| \[m/s\].
    pub max_tracking_error_m_s: f64,
    /// Velocity low-pass cut-off \[Hz\], 0 = none.
    pub velocity_filter_hz: f64,
    /// Largest |duty|.
    pub duty_limit: f64,
    /// Feedforward model; `null` in YAML disables it (PI only).
    pub feedforward: Option<Feedforward>,
}

impl Default for DriveConfig {
    fn default() -> Self {
        // Plant (see crate::plant): dv/dt ≈ 210 m/s² per unit duty, back-EMF pole 96 rad/s.
        // Kp = 0.75 puts the loop's crossover near 2π·40 Hz, Ki/Kp = 30 rad/s.
        DriveConfig {
            bldc_channel: 0,
            kp: 0.75,
            ki: 22.0,
            velocity_limit_m_s: 0.0,
            max_tracking_error_m_s: 0.3,
            velocity_filter_hz: 300.0,
            duty_limit: 0.95,
            feedforward: Some(Feedforward::default()),
        }
    }
}

/// A drive setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("drive: {0}")]
pub struct DriveConfigError(pub String);

impl DriveConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), DriveConfigError> {
        let e = |m: String| Err(DriveConfigError(m));
        if self.bldc_channel >= pendulum_msgs::BLDC_CHANNELS {
            return e(format!(
                "bldc_channel = {}: the unit has 0..2",
                self.bldc_channel
            ));
        }
        for (n, v) in [
            ("kp", self.kp),
            ("ki", self.ki),
            ("velocity_limit_m_s", self.velocity_limit_m_s),
            ("velocity_filter_hz", self.velocity_filter_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return e(format!("{n} = {v}: must be finite and >= 0"));
            }
        }
        if !(self.max_tracking_error_m_s.is_finite() && self.max_tracking_error_m_s > 0.0) {
            return e(format!(
                "max_tracking_error_m_s = {}: must be > 0",
                self.max_tracking_error_m_s
            ));
        }
        if !(self.duty_limit > 0.0 && self.duty_limit <= 1.0) {
            return e(format!(
                "duty_limit = {}: must be in (0, 1]",
                self.duty_limit
            ));
        }
        if let Some(f) = &self.feedforward {
            for (n, v) in [
                ("moving_mass_kg", f.moving_mass_kg),
                ("bus_voltage_v", f.bus_voltage_v),
                ("resistance_ohm", f.resistance_ohm),
                ("torque_constant_nm_per_a", f.torque_constant_nm_per_a),
                ("pulley_radius_m", f.pulley_radius_m),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return e(format!("feedforward.{n} = {v}: must be finite and > 0"));
                }
            }
        }
        Ok(())
    }
}

/// The cart drive's state.
#[derive(Debug, Clone)]
pub struct CartDrive {
    cfg: DriveConfig,
    counts_per_metre: f64,
    velocity_limit: f64,
    last: Option<(i32, u64)>,
    v: f64,
    v_ref: f64,
    integral: f64,
    last_duty: f64,
    last_step_us: Option<u64>,
    /// Whether a sample was observed since the last step, and the last set-point [m/s²].
    observed: bool,
    last_u: f64,
}

/// What one drive step produced (for diagnostics and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    /// BLDC duty −1..1.
    pub duty: f64,
    /// Velocity set-point \[m/s\].
    pub v_ref: f64,
    /// Measured (filtered) velocity \[m/s\].
    pub v: f64,
    /// Whether the duty is at its limit.
    pub saturated: bool,
}

impl CartDrive {
    /// A drive for a cart encoder of `counts_per_metre` and a rail velocity limit
    /// `rig_velocity_limit` \[m/s\] (used when the config gives 0).
    pub fn new(
        cfg: DriveConfig,
        counts_per_metre: f64,
        rig_velocity_limit: f64,
    ) -> Result<Self, DriveConfigError> {
        cfg.validate()?;
        if !(counts_per_metre.is_finite() && counts_per_metre > 0.0) {
            return Err(DriveConfigError(format!(
                "counts_per_metre = {counts_per_metre}: must be > 0"
            )));
        }
        let velocity_limit = if cfg.velocity_limit_m_s > 0.0 {
            cfg.velocity_limit_m_s
        } else {
            rig_velocity_limit
        };
        if !(velocity_limit.is_finite() && velocity_limit > 0.0) {
            return Err(DriveConfigError(format!(
                "velocity limit {velocity_limit}: must be > 0"
            )));
        }
        Ok(CartDrive {
            cfg,
            counts_per_metre,
            velocity_limit,
            last: None,
            v: 0.0,
            v_ref: 0.0,
            integral: 0.0,
            last_duty: 0.0,
            last_step_us: None,
            observed: false,
            last_u: 0.0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &DriveConfig {
        &self.cfg
    }

    /// Feeds the cart encoder of a sample (counts at unit time `t_us`).
    pub fn observe(&mut self, counts: i32, t_us: u64) {
        if let Some((c0, t0)) = self.last {
            if t_us > t0 {
                let dt = (t_us - t0) as f64 * 1e-6;
                let raw = counts.wrapping_sub(c0) as f64 / self.counts_per_metre / dt;
                let f = self.cfg.velocity_filter_hz;
                self.v = if f > 0.0 {
                    let a = 1.0 - (-std::f64::consts::TAU * f * dt).exp();
                    self.v + a * (raw - self.v)
                } else {
                    raw
                };
            }
        }
        self.last = Some((counts, t_us));
        self.observed = true;
    }

    /// Forgets the velocity history and the loop state (new session).
    pub fn reset(&mut self) {
        self.last = None;
        self.v = 0.0;
        self.v_ref = 0.0;
        self.integral = 0.0;
        self.last_duty = 0.0;
        self.last_step_us = None;
        self.observed = false;
        self.last_u = 0.0;
    }

    /// One loop step at unit time `t_us` (the sample just observed) with acceleration
    /// set-point `u` \[m/s²\]; `armed` false gives duty 0 and a bumpless reset. A non-finite u
    /// counts as 0.
    pub fn step(&mut self, u: f64, armed: bool, t_us: u64) -> DriveOutput {
        let u = if u.is_finite() { u } else { 0.0 };
        let dt = match self.last_step_us {
            Some(t0) if t_us > t0 => ((t_us - t0) as f64 * 1e-6).min(0.05),
            _ => 0.0,
        };
        self.last_step_us = Some(t_us);
        // A tick whose sample was lost: predict the velocity with the acceleration that was
        // commanded (the loop keeps its rate; the next sample corrects it).
        if !self.observed && armed {
            self.v += self.last_u * dt;
        }
        self.observed = false;
        self.last_u = if armed { u } else { 0.0 };
        if !armed {
            self.v_ref = self.v;
            self.integral = 0.0;
            self.last_duty = 0.0;
            return DriveOutput {
                duty: 0.0,
                v_ref: self.v_ref,
                v: self.v,
                saturated: false,
            };
        }
        let vl = self.velocity_limit;
        let te = self.cfg.max_tracking_error_m_s;
        self.v_ref = (self.v_ref + u * dt)
            .clamp(self.v - te, self.v + te)
            .clamp(-vl, vl);
        let e = self.v_ref - self.v;
        let ff = match &self.cfg.feedforward {
            Some(f) => {
                let i = f.moving_mass_kg * u * f.pulley_radius_m / f.torque_constant_nm_per_a;
                (f.resistance_ohm * i + f.torque_constant_nm_per_a * self.v_ref / f.pulley_radius_m)
                    / f.bus_voltage_v
            }
            None => 0.0,
        };
        let lim = self.cfg.duty_limit;
        let trial = ff + self.cfg.kp * e + self.cfg.ki * (self.integral + e * dt);
        let pushes_out = (trial > lim && e > 0.0) || (trial < -lim && e < 0.0);
        if !pushes_out {
            self.integral += e * dt;
        }
        let raw = ff + self.cfg.kp * e + self.cfg.ki * self.integral;
        let duty = raw.clamp(-lim, lim);
        self.last_duty = duty;
        DriveOutput {
            duty,
            v_ref: self.v_ref,
            v: self.v,
            saturated: raw.abs() > lim,
        }
    }

    /// Measured velocity \[m/s\].
    pub fn velocity(&self) -> f64 {
        self.v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disarmed_gives_zero_and_tracks_the_measurement() {
        let mut d = CartDrive::new(DriveConfig::default(), 100_000.0, 2.0).unwrap();
        d.observe(0, 0);
        d.observe(100, 1000); // 1 mm in 1 ms: 1 m/s raw
        let o = d.step(10.0, false, 1000);
        assert_eq!(o.duty, 0.0);
        assert_eq!(o.v_ref, o.v);
        assert!(o.v > 0.5 && o.v <= 1.0, "{o:?}");
    }

    #[test]
    fn velocity_reference_is_limited() {
        let cfg = DriveConfig {
            max_tracking_error_m_s: 100.0,
            ..DriveConfig::default()
        };
        let mut d = CartDrive::new(cfg, 100_000.0, 2.0).unwrap();
        let mut t = 0;
        d.observe(0, 0);
        d.step(0.0, true, 0);
        for _ in 0..1000 {
            t += 1000;
            d.observe(0, t);
            let o = d.step(30.0, true, t);
            assert!(o.v_ref <= 2.0 + 1e-12);
            assert!(o.duty.abs() <= 0.95);
        }
        // Saturated for a second: the integrator did not wind up past what one sample adds.
        let o = d.step(0.0, true, t + 1000);
        assert!(o.saturated);
    }

    #[test]
    fn bad_settings_are_named() {
        let e = DriveConfig {
            duty_limit: 1.5,
            ..DriveConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("duty_limit"), "{e}");
        assert!(CartDrive::new(DriveConfig::default(), 0.0, 2.0).is_err());
    }
}
