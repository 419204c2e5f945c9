//! `pendulum plan`: one equilibrium transition by the trajectory planner
//! ([`pendulum_planner`]), printed and optionally written as JSON (t, x*, u*, K and the
//! solver report).

use std::time::Instant;

use anyhow::Context as _;
use pendulum_model::{CartPendulum, Rig, Scheme};
use pendulum_planner::plan::{finish_plan, PlanFile};
use pendulum_planner::planner::{plan_checked, PlanError, PlanRequest, Solution};
use pendulum_planner::sqp::Globalisation;
use pendulum_planner::tvlqr::LqWeights;
use pendulum_planner::verify::VerifyOptions;
use pendulum_runtime::cli as parse;

use crate::values::{self, count, MAX_INTERVALS, MAX_REFINEMENTS, MAX_SQP_ITERATIONS, MAX_STARTS};
use crate::CliError;

/// Plan one transition between two equilibria (collocation + SQP), with its TVLQR gains.
///
/// Plans e.g. down-down-down -> up-up-up by direct collocation and SQP, verifies it by
/// re-simulation and computes its TVLQR gains. Prints T, status, iterations, solve time and the
/// re-simulation error; --out writes the plan file (t, x*, u*, K and the solver report) that
/// pendulum-controller, `pendulum sweep` and `pendulum validate` read. Exits 1 if the plan did not
/// converge.
#[derive(clap::Args, Debug, Clone)]
pub struct PlanArgs {
    /// Rig file (YAML), e.g. nodes/model/rigs/triple-table2.yaml.
    #[arg(long, value_name = "FILE")]
    pub rig: String,
    /// Start equilibrium, one pose per link from the cart up, e.g. down-down-down.
    #[arg(long, value_name = "E", value_parser = values::equilibrium)]
    pub from: String,
    /// Target equilibrium, e.g. up-up-up.
    #[arg(long, value_name = "E", value_parser = values::equilibrium)]
    pub to: String,
    /// Write the plan file (JSON) here.
    #[arg(long, value_name = "PLAN.json")]
    pub out: Option<String>,
    #[command(flatten)]
    pub planner: PlanOptions,
    /// TVLQR weights: diagonal of Q, 2N+3 comma-separated values >= 0 in state order
    /// [y, theta1..N, ydot, theta1dot..N, int y] (default 200 on y and the angles, 1 on the
    /// rates, 10 on int y).
    #[arg(long, value_name = "Q1,..", value_parser = values::weights, help_heading = "Tracking gains")]
    pub lq_q: Option<std::vec::Vec<f64>>,
    /// TVLQR input weight R > 0 [(m/s^2)^-2] (default 0.1).
    #[arg(long, value_name = "R", value_parser = parse::positive, help_heading = "Tracking gains")]
    pub lq_r: Option<f64>,
}

/// Line-search globalisation of the SQP.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlobalisationArg {
    /// Filter line search (Waechter & Biegler).
    Filter,
    /// Armijo decrease of the l1 merit function.
    Merit,
}

