//! The rotary (Furuta) pendulum's recorded run ([`RunSeries`], from
//! `/<ns>/sim/true_state` and `/<ns>/deadbeat/signals`) and its figures of merit
//! ([`metrics`]) of a scenario (swing-up, catch, arm set-point step, disturbance impulse),
//! for `pendulum-deadbeat-report`.
//!
//! Time base: seconds from the stamp of the first true state. Angles \[rad\]: the arm θ as
//! recorded, the pendulum α from upright, wrapped into (−π, π]; voltage \[V\].

use std::path::Path;

use pendulum_model::wrap_pi;
use pendulum_msgs::JointState;
use pendulum_runtime::topics::RigTopics;
use serde::Serialize;

use crate::read::{read_bag, Bag};
use crate::BagError;

/// The recorded series of a rotary run (times \[s\] from the stamp of the first true state).
#[derive(Debug, Clone, Default)]
pub struct RunSeries {
    /// Times of the plant state samples \[s\].
    pub t: Vec<f64>,
    /// Arm angle θ \[rad\].
    pub arm: Vec<f64>,
    /// Pendulum angle α wrapped to (−π, π] \[rad\].
    pub alpha: Vec<f64>,
    /// Times of the controller signals \[s\].
    pub ts: Vec<f64>,
    /// Commanded motor voltage \[V\].
    pub voltage: Vec<f64>,
    /// Controller mode code (0 swing-up, 1 episode, 2 hold, 3 LQ).
    pub mode: Vec<f64>,
    /// Arm set-point \[rad\].
    pub setpoint: Vec<f64>,
}

impl RunSeries {
    /// Reads the recording at `path` and takes the series of rig namespace `ns`
    /// ([`RunSeries::from_bag`]).
    pub fn read(path: &Path, ns: &str) -> Result<RunSeries, BagError> {
        RunSeries::from_bag(&read_bag(path)?, ns)
    }

    /// The series of rig namespace `ns` in `bag`: the plant state from `/<ns>/sim/true_state`
    /// (joint states with two positions, arm and pendulum), the controller signals from
    /// `/<ns>/deadbeat/signals` (at least six positions: `voltage`, …, `arm_setpoint` at 3,
    /// `mode` at 5), each sorted by stamp. Errors if a topic is missing or either series is
    /// empty.
    pub fn from_bag(bag: &Bag, ns: &str) -> Result<RunSeries, BagError> {
        let topics = RigTopics::new(ns);
        let truth = bag.messages::<JointState>(&topics.true_state())?;
        let signals = bag.messages::<JointState>(&topics.deadbeat_signals())?;
        let t0 = truth
            .first()
            .map(|(_, j)| j.header.stamp.as_secs_f64())
            .ok_or(BagError::NoTrueState)?;
        let mut r = RunSeries::default();
        for (_, j) in &truth {
            if j.position.len() == 2 {
                r.t.push(j.header.stamp.as_secs_f64() - t0);
                r.arm.push(j.position[0]);
                r.alpha.push(wrap_pi(j.position[1]));
            }
        }
        for (_, j) in &signals {
            if j.position.len() >= 6 {
                r.ts.push(j.header.stamp.as_secs_f64() - t0);
                r.voltage.push(j.position[0]);
                r.setpoint.push(j.position[3]);
                r.mode.push(j.position[5]);
            }
        }
        // Messages are in receive order; the analysis wants time order.
        let mut idx: Vec<usize> = (0..r.t.len()).collect();
        idx.sort_by(|&a, &b| r.t[a].total_cmp(&r.t[b]));
        r.t = idx.iter().map(|&i| r.t[i]).collect();
        r.arm = idx.iter().map(|&i| r.arm[i]).collect();
        r.alpha = idx.iter().map(|&i| r.alpha[i]).collect();
        let mut idx: Vec<usize> = (0..r.ts.len()).collect();
        idx.sort_by(|&a, &b| r.ts[a].total_cmp(&r.ts[b]));
        r.ts = idx.iter().map(|&i| r.ts[i]).collect();
        r.voltage = idx.iter().map(|&i| r.voltage[i]).collect();
        r.setpoint = idx.iter().map(|&i| r.setpoint[i]).collect();
        r.mode = idx.iter().map(|&i| r.mode[i]).collect();
        if r.t.is_empty() || r.ts.is_empty() {
            return Err(BagError::NoData {
                file: bag.path.display().to_string(),
                what: "empty recording",
            });
        }
        Ok(r)
    }
}

