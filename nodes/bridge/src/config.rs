//! The bridge's configuration file (YAML): the rig's channel map and scaling, the cart drive,
//! the unit's watchdog. Example (`nodes/bridge/config/bldc-drive.yaml`):
//!
//! ```yaml
//! channels:                 # pendulum_msgs::io::ChannelMap
//!   cart_encoder: 0
//!   link_encoders: [1, 2, 3]
//!   link_zero_rad: [-3.141592653589793, 0.0, 0.0]
//!   accel_dac: 0            # where the controller puts its acceleration
//!   accel_per_volt: 3.0     # (m/s²)/V
//! drive:                    # omit or null: pass the controller's outputs through unchanged
//!   bldc_channel: 0
//!   kp: 0.75
//!   ki: 22.0
//! watchdog_ticks: 20
//! setpoint_timeout_ms: 100
//! answer_deadline_fraction: 0.75
//! ```

use pendulum_msgs::io::ChannelMap;
use serde::{Deserialize, Serialize};

use crate::drive::DriveConfig;

/// The bridge's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// The rig's wiring.
    pub channels: ChannelMap,
    /// The host-side cart drive; `None`: the controller's outputs go to the unit unchanged
    /// (one unit command per controller command).
    pub drive: Option<DriveConfig>,
    /// The unit's watchdog, sent in every command \[ticks\] (0 = off).
    pub watchdog_ticks: u16,
    /// With the drive: how long the last controller set-point is held when no new one comes
    /// \[ms\]; after that the bridge stops commanding and the unit's watchdog trips.
    pub setpoint_timeout_ms: f64,
    /// With the drive: a sample whose controller answer has not arrived within this fraction
    /// of the sample period after the sample was received is answered with the held set-point.
    pub answer_deadline_fraction: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            channels: ChannelMap::default(),
            drive: Some(DriveConfig::default()),
            watchdog_ticks: 20,
            setpoint_timeout_ms: 100.0,
            answer_deadline_fraction: 0.75,
        }
    }
}

/// A config file that does not parse or fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// YAML syntax, unknown field, wrong type.
    #[error("bridge config: {0}")]
    Parse(String),
    /// The channel map does not fit the rig.
    #[error("bridge config: channels: {0}")]
    Channels(#[from] pendulum_msgs::io::ChannelMapError),
    /// The drive settings.
    #[error("bridge config: {0}")]
    Drive(#[from] crate::drive::DriveConfigError),
    /// Another value out of range.
    #[error("bridge config: {0}")]
    Value(String),
}

impl BridgeConfig {
    /// The default for `n_links` links (channel map [`ChannelMap::for_links`], BLDC drive).
    pub fn for_links(n_links: usize) -> Self {
        BridgeConfig {
            channels: ChannelMap::for_links(n_links),
            ..BridgeConfig::default()
        }
    }

    /// Parses and validates a YAML config for a rig of `n_links` links. A missing `channels`
    /// section means [`ChannelMap::for_links`].
    pub fn from_yaml(text: &str, n_links: usize) -> Result<Self, ConfigError> {
        let v: serde_yaml_ng::Value =
            serde_yaml_ng::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        let has_channels = v.get("channels").is_some();
        let mut c: BridgeConfig =
            serde_yaml_ng::from_value(v).map_err(|e| ConfigError::Parse(e.to_string()))?;
        if !has_channels {
            c.channels = ChannelMap::for_links(n_links);
        }
        c.validate(n_links)?;
        Ok(c)
    }

    /// Checks every value.
    pub fn validate(&self, n_links: usize) -> Result<(), ConfigError> {
        self.channels.validate(n_links)?;
        if let Some(d) = &self.drive {
            d.validate()?;
        }
        if !(self.setpoint_timeout_ms.is_finite() && self.setpoint_timeout_ms >= 0.0) {
            return Err(ConfigError::Value(format!(
                "setpoint_timeout_ms = {}: must be >= 0",
                self.setpoint_timeout_ms
            )));
        }
        if !(self.answer_deadline_fraction > 0.0 && self.answer_deadline_fraction < 1.0) {
            return Err(ConfigError::Value(format!(
                "answer_deadline_fraction = {}: must be in (0, 1)",
                self.answer_deadline_fraction
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_parses() {
        let c = BridgeConfig::from_yaml(include_str!("../config/bldc-drive.yaml"), 3).unwrap();
        assert_eq!(c, BridgeConfig::for_links(3));
        let p = BridgeConfig::from_yaml(include_str!("../config/passthrough.yaml"), 3).unwrap();
        assert!(p.drive.is_none());
    }

    #[test]
    fn errors_name_the_field() {
        let e = BridgeConfig::from_yaml("drive: { kp: -1 }", 3).unwrap_err();
        assert!(e.to_string().contains("kp = -1"), "{e}");
        let e = BridgeConfig::from_yaml("bogus: 1", 3).unwrap_err();
        assert!(matches!(e, ConfigError::Parse(_)));
        let e = BridgeConfig::from_yaml("channels: { cart_encoder: 9 }", 3).unwrap_err();
        assert!(e.to_string().contains("cart_encoder"), "{e}");
        let e = BridgeConfig::from_yaml("answer_deadline_fraction: 1.5", 3).unwrap_err();
        assert!(matches!(e, ConfigError::Value(_)));
    }
}
