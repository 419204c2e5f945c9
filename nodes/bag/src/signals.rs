//! A run's signals on plan time, and a plan's: what a comparison and the swing-up figures
//! are computed from.
//!
//! Time base: plan time τ \[s\]. A run's τ = 0 is the stamp of its first `controller/status` in
//! a tracking mode (`two-dof` or `feedforward`) with plan time 0; a run without controller
//! status starts at its time origin ([`Run::t0_ns`]: its first sample). Signals, by key: `y`
//! (cart position \[m\]), `ydot` (cart velocity \[m/s\], runs only), `theta1..` (link angles
//! \[deg\]), `u` (control \[m/s²\]).

use std::collections::BTreeMap;
use std::path::Path;

use pendulum_controller::two_dof;
use pendulum_msgs::{ControllerStatus, JointState, Plan};
use pendulum_runtime::topics::RigTopics;

use crate::read::{optional, read_bag, Bag, RUN_METADATA};
use crate::run::{control_scale, joint, Run};
use crate::BagError;

/// One signal: times `t` \[s\], increasing, and values `v` of the same length (angles in
/// degrees, y in m, ẏ in m/s, u in m/s²).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Signal {
    /// Times \[s\].
    pub t: Vec<f64>,
    /// Values, one per time.
    pub v: Vec<f64>,
}

impl Signal {
    /// Linear interpolation at `t` \[s\], `None` outside the samples (the last sample counts
    /// within 1 ns).
    pub fn at(&self, t: f64) -> Option<f64> {
        let i = self.t.partition_point(|&x| x <= t);
        if i == 0 || i >= self.t.len() {
            return (i > 0 && (t - self.t[i - 1]).abs() < 1e-9).then(|| self.v[i - 1]);
        }
        let (t0, t1) = (self.t[i - 1], self.t[i]);
        let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        Some(self.v[i - 1] + w * (self.v[i] - self.v[i - 1]))
    }
}

/// The signals of a recorded run on plan time.
#[derive(Debug, Clone)]
pub struct RunSignals {
    /// (plan time \[s\], controller mode) of every controller status, in recorded order.
    pub modes: Vec<(f64, String)>,
    /// The recording, as named by the caller.
    pub file: String,
    /// `scenario` of its `run` metadata.
    pub scenario: Option<String>,
    /// The signals by key (`y`, `ydot`, `theta1..`, `u`).
    pub signals: BTreeMap<String, Signal>,
    /// The last plan recorded on `/<ns>/plan`, if any.
    pub plan: Option<Plan>,
}

impl RunSignals {
    /// Reads the recording at `path` and takes its signals ([`RunSignals::from_bag`]).
    pub fn read(path: &str) -> Result<RunSignals, BagError> {
        let bag = read_bag(Path::new(path))?;
        RunSignals::from_bag(&bag, path)
    }

    /// The signals of `bag`'s run (rig namespace found in the file), `file` naming it in
    /// errors and in [`RunSignals::file`]. Errors without any stamp to start the time from, or
    /// without joint states.
    pub fn from_bag(bag: &Bag, file: &str) -> Result<RunSignals, BagError> {
        let no_data = |what| BagError::NoData {
            file: file.to_string(),
            what,
        };
        let run = Run::load(bag, None)?;
        let topics = RigTopics::new(&run.ns);
        let status: Vec<ControllerStatus> =
            optional(bag, &topics.controller_status())?.unwrap_or_default();
        let plan = optional::<Plan>(bag, &topics.plan())?.and_then(|v| v.into_iter().next_back());
        let t0 = status
            .iter()
            .find(|s| (s.mode == "two-dof" || s.mode == "feedforward") && s.plan_time == 0.0)
            .map(|s| s.header.stamp.as_nanos())
            .or(run.t0_ns)
            .ok_or_else(|| no_data("no samples, states or controller status"))?;
        let t = |ns: i64| (ns - t0) as f64 * 1e-9;
        let states: &[JointState] = run
            .state()
            .map(|(v, _)| v)
            .ok_or_else(|| no_data("no joint states recorded"))?;
        let mut signals = BTreeMap::new();
        let mut ydot = Signal::default();
        for js in states {
            if let Some(v) = joint(js, "cart").and_then(|i| js.velocity.get(i)) {
                ydot.t.push(t(js.header.stamp.as_nanos()));
                ydot.v.push(*v);
            }
        }
        signals.insert("ydot".into(), ydot);
        let names: Vec<String> = states.first().map(|s| s.name.clone()).unwrap_or_default();
        for name in &names {
            let key = if name == "cart" {
                "y".to_string()
            } else {
                name.clone()
            };
            let k = if name == "cart" {
                1.0
            } else {
                1f64.to_degrees()
            };
            let mut s = Signal::default();
            for js in states {
                if let Some(p) = joint(js, name).and_then(|i| js.position.get(i)) {
                    s.t.push(t(js.header.stamp.as_nanos()));
                    s.v.push(p * k);
                }
            }
            signals.insert(key, s);
        }
        let (dac, per_volt) = control_scale(bag)?;
        let mut u = Signal::default();
        for c in &run.commands {
            u.t.push(t(c.header.stamp.as_nanos()));
            u.v.push(c.dac[dac] as f64 * per_volt);
        }
        signals.insert("u".into(), u);
        let modes = status
            .iter()
            .map(|s| (t(s.header.stamp.as_nanos()), s.mode.clone()))
            .collect();
        Ok(RunSignals {
            modes,
            file: file.to_string(),
            scenario: bag
                .metadata(RUN_METADATA)
                .and_then(|m| m.get("scenario").cloned()),
            signals,
            plan,
        })
    }
}

/// The signals `y`, `theta1..N` and `u` of `plan` on a uniform 1 ms grid over \[0, T\], read as
/// the controller reads it (x* linear between the points, u* by the plan's scheme). Errors if
/// the controller would refuse the plan.
pub fn plan_signals(plan: &Plan) -> Result<BTreeMap<String, Signal>, BagError> {
    let r = two_dof::Reference::from_plan(plan, None)?;
    let n = (plan.state_dim as usize - 3) / 2;
    let mut out = BTreeMap::new();
    let steps = (r.duration() * 1000.0).ceil() as usize;
    let ts: Vec<f64> = (0..=steps)
        .map(|k| (k as f64 * 1e-3).min(r.duration()))
        .collect();
    let pts: Vec<_> = ts.iter().map(|&t| r.at(t)).collect();
    out.insert(
        "y".to_string(),
        Signal {
            t: ts.clone(),
            v: pts.iter().map(|p| p.x[0]).collect(),
        },
    );
    for i in 1..=n {
        out.insert(
            format!("theta{i}"),
            Signal {
                t: ts.clone(),
                v: pts.iter().map(|p| p.x[i].to_degrees()).collect(),
            },
        );
    }
    out.insert(
        "u".to_string(),
        Signal {
            t: ts,
            v: pts.iter().map(|p| p.u).collect(),
        },
    );
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_between_samples_none_outside() {
        let r = Signal {
            t: vec![0.0, 1.0, 2.0],
            v: vec![0.0, 10.0, 0.0],
        };
        assert_eq!(r.at(0.5), Some(5.0));
        assert_eq!(r.at(1.5), Some(5.0));
        assert_eq!(r.at(2.0), Some(0.0));
        assert_eq!(r.at(-0.1), None);
        assert_eq!(r.at(2.1), None);
    }
}
