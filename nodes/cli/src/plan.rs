//! `pendulum plan`: one equilibrium transition by the trajectory planner
//! ([`pendulum_planner`]), printed and optionally written as JSON (t, x*, u*, K and the
//! solver report).

use std::time::Instant;

use anyhow::Context as _;
use pendulum_model::{CartPendulum, Rig};
use pendulum_planner::plan::{finish_plan, PlanFile};
use pendulum_planner::planner::{plan, PlanError, PlanRequest};
use pendulum_planner::sqp::Globalisation;
use pendulum_planner::tvlqr::LqWeights;
use pendulum_planner::verify::VerifyOptions;
use pendulum_ros::args::Args;

use crate::CliError;

/// Usage of `pendulum plan`.
pub const USAGE: &str = "\
  pendulum plan --rig FILE --from E --to E [--R R] [--intervals N] [--scheme hs|trap]
                [--coarse N] [--guesses T1,T2,..] [--starts K] [--seed S] [--homotopy-r R0]
                [--umax A] [--vmax V] [--ymax Y] [--tmax T] [--max-iter N]
                [--mesh-tol E] [--refinements K] [--max-intervals N] [--max-rate W]
                [--globalisation filter|merit] [--lq-q Q1,..,Q2N+3] [--lq-r R]
                [--out plan.json]
      plan a transition between equilibria (e.g. down-down-down -> up-up-up); prints T,
      status, iterations, solve time and the re-simulation error. --max-rate bounds every
      |joint rate| (default 20 rad/s, 0: free); --lq-q/--lq-r are the TVLQR weights
      (default Q = 200 on y and angles, 1 on rates, 10 on int y; R = 0.1)";

/// Default `--max-rate` [rad/s]: see [`pendulum_planner::planner::SWINGUP_MAX_JOINT_RATE`].
const DEFAULT_MAX_RATE: f64 = pendulum_planner::planner::SWINGUP_MAX_JOINT_RATE;

/// A comma-separated list of duration guesses [s] (`--NAME T1,T2,..`), each finite and > 0.
pub(crate) fn duration_list(name: &str, text: &str, usage: &str) -> Result<Vec<f64>, CliError> {
    let v: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| CliError::usage(format!("--{name} {text:?}: {e}"), usage))?;
    if v.is_empty() || v.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(CliError::usage(
            format!("--{name} {text:?}: durations must be finite and > 0"),
            usage,
        ));
    }
    Ok(v)
}

/// Reads the planner options (see [`USAGE`]) into a request.
pub(crate) fn request(
    a: &mut Args,
    rig: &Rig,
    from: &str,
    to: &str,
) -> Result<PlanRequest, CliError> {
    let mut req = PlanRequest::new(rig, from, to);
    req.r_weight = a.get("R", req.r_weight)?;
    req.intervals = a.get("intervals", req.intervals)?;
    req.coarse_intervals = a.get("coarse", req.coarse_intervals)?;
    if let Some(s) = a.opt("scheme") {
        req.scheme = s.parse().map_err(|e: String| CliError::usage(e, USAGE))?;
    }
    if let Some(g) = a.opt("guesses") {
        req.duration_guesses = duration_list("guesses", &g, USAGE)?;
    }
    req.random_starts = a.get("starts", req.random_starts)?;
    req.seed = a.get("seed", req.seed)?;
    req.homotopy_r = a.get("homotopy-r", req.homotopy_r)?;
    req.limits.acceleration = a.get("umax", req.limits.acceleration)?;
    req.limits.velocity = a.get("vmax", req.limits.velocity)?;
    req.limits.position = a.get("ymax", req.limits.position)?;
    req.t_bounds.1 = a.get("tmax", req.t_bounds.1)?;
    req.max_iter = a.get("max-iter", req.max_iter)?;
    req.mesh_tolerance = a.get("mesh-tol", req.mesh_tolerance)?;
    req.max_refinements = a.get("refinements", req.max_refinements)?;
    req.max_intervals = a.get("max-intervals", req.max_intervals)?;
    if let Some(g) = a.opt("globalisation") {
        req.globalisation = match g.as_str() {
            "filter" => Globalisation::Filter,
            "merit" => Globalisation::Merit,
            _ => {
                return Err(CliError::usage(
                    format!("--globalisation {g:?}: expected filter or merit"),
                    USAGE,
                ))
            }
        };
    }
    let rate: f64 = a.get("max-rate", DEFAULT_MAX_RATE)?;
    req.max_joint_rate = (rate > 0.0).then_some(rate);
    Ok(req)
}

