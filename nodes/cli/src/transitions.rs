//! `pendulum transitions`: plans all transitions between the rig's 2^N equilibria
//! (56 for the triple) and prints a table (from, to, status, T, max |u|, solve time),
//! with a progress line on stderr.

use std::io::Write as _;
use std::time::Instant;

use anyhow::Context as _;
use pendulum_model::{Equilibrium, Rig};
use pendulum_planner::plan::make_plan;
use pendulum_planner::tvlqr::LqWeights;
use pendulum_planner::verify::VerifyOptions;
use pendulum_ros::args::Args;
use serde::Serialize;

use crate::CliError;

/// Usage of `pendulum transitions`.
pub const USAGE: &str = "\
  pendulum transitions --rig FILE [plan options, see `pendulum plan`] [--retry-guesses T1,..|none]
                       [--json OUT]
      plan every transition between the rig's equilibria and print a table; a transition that
      does not converge from --guesses is planned again from --retry-guesses (default 2,3,4 s;
      `none`: no retry), and its status says `+retry`";

/// Default `--retry-guesses` [s]. Measured (triple, R = 0.1, 60 intervals): up-down-down →
/// up-up-up ends locally infeasible (|ẏ| ≤ 2 m/s) from the 2.5 s guess and converges from
/// these (T = 7.04 s, 4.8 s).
const RETRY_GUESSES: &str = "2,3,4";

#[derive(Serialize)]
struct Row {
    from: String,
    to: String,
    status: String,
    converged: bool,
    verified: bool,
    /// Planned again from the retry guesses (the first attempt did not converge).
    retried: bool,
    duration: f64,
    max_abs_input: f64,
    input_energy: f64,
    iterations: usize,
    resim_error_window: f64,
    closed_loop_error: f64,
    seconds: f64,
}

/// Runs `pendulum transitions`.
pub fn run(args: &[String]) -> Result<(), CliError> {
    let mut a = Args::parse(args.iter().cloned(), &[], USAGE)?;
    let rig_path: String = a.required("rig")?;
    let json = a.opt("json");
    let text =
        std::fs::read_to_string(&rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let rig = Rig::from_yaml_str(&text).with_context(|| rig_path.clone())?;
    let n = rig.links.len();
    let eqs = Equilibrium::all(n);
    let template = crate::plan::request(&mut a, &rig, "up", "up")?;
    let retry_text = a
        .opt("retry-guesses")
        .unwrap_or_else(|| RETRY_GUESSES.into());
    let retry = if retry_text == "none" {
        None
    } else {
        Some(crate::plan::duration_list(
            "retry-guesses",
            &retry_text,
            USAGE,
        )?)
    };
    a.finish()?;
    let weights = LqWeights::default_for(n);
    let pairs: Vec<(String, String)> = eqs
        .iter()
        .flat_map(|f| {
            eqs.iter()
                .filter(move |t| *t != f)
                .map(move |t| (f.to_string(), t.to_string()))
        })
        .collect();
    let total = pairs.len();
    let mut rows = Vec::new();
    let t_all = Instant::now();
    println!(
        "{:<16} {:<16} {:<16} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8}",
        "from", "to", "status", "T [s]", "max|u|", "int u^2", "resim err", "closed err", "time [s]"
    );
    for (i, (f, t)) in pairs.iter().enumerate() {
        eprint!("\r[{:>2}/{total}] {f} -> {t} ...                ", i + 1);
        let _ = std::io::stderr().flush();
        let mut req = template.clone();
        req.from = f.clone();
        req.to = t.clone();
        let t0 = Instant::now();
        let attempt = |req: &pendulum_planner::planner::PlanRequest| match make_plan(
            &text,
            &rig,
            req,
            &VerifyOptions::default(),
            &weights,
        ) {
            Ok(p) => Row {
                from: f.clone(),
                to: t.clone(),
                status: p.status.to_string(),
                converged: p.status.converged(),
                verified: p.verified(),
                retried: false,
                duration: p.duration,
                max_abs_input: p.max_abs_input,
                input_energy: p.input_energy,
                iterations: p.total_iterations,
                resim_error_window: p
                    .verification
                    .as_ref()
                    .map_or(f64::NAN, |v| v.max_error_in_window),
                closed_loop_error: p.closed_loop.as_ref().map_or(f64::NAN, |c| c.max_error),
                seconds: 0.0,
            },
            Err(e) => Row {
                from: f.clone(),
                to: t.clone(),
                status: format!("error: {e}"),
                converged: false,
                verified: false,
                retried: false,
                duration: f64::NAN,
                max_abs_input: f64::NAN,
                input_energy: f64::NAN,
                iterations: 0,
                resim_error_window: f64::NAN,
                closed_loop_error: f64::NAN,
                seconds: 0.0,
            },
        };
        let mut row = attempt(&req);
        if let (false, Some(g)) = (row.converged, &retry) {
            let mut again = req.clone();
            again.duration_guesses = g.clone();
            let second = attempt(&again);
            if second.converged {
                row = Row {
                    retried: true,
                    ..second
                };
            }
        }
        row.seconds = t0.elapsed().as_secs_f64();
        let status: String = if row.converged {
            let s = if row.verified {
                "converged"
            } else {
                "conv/INACC"
            };
            if row.retried {
                format!("{s}+retry")
            } else {
                s.into()
            }
        } else {
            row.status.chars().take(16).collect()
        };
        eprint!("\r");
        println!(
            "{:<16} {:<16} {:<16} {:>8.4} {:>8.2} {:>9.2} {:>10.2e} {:>10.2e} {:>8.1}",
            row.from,
            row.to,
            status,
            row.duration,
            row.max_abs_input,
            row.input_energy,
            row.resim_error_window,
            row.closed_loop_error,
            row.seconds
        );
        rows.push(row);
    }
    let conv = rows.iter().filter(|r| r.converged).count();
    let retried = rows.iter().filter(|r| r.retried).count();
    let ver = rows.iter().filter(|r| r.verified).count();
    println!(
        "{conv}/{total} converged ({}), {ver} verified by re-simulation (open or closed loop); \
         total {:.1} s",
        retry.as_ref().map_or("no retry".into(), |g| format!(
            "{retried} on the retry from {g:?} s"
        )),
        t_all.elapsed().as_secs_f64()
    );
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&rows).context("json")?)
            .with_context(|| format!("cannot write {path}"))?;
    }
    Ok(())
}
