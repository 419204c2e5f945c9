//! A swing-up (or any transition between two equilibria) in one process, in lockstep: the node set the DDS launch scripts run —
//! simulator (the plant, possibly with parameter error and encoder noise), estimator and
//! 2-DOF controller, the very node types of `pendulum-sim`, `pendulum-estimator` and
//! `pendulum-controller` — on [`pendulum_runtime::Lockstep`], with an observer node that
//! measures the run from the simulator's true state and the controller's status. The plant
//! starts at the plan's start state (its start equilibrium, plus the start error); with a
//! hold the controller first balances there with its LQR, then tracks the plan, then
//! balances at the plan's target. What `pendulum sweep` and `pendulum transitions --fly`
//! repeat with randomised errors, and `pendulum validate --plan` on a plant.

use pendulum_controller::node::{Autostart, ControllerConfig, ControllerNode, LawConfig};
use pendulum_controller::two_dof::{Mode, RefPoint, Reference, TwoDofLimits};
use pendulum_controller::LqWeights;
use pendulum_estimator::node::{Est, EstimatorNode};
use pendulum_estimator::{Estimator, EstimatorConfig};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{ControllerStatus, JointState, Plan};
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Lockstep, Message, Node, Ports, Qos, RunEnd};
use pendulum_sim::{Pacing, Plant, SimConfig, SimNode, SimNodeConfig, Simulator};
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
    /// Estimator settings (filter, observer bandwidth, EKF noise model); the rate is
    /// `rate_hz`.
    pub estimator: EstimatorConfig,
    /// Seconds to balance at the plan's start (mode `hold`, the controller's LQR there)
    /// before the plan starts; 0: the plan starts at the first sample.
    pub hold_s: f64,
    /// Seconds to balance after the plan's end.
    pub balance_s: f64,
    /// Seconds after the plan's end before the tolerance applies (0: from T on).
    pub settle_s: f64,
    /// Success: every link within this of the target for the balance window [deg].
    pub tolerance_deg: f64,
    /// Sample rate [Hz].
    pub rate_hz: f64,
    /// Weights of the balance LQR after T (the controller's `--balance-gain lqr`); `None`:
    /// the plan's final gain.
    pub balance_weights: Option<LqWeights>,
    /// Safe stop while tracking beyond this largest angle error [rad]; `None`: the
    /// controller's default ([`TwoDofLimits::for_rig`]).
    pub max_tracking_error: Option<f64>,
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
    /// Largest |θi − θi,target| over the balance window (from hold + T + settle) [deg], per
    /// link.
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
    /// RMS of the part of u above 50 Hz over the balance window [m/s²]: the square root of
    /// the window's power in the DFT bins above 50 Hz ([`power_above`]).
    pub u_rms_above_50hz_after_t: f64,
    /// Simulated seconds.
    pub sim_seconds: f64,
}

/// Measures a swing-up from the true state and the controller status (in process only).
struct Observer {
    name: String,
    topics: RigTopics,
    reference: Reference,
    /// The reference at a status's plan time (reused).
    point: RefPoint,
    target: Vec<f64>,
    /// Sample time at which the plan starts (the hold) [s].
    start_s: f64,
    /// Seconds after T before the tolerance applies.
    settle_s: f64,
    rail: f64,
    n: usize,
    /// The newest true state: its stamp and positions.
    last_true: Option<(pendulum_msgs::Time, Vec<f64>)>,
    out: SwingupOutcome,
    tracked: usize,
    /// u over the balance window (after T), one per status [m/s²].
    u_after: Vec<f64>,
    ever_left_rail: bool,
}

const OBS_TRUE: usize = 0;
const OBS_STATUS: usize = 1;

fn mode_of(name: &str) -> Mode {
    match name {
        "feedforward" => Mode::Feedforward,
        "two-dof" => Mode::TwoDof,
        "balance" => Mode::Balance,
        "safe-stop" => Mode::SafeStop,
        _ => Mode::Idle,
    }
}

impl Observer {
    fn true_state(&mut self, js: &JointState) {
        let (p, v) = (&js.position, &js.velocity);
        if p.len() != self.n + 1 || v.len() != self.n + 1 {
            return;
        }
        let o = &mut self.out;
        o.max_abs_y_m = o.max_abs_y_m.max(p[0].abs());
        o.max_abs_ydot_m_s = o.max_abs_ydot_m_s.max(v[0].abs());
        self.ever_left_rail |= p[0].abs() > self.rail;
        if js.header.stamp.as_secs_f64() >= self.start_s + self.reference.duration() + self.settle_s
        {
            for i in 0..self.n {
                let e = wrap_deg(p[1 + i] - self.target[1 + i]).abs();
                o.max_error_after_t_deg[i] = o.max_error_after_t_deg[i].max(e);
            }
        }
        match &mut self.last_true {
            Some((t, q)) => {
                *t = js.header.stamp;
                q.copy_from_slice(p);
            }
            None => self.last_true = Some((js.header.stamp, p.clone())),
        }
    }

