//! The decoded topics of one cart-pendulum rig in a recording, which the summary, the
//! signals of a comparison and the plot are computed from.
//!
//! Time base: header stamps \[ns\], relative to the stamp of the first `rcp/sample` (or of the
//! first state message when there are no samples). State: `/<ns>/sim/true_state` if
//! recorded, else `/<ns>/joint_states`; joints `cart` \[m, m/s\] and `theta1..` \[rad, rad/s\].

use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{DiagnosticArray, JointState, RcpCommand, RcpSample};
use pendulum_runtime::topics::{self, RigTopics};

use crate::read::{optional, Bag, RUN_METADATA};
use crate::BagError;

/// The decoded topics of one rig in a recording.
pub struct Run {
    /// Rig namespace (without slashes).
    pub ns: String,
    /// Time origin: first sample's stamp \[ns\].
    pub t0_ns: Option<i64>,
    /// `/<ns>/rcp/sample`.
    pub samples: Vec<RcpSample>,
    /// `/<ns>/rcp/command`.
    pub commands: Vec<RcpCommand>,
    /// `/<ns>/sim/true_state`, if recorded.
    pub true_state: Option<Vec<JointState>>,
    /// `/<ns>/joint_states`, if recorded.
    pub estimate: Option<Vec<JointState>>,
    /// `/diagnostics`.
    pub diagnostics: Vec<DiagnosticArray>,
}

/// The rig namespace: `ns` if given, else the one namespace with an `rcp/sample`,
/// `joint_states` or `sim/true_state` topic, else `cart_pendulum`. Several such namespaces
/// are a [`BagError::SeveralNamespaces`].
pub fn namespace(bag: &Bag, ns: Option<&str>) -> Result<String, BagError> {
    if let Some(ns) = ns {
        return Ok(ns.trim_matches('/').to_string());
    }
    let mut found: Vec<String> = bag
        .topics()
        .iter()
        .filter_map(|t| {
            ["/rcp/sample", "/sim/true_state", "/joint_states"]
                .iter()
                .find_map(|suffix| t.strip_suffix(suffix))
                .map(|p| p.trim_matches('/').to_string())
        })
        .collect();
    found.sort();
    found.dedup();
    match found.len() {
        0 => Ok(topics::CART_PENDULUM.to_string()),
        1 => Ok(found.remove(0)),
        _ => Err(BagError::SeveralNamespaces {
            path: bag.path.clone(),
            found,
        }),
    }
}

impl Run {
    /// Decodes the rig's topics of `bag` (namespace as [`namespace`]); topics not recorded
    /// are empty (or `None`).
    pub fn load(bag: &Bag, ns: Option<&str>) -> Result<Run, BagError> {
        let ns = namespace(bag, ns)?;
        let t = RigTopics::new(&ns);
        let samples: Vec<RcpSample> = optional(bag, &t.sample())?.unwrap_or_default();
        let true_state = optional::<JointState>(bag, &t.true_state())?;
        let estimate = optional::<JointState>(bag, &t.joint_states())?;
        let t0_ns = samples
            .first()
            .map(|s| s.header.stamp.as_nanos())
            .or_else(|| {
                true_state
                    .as_ref()
                    .or(estimate.as_ref())
                    .and_then(|v| v.first())
                    .map(|s| s.header.stamp.as_nanos())
            });
        Ok(Run {
            commands: optional(bag, &t.command())?.unwrap_or_default(),
            diagnostics: optional(bag, topics::DIAGNOSTICS)?.unwrap_or_default(),
            ns,
            t0_ns,
            samples,
            true_state,
            estimate,
        })
    }

    /// Seconds since the time origin of a stamp \[ns\].
    pub fn t(&self, stamp_ns: i64) -> f64 {
        (stamp_ns - self.t0_ns.unwrap_or(0)) as f64 * 1e-9
    }

    /// The state messages the summary uses, and their topic: true state if recorded, else
    /// the estimate.
    pub fn state(&self) -> Option<(&[JointState], String)> {
        let t = RigTopics::new(&self.ns);
        match (&self.true_state, &self.estimate) {
            (Some(v), _) if !v.is_empty() => Some((v, t.true_state())),
            (_, Some(v)) => Some((v, t.joint_states())),
            (Some(v), None) => Some((v, t.true_state())),
            (None, None) => None,
        }
    }
}

