//! Recorded runs against their plan, or against each other: per-signal RMS, max and
//! time-to-departure ([`compare()`]), and the swing-up figures of one recording against its
//! recorded plan ([`swingup_summary`]).
//!
//! Time base: plan time τ \[s\] ([`crate::signals`]). The reference ([`Reference::choose`]) is
//! a given plan, else the `/<ns>/plan` recorded in the first run, else the first run (the
//! others are compared with it). Errors are in the signal's unit: angles \[deg\], y \[m\], u
//! \[m/s²\]; angle errors are wrapped into (−180°, 180°].

use std::collections::BTreeMap;

use pendulum_controller::two_dof;
use pendulum_msgs::Plan;
use serde::Serialize;

use crate::read::Bag;
use crate::signals::{plan_signals, RunSignals, Signal};
use crate::BagError;

/// Errors of one signal against the reference.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SignalError {
    /// RMS error over the common time span (NaN without samples there).
    pub rms: f64,
    /// Largest |error|.
    pub max: f64,
    /// First time |error| exceeded the threshold \[s\], if it did.
    pub departed_at_s: Option<f64>,
    /// Samples compared.
    pub samples: usize,
}

/// One run's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct RunComparison {
    /// The bag.
    pub file: String,
    /// Scenario of its `run` metadata.
    pub scenario: Option<String>,
    /// Per signal (`y`, `theta1`…, `u`): error against the reference, in the signal's unit.
    pub signals: BTreeMap<String, SignalError>,
}

/// The whole comparison (`pendulum compare`'s `PREFIX.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// What the runs were compared with.
    pub reference: String,
    /// Plan duration T \[s\], if the reference is a plan.
    pub plan_duration_s: Option<f64>,
    /// Units: angles deg, y m, u m/s².
    pub units: BTreeMap<String, String>,
    /// Thresholds of the departure time (angles \[deg\], y \[m\]; u has none).
    pub thresholds: BTreeMap<String, f64>,
    /// One entry per run.
    pub runs: Vec<RunComparison>,
}

/// What runs are compared with: a plan's signals or a run's.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Its description, e.g. `plan FILE`, `plan recorded in RUN`, `run RUN`.
    pub name: String,
    /// Plan duration T \[s\], if it is a plan.
    pub plan_duration_s: Option<f64>,
    /// Its signals by key ([`crate::signals`]).
    pub signals: BTreeMap<String, Signal>,
}

impl Reference {
    /// The signals of `plan` ([`plan_signals`]), described as `name`.
    pub fn from_plan(plan: &Plan, name: String) -> Result<Reference, BagError> {
        Ok(Reference {
            name,
            plan_duration_s: Some(plan.duration),
            signals: plan_signals(plan)?,
        })
    }

    /// The signals of a recorded run.
    pub fn from_run(run: &RunSignals) -> Reference {
        Reference {
            name: format!("run {}", run.file),
            plan_duration_s: None,
            signals: run.signals.clone(),
        }
    }

    /// The reference of `runs`: `plan` (its file name and the plan) if given, else the plan
    /// recorded in the first run, else the first run.
    pub fn choose(plan: Option<(&str, &Plan)>, runs: &[RunSignals]) -> Result<Reference, BagError> {
        match (plan, runs.first()) {
            (Some((file, plan)), _) => Reference::from_plan(plan, format!("plan {file}")),
            (None, Some(first)) => match &first.plan {
                Some(plan) => {
                    Reference::from_plan(plan, format!("plan recorded in {}", first.file))
                }
                None => Ok(Reference::from_run(first)),
            },
            (None, None) => Err(BagError::NoRuns),
        }
    }
}

/// Errors of `run` against `reference` (signal `key`: a `theta..` error is wrapped into
/// (−180°, 180°]) at the run's samples within the reference's time span, the reference
/// interpolated linearly; departed at the first |error| above `threshold`.
pub fn compare_signal(key: &str, run: &Signal, reference: &Signal, threshold: f64) -> SignalError {
    let (mut sum, mut max, mut n, mut departed) = (0.0, 0.0f64, 0usize, None);
    let (lo, hi) = (
        reference.t.first().copied().unwrap_or(0.0),
        reference.t.last().copied().unwrap_or(0.0),
    );
    for (&t, &v) in run.t.iter().zip(&run.v) {
        if t < lo || t > hi {
            continue;
        }
        let Some(r) = reference.at(t) else { continue };
        let mut e = v - r;
        if key.starts_with("theta") {
            e = pendulum_model::wrap_deg(e);
        }
        sum += e * e;
        max = max.max(e.abs());
        n += 1;
        if departed.is_none() && e.abs() > threshold {
            departed = Some(t);
        }
    }
    SignalError {
        rms: if n > 0 {
            (sum / n as f64).sqrt()
        } else {
            f64::NAN
        },
        max,
        departed_at_s: departed,
        samples: n,
    }
}