/// The TVLQR weights of `--lq-q` (diagonal of Q, 2N+3 values) and `--lq-r` (R), else
/// [`LqWeights::default_for`].
pub(crate) fn lq_weights(a: &mut Args, n_links: usize) -> Result<LqWeights, CliError> {
    let q = a.opt("lq-q");
    let r: Option<f64> = match a.opt("lq-r") {
        None => None,
        Some(t) => Some(
            t.parse()
                .map_err(|e| CliError::usage(format!("--lq-r {t:?}: {e}"), USAGE))?,
        ),
    };
    LqWeights::from_options(n_links, q.as_deref(), r).map_err(|e| CliError::usage(e, USAGE))
}

/// One line of numbers for a plan.
pub(crate) fn summary(p: &PlanFile, seconds: f64) -> String {
    let v = p.verification.as_ref();
    format!(
        "status {}; T = {:.4} s; cost {:.5}; int u^2 dt = {:.3}; max|u| = {:.2} m/s^2; \
         iterations {} (all starts {}, QP {} + {} active-set solves); |c| = {:.1e}, dual {:.1e}, bounds {:.1e}; \
         mesh {}; local error {}; re-simulation error <= {} s: {}, max {}; closed loop {}; \
         P(t) min eig {}; solve {:.2} s{}",
        p.status,
        p.duration,
        p.objective,
        p.input_energy,
        p.max_abs_input,
        p.iterations,
        p.total_iterations,
        p.qp_iterations,
        p.active_set_solves,
        p.primal_residual,
        p.dual_residual,
        p.bound_violation,
        p.mesh
            .iter()
            .map(|m| format!("{}", m.intervals))
            .collect::<Vec<_>>()
            .join("->"),
        p.max_local_error.map_or("-".into(), |e| format!("{e:.1e}")),
        v.map_or(0.0, |v| v.options.window),
        v.map_or("-".into(), |v| format!(
            "{:.2e}{}",
            v.max_error_in_window,
            if v.accurate { "" } else { " (INACCURATE)" }
        )),
        v.map_or("-".into(), |v| format!("{:.2e}", v.max_error)),
        p.closed_loop.as_ref().map_or("-".into(), |c| format!(
            "{:.2e}{}",
            c.max_error,
            if c.accurate { "" } else { " (INACCURATE)" }
        )),
        p.gains
            .as_ref()
            .map_or("-".into(), |g| format!("{:.3e}", g.p_min_eigenvalue)),
        seconds,
        p.nlp_seconds
            .map_or(String::new(), |t| format!(" (NLP {t:.2} s)"))
    )
}

/// Runs `pendulum plan`.
pub fn run(args: &[String]) -> Result<(), CliError> {
    let mut a = Args::parse(args.iter().cloned(), &[], USAGE)?;
    let rig_path: String = a.required("rig")?;
    let from: String = a.required("from")?;
    let to: String = a.required("to")?;
    let out = a.opt("out");
    let text =
        std::fs::read_to_string(&rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let rig = Rig::from_yaml_str(&text).with_context(|| rig_path.clone())?;
    let req = request(&mut a, &rig, &from, &to)?;
    let weights = lq_weights(&mut a, rig.links.len())?;
    a.finish()?;
    let failed = |e: PlanError| CliError::Failed(anyhow::anyhow!("{rig_path}: {e}"));
    let t0 = Instant::now();
    let model = CartPendulum::new(&rig).map_err(|e| failed(e.into()))?;
    let sol = plan(&model, &req).map_err(failed)?;
    let nlp = t0.elapsed().as_secs_f64();
    let mut p =
        finish_plan(&text, &rig, &req, &VerifyOptions::default(), &weights, sol).map_err(failed)?;
    p.nlp_seconds = Some(nlp);
    let secs = t0.elapsed().as_secs_f64();
    println!("{} -> {} on {}: {}", from, to, rig.name, summary(&p, secs));
    println!("optimum: {}", p.chosen);
    if let Some(path) = out {
        let json = serde_json::to_string_pretty(&p).context("serialise plan")?;
        std::fs::write(&path, json).with_context(|| format!("cannot write {path}"))?;
        println!("wrote {path}");
    }
    if p.status.converged() {
        Ok(())
    } else {
        Err(CliError::Failed(anyhow::anyhow!(
            "not converged: {}",
            p.status
        )))
    }
}
