//! The `pendulum-deadbeat-report` command line: figures of merit and a plot of a recorded rotary-pendulum
//! scenario, optionally against a second run (e.g. deadbeat versus LQR). Reads
//! `/<ns>/sim/true_state` and `/<ns>/deadbeat/signals` from the MCAP file; the series, the
//! figures of merit and the plot are `pendulum_bag::rotary`'s and `pendulum_bag::plot`'s, this
//! module parses the arguments, prints and writes the files.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use pendulum_bag::rotary::{metrics, Events, Metrics, RunSeries};
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;

/// Figures of merit and a plot of a recorded rotary-pendulum scenario (swing-up, catch, arm
/// set-point step, disturbance impulse), optionally against a second run (e.g. deadbeat versus
/// LQR). Reads /<ns>/sim/true_state and /<ns>/deadbeat/signals. Exit code 0, 1 when --check
/// fails, 2 on an error.
#[derive(Parser, Debug)]
#[command(name = "pendulum-deadbeat-report", version)]
pub struct ReportArgs {
    /// The recording (MCAP).
    pub bag: PathBuf,
    /// Name of this run in the plot and report.
    #[arg(long, default_value = "deadbeat")]
    pub label: String,
    /// A second run to overlay and report (e.g. the LQR run).
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// Its name.
    #[arg(long, default_value = "lq")]
    pub compare_label: String,
    /// Topic namespace.
    #[arg(long, default_value = topics::ROTARY_PENDULUM)]
    pub ns: String,
    /// The scenario's arm set-point step, as S:RAD (time [s], new set-point [rad]).
    #[arg(long, value_parser = parse_step, allow_hyphen_values = true)]
    pub step: Option<(f64, f64)>,
    /// The time of the disturbance impulse [s].
    #[arg(long, value_parser = parse::non_negative)]
    pub impulse: Option<f64>,
    /// The settling time the controller promises (N*T) [s].
    #[arg(long, default_value_t = 0.8, value_parser = parse::positive)]
    pub promise: f64,
    /// Write the figures of merit (JSON).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the plot (PNG).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Exit 1 unless the first run was caught, never fell, holds |alpha| < 0.02 rad over its
    /// last second, and ends the step within 0.01 rad.
    #[arg(long)]
    pub check: bool,
}

fn parse_step(s: &str) -> Result<(f64, f64), String> {
    let (t, r) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: expected SECONDS:RAD"))?;
    let t: f64 = t.trim().parse().map_err(|e| format!("{t:?}: {e}"))?;
    let r: f64 = r.trim().parse().map_err(|e| format!("{r:?}: {e}"))?;
    if !(t.is_finite() && t >= 0.0 && r.is_finite()) {
        return Err(format!("{s:?}: time must be >= 0 and both finite"));
    }
    Ok((t, r))
}

fn print(label: &str, m: &Metrics) {
    let f = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.4}"));
    println!(
        "{label}: caught at {} s, {} falls, |V| <= {:.2} V; step: settled (2 %) after {} s, overshoot {} rad, \
         final error {} rad; impulse: peak |alpha| {} rad, settled (3 % of peak) after {} s, residual after N*T {} rad; \
         last 1 s max |alpha| {:.2e} rad",
        f(m.catch_s),
        m.falls,
        m.max_voltage_v,
        f(m.step_settle_s),
        f(m.step_overshoot_rad),
        f(m.step_final_error_rad),
        f(m.impulse_peak_alpha_rad),
        f(m.impulse_settle_s),
        m.impulse_residual_rad.map_or("n/a".into(), |v| format!("{v:.2e}")),
        m.final_alpha_rad
    );
}

/// Reads the recordings, prints the figures of merit, writes the JSON and the plot; `Ok(false)`
/// when `--check` fails.
pub fn run(a: ReportArgs) -> anyhow::Result<bool> {
    let ReportArgs {
        bag,
        label,
        compare,
        compare_label,
        ns,
        step,
        impulse,
        promise,
        json,
        png,
        check,
    } = a;
    let ev = Events {
        step,
        impulse,
        settle_promise_s: promise,
    };
    let mut runs = vec![(label.clone(), RunSeries::read(&bag, &ns)?)];
    if let Some(c) = &compare {
        runs.push((compare_label.clone(), RunSeries::read(c, &ns)?));
    }
    let all: Vec<(String, Metrics)> = runs
        .iter()
        .map(|(l, r)| (l.clone(), metrics(r, &ev)))
        .collect();
    for (l, m) in &all {
        print(l, m);
    }
    if let Some(path) = json {
        let obj: serde_json::Map<String, serde_json::Value> = all
            .iter()
            .map(|(l, m)| (l.clone(), serde_json::to_value(m).unwrap_or_default()))
            .chain(std::iter::once((
                "events".to_string(),
                serde_json::to_value(ev).unwrap_or_default(),
            )))
            .collect();
        std::fs::write(&path, serde_json::to_string_pretty(&obj)?)
            .with_context(|| path.display().to_string())?;
    }
    if let Some(path) = png {
        pendulum_bag::rotary_figure(&runs)
            .save_png(&path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if check {
        let m = &all[0].1;
        let ok = m.catch_s.is_some()
            && m.falls == 0
            && m.final_alpha_rad < 0.02
            && m.step_final_error_rad.is_none_or(|e| e < 0.01);
        if !ok {
            log::error!("check FAILED for {}", all[0].0);
        }
        return Ok(ok);
    }
    Ok(true)
}