/// Index of joint `name` in a state message.
pub fn joint(js: &JointState, name: &str) -> Option<usize> {
    js.name.iter().position(|n| n == name)
}

/// The DAC channel and scale \[(m/s²)/V\] of the control u = `dac\[channel\]` × scale of
/// `rcp/command`: the `run` metadata keys `accel_dac` and `accel_per_volt` if present, else
/// [`ChannelMap::default`].
pub fn control_scale(bag: &Bag) -> Result<(usize, f64), BagError> {
    let d = ChannelMap::default();
    let meta = bag.metadata(RUN_METADATA);
    let get = |k: &str| meta.and_then(|m| m.get(k));
    let bad = |key: &'static str, value: &String, expected: &'static str| BagError::BadMetadata {
        key,
        value: value.clone(),
        expected,
    };
    let dac = match get("accel_dac") {
        None => d.accel_dac,
        Some(v) => v
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&c| c < pendulum_msgs::DAC_CHANNELS)
            .ok_or_else(|| bad("accel_dac", v, "a DAC channel 0..4"))?,
    };
    let scale = match get("accel_per_volt") {
        None => d.accel_per_volt,
        Some(v) => v
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|s| s.is_finite())
            .ok_or_else(|| bad("accel_per_volt", v, "a number"))?,
    };
    Ok((dac, scale))
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::read::{BagChannel, ScanEnd, StopReason};

    /// A recording of `topics` without messages, with `run` metadata `meta`.
    fn bag(topics: &[&str], meta: &[(&str, &str)]) -> Bag {
        Bag {
            path: "/runs/run.mcap".into(),
            profile: "ros2".into(),
            library: String::new(),
            channels: topics
                .iter()
                .enumerate()
                .map(|(i, t)| BagChannel {
                    id: i as u16,
                    topic: t.to_string(),
                    schema_name: String::new(),
                    schema_encoding: String::new(),
                    schema_text: String::new(),
                    message_encoding: "cdr".into(),
                    metadata: BTreeMap::new(),
                    messages: vec![],
                })
                .collect(),
            metadata: vec![(
                RUN_METADATA.to_string(),
                meta.iter()
                    .map(|(k, v)| (k.to_string(), v.to_string()))
                    .collect(),
            )],
            orphan_messages: 0,
            end: ScanEnd {
                readable_bytes: 0,
                file_bytes: 0,
                chunks: 0,
                reason: StopReason::Complete,
                skipped: vec![],
            },
        }
    }

    #[test]
    fn the_namespace_is_given_found_or_the_default() {
        let one = bag(&["/diagnostics", "/a/joint_states", "/a/rcp/sample"], &[]);
        assert_eq!(namespace(&one, None).unwrap(), "a");
        assert_eq!(namespace(&one, Some("/b/")).unwrap(), "b");
        assert_eq!(
            namespace(&bag(&["/clock"], &[]), None).unwrap(),
            topics::CART_PENDULUM
        );
        let two = bag(&["/b/sim/true_state", "/a/rcp/sample"], &[]);
        assert_eq!(
            namespace(&two, None).unwrap_err().to_string(),
            "/runs/run.mcap: several rig namespaces (a, b); choose one with --ns"
        );
    }

    #[test]
    fn the_control_scale_comes_from_the_run_metadata() {
        let d = ChannelMap::default();
        assert_eq!(
            control_scale(&bag(&[], &[])).unwrap(),
            (d.accel_dac, d.accel_per_volt)
        );
        let set = bag(&[], &[("accel_dac", " 2"), ("accel_per_volt", "2.5 ")]);
        assert_eq!(control_scale(&set).unwrap(), (2, 2.5));
        let bad_dac = bag(&[], &[("accel_dac", "7")]);
        assert_eq!(
            control_scale(&bad_dac).unwrap_err().to_string(),
            "run metadata accel_dac = \"7\" is not a DAC channel 0..4"
        );
        let bad_scale = bag(&[], &[("accel_per_volt", "inf")]);
        assert_eq!(
            control_scale(&bad_scale).unwrap_err().to_string(),
            "run metadata accel_per_volt = \"inf\" is not a number"
        );
    }
}
