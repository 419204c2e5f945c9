//! A swing-up run in one process, in lockstep: simulator (the plant, possibly with parameter
//! error and encoder noise) → estimator → 2-DOF controller → simulator, the same libraries the
//! DDS nodes run. What `pendulum sweep` repeats with randomised errors.

use pendulum_controller::command;
use pendulum_controller::two_dof::{Mode, Reference, TwoDof, TwoDofLimits};
use pendulum_controller::{ControlOutput, SampleIndex};
use pendulum_estimator::{Estimator, EstimatorConfig, FilterKind};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{Plan, Time};
use pendulum_sim::{SimConfig, Simulator};
use serde::Serialize;

/// One lockstep swing-up.
#[derive(Debug, Clone)]
pub struct SwingupRun {
    /// The rig the plan and controller were made for (the model).
    pub model: Rig,
    /// The simulated plant (the model with parameter error, or the same).
    pub plant: Rig,
    /// The plan (`pendulum_msgs/Plan`).
    pub plan: Plan,
    /// Feedforward only instead of 2-DOF.
    pub feedforward_only: bool,
    /// Added to the plan's start angles [rad], one per link.
    pub start_error: Vec<f64>,
    /// Encoder noise std [counts].
    pub noise_counts: f64,
    /// Noise seed.
    pub seed: u64,
    /// Estimator filter.
    pub filter: FilterKind,
    /// Seconds to balance after the plan's end.
    pub balance_s: f64,
    /// Success: every link within this of the target for the balance window [deg].
    pub tolerance_deg: f64,
    /// Sample rate [Hz].
    pub rate_hz: f64,
    /// Balance gain after T instead of the plan's final gain (2N+3), if set.
    pub balance_gain: Option<Vec<f64>>,
}

/// What happened.
#[derive(Debug, Clone, Serialize)]
pub struct SwingupOutcome {
    /// Reached the target and stayed within the tolerance for the balance window, the cart
    /// inside its limits throughout.
    pub success: bool,
    /// The plan's T [s].
    pub swingup_time_s: f64,
    /// Mode at the end.
    pub final_mode: String,
    /// Why the last mode change happened.
    pub reason: String,
    /// Largest |θi − θi,target| over the balance window [deg], per link.
    pub max_error_after_t_deg: Vec<f64>,
    /// Largest |y| [m], |ẏ| [m/s] and |u| [m/s²] over the run.
    pub max_abs_y_m: f64,
    /// Largest |ẏ| [m/s].
    pub max_abs_ydot_m_s: f64,
    /// Largest |u| [m/s²].
    pub max_abs_u: f64,
    /// RMS and max |θi − θi*(t)| during the plan [deg], per link.
    pub tracking_rms_deg: Vec<f64>,
    /// Max tracking error during the plan [deg], per link.
    pub tracking_max_deg: Vec<f64>,
    /// First plan time at which an angle was more than 10° off the plan [s], if any.
    pub divergence_time_s: Option<f64>,
    /// RMS of u over the balance window (after T) [m/s²].
    pub u_rms_after_t: f64,
    /// Simulated seconds.
    pub sim_seconds: f64,
}

