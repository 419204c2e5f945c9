//! Rig files: the physical parameters of one cart pendulum, in YAML.
//!
//! A rig file lists the links from the cart upwards, the gravity, the cart's
//! travel limits and the encoder resolutions. All quantities are SI. Example
//! (`rigs/triple-table2.yaml`, paper 1 Table 2):
//!
//! ```yaml
//! name: triple-table2
//! gravity: 9.81
//! links:
//!   - { length: 0.1645, mass: 0.2297, com: 0.0819, inertia: 1.269e-3, friction: 1.293e-3 }
//!   - { length: 0.210,  mass: 0.1345, com: 0.1239, inertia: 9.371e-4, friction: 1.626e-6 }
//!   - { length: 0.245,  mass: 0.1644, com: 0.1532, inertia: 1.744e-3, friction: 3.305e-4 }
//! limits: { position: 0.5, velocity: 2.0, acceleration: 30.0 }
//! sensors:
//!   cart_counts_per_metre: 100000.0
//!   link_counts_per_rev: [10000, 10000, 10000]
//! ```
//!
//! Unknown fields are rejected, every number must be finite and physically
//! meaningful; see [`Rig::validate`].

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Largest number of links a rig (and [`crate::chain::CartPendulum`]) may have.
pub const MAX_LINKS: usize = 5;

/// The rig files shipped with the crate (`nodes/model/rigs/`), embedded as text.
pub mod builtin {
    /// `rigs/triple-table2.yaml`: paper 1, Table 2 (three links).
    pub const TRIPLE_TABLE2: &str = include_str!("../rigs/triple-table2.yaml");
    /// `rigs/double.yaml`: the first two links of Table 2.
    pub const DOUBLE: &str = include_str!("../rigs/double.yaml");
    /// `rigs/single.yaml`: the first link of Table 2.
    pub const SINGLE: &str = include_str!("../rigs/single.yaml");
}

/// Parameters of one link (rigid body hinged at its lower pivot).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkParams {
    /// L_i: distance from this link's pivot to the next link's pivot \[m\].
    /// (For the top link it is the link length; it does not enter the dynamics.)
    pub length: f64,
    /// m_i: mass \[kg\].
    pub mass: f64,
    /// l_i: distance from this link's pivot to its centre of mass \[m\].
    pub com: f64,
    /// I_i: moment of inertia about the link's own centre of mass [kg m^2].
    pub inertia: f64,
    /// c_i: viscous friction on the relative joint rate θ̇_i [N m s/rad].
    pub friction: f64,
}

/// Travel limits of the cart (symmetric, magnitudes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartLimits {
    /// max |y| from the rail centre \[m\].
    pub position: f64,
    /// max |ẏ| [m/s].
    pub velocity: f64,
    /// max |u| = |ÿ| [m/s^2].
    pub acceleration: f64,
}

/// Encoder resolutions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Cart position encoder [counts/m].
    pub cart_counts_per_metre: f64,
    /// Joint encoders, one per link, from the cart upwards [counts/rev].
    pub link_counts_per_rev: Vec<u32>,
}

/// Encoder counts to SI units and back: the one conversion the simulators (angle to counts),
/// the estimator and the identification (counts to angle) share. `zero` is the channel map's
/// reading at count 0 (\[m\] or \[rad\]). A link index without an encoder gives NaN.
impl Sensors {
    /// Cart position \[m\] at `counts`.
    #[inline]
    pub fn cart_position(&self, counts: f64, zero_m: f64) -> f64 {
        zero_m + counts / self.cart_counts_per_metre
    }

    /// Cart encoder reading (unrounded counts) at position `y` \[m\].
    #[inline]
    pub fn cart_counts(&self, y: f64, zero_m: f64) -> f64 {
        (y - zero_m) * self.cart_counts_per_metre
    }

    /// Link `i`'s angle \[rad\] (θ_i, relative to link i−1) at `counts`.
    #[inline]
    pub fn link_angle(&self, i: usize, counts: f64, zero_rad: f64) -> f64 {
        match self.link_counts_per_rev.get(i) {
            Some(&c) => zero_rad + counts * std::f64::consts::TAU / c as f64,
            None => f64::NAN,
        }
    }

    /// Link `i`'s encoder resolution \[rad/count\].
    #[inline]
    pub fn link_resolution(&self, i: usize) -> f64 {
        self.link_angle(i, 1.0, 0.0)
    }

    /// Link `i`'s encoder reading (unrounded counts) at angle `theta` \[rad\].
    #[inline]
    pub fn link_counts(&self, i: usize, theta: f64, zero_rad: f64) -> f64 {
        match self.link_counts_per_rev.get(i) {
            Some(&c) => (theta - zero_rad) * c as f64 / std::f64::consts::TAU,
            None => f64::NAN,
        }
    }
}

