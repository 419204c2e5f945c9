//! `pendulum transitions`: plans all transitions between the rig's 2^N equilibria
//! (56 for the triple), on every CPU (the transitions are independent), and prints a table
//! (from, to, status, T, max |u|, solve time); with `--fly N` every usable plan is then
//! flown N times in lockstep ([`crate::sweep`]) and the table gains the successes.

use std::io::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context as _;
use pendulum_model::{Equilibrium, Rig};
use pendulum_msgs::Header;
use pendulum_planner::plan::{make_plan, to_msg, PlanFile};
use pendulum_planner::planner::PlanRequest;
use pendulum_planner::tvlqr::LqWeights;
use pendulum_planner::verify::VerifyOptions;
use serde::Serialize;

use crate::plan::PlanOptions;
use crate::sweep::{self, RunOptions};
use crate::values::{self, count, MAX_RUNS};
use crate::CliError;

/// Plan every transition between the rig's equilibria and print a table.
///
/// The rig's 2^N equilibria give 2^N (2^N - 1) transitions (56 for the triple). Columns: from, to,
/// status, T, max |u|, int u^2 dt, re-simulation and closed-loop error, solve time; a progress line
/// goes to stderr.
///
/// A transition that does not converge from --guesses is planned again from --retry-guesses, and
/// its status says `+retry`. The TVLQR weights are the defaults of `pendulum plan`.
///
/// With --fly N, every usable plan is flown N times in lockstep (simulator, estimator and
/// controller nodes as in `pendulum sweep`, the same N plant draws for every transition): the
/// plant starts at the start equilibrium, the controller balances there for --hold s with its
/// LQR, tracks the plan and balances at the target; the column `flown` counts the successes,
/// `why` gives the first failure's final mode and reason.
#[derive(clap::Args, Debug, Clone)]
pub struct TransitionsArgs {
    /// Rig file (YAML), e.g. nodes/model/rigs/triple-table2.yaml.
    #[arg(long, value_name = "FILE")]
    pub rig: String,
    /// Duration guesses [s] of the second attempt at a transition that did not converge,
    /// comma-separated, each > 0, at most 100; `none`: no retry.
    #[arg(long, value_name = "T1,..|none", default_value = RETRY_GUESSES, value_parser = retry_guesses)]
    pub retry_guesses: Retry,
    /// Write the table as JSON here.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<String>,
    /// Threads to plan (and fly) on, 1..=1024 (default: every CPU); the table is the same
    /// for any count.
    #[arg(long, value_name = "N", value_parser = count::<1, 1024>)]
    pub threads: Option<usize>,
    /// Fly every usable plan this many times in lockstep, 0..=100000 (0: plan only).
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = count::<0, MAX_RUNS>)]
    pub fly: usize,
    /// Seed of the closed-loop runs' draws (plants, start angles, noise).
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub fly_seed: u64,
    #[command(flatten)]
    pub runs: RunOptions,
    #[command(flatten)]
    pub planner: PlanOptions,
}

/// The hold at the start equilibrium before a flown transition [s] (`--hold`'s default here).
const FLY_HOLD_S: f64 = 2.0;

/// Default `--retry-guesses` [s]. Measured (triple, R = 0.1, 60 intervals): up-down-down →
/// up-up-up ends locally infeasible (|ẏ| ≤ 2 m/s) from the 2.5 s guess and converges from
/// these (T = 7.04 s, 4.8 s).
const RETRY_GUESSES: &str = "2,3,4";

/// The second attempt of a transition that did not converge.
#[derive(Debug, Clone, PartialEq)]
pub enum Retry {
    /// None (`--retry-guesses none`).
    Off,
    /// From these duration guesses [s].
    From(Vec<f64>),
}

