//! The run summary of a recording (`pendulum bag summary`, also written as JSON) and the
//! balance check on it.
//!
//! Time base: seconds from the run's time origin ([`Run::t0_ns`]: the first `rcp/sample`, or
//! the first state message without samples). State: the true state if recorded, else the
//! estimate ([`Run::state`]); joints `cart` \[m, m/s\] and `theta1..` \[rad, rad/s\], angles in the
//! summary in degrees, wrapped into (−180°, 180°].

use std::collections::BTreeMap;

use pendulum_msgs::JointState;
use serde::Serialize;

use crate::compare::{swingup_summary, SwingupSummary};
use crate::read::{sequence_gaps, Bag, RECORDING_METADATA, RUN_METADATA};
use crate::run::{joint, Run};
use crate::BagError;

/// The last state.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FinalState {
    /// Time of the state \[s\] from the first sample.
    pub t_s: f64,
    /// Joint names.
    pub names: Vec<String>,
    /// Positions \[m, rad\].
    pub positions: Vec<f64>,
    /// Velocities \[m/s, rad/s\].
    pub velocities: Vec<f64>,
}

/// Loop latency as the simulator measured it (sample published → answering command
/// received) \[µs\].
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Latency {
    /// Median \[µs\].
    pub p50: f64,
    /// 99th percentile \[µs\].
    pub p99: f64,
    /// Largest \[µs\].
    pub max: f64,
    /// Commands measured.
    pub count: u64,
}

/// RMS error of the estimate against the true state, per joint.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RmsError {
    /// Position RMS error \[m or rad\].
    pub position: f64,
    /// Velocity RMS error \[m/s or rad/s\].
    pub velocity: f64,
    /// Pairs of messages matched by header stamp.
    pub matched: usize,
}

/// The run summary (`pendulum bag summary`, also written as JSON).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// The recording.
    pub file: String,
    /// Whether the recording was finished (a cut-off file is summarised as far as readable).
    pub complete: bool,
    /// `scenario` of the `run` metadata record.
    pub scenario: Option<String>,
    /// `rig` of the `run` metadata record, else the first sample's `frame_id`.
    pub rig: Option<String>,
    /// Rig namespace.
    pub namespace: String,
    /// First to last `rcp/sample` header stamp \[s\] (state stamps if there are no samples).
    pub duration_s: Option<f64>,
    /// Settling time used \[s\].
    pub settle_s: f64,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Sequence gaps per topic: the recorder's own per-publisher count (`<topic>.gaps` of the
    /// `recording` metadata record, DDS writer sequence numbers) when the file has it, else
    /// jumps > 1 of the MCAP `sequence` between consecutive messages of a channel (exact only
    /// for a topic with one publisher).
    pub sequence_gaps: BTreeMap<String, u64>,
    /// Jumps > 1 of `RcpSample.sequence` (samples the unit numbered but that were not
    /// recorded).
    pub rcp_sample_sequence_gaps: Option<u64>,
    /// Topic of the state used below.
    pub state_source: Option<String>,
    /// Largest |cart position| over the run \[m\].
    pub max_abs_y_m: Option<f64>,
    /// Largest |cart position| from `settle_s` on \[m\].
    pub max_abs_y_m_after_settle: Option<f64>,
    /// Per link, largest |θ| from `settle_s` on \[deg\], θ wrapped into (−180°, 180°].
    pub max_abs_theta_deg_after_settle: BTreeMap<String, f64>,
    /// The last state.
    pub final_state: Option<FinalState>,
    /// From the last `/diagnostics` status with the loop latency keys.
    pub loop_latency_us: Option<Latency>,
    /// `late_commands` of that status (of the last status with the key if none has the
    /// latency).
    pub late_commands: Option<u64>,
    /// `bad_commands` of that status.
    pub bad_commands: Option<u64>,
    /// Estimate (`joint_states`) against true state, matched by stamp, per joint; when both
    /// have messages.
    pub estimator_rms_error: Option<BTreeMap<String, RmsError>>,
    /// Swing-up figures, when the recording has a plan and controller status (criteria:
    /// within 2° for the balance window after T (10 s unless `--balance-window`), cart inside
    /// ±0.5 m; see [`swingup_summary`]).
    pub swingup: Option<SwingupSummary>,
}

fn max_abs(values: impl Iterator<Item = f64>) -> Option<f64> {
    values
        .filter(|v| v.is_finite())
        .map(f64::abs)
        .reduce(f64::max)
}

