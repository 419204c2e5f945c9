//! The plan as published and cached: solution + verification + gains + provenance
//! (serde JSON), its `pendulum_msgs/msg/Plan` form, and the cache key.

use pendulum_model::{CartPendulum, Equilibrium, Rig};
use pendulum_msgs::{Header, Plan as PlanMsg};
use serde::{Deserialize, Serialize};

use crate::collocation::Scheme;
use crate::planner::{plan_checked, MeshRound, PlanError, PlanRequest, Solution, StartReport};
use crate::sqp::SqpStatus;
use crate::tvlqr::{tvlqr, Gains, LqWeights};
use crate::verify::{
    resimulate, resimulate_closed_loop, ClosedLoopCheck, Verification, VerifyOptions,
};

/// Version of the plan format and algorithm; part of the cache key.
pub const PLANNER_VERSION: &str = "pendulum_planner/5";

/// A complete plan. Times \[s\]; states row per point `[y, θ, ẏ, θ̇, ∫y]` (SI);
/// inputs u = ÿ [m/s^2]; gains K(t) rows (u = u* − K (x − x*)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanFile {
    /// [`PLANNER_VERSION`].
    pub version: String,
    /// Rig name from the rig file.
    pub rig_name: String,
    /// FNV-1a 64 hash (hex) of the rig file text.
    pub rig_hash: String,
    /// The request.
    pub request: PlanRequest,
    /// SQP status of the final solve.
    pub status: SqpStatus,
    /// Duration T \[s\].
    pub duration: f64,
    /// ∫(1 + R u²) dt \[s\].
    pub objective: f64,
    /// ∫u² dt [m²/s³].
    pub input_energy: f64,
    /// max |u| over the points [m/s^2].
    pub max_abs_input: f64,
    /// Final-solve SQP iterations.
    pub iterations: usize,
    /// All SQP iterations (multi-start, homotopy, refinement).
    pub total_iterations: usize,
    /// All QP interior-point iterations (clarabel).
    pub qp_iterations: u64,
    /// All LDLᵀ solves of the active-set QP method.
    #[serde(default)]
    pub active_set_solves: u64,
    /// Wall time of the NLP solves (multi-start, homotopy, refinement) [s], without the
    /// re-simulation and gain computations, as measured by `pendulum plan` (none from the
    /// library, which has no clock, and from the planner node).
    #[serde(default)]
    pub nlp_seconds: Option<f64>,
    /// ‖c‖∞ of the defects at the end.
    pub primal_residual: f64,
    /// Relative dual residual at the end.
    pub dual_residual: f64,
    /// Largest bound violation.
    pub bound_violation: f64,
    /// Which optimum was returned and how it was found.
    pub chosen: String,
    /// Every start of the multi-start.
    pub starts: Vec<StartReport>,
    /// Scheme of the grid.
    pub scheme: Scheme,
    /// Point times.
    pub times: Vec<f64>,
    /// States at the points.
    pub states: Vec<Vec<f64>>,
    /// Inputs at the points.
    pub inputs: Vec<f64>,
    /// Start state.
    pub start: Vec<f64>,
    /// Target state (with the chosen turn directions).
    pub target: Vec<f64>,
    /// The meshes of the refinement, coarse-to-fine solve first.
    #[serde(default)]
    pub mesh: Vec<MeshRound>,
    /// Largest local error of an interval of the final mesh (m, rad; rates × 0.1 s).
    #[serde(default)]
    pub max_local_error: Option<f64>,
    /// Re-simulation check (None if the solve did not converge).
    pub verification: Option<Verification>,
    /// Closed-loop re-simulation with the plan's gains (None without gains).
    #[serde(default)]
    pub closed_loop: Option<ClosedLoopCheck>,
    /// LQ weights of the gains.
    pub weights: LqWeights,
    /// TVLQR gains (None if not converged or the Riccati step failed).
    pub gains: Option<Gains>,
    /// Why the gains are missing, if they are.
    pub gains_error: Option<String>,
}

impl PlanFile {
    /// Converged, with positive-definite Riccati solution, and verified by a second code
    /// path: the open-loop re-simulation within its window, or (for plans from an unstable
    /// equilibrium, whose open-loop replay the instability dominates) the closed-loop
    /// re-simulation with the plan's gains over the whole plan.
    pub fn usable(&self) -> bool {
        self.status.converged()
            && self.verified()
            && self.gains.as_ref().is_some_and(|g| g.positive_definite)
    }

    /// The open-loop or the closed-loop re-simulation check passed.
    pub fn verified(&self) -> bool {
        self.verification.as_ref().is_some_and(|v| v.accurate)
            || self.closed_loop.as_ref().is_some_and(|c| c.accurate)
    }

    /// The accuracy in words: `verified` (with the meshes it took), `INACCURATE` (converged,
    /// but neither re-simulation check passed on the finest mesh reached), or `not
    /// converged`.
    pub fn accuracy(&self) -> String {
        let meshes = self
            .mesh
            .iter()
            .map(|m| m.intervals.to_string())
            .collect::<Vec<_>>()
            .join("->");
        if !self.status.converged() {
            "not converged".into()
        } else if self.verified() {
            format!("verified by re-simulation (mesh {meshes})")
        } else {
            format!(
                "INACCURATE: neither re-simulation check passed (mesh {meshes}, {} accuracy rounds allowed)",
                self.request.accuracy_rounds
            )
        }
    }
}

/// FNV-1a 64-bit hash of bytes, as 16 hex digits (not cryptographic: a cache key); the same
/// hash the controller compares plans with ([`pendulum_model::rig::text_hash`]).
pub fn fnv1a_hex(data: &[u8]) -> String {
    pendulum_model::rig::text_hash(&String::from_utf8_lossy(data))
}

