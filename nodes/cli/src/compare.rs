//! `pendulum compare`: recorded runs against their plan, or against each other, from MCAP files
//! alone — aligned time series, per-signal RMS, max and time-to-divergence, plots (PNG, SVG)
//! of θ1…θN, y and u planned versus actual (paper 1, Fig. 12–17), and JSON.
//!
//! Time base: plan time τ. A run's τ = 0 is the stamp of its first `controller/status` in a
//! tracking mode (`two-dof` or `feedforward`) with plan time 0; a run without controller
//! status starts at its first sample. The reference is `--plan FILE`, else the `/<ns>/plan`
//! recorded in the first bag, else the first run (the others are compared with it).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use pendulum_controller::two_dof::Reference;
use pendulum_msgs::{ControllerStatus, JointState, Plan};
use pendulum_plot::{Figure, Panel, Series, Style};
use pendulum_recorder::read_bag;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics::RigTopics;
use serde::Serialize;

use crate::bag::plot::control_scale;
use crate::bag::summary::{joint, Run};
use crate::CliError;

/// Recorded runs against their plan, or against each other: errors, departure, plots.
///
/// The reference is --plan, else the plan recorded in the first bag, else the first run (the others
/// are compared with it); everything comes from the MCAP files. Prints per-signal RMS and max error
/// and the time the run departed (|error| above the threshold); writes PREFIX.json, PREFIX.png and
/// PREFIX.svg (theta1..N, y and u, planned versus actual). Time base: plan time, 0 at the
/// controller's first tracking status.
#[derive(clap::Args, Debug, Clone)]
pub struct CompareArgs {
    /// Recordings (MCAP) of the runs.
    #[arg(value_name = "RUN.mcap", required = true)]
    pub runs: Vec<String>,
    /// The reference plan file (JSON, from `pendulum plan --out`).
    #[arg(long, value_name = "PLAN.json")]
    pub plan: Option<String>,
    /// Prefix of the written files (default: next to the first bag, RUN.compare).
    #[arg(long, value_name = "PREFIX")]
    pub out: Option<String>,
    /// An angle has departed when its error exceeds this [deg], > 0.
    #[arg(long, value_name = "D", default_value_t = 10.0, value_parser = parse::positive)]
    pub threshold_deg: f64,
    /// The cart has departed when its position error exceeds this [m], > 0.
    #[arg(long, value_name = "M", default_value_t = 0.05, value_parser = parse::positive)]
    pub threshold_m: f64,
}

/// One signal of one run: time [s] and value (angles in degrees, y in m, u in m/s²).
#[derive(Debug, Clone, Default)]
struct Signal {
    t: Vec<f64>,
    v: Vec<f64>,
}

impl Signal {
    /// Linear interpolation at `t`, `None` outside the samples.
    fn at(&self, t: f64) -> Option<f64> {
        let i = self.t.partition_point(|&x| x <= t);
        if i == 0 || i >= self.t.len() {
            return (i > 0 && (t - self.t[i - 1]).abs() < 1e-9).then(|| self.v[i - 1]);
        }
        let (t0, t1) = (self.t[i - 1], self.t[i]);
        let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        Some(self.v[i - 1] + w * (self.v[i] - self.v[i - 1]))
    }
}

/// Errors of one signal against the reference.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SignalError {
    /// RMS error over the common time span.
    pub rms: f64,
    /// Largest |error|.
    pub max: f64,
    /// First time |error| exceeded the threshold [s], if it did.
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

/// The whole comparison (`PREFIX.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// What the runs were compared with.
    pub reference: String,
    /// Plan duration T [s], if the reference is a plan.
    pub plan_duration_s: Option<f64>,
    /// Units: angles deg, y m, u m/s².
    pub units: BTreeMap<String, String>,
    /// Thresholds of the departure time.
    pub thresholds: BTreeMap<String, f64>,
    /// One entry per run.
    pub runs: Vec<RunComparison>,
}

/// The signals of a run on plan time.
struct RunSignals {
    /// (plan time, controller mode) of every controller status.
    modes: Vec<(f64, String)>,
    file: String,
    scenario: Option<String>,
    signals: BTreeMap<String, Signal>,
    plan: Option<Plan>,
}

fn load_run(path: &str) -> anyhow::Result<RunSignals> {
    let bag = read_bag(Path::new(path))?;
    run_signals(&bag, path)
}