/// Computes the summary of `bag` for rig namespace `ns` (found in the file if `None`) with
/// settling time `settle_s` \[s\].
/// A swing-up (plan and controller status recorded) is judged over `balance_window_s` seconds
/// after T.
pub fn summarise(
    bag: &Bag,
    ns: Option<&str>,
    settle_s: f64,
    balance_window_s: f64,
) -> Result<Summary, BagError> {
    let run = Run::load(bag, ns).map_err(|e| BagError::DecodingRun(Box::new(e)))?;
    let meta = bag.metadata(RUN_METADATA);
    let recording = bag.metadata(RECORDING_METADATA);
    let gaps = sequence_gaps(bag);
    let mut messages = BTreeMap::new();
    let mut sequence_gaps = BTreeMap::new();
    for topic in bag.topics() {
        let g = gaps.stats(topic);
        messages.insert(topic.to_string(), g.messages);
        let live = recording
            .and_then(|m| m.get(&format!("{topic}.gaps")))
            .and_then(|v| v.trim().parse::<u64>().ok());
        sequence_gaps.insert(topic.to_string(), live.unwrap_or(g.gaps));
    }
    let rcp_sample_sequence_gaps = (!run.samples.is_empty()).then(|| {
        run.samples
            .windows(2)
            .filter(|w| {
                w[1].sequence > w[0].sequence.wrapping_add(1) || w[1].sequence < w[0].sequence
            })
            .count() as u64
    });
    let stamps: Vec<i64> = if run.samples.is_empty() {
        run.state()
            .map(|(v, _)| v.iter().map(|s| s.header.stamp.as_nanos()).collect())
            .unwrap_or_default()
    } else {
        run.samples
            .iter()
            .map(|s| s.header.stamp.as_nanos())
            .collect()
    };
    let duration_s = match (stamps.first(), stamps.last()) {
        (Some(a), Some(b)) => Some((b - a) as f64 * 1e-9),
        _ => None,
    };

    let mut s = Summary {
        file: bag.path.display().to_string(),
        complete: bag.is_complete(),
        scenario: meta.and_then(|m| m.get("scenario").cloned()),
        rig: meta
            .and_then(|m| m.get("rig").cloned())
            .or_else(|| run.samples.first().map(|s| s.header.frame_id.clone())),
        namespace: run.ns.clone(),
        duration_s,
        settle_s,
        messages,
        sequence_gaps,
        rcp_sample_sequence_gaps,
        state_source: None,
        max_abs_y_m: None,
        max_abs_y_m_after_settle: None,
        max_abs_theta_deg_after_settle: BTreeMap::new(),
        final_state: None,
        loop_latency_us: None,
        late_commands: None,
        bad_commands: None,
        estimator_rms_error: None,
        swingup: swingup_summary(bag, 2.0, balance_window_s, 0.5)?,
    };

    if let Some((states, topic)) = run.state() {
        s.state_source = Some(topic);
        let settled = |js: &&JointState| run.t(js.header.stamp.as_nanos()) >= settle_s - 1e-9;
        let cart = |js: &JointState| joint(js, "cart").and_then(|i| js.position.get(i).copied());
        s.max_abs_y_m = max_abs(states.iter().filter_map(cart));
        s.max_abs_y_m_after_settle = max_abs(states.iter().filter(settled).filter_map(cart));
        if let Some(first) = states.first() {
            for name in first.name.iter().filter(|n| n.starts_with("theta")) {
                let v = max_abs(states.iter().filter(settled).filter_map(|js| {
                    joint(js, name).and_then(|i| {
                        js.position
                            .get(i)
                            .map(|&p| pendulum_model::wrap_deg(p.to_degrees()))
                    })
                }));
                if let Some(v) = v {
                    s.max_abs_theta_deg_after_settle.insert(name.clone(), v);
                }
            }
        }
        s.final_state = states.last().map(|js| FinalState {
            t_s: run.t(js.header.stamp.as_nanos()),
            names: js.name.clone(),
            positions: js.position.clone(),
            velocities: js.velocity.clone(),
        });
    }

    // The last diagnostics status carrying the loop latency.
    let keys = [
        "loop_latency_p50_us",
        "loop_latency_p99_us",
        "loop_latency_max_us",
        "loop_latency_count",
    ];
    let latest = run
        .diagnostics
        .iter()
        .rev()
        .flat_map(|d| d.status.iter())
        .find(|st| keys.iter().all(|k| st.values.iter().any(|kv| kv.key == *k)));
    if let Some(st) = latest {
        let get = |k: &str| {
            st.values
                .iter()
                .find(|kv| kv.key == k)
                .map(|kv| kv.value.trim().to_string())
        };
        let num = |k: &str| -> Result<f64, BagError> {
            let v = get(k).unwrap_or_default();
            v.parse::<f64>().map_err(|source| BagError::BadDiagnostics {
                key: k.to_string(),
                value: v,
                source,
            })
        };
        s.loop_latency_us = Some(Latency {
            p50: num(keys[0])?,
            p99: num(keys[1])?,
            max: num(keys[2])?,
            count: num(keys[3])? as u64,
        });
        s.late_commands = get("late_commands").and_then(|v| v.parse().ok());
        s.bad_commands = get("bad_commands").and_then(|v| v.parse().ok());
    } else if let Some(st) = run
        .diagnostics
        .iter()
        .rev()
        .flat_map(|d| d.status.iter())
        .find(|st| st.values.iter().any(|kv| kv.key == "late_commands"))
    {
        // No latency measured (no command answered): the counters of the last status
        // that has them.
        let get = |k: &str| {
            st.values
                .iter()
                .find(|kv| kv.key == k)
                .and_then(|kv| kv.value.trim().parse().ok())
        };
        s.late_commands = get("late_commands");
        s.bad_commands = get("bad_commands");
    }

    if let (Some(truth), Some(est)) = (&run.true_state, &run.estimate) {
        if !truth.is_empty() && !est.is_empty() {
            s.estimator_rms_error = Some(rms_error(truth, est));
        }
    }
    Ok(s)
}