/// One rig: everything the model needs, plus limits and sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    /// Human-readable name, e.g. `triple-table2`.
    pub name: String,
    /// Gravitational acceleration g [m/s^2], > 0.
    pub gravity: f64,
    /// Links from the cart upwards; 1..=[`MAX_LINKS`] entries.
    pub links: Vec<LinkParams>,
    /// Cart travel limits.
    pub limits: CartLimits,
    /// Encoder resolutions.
    pub sensors: Sensors,
}

/// Why a rig could not be loaded. Every variant names its origin (`path`: the
/// file path, or `<string>` for [`Rig::from_yaml_str`]) and the problem.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The file could not be read.
    #[error("cannot read {path}: {error}")]
    Io {
        /// File path.
        path: String,
        /// Underlying I/O error (in the message; not chained, so that it is printed once).
        error: std::io::Error,
    },
    /// The text is not valid YAML for a [`Rig`] (syntax, missing or unknown field, wrong type).
    #[error("{path}: {message}")]
    Parse {
        /// File path or `<string>`.
        path: String,
        /// Parser message, e.g. ``links[0]: missing field `friction` at line 4 column 5``.
        message: String,
    },
    /// The rig parsed but a value is out of range, e.g. `links[2].mass = -0.1: must be > 0`.
    #[error("{path}: {message}")]
    Invalid {
        /// File path or `<string>`.
        path: String,
        /// What is wrong, naming the field.
        message: String,
    },
}

const STRING_ORIGIN: &str = "<string>";

impl Rig {
    /// Parses and validates a rig from YAML text.
    pub fn from_yaml_str(text: &str) -> Result<Rig, RigError> {
        Self::parse(text, STRING_ORIGIN)
    }

    /// Reads, parses and validates a rig file.
    pub fn load(path: impl AsRef<Path>) -> Result<Rig, RigError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| RigError::Io {
            path: origin.clone(),
            error,
        })?;
        Self::parse(&text, &origin)
    }

    fn parse(text: &str, origin: &str) -> Result<Rig, RigError> {
        let rig: Rig = serde_yaml_ng::from_str(text).map_err(|e| RigError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        rig.validate().map_err(|message| RigError::Invalid {
            path: origin.to_string(),
            message,
        })?;
        Ok(rig)
    }

    /// Checks ranges: 1..=[`MAX_LINKS`] links; every number finite; gravity,
    /// length, mass, com, inertia, limits and counts > 0; friction >= 0; one
    /// joint encoder per link. Returns the first problem found, naming the
    /// field, e.g. `links[2].mass = -0.1: must be > 0`.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.links.len();
        if n == 0 || n > MAX_LINKS {
            return Err(format!("links: {n} links given, must be 1..={MAX_LINKS}"));
        }
        positive("gravity", self.gravity)?;
        for (i, link) in self.links.iter().enumerate() {
            positive(&format!("links[{i}].length"), link.length)?;
            positive(&format!("links[{i}].mass"), link.mass)?;
            positive(&format!("links[{i}].com"), link.com)?;
            positive(&format!("links[{i}].inertia"), link.inertia)?;
            non_negative(&format!("links[{i}].friction"), link.friction)?;
        }
        positive("limits.position", self.limits.position)?;
        positive("limits.velocity", self.limits.velocity)?;
        positive("limits.acceleration", self.limits.acceleration)?;
        positive(
            "sensors.cart_counts_per_metre",
            self.sensors.cart_counts_per_metre,
        )?;
        let counts = &self.sensors.link_counts_per_rev;
        if counts.len() != n {
            return Err(format!(
                "sensors.link_counts_per_rev: {} entries, must be one per link ({n})",
                counts.len()
            ));
        }
        for (i, &c) in counts.iter().enumerate() {
            if c == 0 {
                return Err(format!("sensors.link_counts_per_rev[{i}] = 0: must be > 0"));
            }
        }
        Ok(())
    }
}

fn finite(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be finite"))
    }
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    finite(name, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be > 0"))
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), String> {
    finite(name, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be >= 0"))
    }
}

/// FNV-1a 64-bit hash of a rig file's text, as 16 hex digits: how plans name the rig they were
/// made for (not cryptographic; a plan for another rig file is refused by comparing it).
pub fn text_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in text.as_bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

impl Rig {
    /// A copy with every link's mass, length, centre of mass and inertia scaled by
    /// 1 + f·(2w − 1), w drawn from `uniform01` (uniform in [0, 1)): a plant that differs from
    /// the model by up to ±f, for robustness runs. Friction, limits and sensors are kept.
    pub fn perturbed(&self, f: f64, mut uniform01: impl FnMut() -> f64) -> Rig {
        let mut p = self.clone();
        let mut s = || 1.0 + f * (2.0 * uniform01() - 1.0);
        for l in &mut p.links {
            l.mass *= s();
            l.length *= s();
            l.com *= s();
            l.inertia *= s();
        }
        p
    }
}

#[cfg(test)]
mod hash_tests {
    #[test]
    fn fnv1a_known_answers() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(super::text_hash(""), "cbf29ce484222325");
        assert_eq!(super::text_hash("a"), "af63dc4c8601ec8c");
        assert_eq!(super::text_hash("foobar"), "85944171f73967e8");
    }
}