fn run_signals(bag: &pendulum_recorder::Bag, path: &str) -> anyhow::Result<RunSignals> {
    let run = Run::load(bag, None)?;
    let topics = RigTopics::new(&run.ns);
    let status: Vec<ControllerStatus> = if bag.has_topic(&topics.controller_status()) {
        bag.messages::<ControllerStatus>(&topics.controller_status())?
            .into_iter()
            .map(|(_, m)| m)
            .collect()
    } else {
        vec![]
    };
    let plan = if bag.has_topic(&topics.plan()) {
        bag.messages::<Plan>(&topics.plan())?
            .into_iter()
            .map(|(_, m)| m)
            .next_back()
    } else {
        None
    };
    let t0 = status
        .iter()
        .find(|s| (s.mode == "two-dof" || s.mode == "feedforward") && s.plan_time == 0.0)
        .map(|s| s.header.stamp.as_nanos())
        .or(run.t0_ns)
        .ok_or_else(|| anyhow::anyhow!("{path}: no samples, states or controller status"))?;
    let t = |ns: i64| (ns - t0) as f64 * 1e-9;
    let states: &[JointState] = run
        .state()
        .map(|(v, _)| v)
        .ok_or_else(|| anyhow::anyhow!("{path}: no joint states recorded"))?;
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
        file: path.to_string(),
        scenario: bag
            .metadata(pendulum_recorder::RUN_METADATA)
            .and_then(|m| m.get("scenario").cloned()),
        signals,
        plan,
    })
}