/// Per joint RMS error of `est` against `truth`, pairs matched by equal header stamps.
pub fn rms_error(truth: &[JointState], est: &[JointState]) -> BTreeMap<String, RmsError> {
    let by_stamp: BTreeMap<i64, &JointState> = truth
        .iter()
        .map(|t| (t.header.stamp.as_nanos(), t))
        .collect();
    // name → (sum sq position, sum sq velocity, n)
    let mut acc: BTreeMap<String, (f64, f64, usize)> = BTreeMap::new();
    for e in est {
        let Some(t) = by_stamp.get(&e.header.stamp.as_nanos()) else {
            continue;
        };
        for (i, name) in e.name.iter().enumerate() {
            let Some(j) = joint(t, name) else { continue };
            let (Some(pe), Some(pt), Some(ve), Some(vt)) = (
                e.position.get(i),
                t.position.get(j),
                e.velocity.get(i),
                t.velocity.get(j),
            ) else {
                continue;
            };
            let a = acc.entry(name.clone()).or_default();
            a.0 += (pe - pt).powi(2);
            a.1 += (ve - vt).powi(2);
            a.2 += 1;
        }
    }
    acc.into_iter()
        .map(|(name, (p, v, n))| {
            (
                name,
                RmsError {
                    position: (p / n as f64).sqrt(),
                    velocity: (v / n as f64).sqrt(),
                    matched: n,
                },
            )
        })
        .collect()
}

fn opt<T: std::fmt::Display>(v: &Option<T>) -> String {
    v.as_ref().map_or("n/a".to_string(), |v| v.to_string())
}

fn optf(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".to_string(), |v| format!("{v:.digits$}"))
}

/// The summary as text for the terminal.
pub fn to_text(s: &Summary) -> String {
    let mut o = String::new();
    let mut line = |l: String| {
        o.push_str(&l);
        o.push('\n');
    };
    line(format!(
        "{}{}",
        s.file,
        if s.complete { "" } else { " (not finished)" }
    ));
    line(format!(
        "scenario: {}   rig: {}   namespace: {}",
        opt(&s.scenario),
        opt(&s.rig),
        s.namespace
    ));
    line(format!("duration: {} s", optf(s.duration_s, 3)));
    line("messages (sequence gaps):".into());
    for (t, n) in &s.messages {
        line(format!(
            "  {t:<32} {n:>9} ({})",
            s.sequence_gaps.get(t).unwrap_or(&0)
        ));
    }
    line(format!(
        "rcp/sample sequence gaps: {}",
        opt(&s.rcp_sample_sequence_gaps)
    ));
    line(format!("state source: {}", opt(&s.state_source)));
    line(format!(
        "max |y|: {} m (after {} s: {} m)",
        optf(s.max_abs_y_m, 4),
        s.settle_s,
        optf(s.max_abs_y_m_after_settle, 4)
    ));
    for (n, v) in &s.max_abs_theta_deg_after_settle {
        line(format!("max |{n}| after {} s: {v:.3} deg", s.settle_s));
    }
    if let Some(f) = &s.final_state {
        line(format!("final state at {:.3} s:", f.t_s));
        for (i, n) in f.names.iter().enumerate() {
            line(format!(
                "  {n:<8} position {:>12.6}  velocity {:>12.6}",
                f.positions.get(i).copied().unwrap_or(f64::NAN),
                f.velocities.get(i).copied().unwrap_or(f64::NAN)
            ));
        }
    }
    match &s.loop_latency_us {
        Some(l) => line(format!(
            "loop latency: p50 {} us, p99 {} us, max {} us over {}",
            l.p50, l.p99, l.max, l.count
        )),
        None => line("loop latency: n/a".into()),
    }
    line(format!(
        "late commands: {}   bad commands: {}",
        opt(&s.late_commands),
        opt(&s.bad_commands)
    ));
    if let Some(e) = &s.estimator_rms_error {
        line("estimator RMS error (position, velocity; matched):".into());
        for (n, r) in e {
            line(format!(
                "  {n:<8} {:.6}  {:.6}  ({})",
                r.position, r.velocity, r.matched
            ));
        }
    }
    if let Some(w) = &s.swingup {
        line(format!(
            "swing-up: {} (T = {:.3} s, final mode {}, balanced {:.2} s after T){}",
            if w.success { "SUCCESS" } else { "FAILED" },
            w.swing_up_time_s,
            w.final_mode.as_deref().unwrap_or("-"),
            w.balanced_for_s,
            w.failure
                .as_ref()
                .map(|f| format!(": {f}"))
                .unwrap_or_default()
        ));
        line(format!(
            "  max |y| {:.4} m, max |ydot| {:.3} m/s, max |u| {:.2} m/s^2",
            w.max_abs_y_m, w.max_abs_ydot_m_s, w.max_abs_u
        ));
        line(format!(
            "  after T: max |u| {:.2} m/s^2, u RMS {:.3} m/s^2",
            w.max_abs_u_after_t, w.u_rms_after_t
        ));
        for (k, e) in &w.tracking_deg {
            line(format!(
                "  {k}: tracking rms {:.3} deg, max {:.3} deg; max error after T {:.3} deg",
                e.rms,
                e.max,
                w.max_error_after_t_deg.get(k).copied().unwrap_or(f64::NAN)
            ));
        }
    }
    o
}