/// Cache key of a plan: hash of the planner version, the rig file text, the request and
/// the weights (JSON).
pub fn cache_key(rig_text: &str, req: &PlanRequest, weights: &LqWeights) -> String {
    let mut s = String::from(PLANNER_VERSION);
    s.push('\n');
    s.push_str(rig_text);
    s.push('\n');
    s.push_str(&serde_json::to_string(req).unwrap_or_default());
    s.push('\n');
    s.push_str(&serde_json::to_string(weights).unwrap_or_default());
    fnv1a_hex(s.as_bytes())
}

/// Plans, verifies and computes the gains, refining the mesh while the plan converges but
/// its re-simulation check fails ([`PlanRequest::accuracy_rounds`]; a plan still not verified
/// after them is returned with [`PlanFile::verified`] false, and [`PlanFile::accuracy`] says
/// so). `rig_text` is the rig file's text (hashed into the plan); `rig` its parsed form.
pub fn make_plan(
    rig_text: &str,
    rig: &Rig,
    req: &PlanRequest,
    vopts: &VerifyOptions,
    weights: &LqWeights,
) -> Result<PlanFile, PlanError> {
    let model = CartPendulum::new(rig)?;
    let mut accept = |sol: &Solution| {
        finish_plan(rig_text, rig, req, vopts, weights, sol.clone()).is_ok_and(|p| p.verified())
    };
    let sol = plan_checked(&model, req, &mut accept)?;
    finish_plan(rig_text, rig, req, vopts, weights, sol)
}

/// The plan file of a solved request (the second half of [`make_plan`]): re-simulation
/// checks, time-varying LQ gains along it, closed-loop check. `nlp_seconds` is left
/// empty for the caller that timed [`plan`].
pub fn finish_plan(
    rig_text: &str,
    rig: &Rig,
    req: &PlanRequest,
    vopts: &VerifyOptions,
    weights: &LqWeights,
    sol: Solution,
) -> Result<PlanFile, PlanError> {
    let model = CartPendulum::new(rig)?;
    let to = Equilibrium::parse_for(&req.to, model.n_links())?;
    let converged = sol.status.converged();
    let verification = if converged {
        resimulate(
            &model,
            sol.scheme,
            &sol.times,
            &sol.states,
            &sol.inputs,
            vopts,
        )
        .ok()
    } else {
        None
    };
    let (gains, gains_error) = if converged {
        match tvlqr(
            &model,
            sol.scheme,
            &sol.times,
            &sol.states,
            &sol.inputs,
            &to,
            weights,
        ) {
            Ok(g) => (Some(g), None),
            Err(e) => (None, Some(e.to_string())),
        }
    } else {
        (None, Some("plan did not converge".into()))
    };
    let closed_loop = gains.as_ref().and_then(|g| {
        resimulate_closed_loop(
            &model,
            sol.scheme,
            &sol.times,
            &sol.states,
            &sol.inputs,
            &g.k,
            vopts.tolerance,
        )
        .ok()
    });
    Ok(PlanFile {
        version: PLANNER_VERSION.into(),
        rig_name: rig.name.clone(),
        rig_hash: fnv1a_hex(rig_text.as_bytes()),
        request: req.clone(),
        status: sol.status,
        duration: sol.duration,
        objective: sol.objective,
        input_energy: sol.input_energy,
        max_abs_input: sol.inputs.iter().fold(0.0f64, |m, u| m.max(u.abs())),
        iterations: sol.iterations,
        total_iterations: sol.total_iterations,
        qp_iterations: sol.qp_iterations,
        active_set_solves: sol.active_set_solves,
        primal_residual: sol.primal_residual,
        dual_residual: sol.dual_residual,
        bound_violation: sol.bound_violation,
        chosen: sol.chosen,
        starts: sol.starts,
        scheme: sol.scheme,
        times: sol.times,
        states: sol.states,
        inputs: sol.inputs,
        start: sol.start,
        target: sol.target,
        mesh: sol.mesh,
        max_local_error: sol.max_local_error,
        verification,
        closed_loop,
        weights: weights.clone(),
        gains,
        gains_error,
        nlp_seconds: None,
    })
}

/// The message form (flattened arrays, see `msgs/msg/Plan.msg`).
pub fn to_msg(p: &PlanFile, header: Header) -> PlanMsg {
    let nx = p.states.first().map_or(0, |s| s.len());
    PlanMsg {
        header,
        rig_name: p.rig_name.clone(),
        rig_hash: p.rig_hash.clone(),
        from_equilibrium: p.request.from.clone(),
        to_equilibrium: p.request.to.clone(),
        scheme: p.scheme.to_string(),
        input_weight: p.request.r_weight,
        intervals: p.request.intervals as u32,
        status: if p.status.converged() && !p.verified() {
            format!("{}, {}", p.status, p.accuracy())
        } else {
            p.status.to_string()
        },
        usable: p.usable(),
        duration: p.duration,
        state_dim: nx as u32,
        input_dim: 1,
        times: p.times.clone(),
        states: p.states.iter().flatten().copied().collect(),
        inputs: p.inputs.clone(),
        gains: p
            .gains
            .as_ref()
            .map(|g| g.k.iter().flatten().copied().collect())
            .unwrap_or_default(),
        final_gain: p
            .gains
            .as_ref()
            .map(|g| g.k_final.clone())
            .unwrap_or_default(),
        problem_json: serde_json::to_string(&p.request).unwrap_or_default(),
    }
}
