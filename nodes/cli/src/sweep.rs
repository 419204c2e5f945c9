//! `pendulum sweep`: many lockstep swing-ups (or any transitions) with randomised parameter
//! error, start-angle error and encoder noise; the success rate, with the seed, and the lockstep real-time factor.

use std::time::Instant;

use anyhow::Context as _;
use pendulum_estimator::{EstimatorConfig, FilterKind};
use pendulum_model::Rig;
use pendulum_model::SplitMix64;
use pendulum_msgs::{Header, Plan};
use pendulum_planner::plan::{to_msg, PlanFile};
use pendulum_runtime::cli as parse;
use serde::Serialize;

use crate::scenario::{self, SwingupOutcome, SwingupRun};
use crate::values::{self, count, MAX_RUNS};
use crate::CliError;

/// Many lockstep swing-ups of a plan with randomised plant, start and noise: the success rate.
///
/// N swing-ups of a plan (from `pendulum plan --out`) in one process, on plants whose masses,
/// lengths, centres of mass and inertias are each off by a uniform +-F, with start angles off by
/// +-D deg and encoder noise.
///
/// Any plan between two equilibria flies: the plant starts at the plan's start equilibrium; with
/// --hold S the controller first balances there for S s with its LQR, then tracks the plan.
///
/// Success = every link within the tolerance of the target for the balance window after the plan's
/// duration T, and the cart inside the rail; after T the controller balances with the LQR of R =
/// --balance-r (as pendulum-controller). Prints the success rate, the mean RMS of u after T and the
/// real-time factor. Each run is the node set of the DDS launch scripts (simulator, estimator,
/// 2-DOF controller) on the one-process lockstep executor.
#[derive(clap::Args, Debug, Clone)]
pub struct SweepArgs {
    /// Rig file (YAML) the plan and the controller were made for.
    #[arg(long, value_name = "FILE")]
    pub rig: String,
    /// Plan file (JSON), from `pendulum plan --out`.
    #[arg(long, value_name = "PLAN.json")]
    pub plan: String,
    /// Number of runs, 1..=100000.
    #[arg(long, value_name = "N", default_value_t = 200, value_parser = count::<1, MAX_RUNS>)]
    pub runs: usize,
    /// Seed of the random draws (plants, start angles, noise).
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub draw: RunOptions,
    /// Write the report (JSON) here.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<String>,
    /// Threads to spread the runs over (default: every CPU); the result is the same for any
    /// count.
    #[arg(long, value_name = "N", value_parser = count::<1, 1024>)]
    pub threads: Option<usize>,
}

