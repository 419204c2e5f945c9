//! `pendulum sweep`: many lockstep swing-ups with randomised parameter error, start-angle
//! error and encoder noise; the success rate, with the seed, and the lockstep real-time factor.

use std::time::Instant;

use anyhow::Context as _;
use pendulum_estimator::FilterKind;
use pendulum_model::Rig;
use pendulum_msgs::{Header, Plan};
use pendulum_planner::plan::{to_msg, PlanFile};
use pendulum_ros::args::Args;
use pendulum_sim::rng::SplitMix64;
use serde::Serialize;

use crate::scenario::{self, SwingupOutcome, SwingupRun};
use crate::CliError;

/// Usage of the group.
pub const USAGE: &str = "\
  pendulum sweep --rig FILE --plan PLAN.json [--runs N] [--seed S] [--param-error F]
                 [--angle-error-deg D] [--noise COUNTS] [--feedforward] [--filter kinematic|ekf]
                 [--balance S] [--tolerance-deg D] [--balance-r R] [--json OUT]
      N lockstep swing-ups (default 200) of the plan (from `pendulum plan --out`) on plants whose
      masses, lengths, centres of mass and inertias are each off by a uniform +-F (default 0.05),
      start angles off by +-D deg (default 1), encoder noise COUNTS std (default 1); success =
      every link within the tolerance (default 2 deg) of the target for S s after T (default
      10) and the cart inside the rail; balance after T with the LQR of R = --balance-r
      (default 1, as pendulum-controller; 0: the plan's final gain); prints the success rate,
      the mean RMS of u after T and the real-time factor";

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
    failures: Vec<(usize, SwingupOutcome)>,
}

/// Runs `pendulum sweep <args>`.
pub fn run(args: &[String]) -> Result<(), CliError> {
    let mut a = Args::parse(args.iter().cloned(), &["feedforward"], USAGE)?;
    let rig_path: String = a.required("rig")?;
    let plan_path: String = a.required("plan")?;
    let runs: usize = a.get("runs", 200)?;
    let seed: u64 = a.get("seed", 1)?;
    let f: f64 = a.get("param-error", 0.05)?;
    let angle: f64 = a.get("angle-error-deg", 1.0)?;
    let noise: f64 = a.get("noise", 1.0)?;
    let ff = a.flag("feedforward");
    let filter: FilterKind = a
        .get("filter", FilterKind::Kinematic)
        .map_err(CliError::from)?;
    let balance: f64 = a.get("balance", 10.0)?;
    let tol: f64 = a.get("tolerance-deg", 2.0)?;
    // As pendulum-controller: balance after T with its LQR (R = 1), 0 = the plan's gain.
    let balance_r: f64 = a.get("balance-r", 1.0)?;
    let balance_r = (balance_r > 0.0).then_some(balance_r);
    let json = a.opt("json");
    a.finish()?;
    if !(0.0..0.5).contains(&f)
        || angle.is_nan()
        || angle < 0.0
        || noise.is_nan()
        || noise < 0.0
        || runs == 0
    {
        return Err(CliError::usage(
            "--param-error must be in [0, 0.5), --angle-error-deg and --noise >= 0, --runs > 0",
            USAGE,
        ));
    }
    let rig = Rig::load(&rig_path).map_err(anyhow::Error::from)?;
    let (_, plan) = load_plan(&plan_path)?;
    let mut rng = SplitMix64::new(seed);
    let n = rig.links.len();
    // The controller's own LQR at the target with R = --balance-r (its default Q).
    let balance_gain = match balance_r {
        None => None,
        Some(r) => {
            let mut cfg = pendulum_controller::LqConfig::upright(n);
            cfg.equilibrium = pendulum_model::Equilibrium::parse_for(&plan.to_equilibrium, n)
                .map_err(anyhow::Error::from)?;
            cfg.weights.r = r;
            let lq = pendulum_controller::LqBalance::new(&rig, cfg).map_err(anyhow::Error::from)?;
            Some(lq.gain().to_vec())
        }
    };
    let start = Instant::now();
    let (mut ok, mut sim_s, mut u_rms_sum) = (0usize, 0.0, 0.0);
    let mut failures = vec![];
    for i in 0..runs {
        let plant = rig.perturbed(f, || rng.uniform());
        let start_error = (0..n)
            .map(|_| angle.to_radians() * (2.0 * rng.uniform() - 1.0))
            .collect();
        let r = SwingupRun {
            model: rig.clone(),
            plant,
            plan: plan.clone(),
            feedforward_only: ff,
            start_error,
            noise_counts: noise,
            seed: rng.next_u64(),
            filter,
            balance_s: balance,
            tolerance_deg: tol,
            rate_hz: 1000.0,
            balance_gain: balance_gain.clone(),
        };
        let o = scenario::run(&r)?;
        sim_s += o.sim_seconds;
        u_rms_sum += o.u_rms_after_t;
        if o.success {
            ok += 1;
        } else {
            failures.push((i, o));
        }
        eprint!("\r  {}/{runs} runs, {ok} successes", i + 1);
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
        "  u RMS after T, mean over the runs: {:.2} m/s^2",
        report.mean_u_rms_after_t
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
            &out,
            serde_json::to_string_pretty(&report).context("JSON")? + "\n",
        )
        .with_context(|| format!("writing {out}"))?;
        println!("wrote {out}");
    }
    Ok(())
}