/// `none`, or a duration list ([`values::durations`]).
fn retry_guesses(s: &str) -> Result<Retry, String> {
    if s.trim() == "none" {
        Ok(Retry::Off)
    } else {
        values::durations(s).map(Retry::From)
    }
}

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
    /// Successes of the lockstep runs (None: not flown).
    flown: Option<usize>,
    /// Lockstep runs.
    flights: usize,
    /// Why the first failed run failed, or why the plan was not flown.
    why: String,
    #[serde(skip)]
    plan: Option<Box<PlanFile>>,
}

impl Row {
    fn failed(from: &str, to: &str, status: String) -> Self {
        Row {
            from: from.into(),
            to: to.into(),
            status,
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
            flown: None,
            flights: 0,
            why: String::new(),
            plan: None,
        }
    }

    fn of(from: &str, to: &str, p: PlanFile) -> Self {
        Row {
            status: p.status.to_string(),
            converged: p.status.converged(),
            verified: p.verified(),
            duration: p.duration,
            max_abs_input: p.max_abs_input,
            input_energy: p.input_energy,
            iterations: p.total_iterations,
            resim_error_window: p
                .verification
                .as_ref()
                .map_or(f64::NAN, |v| v.max_error_in_window),
            closed_loop_error: p.closed_loop.as_ref().map_or(f64::NAN, |c| c.max_error),
            plan: Some(Box::new(p)),
            ..Row::failed(from, to, String::new())
        }
    }

    /// The status column: converged or not, verified or not, retried or not.
    fn status_column(&self) -> String {
        if self.converged {
            let s = if self.verified {
                "converged"
            } else {
                "conv/INACC"
            };
            if self.retried {
                format!("{s}+retry")
            } else {
                s.into()
            }
        } else {
            self.status.chars().take(16).collect()
        }
    }
}