/// What every lockstep run of a sweep shares: the error draws, the controller's balance and
/// the success rule (`pendulum sweep` and `pendulum transitions --fly`).
#[derive(clap::Args, Debug, Clone)]
#[command(next_help_heading = "Closed-loop runs")]
pub struct RunOptions {
    /// Relative error F of every link parameter, uniform in +-F, 0 <= F < 0.5.
    #[arg(long, value_name = "F", default_value_t = 0.05, value_parser = values::fraction_below_half)]
    pub param_error: f64,
    /// Start-angle error [deg], uniform in +-D per link, 0..=180.
    #[arg(long, value_name = "D", default_value_t = 1.0, value_parser = values::degrees_0_180)]
    pub angle_error_deg: f64,
    /// Std of the encoder noise [counts], >= 0.
    #[arg(long, value_name = "COUNTS", default_value_t = 1.0, value_parser = parse::non_negative)]
    pub noise: f64,
    /// Feedforward only: the plan's input without feedback (paper 1's comparison).
    #[arg(long)]
    pub feedforward: bool,
    /// Estimator filter: kinematic (per-joint observers) or ekf (model-based).
    #[arg(long, value_name = "kinematic|ekf", default_value = "kinematic", value_parser = parse_filter)]
    pub filter: FilterKind,
    /// Balance at the plan's start equilibrium for this long [s] (the controller's LQR of
    /// --balance-r there) before the plan starts, in [0, 3600] (default: 0, the plan starts
    /// at the first sample, for `sweep`; 2 for `transitions --fly`).
    #[arg(long, value_name = "S", value_parser = values::hold_seconds)]
    pub hold: Option<f64>,
    /// Balance window after T [s] that a success must hold, in (0, 3600].
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = values::balance_seconds)]
    pub balance: f64,
    /// The tolerance applies from this long after T [s], in [0, 3600], shorter than
    /// --balance (0: from T on; a settling transient after T is then a failure).
    #[arg(long, value_name = "S", default_value_t = 0.0, value_parser = values::hold_seconds)]
    pub settle: f64,
    /// Largest error of every link from the target during the balance window [deg], in
    /// (0, 180].
    #[arg(long, value_name = "D", default_value_t = 2.0, value_parser = values::degrees_positive)]
    pub tolerance_deg: f64,
    /// Input weight R of the balancing LQR after T [(m/s^2)^-2], >= 0 (1: as
    /// pendulum-controller; 0: the plan's final gain).
    #[arg(long, value_name = "R", default_value_t = 1.0, value_parser = parse::non_negative)]
    pub balance_r: f64,
    /// Diagonal of Q of the balancing LQR after T, 2N+3 comma-separated values >= 0 in state
    /// order [y, theta1..N, ydot, theta1dot..N, int y] (default: pendulum-controller's).
    #[arg(long, value_name = "Q1,..", value_parser = values::weights)]
    pub balance_q: Option<std::vec::Vec<f64>>,
    /// Kinematic observer bandwidth [Hz] (as pendulum-estimator --bandwidth).
    #[arg(long, value_name = "HZ", default_value_t = 30.0, value_parser = parse::positive)]
    pub bandwidth: f64,
    /// EKF: std of the cart acceleration error [m/s^2] (pendulum-estimator's default).
    #[arg(long, value_name = "A", default_value_t = 2.0, value_parser = parse::positive)]
    pub ekf_accel_noise: f64,
    /// EKF: std of unmodelled joint accelerations [rad/s^2] (pendulum-estimator's default).
    #[arg(long, value_name = "A", default_value_t = 1.0, value_parser = parse::positive)]
    pub ekf_joint_noise: f64,
    /// EKF: std of the encoder noise beyond quantisation it assumes [counts] (default: the
    /// plant's --noise).
    #[arg(long, value_name = "COUNTS", value_parser = parse::non_negative)]
    pub ekf_encoder_noise: Option<f64>,
    /// Safe stop while tracking beyond this largest angle error [rad], > 0 (default: the
    /// controller's, 0.5).
    #[arg(long, value_name = "RAD", value_parser = parse::positive)]
    pub max_tracking_error: Option<f64>,
}

impl RunOptions {
    /// A usage error unless --settle is shorter than --balance and --balance-q has one
    /// weight per state of `rig`.
    pub fn check(&self, rig: &Rig) -> Result<(), CliError> {
        if self.settle >= self.balance {
            return Err(CliError::usage(format!(
                "--settle {} s must be shorter than --balance {} s",
                self.settle, self.balance
            )));
        }
        let states = 2 * rig.links.len() + 3;
        match &self.balance_q {
            Some(q) if q.len() != states => Err(CliError::usage(format!(
                "--balance-q has {} values, the state {states}",
                q.len()
            ))),
            _ => Ok(()),
        }
    }