/// What happened when (from the scenario).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Events {
    /// Set-point step time \[s\] and its new value \[rad\].
    pub step: Option<(f64, f64)>,
    /// Disturbance impulse time \[s\].
    pub impulse: Option<f64>,
    /// Deadbeat N·T \[s\] (the settling time it promises).
    pub settle_promise_s: f64,
}

/// Figures of merit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// First time the controller left swing-up \[s\].
    pub catch_s: Option<f64>,
    /// Returns to swing-up after the catch.
    pub falls: usize,
    /// Largest |V| \[V\].
    pub max_voltage_v: f64,
    /// Step: time from the step until |θ − r| stays within 2 % of the step \[s\].
    pub step_settle_s: Option<f64>,
    /// Step: overshoot beyond the new set-point \[rad\].
    pub step_overshoot_rad: Option<f64>,
    /// Step: |θ − r| averaged over the last 0.5 s before the next event (or the end) \[rad\].
    pub step_final_error_rad: Option<f64>,
    /// Impulse: largest |α| after it \[rad\].
    pub impulse_peak_alpha_rad: Option<f64>,
    /// Impulse: time until |α| and |θ − r| stay within 3 % of that peak \[s\].
    pub impulse_settle_s: Option<f64>,
    /// Impulse: max(|α|, |θ − r|) over every plant sample from impulse +
    /// promise + one period to the end \[rad\] (between deadbeat samples too).
    pub impulse_residual_rad: Option<f64>,
    /// Held: max |α| over the last second \[rad\].
    pub final_alpha_rad: f64,
}

fn value_at(t: &[f64], v: &[f64], at: f64) -> Option<f64> {
    let i = t.partition_point(|&x| x <= at);
    if i == 0 {
        None
    } else {
        v.get(i - 1).copied()
    }
}