    /// The controller's decision for a sample: the tracking error of the plant state at
    /// that sample against the plan at the controller's plan time.
    fn status(&mut self, s: &ControllerStatus) {
        let o = &mut self.out;
        o.max_abs_u = o.max_abs_u.max(s.u.abs());
        let t_plan = self.reference.duration();
        if s.header.stamp.as_secs_f64() >= self.start_s + t_plan {
            self.u_after.push(s.u);
        }
        if o.final_mode != s.mode {
            o.final_mode = s.mode.clone();
        }
        if o.reason != s.reason {
            o.reason = s.reason.clone();
        }
        let mode = mode_of(&s.mode);
        let Some((t, p)) = &self.last_true else {
            return;
        };
        if *t != s.header.stamp
            || s.plan_time >= t_plan
            || !matches!(mode, Mode::TwoDof | Mode::Feedforward)
        {
            return;
        }
        self.reference.at_into(s.plan_time, &mut self.point);
        for i in 0..self.n {
            let e = wrap_deg(p[1 + i] - self.point.x[1 + i]);
            o.tracking_rms_deg[i] += e * e;
            o.tracking_max_deg[i] = o.tracking_max_deg[i].max(e.abs());
            if e.abs() > 10.0 && o.divergence_time_s.is_none() {
                o.divergence_time_s = Some(s.plan_time);
            }
        }
        self.tracked += 1;
    }
}

impl Node for Observer {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<JointState>(self.topics.true_state(), Qos::STREAM);
        p.input::<ControllerStatus>(self.topics.controller_status(), Qos::STREAM);
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, _ctx: &mut Context<'_>) {
        match (input, msg) {
            (OBS_TRUE, Message::JointState(js)) => self.true_state(js),
            (OBS_STATUS, Message::ControllerStatus(s)) => self.status(s),
            _ => {}
        }
    }
}

/// Runs one lockstep swing-up. Errors only for a setup that cannot run (bad plan or rig).
pub fn run(r: &SwingupRun) -> anyhow::Result<SwingupOutcome> {
    let n = r.model.links.len();
    let map = ChannelMap::for_links(n);
    let model = pendulum_model::CartPendulum::new(&r.model)?;
    // x* as the plan's collocation scheme interpolates it, with the model the plan was made
    // for (what pendulum-controller does).
    let reference = Reference::from_plan(&r.plan, None)?.with_model(&model)?;
    let mut x0 = reference.at(0.0).x;
    for (i, e) in r.start_error.iter().enumerate().take(n) {
        x0[1 + i] += e;
    }
    let ns = pendulum_runtime::topics::CART_PENDULUM;
    let topics = RigTopics::new(ns);
    let t_plan = reference.duration();
    let period = 1.0 / r.rate_hz;
    let sim = Simulator::new(
        &r.plant,
        SimConfig {
            rate_hz: r.rate_hz,
            encoder_noise_counts: r.noise_counts,
            seed: r.seed,
            channels: map.clone(),
            frame_id: ns.into(),
            ..SimConfig::default()
        },
        &x0,
    )?;
    let est = Estimator::new(
        &r.model,
        map.clone(),
        &EstimatorConfig {
            rate_hz: r.rate_hz,
            ..r.estimator.clone()
        },
    )?;
    let mut limits = TwoDofLimits::for_rig(r.model.limits.acceleration, r.model.limits.position);
    limits.feedforward_lead = 1.5 * period;
    if let Some(e) = r.max_tracking_error {
        limits.max_tracking_error = e;
    }
    let controller = ControllerNode::new(ControllerConfig {
        ns: ns.into(),
        rig: r.model.clone(),
        // The plan is handed over in process, without a rig check.
        rig_hash: r.plan.rig_hash.clone(),
        map,
        rate_hz: r.rate_hz,
        law: LawConfig::Swingup {
            limits,
            balance_weights: r.balance_weights.clone(),
            start_after_s: r.hold_s,
            hold_at_start: r.hold_s > 0.0,
        },
        autostart: if r.feedforward_only {
            Autostart::Feedforward
        } else {
            Autostart::On
        },
        state_timeout_s: 0.02,
        exit_after_balance_s: None,
        hold_after_finish: false,
        max_position: (2.0 * r.model.limits.position, 1e3),
        max_rate: 1e3,
    })?;
    let observer = Observer {
        name: topics.node("observer"),
        topics: topics.clone(),
        target: reference.target().to_vec(),
        start_s: r.hold_s,
        settle_s: r.settle_s,
        rail: r.plant.limits.position,
        n,
        last_true: None,
        out: SwingupOutcome {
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
            u_rms_above_50hz_after_t: 0.0,
            sim_seconds: 0.0,
        },
        tracked: 0,
        u_after: Vec::with_capacity((r.balance_s * r.rate_hz) as usize + 1),
        ever_left_rail: false,
        point: reference.at(0.0),
        reference,
    };
    let mut ls = Lockstep::new().diagnostics_period(0.0);
    let sim_id = ls.add(SimNode::new(
        Plant::Cart(Box::new(sim)),
        SimNodeConfig {
            ns: ns.into(),
            pacing: Pacing::Lockstep {
                step_timeout_s: 1.0,
            },
            duration_s: Some(r.hold_s + t_plan + r.balance_s),
            impulses: vec![],
        },
    ));
    ls.add(EstimatorNode::new(ns, Est::Cart(Box::new(est)), None));
    let ctl_id = ls.add(controller);
    let obs_id = ls.add(observer);
    // The plan, as the planner's latched publication reaches a controller that starts.
    ls.inject(&topics.plan(), r.plan.clone());
    match ls.run(None, None)? {
        RunEnd::Finished { .. } => {}
        other => anyhow::bail!("the lockstep run ended early: {other:?}"),
    }
    ls.stop();
    let sim = ls.node::<SimNode>(sim_id)?;
    let end_stop_ticks = sim.plant().stats().end_stop_ticks;
    let sim_seconds = sim.plant().time();
    let mode = ls.node::<ControllerNode>(ctl_id)?.mode();
    let obs = ls.node::<Observer>(obs_id)?;
    let mut out = obs.out.clone();
    for v in &mut out.tracking_rms_deg {
        *v = (*v / obs.tracked.max(1) as f64).sqrt();
    }
    let u = &obs.u_after;
    out.u_rms_after_t = (u.iter().fold(0.0, |s, v| s + v * v) / u.len().max(1) as f64).sqrt();
    out.u_rms_above_50hz_after_t = power_above(u, r.rate_hz, 50.0).sqrt();
    out.sim_seconds = sim_seconds;
    out.success = mode == Mode::Balance
        && !obs.ever_left_rail
        && end_stop_ticks == 0
        && out
            .max_error_after_t_deg
            .iter()
            .all(|&e| e < r.tolerance_deg);
    Ok(out)
}