/// The planner's options, shared by `pendulum plan` and `pendulum transitions` (a
/// [`PlanRequest`] without its equilibria). Defaults are [`PlanRequest::new`]'s, cart limits
/// the rig's.
#[derive(clap::Args, Debug, Clone)]
#[command(next_help_heading = "Planner options")]
pub struct PlanOptions {
    /// Input weight R >= 0 of the objective int (1 + R u^2) dt [s^4/m^2]; 0: minimum time.
    #[arg(long = "R", value_name = "R", default_value_t = 0.0, value_parser = parse::non_negative)]
    pub r_weight: f64,
    /// Collocation intervals of the final grid, 2..=5000.
    #[arg(long, value_name = "N", default_value_t = 60, value_parser = count::<2, MAX_INTERVALS>)]
    pub intervals: usize,
    /// Collocation scheme: hs (Hermite-Simpson) or trap (trapezoidal).
    #[arg(long, value_name = "hs|trap", default_value = "hs", value_parser = parse_scheme)]
    pub scheme: Scheme,
    /// Intervals of the coarse grid of the multi-start stage, 2..=5000.
    #[arg(long, value_name = "N", default_value_t = 30, value_parser = count::<2, MAX_INTERVALS>)]
    pub coarse: usize,
    /// Duration guesses of the multi-start [s], comma-separated, each > 0, at most 100
    /// (default 2.5).
    #[arg(long, value_name = "T1,T2,..", value_parser = values::durations)]
    pub guesses: Option<std::vec::Vec<f64>>,
    /// Extra randomly perturbed starts per (direction pattern, guess), 0..=1000.
    #[arg(long, value_name = "K", default_value_t = 0, value_parser = count::<0, MAX_STARTS>)]
    pub starts: usize,
    /// Seed of the perturbed starts.
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub seed: u64,
    /// Smallest R of the coarse stage's homotopy (its start) [s^4/m^2], >= 0.
    #[arg(long, value_name = "R0", default_value_t = 0.1, value_parser = parse::non_negative)]
    pub homotopy_r: f64,
    /// Bound on |u| = |cart acceleration| [m/s^2], > 0 (default: the rig's limit).
    #[arg(long, value_name = "A", value_parser = parse::positive)]
    pub umax: Option<f64>,
    /// Bound on |cart velocity| [m/s], > 0 (default: the rig's limit).
    #[arg(long, value_name = "V", value_parser = parse::positive)]
    pub vmax: Option<f64>,
    /// Bound on |cart position| [m], > 0 (default: the rig's limit).
    #[arg(long, value_name = "Y", value_parser = parse::positive)]
    pub ymax: Option<f64>,
    /// Longest transition T [s], > 0.2 (the shortest the planner allows).
    #[arg(long, value_name = "T", default_value_t = 15.0, value_parser = longest_duration)]
    pub tmax: f64,
    /// SQP iterations per solve, 1..=100000.
    #[arg(long, value_name = "N", default_value_t = 1000, value_parser = count::<1, MAX_SQP_ITERATIONS>)]
    pub max_iter: usize,
    /// Mesh refinement: largest accepted local error of an interval, >= 0 (0: no refinement).
    #[arg(long, value_name = "E", default_value_t = 1e-4, value_parser = parse::non_negative)]
    pub mesh_tol: f64,
    /// Mesh refinement: most rounds after the fine solve, 0..=100 (0: off).
    #[arg(long, value_name = "K", default_value_t = 0, value_parser = count::<0, MAX_REFINEMENTS>)]
    pub refinements: usize,
    /// Accuracy rounds: most extra refinements of a converged plan whose re-simulation check
    /// fails (each to a tenth of the largest local error), 0..=100 (0: accept it as it is).
    #[arg(long, value_name = "K", default_value_t = 4, value_parser = count::<0, MAX_REFINEMENTS>)]
    pub accuracy_rounds: usize,
    /// Mesh refinement: most intervals of a refined mesh, 2..=5000.
    #[arg(long, value_name = "N", default_value_t = 600, value_parser = count::<2, MAX_INTERVALS>)]
    pub max_intervals: usize,
    /// Bound on every |joint rate| [rad/s], >= 0 (0: free).
    #[arg(long, value_name = "W", default_value_t = DEFAULT_MAX_RATE, value_parser = parse::non_negative)]
    pub max_rate: f64,
    /// Step acceptance of the SQP line search.
    #[arg(long, value_enum, value_name = "filter|merit", default_value_t = GlobalisationArg::Filter)]
    pub globalisation: GlobalisationArg,
}

/// Default `--max-rate` [rad/s]: see [`pendulum_planner::planner::SWINGUP_MAX_JOINT_RATE`].
const DEFAULT_MAX_RATE: f64 = pendulum_planner::planner::SWINGUP_MAX_JOINT_RATE;

fn parse_scheme(s: &str) -> Result<Scheme, String> {
    s.parse()
}