/// Every signal of every run that the reference has, against it. An angle has departed when
/// its error exceeds `threshold_deg` \[deg\], the cart when its position error exceeds
/// `threshold_m` \[m\]; u never departs.
pub fn compare(
    runs: &[RunSignals],
    reference: &Reference,
    threshold_deg: f64,
    threshold_m: f64,
) -> Comparison {
    let mut thresholds = BTreeMap::new();
    let mut units = BTreeMap::new();
    for k in reference.signals.keys() {
        let (th, unit) = match k.as_str() {
            "y" => (threshold_m, "m"),
            "u" => (f64::INFINITY, "m/s^2"),
            _ => (threshold_deg, "deg"),
        };
        thresholds.insert(k.clone(), th);
        units.insert(k.clone(), unit.to_string());
    }
    let mut cmp = Comparison {
        reference: reference.name.clone(),
        plan_duration_s: reference.plan_duration_s,
        units,
        thresholds: thresholds
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(k, v)| (k.clone(), *v))
            .collect(),
        runs: vec![],
    };
    for r in runs {
        let mut signals = BTreeMap::new();
        for (k, refsig) in &reference.signals {
            if let Some(s) = r.signals.get(k) {
                signals.insert(k.clone(), compare_signal(k, s, refsig, thresholds[k]));
            }
        }
        cmp.runs.push(RunComparison {
            file: r.file.clone(),
            scenario: r.scenario.clone(),
            signals,
        });
    }
    cmp
}

/// The swing-up figures of a recording with a plan and controller status (the summary's
/// `swingup` section).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SwingupSummary {
    /// Balanced: the controller reached `balance` and never left it, every link stayed within
    /// `tolerance_deg` of the target over the window \[T, T + `balance_window_s`\] (the run must
    /// last that long; what comes after the window, e.g. once the controller has exited, is not
    /// judged), and the cart stayed inside ±`rail_m`.
    pub success: bool,
    /// Why not, when it failed.
    pub failure: Option<String>,
    /// Mode the controller ended in.
    pub final_mode: Option<String>,
    /// Plan duration T \[s\] (the swing-up time).
    pub swing_up_time_s: f64,
    /// Time balanced after T \[s\].
    pub balanced_for_s: f64,
    /// Largest |θi − target| over \[T, T + window\] \[deg\], per link.
    pub max_error_after_t_deg: BTreeMap<String, f64>,
    /// Largest |y| \[m\], |ẏ| \[m/s\], |u| \[m/s²\] over the run.
    pub max_abs_y_m: f64,
    /// Largest |ẏ| \[m/s\].
    pub max_abs_ydot_m_s: f64,
    /// Largest |u| \[m/s²\].
    pub max_abs_u: f64,
    /// Largest |u| over \[T, T + window\] \[m/s²\] (0 without samples there).
    pub max_abs_u_after_t: f64,
    /// RMS of u over \[T, T + window\] \[m/s²\] (0 without samples there).
    pub u_rms_after_t: f64,
    /// Tracking error against the plan during \[0, T\] \[deg\], per link.
    pub tracking_deg: BTreeMap<String, SignalError>,
}