/// `a` \[rad\] in degrees, wrapped into (−180°, 180°].
fn wrap_deg(a: f64) -> f64 {
    pendulum_model::wrap_deg(a.to_degrees())
}

/// Mean-square power [unit²] of the samples `x` (rate `rate_hz` [Hz]) in the DFT bins of the
/// whole record above `f_hz`: by Parseval, the mean square of `x` less the power of the bins
/// 0..=⌊f N / rate⌋ and their mirror images (Goertzel recurrences, one per bin). 0 for an
/// empty record; the whole mean square when `f_hz` is 0 or less; 0 from Nyquist up.
pub fn power_above(x: &[f64], rate_hz: f64, f_hz: f64) -> f64 {
    let n = x.len();
    if n == 0 {
        return 0.0;
    }
    let nf = n as f64;
    let total = x.iter().map(|v| v * v).sum::<f64>() / nf;
    if f_hz <= 0.0 {
        return total;
    }
    if 2.0 * f_hz >= rate_hz {
        return 0.0;
    }
    let k_max = ((f_hz * nf / rate_hz).floor() as usize).min((n - 1) / 2);
    let mut low = 0.0;
    for k in 0..=k_max {
        let c = 2.0 * (std::f64::consts::TAU * k as f64 / nf).cos();
        let (mut s1, mut s2) = (0.0, 0.0);
        for &v in x {
            let s0 = v + c * s1 - s2;
            s2 = s1;
            s1 = s0;
        }
        // |X_k|² of the record's DFT X_k = Σ x_j e^{−2πi kj/N}.
        let p = s1 * s1 + s2 * s2 - c * s1 * s2;
        low += if k == 0 { p } else { 2.0 * p };
    }
    (total - low / (nf * nf)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::power_above;

    /// Two sines on whole bins: 1 m/s² at 10 Hz and 0.5 m/s² at 120 Hz, 2 s at 1 kHz.
    #[test]
    fn power_above_splits_two_sines() {
        let x: Vec<f64> = (0..2000)
            .map(|j| {
                let t = j as f64 / 1000.0;
                (std::f64::consts::TAU * 10.0 * t).sin()
                    + 0.5 * (std::f64::consts::TAU * 120.0 * t).sin()
            })
            .collect();
        let total = power_above(&x, 1000.0, 0.0);
        assert!((total - (0.5 + 0.125)).abs() < 1e-9, "total {total}");
        let high = power_above(&x, 1000.0, 50.0);
        assert!((high - 0.125).abs() < 1e-9, "above 50 Hz {high}");
        assert!(power_above(&x, 1000.0, 200.0) < 1e-9);
        assert_eq!(power_above(&[], 1000.0, 50.0), 0.0);
    }
}