/// The shortest transition the planner allows [s]: the lower end of
/// [`PlanRequest::t_bounds`] as [`PlanRequest::new`] sets it (`--tmax` must lie above it).
const SHORTEST_T: f64 = 0.2;

/// `--tmax`: finite and > [`SHORTEST_T`].
fn longest_duration(s: &str) -> Result<f64, String> {
    let v = parse::positive(s)?;
    if v > SHORTEST_T {
        Ok(v)
    } else {
        Err(format!("{v}: must be > {SHORTEST_T} s"))
    }
}

impl PlanOptions {
    /// The request for `from` -> `to` on `rig` with these options.
    pub fn request(&self, rig: &Rig, from: &str, to: &str) -> PlanRequest {
        let mut req = PlanRequest::new(rig, from, to);
        req.r_weight = self.r_weight;
        req.intervals = self.intervals;
        req.coarse_intervals = self.coarse;
        req.scheme = self.scheme;
        if let Some(g) = &self.guesses {
            req.duration_guesses = g.clone();
        }
        req.random_starts = self.starts;
        req.seed = self.seed;
        req.homotopy_r = self.homotopy_r;
        if let Some(v) = self.umax {
            req.limits.acceleration = v;
        }
        if let Some(v) = self.vmax {
            req.limits.velocity = v;
        }
        if let Some(v) = self.ymax {
            req.limits.position = v;
        }
        req.t_bounds.1 = self.tmax;
        req.max_iter = self.max_iter;
        req.mesh_tolerance = self.mesh_tol;
        req.max_refinements = self.refinements;
        req.max_intervals = self.max_intervals;
        req.accuracy_rounds = self.accuracy_rounds;
        req.globalisation = match self.globalisation {
            GlobalisationArg::Filter => Globalisation::Filter,
            GlobalisationArg::Merit => Globalisation::Merit,
        };
        req.max_joint_rate = (self.max_rate > 0.0).then_some(self.max_rate);
        req
    }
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
pub fn run(a: &PlanArgs) -> Result<(), CliError> {
    let rig_path = &a.rig;
    let (from, to) = (&a.from, &a.to);
    let text =
        std::fs::read_to_string(rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let rig = Rig::from_yaml_str(&text).with_context(|| rig_path.clone())?;
    let req = a.planner.request(&rig, from, to);
    // The number of Q entries depends on the rig: checked here, a usage error as before.
    let q_text = a.lq_q.as_ref().map(|q| {
        q.iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(",")
    });
    let weights = LqWeights::from_options(rig.links.len(), q_text.as_deref(), a.lq_r)
        .map_err(|e| CliError::usage(format!("--lq-q/--lq-r: {e}")))?;
    let failed = |e: PlanError| CliError::Failed(anyhow::anyhow!("{rig_path}: {e}"));
    let t0 = Instant::now();
    let model = CartPendulum::new(&rig).map_err(|e| failed(e.into()))?;
    let vopts = VerifyOptions::default();
    // The accuracy rounds' checks are timed apart from the NLP solves.
    let mut check_s = 0.0;
    let mut accept = |sol: &Solution| {
        let t = Instant::now();
        let ok = finish_plan(&text, &rig, &req, &vopts, &weights, sol.clone())
            .is_ok_and(|p| p.verified());
        check_s += t.elapsed().as_secs_f64();
        ok
    };
    let sol = plan_checked(&model, &req, &mut accept).map_err(failed)?;
    let nlp = t0.elapsed().as_secs_f64() - check_s;
    let mut p = finish_plan(&text, &rig, &req, &vopts, &weights, sol).map_err(failed)?;
    p.nlp_seconds = Some(nlp);
    let secs = t0.elapsed().as_secs_f64();
    println!("{} -> {} on {}: {}", from, to, rig.name, summary(&p, secs));
    println!("accuracy: {}", p.accuracy());
    println!("optimum: {}", p.chosen);
    if let Some(path) = &a.out {
        let json = serde_json::to_string_pretty(&p).context("serialise plan")?;
        std::fs::write(path, json).with_context(|| format!("cannot write {path}"))?;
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