    /// `runs` runs of `plan` (made for `rig`) drawn from `seed`, the hold `hold_s` [s] unless
    /// --hold gives one: every draw first, in order, so that the outcome does not depend on
    /// how the runs are spread over threads.
    pub fn draw(
        &self,
        rig: &Rig,
        plan: &Plan,
        runs: usize,
        seed: u64,
        hold_s: f64,
    ) -> Vec<SwingupRun> {
        let mut rng = SplitMix64::new(seed);
        let n = rig.links.len();
        // The controller's own LQR at the target with R = --balance-r (its default Q unless
        // --balance-q, whose length `check` verified); 0: the plan's gain.
        let balance_weights = (self.balance_r > 0.0).then(|| {
            let mut w = pendulum_controller::LqWeights {
                r: self.balance_r,
                ..pendulum_controller::LqWeights::default_for(n)
            };
            if let Some(q) = &self.balance_q {
                w.q = q.clone();
            }
            w
        });
        let estimator = EstimatorConfig {
            filter: self.filter,
            bandwidth_hz: self.bandwidth,
            ekf_accel_noise: self.ekf_accel_noise,
            ekf_joint_accel_noise: self.ekf_joint_noise,
            ekf_extra_counts: self.ekf_encoder_noise.unwrap_or(self.noise),
            ..EstimatorConfig::default()
        };
        let angle = self.angle_error_deg;
        (0..runs)
            .map(|_| {
                let plant = rig.perturbed(self.param_error, || rng.uniform());
                let start_error = (0..n)
                    .map(|_| angle.to_radians() * (2.0 * rng.uniform() - 1.0))
                    .collect();
                SwingupRun {
                    model: rig.clone(),
                    plant,
                    plan: plan.clone(),
                    feedforward_only: self.feedforward,
                    start_error,
                    noise_counts: self.noise,
                    seed: rng.next_u64(),
                    estimator: estimator.clone(),
                    hold_s: self.hold.unwrap_or(hold_s),
                    balance_s: self.balance,
                    settle_s: self.settle,
                    tolerance_deg: self.tolerance_deg,
                    rate_hz: 1000.0,
                    balance_weights: balance_weights.clone(),
                    max_tracking_error: self.max_tracking_error,
                }
            })
            .collect()
    }
}

/// Every CPU, or `threads`.
pub fn threads_or_all(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn parse_filter(s: &str) -> Result<FilterKind, String> {
    s.parse()
}

/// Loads a plan file (`pendulum plan --out`) as the message the controller takes.
pub fn load_plan(path: &str) -> anyhow::Result<(PlanFile, Plan)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    let file: PlanFile =
        serde_json::from_str(&text).with_context(|| format!("{path}: not a plan file"))?;
    let msg = to_msg(&file, Header::default());
    Ok((file, msg))
}

#[derive(Serialize)]
struct Report {
    runs: usize,
    successes: usize,
    success_rate: f64,
    seed: u64,
    param_error: f64,
    angle_error_deg: f64,
    noise_counts: f64,
    feedforward_only: bool,
    sim_seconds: f64,
    wall_seconds: f64,
    real_time_factor: f64,
    /// Mean over the runs of the RMS of u after T [m/s²].
    mean_u_rms_after_t: f64,
    /// Largest RMS of u after T of a run [m/s²].
    max_u_rms_after_t: f64,
    /// Mean over the runs of the RMS of u's part above 50 Hz after T [m/s²].
    mean_u_rms_above_50hz_after_t: f64,
    /// Largest |θi − θi,target| after T over the links and the successful runs [deg].
    max_error_after_t_deg_successes: f64,
    failures: Vec<(usize, SwingupOutcome)>,
}

