//! How the rotary (Furuta) pendulum's signals map onto the unit's channels: the
//! arm and pendulum encoders, their zero angles, and the PWM channel that
//! drives the motor (signed duty × the supply voltage). Loaded from YAML by
//! the simulator, estimator and deadbeat controller (`--channels FILE` with a
//! rotary rig); the defaults are the simulated rig's wiring.

use serde::{Deserialize, Serialize};

/// Channel map of a rotary pendulum rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotaryChannelMap {
    /// Encoder channel (0..8) of the arm angle θ.
    pub arm_encoder: usize,
    /// Encoder channel (0..8) of the pendulum angle α.
    pub pendulum_encoder: usize,
    /// Arm angle \[rad\] at which the arm encoder reads 0.
    pub arm_zero_rad: f64,
    /// Pendulum angle \[rad\] (from upright) at which its encoder reads 0:
    /// default π, the rig powered on hanging at rest.
    pub pendulum_zero_rad: f64,
    /// PWM channel (0..7) of the motor amplifier.
    pub motor_pwm: usize,
    /// Motor voltage at duty 1 \[V\] (the supply; duty −1..1 ↔ ±this), > 0.
    pub pwm_full_scale_v: f64,
}

impl Default for RotaryChannelMap {
    fn default() -> Self {
        RotaryChannelMap {
            arm_encoder: 0,
            pendulum_encoder: 1,
            arm_zero_rad: 0.0,
            pendulum_zero_rad: std::f64::consts::PI,
            motor_pwm: 0,
            pwm_full_scale_v: 10.0,
        }
    }
}

impl RotaryChannelMap {
    /// Parses and validates YAML.
    pub fn from_yaml(text: &str) -> Result<Self, String> {
        let m: RotaryChannelMap =
            serde_yaml_ng::from_str(text).map_err(|e| format!("rotary channel map: {e}"))?;
        m.validate()?;
        Ok(m)
    }

    /// The map in the file at `path`, or the default when `None`.
    pub fn load_or_default(path: Option<&str>) -> Result<Self, String> {
        match path {
            None => Ok(Self::default()),
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| format!("cannot read channel map {p}: {e}"))?;
                Self::from_yaml(&text)
            }
        }
    }

    /// Channel indices within the unit, distinct encoders, finite zeros, a
    /// positive full scale.
    pub fn validate(&self) -> Result<(), String> {
        for (n, c) in [
            ("arm_encoder", self.arm_encoder),
            ("pendulum_encoder", self.pendulum_encoder),
        ] {
            if c >= crate::ENCODER_CHANNELS {
                return Err(format!(
                    "{n} = {c}: the unit has encoders 0..{}",
                    crate::ENCODER_CHANNELS
                ));
            }
        }
        if self.arm_encoder == self.pendulum_encoder {
            return Err(format!(
                "encoder channel {} is used twice",
                self.arm_encoder
            ));
        }
        if self.motor_pwm >= crate::PWM_CHANNELS {
            return Err(format!(
                "motor_pwm = {}: the unit has PWM channels 0..{}",
                self.motor_pwm,
                crate::PWM_CHANNELS
            ));
        }
        if !(self.arm_zero_rad.is_finite() && self.pendulum_zero_rad.is_finite()) {
            return Err("zero angles must be finite".into());
        }
        if !(self.pwm_full_scale_v.is_finite() && self.pwm_full_scale_v > 0.0) {
            return Err(format!(
                "pwm_full_scale_v = {}: must be > 0",
                self.pwm_full_scale_v
            ));
        }
        Ok(())
    }

    /// Duty (−1..1) for a motor voltage \[V\], clamped to the full scale.
    pub fn volts_to_duty(&self, v: f64) -> f32 {
        (v / self.pwm_full_scale_v).clamp(-1.0, 1.0) as f32
    }

    /// Motor voltage \[V\] of a duty.
    pub fn duty_to_volts(&self, duty: f32) -> f64 {
        duty as f64 * self.pwm_full_scale_v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_and_errors() {
        let m = RotaryChannelMap::default();
        m.validate().unwrap();
        assert_eq!(m.volts_to_duty(5.0), 0.5);
        assert_eq!(m.volts_to_duty(50.0), 1.0);
        assert_eq!(m.duty_to_volts(-0.25), -2.5);
        assert!(RotaryChannelMap::from_yaml("arm_encoder: 9")
            .unwrap_err()
            .contains("arm_encoder = 9"));
        assert!(RotaryChannelMap::from_yaml("pendulum_encoder: 0")
            .unwrap_err()
            .contains("twice"));
        assert!(RotaryChannelMap::from_yaml("motor_pwm: 7").is_err());
        assert!(RotaryChannelMap::from_yaml("pwm_full_scale_v: 0").is_err());
        assert!(RotaryChannelMap::from_yaml("colour: 1").is_err());
    }
}
