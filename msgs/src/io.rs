//! How a rig's signals map onto the channels of [`RcpSample`](crate::RcpSample) and
//! [`RcpCommand`](crate::RcpCommand): which encoder counts what, where the angle zero is, and
//! which output carries the cart's acceleration command. Loaded from a YAML file by the nodes
//! (`--channels FILE`); the defaults below are the simulated rig's wiring.

use serde::{Deserialize, Serialize};

/// Channel map of a cart-pendulum rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelMap {
    /// Encoder channel (0..8) of the cart position.
    pub cart_encoder: usize,
    /// Encoder channels of the joint angles θ1, θ2, … (paper coordinates: θ1 absolute, the
    /// others relative to the link below).
    pub link_encoders: Vec<usize>,
    /// Joint angle [rad] at which each link encoder reads 0 counts. The default is the rig
    /// powered on hanging at rest: θ1 = −π, θ2 = θ3 = 0.
    pub link_zero_rad: Vec<f64>,
    /// Cart position [m] at which the cart encoder reads 0 (the rail centre).
    pub cart_zero_m: f64,
    /// DAC channel (0..4) carrying the cart acceleration set-point (ideal drive).
    pub accel_dac: usize,
    /// Scale of that DAC channel [(m/s²)/V]: ±10 V ↔ ±30 m/s² by default.
    pub accel_per_volt: f64,
}

impl Default for ChannelMap {
    fn default() -> Self {
        ChannelMap {
            cart_encoder: 0,
            link_encoders: vec![1, 2, 3],
            link_zero_rad: vec![-std::f64::consts::PI, 0.0, 0.0],
            cart_zero_m: 0.0,
            accel_dac: 0,
            accel_per_volt: 3.0,
        }
    }
}

/// A channel map that does not fit the unit or the rig.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChannelMapError {
    /// A channel index past the unit's channels.
    #[error("{what} = {index}: the unit has channels 0..{count}")]
    NoSuchChannel {
        /// Which field.
        what: &'static str,
        /// The index given.
        index: usize,
        /// Channels available.
        count: usize,
    },
    /// Two signals on one encoder.
    #[error("encoder channel {0} is used twice")]
    DuplicateEncoder(usize),
    /// Link lists of different lengths, or not matching the rig.
    #[error("{0}")]
    Links(String),
    /// A scale that is zero or not finite.
    #[error("accel_per_volt = {0}: must be finite and non-zero")]
    Scale(f64),
    /// The YAML does not parse.
    #[error("channel map: {0}")]
    Parse(String),
    /// The file cannot be read.
    #[error("cannot read channel map {path}: {error}")]
    Io {
        /// The path.
        path: String,
        /// Why.
        error: String,
    },
}

impl ChannelMap {
    /// The default map for `n_links` links (encoders 1..=n, hanging zero).
    pub fn for_links(n_links: usize) -> Self {
        let mut m = ChannelMap {
            link_encoders: (1..=n_links).collect(),
            link_zero_rad: vec![0.0; n_links],
            ..ChannelMap::default()
        };
        if n_links > 0 {
            m.link_zero_rad[0] = -std::f64::consts::PI;
        }
        m
    }

    /// The map in the YAML file at `path` (validated for `n_links` links), or the default
    /// [`ChannelMap::for_links`] when `path` is `None`: what every node's `--channels` does.
    pub fn load_or_default(path: Option<&str>, n_links: usize) -> Result<Self, ChannelMapError> {
        match path {
            None => Ok(Self::for_links(n_links)),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| ChannelMapError::Io {
                    path: p.to_string(),
                    error: e.to_string(),
                })?;
                Self::from_yaml(&text, n_links)
            }
        }
    }

    /// Parses and validates a YAML channel map for a rig of `n_links` links.
    pub fn from_yaml(text: &str, n_links: usize) -> Result<Self, ChannelMapError> {
        let m: ChannelMap =
            serde_yaml_ng::from_str(text).map_err(|e| ChannelMapError::Parse(e.to_string()))?;
        m.validate(n_links)?;
        Ok(m)
    }

    /// Checks channel indices against the unit and the link count against the rig.
    pub fn validate(&self, n_links: usize) -> Result<(), ChannelMapError> {
        let enc = crate::ENCODER_CHANNELS;
        let mut used = Vec::new();
        for (what, &c) in std::iter::once(("cart_encoder", &self.cart_encoder))
            .chain(self.link_encoders.iter().map(|c| ("link_encoders", c)))
        {
            if c >= enc {
                return Err(ChannelMapError::NoSuchChannel {
                    what,
                    index: c,
                    count: enc,
                });
            }
            if used.contains(&c) {
                return Err(ChannelMapError::DuplicateEncoder(c));
            }
            used.push(c);
        }
        if self.link_encoders.len() != n_links || self.link_zero_rad.len() != n_links {
            return Err(ChannelMapError::Links(format!(
                "link_encoders has {} and link_zero_rad {} entries; the rig has {n_links} links",
                self.link_encoders.len(),
                self.link_zero_rad.len()
            )));
        }
        if self.accel_dac >= crate::DAC_CHANNELS {
            return Err(ChannelMapError::NoSuchChannel {
                what: "accel_dac",
                index: self.accel_dac,
                count: crate::DAC_CHANNELS,
            });
        }
        if !self.accel_per_volt.is_finite() || self.accel_per_volt == 0.0 {
            return Err(ChannelMapError::Scale(self.accel_per_volt));
        }
        Ok(())
    }

    /// The DAC voltage [V] that commands cart acceleration `u` [m/s²], clamped to the DAC's
    /// ±10 V.
    pub fn accel_to_volts(&self, u: f64) -> f32 {
        let limit = crate::RcpCommand::DAC_LIMIT_V as f64;
        (u / self.accel_per_volt).clamp(-limit, limit) as f32
    }

    /// The cart acceleration [m/s²] a DAC voltage [V] commands.
    pub fn volts_to_accel(&self, v: f32) -> f64 {
        v as f64 * self.accel_per_volt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_round_trips_the_scale() {
        let m = ChannelMap::default();
        m.validate(3).unwrap();
        assert_eq!(m.accel_to_volts(15.0), 5.0);
        assert_eq!(m.accel_to_volts(1e9), 10.0);
        assert_eq!(m.volts_to_accel(-2.0), -6.0);
    }

    #[test]
    fn bad_maps_are_named() {
        let e = ChannelMap::from_yaml("link_encoders: [1, 1, 2]", 3).unwrap_err();
        assert_eq!(e, ChannelMapError::DuplicateEncoder(1));
        let e = ChannelMap::from_yaml("cart_encoder: 9", 3).unwrap_err();
        assert!(e.to_string().contains("cart_encoder = 9"), "{e}");
        let e = ChannelMap::from_yaml("accel_per_volt: 0", 3).unwrap_err();
        assert!(matches!(e, ChannelMapError::Scale(_)));
        let e = ChannelMap::from_yaml("", 2).unwrap_err();
        assert!(matches!(e, ChannelMapError::Links(_)), "{e}");
        assert!(ChannelMap::from_yaml("bogus: 1", 3).is_err());
        ChannelMap::for_links(2).validate(2).unwrap();
        let e = ChannelMap::load_or_default(Some("/nonexistent/map.yaml"), 3).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/map.yaml"), "{e}");
        assert_eq!(
            ChannelMap::load_or_default(None, 3).unwrap(),
            ChannelMap::for_links(3)
        );
    }
}