/// Runs `pendulum sweep`.
pub fn run(a: &SweepArgs) -> Result<(), CliError> {
    let SweepArgs {
        rig: ref rig_path,
        plan: ref plan_path,
        runs,
        seed,
        ref draw,
        ref json,
        threads,
    } = *a;
    let (f, angle, noise, ff) = (
        draw.param_error,
        draw.angle_error_deg,
        draw.noise,
        draw.feedforward,
    );
    let rig = Rig::load(rig_path).map_err(anyhow::Error::from)?;
    draw.check(&rig)?;
    let (_, plan) = load_plan(plan_path)?;
    let threads = threads_or_all(threads);
    let specs = draw.draw(&rig, &plan, runs, seed, 0.0);
    let start = Instant::now();
    let outcomes = run_all(&specs, threads, true)?;
    let (mut ok, mut sim_s, mut u_rms_sum, mut u_hf_sum) = (0usize, 0.0, 0.0, 0.0);
    let (mut u_rms_max, mut err_max) = (0.0f64, 0.0f64);
    let mut failures = vec![];
    for (i, o) in outcomes.into_iter().enumerate() {
        sim_s += o.sim_seconds;
        u_rms_sum += o.u_rms_after_t;
        u_hf_sum += o.u_rms_above_50hz_after_t;
        u_rms_max = u_rms_max.max(o.u_rms_after_t);
        if o.success {
            ok += 1;
            err_max = o
                .max_error_after_t_deg
                .iter()
                .fold(err_max, |m, &e| m.max(e));
        } else {
            failures.push((i, o));
        }
    }
    eprintln!();
    let wall = start.elapsed().as_secs_f64();
    let report = Report {
        runs,
        successes: ok,
        success_rate: ok as f64 / runs as f64,
        seed,
        param_error: f,
        angle_error_deg: angle,
        noise_counts: noise,
        feedforward_only: ff,
        sim_seconds: sim_s,
        wall_seconds: wall,
        real_time_factor: sim_s / wall,
        mean_u_rms_after_t: u_rms_sum / runs as f64,
        max_u_rms_after_t: u_rms_max,
        mean_u_rms_above_50hz_after_t: u_hf_sum / runs as f64,
        max_error_after_t_deg_successes: err_max,
        failures,
    };
    println!(
        "{}: {ok}/{runs} successes ({:.1} %), seed {seed}, parameter error ±{:.0} %, start ±{angle}°, noise {noise} counts; {:.0} s simulated in {:.1} s: real-time factor {:.1}",
        if ff { "feedforward only" } else { "2-DOF" },
        100.0 * report.success_rate,
        100.0 * f,
        sim_s,
        wall,
        report.real_time_factor
    );
    println!(
        "  u RMS after T, mean over the runs: {:.3} m/s^2 (largest {:.3}); above 50 Hz: {:.3} m/s^2",
        report.mean_u_rms_after_t,
        report.max_u_rms_after_t,
        report.mean_u_rms_above_50hz_after_t
    );
    println!(
        "  largest angle error after T of a success: {:.3} deg",
        report.max_error_after_t_deg_successes
    );
    for (i, o) in report.failures.iter().take(10) {
        println!(
            "  run {i}: mode {} ({}), max error after T {:?} deg, max |y| {:.3} m",
            o.final_mode,
            o.reason,
            o.max_error_after_t_deg
                .iter()
                .map(|e| (e * 10.0).round() / 10.0)
                .collect::<Vec<_>>(),
            o.max_abs_y_m
        );
    }
    if let Some(out) = json {
        std::fs::write(
            out,
            serde_json::to_string_pretty(&report).context("JSON")? + "\n",
        )
        .with_context(|| format!("writing {out}"))?;
        println!("wrote {out}");
    }
    Ok(())
}

/// Runs `specs` on `threads` threads (each its own lockstep executors), outcomes in order.
/// With `progress`, a count of the finished runs goes to stderr.
pub fn run_all(
    specs: &[SwingupRun],
    threads: usize,
    progress: bool,
) -> anyhow::Result<Vec<SwingupOutcome>> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut slots: Vec<Option<anyhow::Result<SwingupOutcome>>> = Vec::new();
    slots.resize_with(specs.len(), || None);
    let slots = std::sync::Mutex::new(slots);
    std::thread::scope(|s| {
        for _ in 0..threads.min(specs.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(spec) = specs.get(i) else { break };
                let o = scenario::run(spec);
                slots.lock().expect("no thread panics while holding it")[i] = Some(o);
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                if progress {
                    eprint!("\r  {d}/{} runs", specs.len());
                }
            });
        }
    });
    if progress {
        eprintln!();
    }
    slots
        .into_inner()
        .expect("no thread panicked")
        .into_iter()
        .map(|o| o.unwrap_or_else(|| Err(anyhow::anyhow!("a run did not complete"))))
        .collect()
}
