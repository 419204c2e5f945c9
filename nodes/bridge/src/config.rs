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
use crate::protocol::{LinkOptions, MAX_REPEAT};
use pendulum_msgs::ADC_CHANNELS;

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
    /// Link options of protocol 1.1 asked for in the handshake.
    pub link: LinkConfig,
}

/// The `link:` section: what the bridge asks the unit for in HELLO (protocol 1.1,
/// `docs/lw-rcp02-protocol.md`). A unit that grants nothing (protocol 1.0) gets full frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Ask for COMPACT_SAMPLE frames carrying only the channel map's encoders and
    /// `sample_adcs`.
    pub compact_samples: bool,
    /// ADC channels the compact samples carry besides the encoders (0..8).
    pub sample_adcs: Vec<usize>,
    /// Send COMPACT_COMMAND frames (BLDC duties only) when every other output is zero.
    pub compact_commands: bool,
    /// Copies of every sample and command on the link, 1..=3.
    pub repeat: u8,
}

impl Default for LinkConfig {
    /// Protocol 1.0: full frames, once.
    fn default() -> Self {
        LinkConfig {
            compact_samples: false,
            sample_adcs: Vec::new(),
            compact_commands: false,
            repeat: 1,
        }
    }
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            channels: ChannelMap::default(),
            drive: Some(DriveConfig::default()),
            watchdog_ticks: 20,
            setpoint_timeout_ms: 100.0,
            answer_deadline_fraction: 0.75,
            link: LinkConfig::default(),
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
        let l = &self.link;
        if !(1..=MAX_REPEAT).contains(&l.repeat) {
            return Err(ConfigError::Value(format!(
                "link.repeat = {}: must be 1..={MAX_REPEAT}",
                l.repeat
            )));
        }
        if let Some(a) = l.sample_adcs.iter().find(|&&a| a >= ADC_CHANNELS) {
            return Err(ConfigError::Value(format!(
                "link.sample_adcs: ADC {a}: the unit has {ADC_CHANNELS}"
            )));
        }
        Ok(())
    }

    /// The [`LinkOptions`] to ask for: compact samples carry the channel map's encoders
    /// (cart and links) and `link.sample_adcs`.
    pub fn link_options(&self) -> LinkOptions {
        let l = &self.link;
        let mut o = LinkOptions {
            compact_commands: l.compact_commands,
            repeat: l.repeat,
            ..LinkOptions::default()
        };
        if l.compact_samples {
            o.compact_samples = true;
            let m = &self.channels;
            for &e in std::iter::once(&m.cart_encoder).chain(&m.link_encoders) {
                o.sample_encoders |= 1 << e;
            }
            for &a in &l.sample_adcs {
                o.sample_adcs |= 1 << a;
            }
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_parses() {
        let c = BridgeConfig::from_yaml(include_str!("../config/bldc-drive.yaml"), 3).unwrap();
        // The defaults, but for the link options of protocol 1.1.
        let link = LinkConfig {
            compact_samples: true,
            sample_adcs: vec![6, 7],
            compact_commands: true,
            repeat: 2,
        };
        assert_eq!(
            c,
            BridgeConfig {
                link,
                ..BridgeConfig::for_links(3)
            }
        );
        let o = c.link_options();
        assert_eq!(
            (o.sample_encoders, o.sample_adcs, o.repeat),
            (0x0f, 0xc0, 2)
        );
        assert!(o.compact_samples && o.compact_commands);
        assert_eq!(
            BridgeConfig::for_links(3).link_options(),
            LinkOptions::default()
        );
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
        let e = BridgeConfig::from_yaml("link: { repeat: 4 }", 3).unwrap_err();
        assert!(e.to_string().contains("link.repeat = 4"), "{e}");
        let e = BridgeConfig::from_yaml("link: { sample_adcs: [8] }", 3).unwrap_err();
        assert!(e.to_string().contains("ADC 8"), "{e}");
    }
}