/// Acceptance limits of a balance run (`pendulum bag summary --check-balance`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BalanceLimits {
    /// Largest |y| allowed after the settling time \[m\].
    pub max_y_m: f64,
    /// Largest |θi| allowed after the settling time \[deg\].
    pub max_theta_deg: f64,
}

impl Default for BalanceLimits {
    /// The balance scenario's: |y| < 5 cm and |θi| < 1° after the settling time.
    fn default() -> Self {
        BalanceLimits {
            max_y_m: 0.05,
            max_theta_deg: 1.0,
        }
    }
}

/// Why a run fails the balance check; empty when it passes: the pendulum stayed within the
/// limits after the settling time, and no recorded topic has a sequence gap.
pub fn balance_failures(s: &Summary, limits: &BalanceLimits) -> Vec<String> {
    let mut f = Vec::new();
    match s.max_abs_y_m_after_settle {
        Some(y) if y < limits.max_y_m => {}
        Some(y) => f.push(format!(
            "max |y| after {} s is {y:.4} m (limit {} m)",
            s.settle_s, limits.max_y_m
        )),
        None => f.push("no cart position after the settling time".into()),
    }
    if s.max_abs_theta_deg_after_settle.is_empty() {
        f.push("no joint angles after the settling time".into());
    }
    for (n, v) in &s.max_abs_theta_deg_after_settle {
        if v.is_nan() || *v >= limits.max_theta_deg {
            f.push(format!(
                "max |{n}| after {} s is {v:.3} deg (limit {} deg)",
                s.settle_s, limits.max_theta_deg
            ));
        }
    }
    for (t, g) in &s.sequence_gaps {
        if *g > 0 {
            f.push(format!("{t}: {g} sequence gap(s)"));
        }
    }
    if let Some(g) = s.rcp_sample_sequence_gaps.filter(|g| *g > 0) {
        f.push(format!("rcp/sample: {g} gap(s) in RcpSample.sequence"));
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_msgs::{Header, Time};

    #[test]
    fn rms_error_matches_by_stamp_and_name() {
        let js = |ns: i64, names: &[&str], p: &[f64]| JointState {
            header: Header {
                stamp: Time::from_nanos(ns),
                frame_id: String::new(),
            },
            name: names.iter().map(|s| s.to_string()).collect(),
            position: p.to_vec(),
            velocity: vec![0.0; p.len()],
            effort: vec![],
        };
        let truth = [
            js(1, &["cart", "theta1"], &[0.0, 0.0]),
            js(2, &["cart", "theta1"], &[0.0, 0.0]),
        ];
        // Other name order; one estimate without a true state at its stamp.
        let est = [
            js(1, &["theta1", "cart"], &[0.3, 0.1]),
            js(2, &["theta1", "cart"], &[0.4, 0.1]),
            js(3, &["theta1", "cart"], &[9.0, 9.0]),
        ];
        let e = rms_error(&truth, &est);
        assert_eq!(e["cart"].matched, 2);
        assert!((e["cart"].position - 0.1).abs() < 1e-12);
        assert!((e["theta1"].position - (0.125f64).sqrt()).abs() < 1e-12);
        assert_eq!(e["theta1"].velocity, 0.0);
    }
}