/// The swing-up section of `bag`'s summary, `None` without a recorded plan and status:
/// within `tolerance_deg` \[deg\] of the target over `balance_window_s` \[s\] after T, the cart
/// inside ±`rail_m` \[m\].
pub fn swingup_summary(
    bag: &Bag,
    tolerance_deg: f64,
    balance_window_s: f64,
    rail_m: f64,
) -> Result<Option<SwingupSummary>, BagError> {
    let r = RunSignals::from_bag(bag, &bag.path.display().to_string())?;
    let (Some(plan), false) = (&r.plan, r.modes.is_empty()) else {
        return Ok(None);
    };
    let reference = plan_signals(plan)?;
    let t_plan = plan.duration;
    let target = two_dof::Reference::from_plan(plan, None)?.target().to_vec();
    let mut tracking = BTreeMap::new();
    let mut after = BTreeMap::new();
    let mut end_t = 0.0f64;
    for (k, s) in r.signals.iter().filter(|(k, _)| k.starts_with("theta")) {
        let i: usize = k["theta".len()..].parse().unwrap_or(0);
        tracking.insert(
            k.clone(),
            compare_signal(k, s, &reference[k], f64::INFINITY),
        );
        let tgt = target.get(i).copied().unwrap_or(0.0).to_degrees();
        let m =
            s.t.iter()
                .zip(&s.v)
                .filter(|(t, _)| **t >= t_plan && **t <= t_plan + balance_window_s)
                .map(|(_, v)| pendulum_model::wrap_deg(v - tgt).abs())
                .fold(0.0, f64::max);
        after.insert(k.clone(), m);
        end_t = end_t.max(s.t.last().copied().unwrap_or(0.0));
    }
    let max_abs = |k: &str| {
        r.signals
            .get(k)
            .map_or(0.0, |s| s.v.iter().fold(0.0f64, |m, v| m.max(v.abs())))
    };
    let u_after: Vec<f64> = r.signals.get("u").map_or_else(Vec::new, |s| {
        s.t.iter()
            .zip(&s.v)
            .filter(|(t, _)| **t >= t_plan && **t <= t_plan + balance_window_s)
            .map(|(_, v)| *v)
            .collect()
    });
    let max_abs_u_after_t = u_after.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let u_rms_after_t =
        (u_after.iter().fold(0.0, |s, v| s + v * v) / u_after.len().max(1) as f64).sqrt();
    let final_mode = r.modes.last().map(|(_, m)| m.clone());
    let reached = r.modes.iter().position(|(_, m)| m == "balance");
    let left = reached.and_then(|i| {
        r.modes[i..]
            .iter()
            .find(|(t, m)| m != "balance" && *t <= t_plan + balance_window_s)
    });
    let balanced_for = (end_t - t_plan).max(0.0);
    let max_y = max_abs("y");
    let failure = if reached.is_none() {
        Some(format!(
            "never reached balance (final mode {})",
            final_mode.as_deref().unwrap_or("-")
        ))
    } else if let Some((t, m)) = left {
        Some(format!("left balance for {m} at {t:.3} s"))
    } else if balanced_for + 1e-3 < balance_window_s {
        Some(format!(
            "balanced for {balanced_for:.2} s only (window {balance_window_s} s)"
        ))
    } else if let Some((k, e)) = after.iter().find(|(_, e)| **e >= tolerance_deg) {
        Some(format!(
            "{k} was {e:.2} deg from the target after T (tolerance {tolerance_deg})"
        ))
    } else if max_y > rail_m {
        Some(format!("the cart reached {max_y:.3} m (rail ±{rail_m} m)"))
    } else {
        None
    };
    Ok(Some(SwingupSummary {
        success: failure.is_none(),
        failure,
        final_mode,
        swing_up_time_s: t_plan,
        balanced_for_s: balanced_for,
        max_error_after_t_deg: after,
        max_abs_y_m: max_y,
        max_abs_ydot_m_s: max_abs("ydot"),
        max_abs_u: max_abs("u"),
        max_abs_u_after_t,
        u_rms_after_t,
        tracking_deg: tracking,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(t: &[f64], v: &[f64]) -> Signal {
        Signal {
            t: t.to_vec(),
            v: v.to_vec(),
        }
    }

    #[test]
    fn angle_errors_wrap_and_the_departure_is_the_first_above_the_threshold() {
        let reference = signal(&[0.0, 3.0], &[0.0, 0.0]);
        // 359 deg is 1 deg off 0 deg; the sample at 4 s is outside the reference.
        let run = signal(&[0.0, 1.0, 2.0, 4.0], &[359.0, 5.0, -20.0, 90.0]);
        let e = compare_signal("theta1", &run, &reference, 4.0);
        assert_eq!(e.samples, 3);
        assert!((e.max - 20.0).abs() < 1e-9);
        assert_eq!(e.departed_at_s, Some(1.0));
        let want = ((1.0 + 25.0 + 400.0) / 3.0f64).sqrt();
        assert!((e.rms - want).abs() < 1e-9, "{}", e.rms);
        // Not an angle: no wrap.
        assert!((compare_signal("y", &run, &reference, 1e9).max - 359.0).abs() < 1e-9);
        // No common span.
        assert!(
            compare_signal("u", &signal(&[5.0], &[1.0]), &reference, 1.0)
                .rms
                .is_nan()
        );
    }

    #[test]
    fn the_reference_is_the_plan_given_else_the_first_run() {
        let run = |file: &str| RunSignals {
            modes: vec![],
            file: file.into(),
            scenario: None,
            signals: BTreeMap::from([("y".to_string(), signal(&[0.0, 1.0], &[0.0, 0.1]))]),
            plan: None,
        };
        let runs = [run("a.mcap"), run("b.mcap")];
        let r = Reference::choose(None, &runs).unwrap();
        assert_eq!(r.name, "run a.mcap");
        assert_eq!(r.plan_duration_s, None);
        let cmp = compare(&runs, &r, 10.0, 0.05);
        assert_eq!(cmp.runs.len(), 2);
        assert_eq!(cmp.runs[1].signals["y"].max, 0.0);
        assert_eq!(cmp.units["y"], "m");
        assert_eq!(cmp.thresholds["y"], 0.05);
        assert!(matches!(
            Reference::choose(None, &[]),
            Err(BagError::NoRuns)
        ));
    }
}