/// Runs one lockstep swing-up. Errors only for a setup that cannot run (bad plan or rig).
pub fn run(r: &SwingupRun) -> anyhow::Result<SwingupOutcome> {
    let n = r.model.links.len();
    let map = ChannelMap::for_links(n);
    // x* as the plan's collocation scheme interpolates it, with the model the plan was
    // made for (what pendulum-controller does).
    let reference = Reference::from_plan(&r.plan, None)?
        .with_model(&pendulum_model::CartPendulum::new(&r.model)?)?;
    let mut x0 = reference.at(0.0).x;
    for (i, e) in r.start_error.iter().enumerate().take(n) {
        x0[1 + i] += e;
    }
    let cfg = SimConfig {
        rate_hz: r.rate_hz,
        encoder_noise_counts: r.noise_counts,
        seed: r.seed,
        channels: map.clone(),
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&r.plant, cfg, &x0)?;
    let ecfg = EstimatorConfig {
        rate_hz: r.rate_hz,
        filter: r.filter,
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(&r.model, map.clone(), &ecfg)?;
    let period = 1.0 / r.rate_hz;
    let mut limits = TwoDofLimits::for_rig(r.model.limits.acceleration, r.model.limits.position);
    limits.feedforward_lead = 1.5 * period;
    let t_plan = reference.duration();
    let target = reference.target().to_vec();
    let mut ctrl = TwoDof::new(reference.clone(), limits);
    ctrl.start(r.feedforward_only);
    let mut index = SampleIndex::new(16);
    let mut cmds = vec![];
    let steps = ((t_plan + r.balance_s) * r.rate_hz).ceil() as u32;
    let mut out = SwingupOutcome {
        success: false,
        swingup_time_s: t_plan,
        final_mode: String::new(),
        reason: String::new(),
        max_error_after_t_deg: vec![0.0; n],
        max_abs_y_m: 0.0,
        max_abs_ydot_m_s: 0.0,
        max_abs_u: 0.0,
        tracking_rms_deg: vec![0.0; n],
        tracking_max_deg: vec![0.0; n],
        divergence_time_s: None,
        u_rms_after_t: 0.0,
        sim_seconds: 0.0,
    };
    if let Some(k) = &r.balance_gain {
        if !ctrl.set_balance_gain(k.clone()) {
            anyhow::bail!("balance gain of {} entries refused", k.len());
        }
    }
    let mut after = 0usize;
    let mut tracked = 0usize;
    let mut ever_left_rail = false;
    for k in 0..steps {
        let t = sim.time();
        let tick = sim.tick(&cmds, Time::from_secs_f64(t));
        index.insert(tick.sample.header.stamp, tick.sample.sequence);
        let js = est.step(&tick.sample);
        let o = ctrl.step(&js)?;
        let answers = index
            .lookup(js.header.stamp)
            .unwrap_or(tick.sample.sequence);
        cmds = vec![command(
            &map,
            ControlOutput {
                u: o.u,
                armed: o.armed,
            },
            k + 1,
            answers,
            &js.header,
        )];
        est.command(&cmds[0]);
        let p = &tick.true_state.position;
        let v = &tick.true_state.velocity;
        out.max_abs_y_m = out.max_abs_y_m.max(p[0].abs());
        out.max_abs_ydot_m_s = out.max_abs_ydot_m_s.max(v[0].abs());
        out.max_abs_u = out.max_abs_u.max(o.u.abs());
        ever_left_rail |= p[0].abs() > r.plant.limits.position;
        if o.plan_time < t_plan && matches!(o.mode, Mode::TwoDof | Mode::Feedforward) {
            let refp = reference.at(o.plan_time);
            for i in 0..n {
                let e = wrap_deg(p[1 + i] - refp.x[1 + i]);
                out.tracking_rms_deg[i] += e * e;
                out.tracking_max_deg[i] = out.tracking_max_deg[i].max(e.abs());
                if e.abs() > 10.0 && out.divergence_time_s.is_none() {
                    out.divergence_time_s = Some(o.plan_time);
                }
            }
            tracked += 1;
        }
        if t >= t_plan {
            out.u_rms_after_t += o.u * o.u;
            after += 1;
            for i in 0..n {
                let e = wrap_deg(p[1 + i] - target[1 + i]).abs();
                out.max_error_after_t_deg[i] = out.max_error_after_t_deg[i].max(e);
            }
        }
    }
    for v in &mut out.tracking_rms_deg {
        *v = (*v / tracked.max(1) as f64).sqrt();
    }
    out.u_rms_after_t = (out.u_rms_after_t / after.max(1) as f64).sqrt();
    out.sim_seconds = sim.time();
    out.final_mode = ctrl.mode().name().into();
    out.reason = ctrl.reason().into();
    out.success = ctrl.mode() == Mode::Balance
        && !ever_left_rail
        && sim.stats().end_stop_ticks == 0
        && out
            .max_error_after_t_deg
            .iter()
            .all(|&e| e < r.tolerance_deg);
    Ok(out)
}

fn wrap_deg(a: f64) -> f64 {
    let d = a.to_degrees().rem_euclid(360.0);
    if d > 180.0 {
        d - 360.0
    } else {
        d
    }
}