/// Plans one transition (again from `retry` if it does not converge), timed.
fn plan_row(
    text: &str,
    rig: &Rig,
    req: &PlanRequest,
    retry: Option<&Vec<f64>>,
    weights: &LqWeights,
) -> Row {
    let t0 = Instant::now();
    let attempt =
        |req: &PlanRequest| match make_plan(text, rig, req, &VerifyOptions::default(), weights) {
            Ok(p) => Row::of(&req.from, &req.to, p),
            Err(e) => Row::failed(&req.from, &req.to, format!("error: {e}")),
        };
    let mut row = attempt(req);
    if let (false, Some(g)) = (row.converged, retry) {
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
    row
}

/// Flies a row's plan `a.fly` times; fills `flown` and `why`.
fn fly_row(row: &mut Row, rig: &Rig, a: &TransitionsArgs, threads: usize) -> anyhow::Result<()> {
    row.flights = a.fly;
    let Some(p) = row.plan.as_deref().filter(|p| p.usable()) else {
        row.why = if row.converged {
            "plan not usable (not verified by re-simulation)".into()
        } else {
            "no plan".into()
        };
        return Ok(());
    };
    let msg = to_msg(p, Header::default());
    let specs = a.runs.draw(rig, &msg, a.fly, a.fly_seed, FLY_HOLD_S);
    let outcomes = sweep::run_all(&specs, threads, false)?;
    row.flown = Some(outcomes.iter().filter(|o| o.success).count());
    if let Some(o) = outcomes.iter().find(|o| !o.success) {
        // The reason without its numbers, so that the same failure reads the same.
        let reason = o
            .reason
            .split_whitespace()
            .filter(|w| !w.chars().any(|c| c.is_ascii_digit()))
            .collect::<Vec<_>>()
            .join(" ");
        row.why = format!(
            "{} ({reason}); max error after T {:.1} deg",
            o.final_mode,
            o.max_error_after_t_deg
                .iter()
                .fold(0.0f64, |m, &e| m.max(e))
        );
    }
    Ok(())
}

/// Runs `pendulum transitions`.
pub fn run(a: &TransitionsArgs) -> Result<(), CliError> {
    let rig_path = &a.rig;
    let text =
        std::fs::read_to_string(rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let rig = Rig::from_yaml_str(&text).with_context(|| rig_path.clone())?;
    a.runs.check(&rig)?;
    let n = rig.links.len();
    let eqs = Equilibrium::all(n);
    let template = a.planner.request(&rig, "up", "up");
    let retry = match &a.retry_guesses {
        Retry::Off => None,
        Retry::From(g) => Some(g.clone()),
    };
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
    let threads = sweep::threads_or_all(a.threads);
    let t_all = Instant::now();
    // The transitions are independent: each thread takes the next one; rows in order.
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Row>>> = Mutex::new((0..total).map(|_| None).collect());
    std::thread::scope(|sc| {
        for _ in 0..threads.min(total) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((f, t)) = pairs.get(i) else { break };
                let mut req = template.clone();
                req.from = f.clone();
                req.to = t.clone();
                let row = plan_row(&text, &rig, &req, retry.as_ref(), &weights);
                slots.lock().expect("no thread panics while holding it")[i] = Some(row);
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                eprint!("\r[{d:>2}/{total}] planned ");
                let _ = std::io::stderr().flush();
            });
        }
    });
    let plan_seconds = t_all.elapsed().as_secs_f64();
    let mut rows: Vec<Row> = slots
        .into_inner()
        .expect("no thread panicked")
        .into_iter()
        .zip(&pairs)
        .map(|(r, (f, t))| r.unwrap_or_else(|| Row::failed(f, t, "not planned".into())))
        .collect();
    eprintln!();
    let t_fly = Instant::now();
    if a.fly > 0 {
        for (i, row) in rows.iter_mut().enumerate() {
            eprint!(
                "\r[{:>2}/{total}] flying {} -> {} ...      ",
                i + 1,
                row.from,
                row.to
            );
            let _ = std::io::stderr().flush();
            fly_row(row, &rig, a, threads)?;
        }
        eprintln!();
    }
    let fly_seconds = t_fly.elapsed().as_secs_f64();
    let flown_col = a.fly > 0;
    println!(
        "{:<16} {:<16} {:<16} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8}{}",
        "from",
        "to",
        "status",
        "T [s]",
        "max|u|",
        "int u^2",
        "resim err",
        "closed err",
        "time [s]",
        if flown_col { "   flown  why" } else { "" }
    );
    for row in &rows {
        let flown = if flown_col {
            format!(
                " {:>7}  {}",
                row.flown
                    .map_or("-".into(), |k| format!("{k}/{}", row.flights)),
                row.why
            )
        } else {
            String::new()
        };
        println!(
            "{:<16} {:<16} {:<16} {:>8.4} {:>8.2} {:>9.2} {:>10.2e} {:>10.2e} {:>8.1}{}",
            row.from,
            row.to,
            row.status_column(),
            row.duration,
            row.max_abs_input,
            row.input_energy,
            row.resim_error_window,
            row.closed_loop_error,
            row.seconds,
            flown.trim_end()
        );
    }
    let conv = rows.iter().filter(|r| r.converged).count();
    let retried = rows.iter().filter(|r| r.retried).count();
    let ver = rows.iter().filter(|r| r.verified).count();
    println!(
        "{conv}/{total} converged ({}), {ver} verified by re-simulation (open or closed loop); \
         planned in {plan_seconds:.1} s on {threads} threads",
        retry.as_ref().map_or("no retry".into(), |g| format!(
            "{retried} on the retry from {g:?} s"
        )),
    );
    if flown_col {
        let min = a.fly - a.fly / 10;
        let good = rows
            .iter()
            .filter(|r| r.flown.is_some_and(|k| k >= min))
            .count();
        println!(
            "flown {} times each (seed {}): {good}/{total} transitions with >= {min}/{} successes; \
             flown in {fly_seconds:.1} s",
            a.fly, a.fly_seed, a.fly
        );
    }
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows).context("json")?)
            .with_context(|| format!("cannot write {path}"))?;
    }
    Ok(())
}