/// Computes [`Metrics`] (NaN-free; missing data gives `None`).
pub fn metrics(r: &RunSeries, ev: &Events) -> Metrics {
    let catch_idx = r.mode.iter().position(|&m| m != 0.0);
    let catch_s = catch_idx.map(|i| r.ts[i]);
    let falls = match catch_idx {
        None => 0,
        Some(i) => r.mode[i..]
            .windows(2)
            .filter(|w| w[0] != 0.0 && w[1] == 0.0)
            .count(),
    };
    let max_voltage_v = r.voltage.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let end = r.t.last().copied().unwrap_or(0.0);
    let sp = |t: f64| value_at(&r.ts, &r.setpoint, t).unwrap_or(0.0);
    let idx_from = |t0: f64| r.t.partition_point(|&x| x < t0);
    let (mut step_settle_s, mut step_overshoot_rad, mut step_final_error_rad) = (None, None, None);
    if let Some((ts, to)) = ev.step {
        let next = ev.impulse.filter(|&ti| ti > ts).unwrap_or(end);
        let before = sp(ts - 1e-6);
        let size = (to - before).abs().max(1e-9);
        let k0 = idx_from(ts);
        let k1 = idx_from(next);
        if k1 > k0 {
            let last_out = (k0..k1)
                .rev()
                .find(|&k| (r.arm[k] - to).abs() > 0.02 * size)
                .map_or(k0, |k| k + 1);
            step_settle_s = (last_out < k1).then(|| r.t[last_out.min(k1 - 1)] - ts);
            let sign = (to - before).signum();
            step_overshoot_rad = Some(
                r.arm[k0..k1]
                    .iter()
                    .map(|a| sign * (a - to))
                    .fold(0.0f64, f64::max),
            );
            let kf = idx_from(next - 0.5).max(k0);
            let n = (k1 - kf).max(1) as f64;
            step_final_error_rad =
                Some(r.arm[kf..k1].iter().map(|a| (a - to).abs()).sum::<f64>() / n);
        }
    }
    let (mut peak, mut settle, mut resid) = (None, None, None);
    if let Some(ti) = ev.impulse {
        let k0 = idx_from(ti);
        let k1 = r.t.len();
        if k1 > k0 {
            let p = r.alpha[k0..].iter().fold(0.0f64, |m, a| m.max(a.abs()));
            peak = Some(p);
            let err = |k: usize| r.alpha[k].abs().max((r.arm[k] - sp(r.t[k])).abs());
            let last_out = (k0..k1).rev().find(|&k| err(k) > 0.03 * p);
            settle = last_out.map(|k| r.t[k] - ti);
            let kr = idx_from(ti + ev.settle_promise_s + 0.05);
            if kr < k1 {
                resid = Some((kr..k1).map(err).fold(0.0f64, f64::max));
            }
        }
    }
    let kl = idx_from(end - 1.0);
    let final_alpha_rad = r.alpha[kl.min(r.alpha.len())..]
        .iter()
        .fold(0.0f64, |m, a| m.max(a.abs()));
    Metrics {
        catch_s,
        falls,
        max_voltage_v,
        step_settle_s,
        step_overshoot_rad,
        step_final_error_rad,
        impulse_peak_alpha_rad: peak,
        impulse_settle_s: settle,
        impulse_residual_rad: resid,
        final_alpha_rad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic run with known answers: caught at 1 s, a step to 0.5 at 2 s
    /// reached with a first-order lag of 0.1 s, an impulse at 5 s decaying
    /// with 0.1 s.
    #[test]
    fn metrics_of_a_synthetic_run() {
        let t: Vec<f64> = (0..7000).map(|k| k as f64 * 1e-3).collect();
        let arm: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 2.0 {
                    0.0
                } else {
                    0.5 * (1.0 - (-(t - 2.0) / 0.1).exp())
                }
            })
            .collect();
        let alpha: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 5.0 {
                    0.0
                } else {
                    0.1 * (-(t - 5.0) / 0.1).exp()
                }
            })
            .collect();
        let mode: Vec<f64> = t.iter().map(|&t| if t < 1.0 { 0.0 } else { 2.0 }).collect();
        let setpoint: Vec<f64> = t.iter().map(|&t| if t < 2.0 { 0.0 } else { 0.5 }).collect();
        let r = RunSeries {
            ts: t.clone(),
            voltage: vec![1.0; t.len()],
            t,
            arm,
            alpha,
            mode,
            setpoint,
        };
        let m = metrics(
            &r,
            &Events {
                step: Some((2.0, 0.5)),
                impulse: Some(5.0),
                settle_promise_s: 0.8,
            },
        );
        assert!((m.catch_s.unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(m.falls, 0);
        // 2 % band of a first-order lag: 0.1·ln 50 = 0.391 s.
        assert!(
            (m.step_settle_s.unwrap() - 0.391).abs() < 2e-3,
            "{:?}",
            m.step_settle_s
        );
        assert!(m.step_overshoot_rad.unwrap() < 1e-12);
        // 3 % of the peak: 0.1·ln(1/0.03) = 0.351 s.
        assert!((m.impulse_settle_s.unwrap() - 0.351).abs() < 2e-3);
        assert!((m.impulse_peak_alpha_rad.unwrap() - 0.1).abs() < 1e-12);
        let want = 0.1 * (-0.85f64 / 0.1).exp();
        assert!((m.impulse_residual_rad.unwrap() - want).abs() < 1e-5);
    }
}