fn plan_signals(plan: &Plan) -> anyhow::Result<BTreeMap<String, Signal>> {
    let r = Reference::from_plan(plan, None)?;
    let n = (plan.state_dim as usize - 3) / 2;
    let mut out = BTreeMap::new();
    // Fine, uniform grid (1 ms) of the plan as the controller reads it.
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

fn compare_signal(key: &str, run: &Signal, reference: &Signal, threshold: f64) -> SignalError {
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

/// Runs `pendulum compare`.
pub fn run(a: &CompareArgs) -> Result<(), CliError> {
    let (plan_path, out) = (&a.plan, a.out.clone());
    let (th_deg, th_m) = (a.threshold_deg, a.threshold_m);
    let files = &a.runs;
    let runs: Vec<RunSignals> = files
        .iter()
        .map(|f| load_run(f))
        .collect::<anyhow::Result<_>>()?;
    let (reference, ref_name, plan_t) = match (&plan_path, &runs[0].plan) {
        (Some(p), _) => {
            let (_, plan) = crate::sweep::load_plan(p)?;
            (
                plan_signals(&plan)?,
                format!("plan {p}"),
                Some(plan.duration),
            )
        }
        (None, Some(plan)) => (
            plan_signals(plan)?,
            format!("plan recorded in {}", runs[0].file),
            Some(plan.duration),
        ),
        (None, None) => (
            runs[0].signals.clone(),
            format!("run {}", runs[0].file),
            None,
        ),
    };
    let mut thresholds = BTreeMap::new();
    let mut units = BTreeMap::new();
    for k in reference.keys() {
        let (th, unit) = match k.as_str() {
            "y" => (th_m, "m"),
            "u" => (f64::INFINITY, "m/s^2"),
            _ => (th_deg, "deg"),
        };
        thresholds.insert(k.clone(), th);
        units.insert(k.clone(), unit.to_string());
    }
    let mut cmp = Comparison {
        reference: ref_name,
        plan_duration_s: plan_t,
        units,
        thresholds: thresholds
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(k, v)| (k.clone(), *v))
            .collect(),
        runs: vec![],
    };
    for r in &runs {
        let mut signals = BTreeMap::new();
        for (k, refsig) in &reference {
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

    // Table.
    println!("reference: {}", cmp.reference);
    for rc in &cmp.runs {
        println!("{} ({})", rc.file, rc.scenario.as_deref().unwrap_or("-"));
        println!(
            "  {:<8} {:>10} {:>10} {:>12}",
            "signal", "rms", "max", "departed [s]"
        );
        for (k, e) in &rc.signals {
            println!(
                "  {:<8} {:>10.4} {:>10.4} {:>12}  {}",
                k,
                e.rms,
                e.max,
                e.departed_at_s.map_or("-".into(), |t| format!("{t:.3}")),
                cmp.units.get(k).map(String::as_str).unwrap_or("")
            );
        }
    }

    // Figure: one panel per signal, reference dashed black, runs solid.
    let keys: Vec<&String> = {
        let mut k: Vec<&String> = reference
            .keys()
            .filter(|k| k.starts_with("theta"))
            .collect();
        k.extend(reference.keys().filter(|k| *k == "y"));
        k.extend(reference.keys().filter(|k| *k == "u"));
        k
    };
    let mut fig = Figure::new(
        format!("{} vs {}", files.join(", "), cmp.reference),
        1400,
        260 * keys.len() as u32 + 120,
    );
    for k in keys {
        let unit = cmp.units.get(k).cloned().unwrap_or_default();
        let mut panel = Panel::new(k.clone(), unit);
        let rs = &reference[k];
        panel = panel.with_series(Series::new(
            "reference",
            rs.t.clone(),
            rs.v.clone(),
            Style::solid(pendulum_plot::Rgb::BLACK).into_dashed(),
        ));
        for (i, r) in runs.iter().enumerate() {
            if let Some(s) = r.signals.get(k) {
                let label = Path::new(&r.file)
                    .file_stem()
                    .map_or(r.file.clone(), |s| s.to_string_lossy().into_owned());
                panel = panel.with_series(Series::new(
                    label,
                    s.t.clone(),
                    s.v.clone(),
                    Style::palette(i),
                ));
            }
        }
        fig = fig.with_panel(panel);
    }
    let prefix = out.unwrap_or_else(|| {
        let p = Path::new(&files[0]);
        p.with_file_name(format!(
            "{}.compare",
            p.file_stem().map_or("run".into(), |s| s.to_string_lossy())
        ))
        .display()
        .to_string()
    });
    let json = format!("{prefix}.json");
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&cmp).context("JSON")? + "\n",
    )
    .with_context(|| format!("writing {json}"))?;
    fig.save_png(Path::new(&format!("{prefix}.png")))
        .with_context(|| format!("writing {prefix}.png"))?;
    fig.save_svg(Path::new(&format!("{prefix}.svg")))
        .with_context(|| format!("writing {prefix}.svg"))?;
    println!("wrote {json}, {prefix}.png, {prefix}.svg");
    Ok(())
}

/// The swing-up figures of a recording with a plan and controller status (the summary's
/// `swingup` section).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SwingupSummary {
    /// Balanced: the controller reached `balance` and never left it, every link stayed within
    /// `tolerance_deg` of the target over the window [T, T + `balance_window_s`] (the run must
    /// last that long; what comes after the window, e.g. once the controller has exited, is not
    /// judged), and the cart stayed inside ±`rail_m`.
    pub success: bool,
    /// Why not, when it failed.
    pub failure: Option<String>,
    /// Mode the controller ended in.
    pub final_mode: Option<String>,
    /// Plan duration T [s] (the swing-up time).
    pub swing_up_time_s: f64,
    /// Time balanced after T [s].
    pub balanced_for_s: f64,
    /// Largest |θi − target| over [T, T + window] [deg], per link.
    pub max_error_after_t_deg: BTreeMap<String, f64>,
    /// Largest |y| [m], |ẏ| [m/s], |u| [m/s²] over the run.
    pub max_abs_y_m: f64,
    /// Largest |ẏ| [m/s].
    pub max_abs_ydot_m_s: f64,
    /// Largest |u| [m/s²].
    pub max_abs_u: f64,
    /// Largest |u| over [T, T + window] [m/s²] (0 without samples there).
    pub max_abs_u_after_t: f64,
    /// RMS of u over [T, T + window] [m/s²] (0 without samples there).
    pub u_rms_after_t: f64,
    /// Tracking error against the plan during [0, T] [deg], per link.
    pub tracking_deg: BTreeMap<String, SignalError>,
}

/// The swing-up section of `bag`'s summary, `None` without a recorded plan and status.
pub fn swingup_summary(
    bag: &pendulum_recorder::Bag,
    tolerance_deg: f64,
    balance_window_s: f64,
    rail_m: f64,
) -> anyhow::Result<Option<SwingupSummary>> {
    let r = run_signals(bag, &bag.path.display().to_string())?;
    let (Some(plan), false) = (&r.plan, r.modes.is_empty()) else {
        return Ok(None);
    };
    let reference = plan_signals(plan)?;
    let t_plan = plan.duration;
    let target = Reference::from_plan(plan, None)?.target().to_vec();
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
