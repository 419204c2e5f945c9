//! The rotary-pendulum controller as pure logic: energy swing-up from hanging,
//! the catch, and balancing by the shrinking-horizon deadbeat controller (or
//! by LQR, the comparison).
//!
//! [`DeadbeatController::step`] takes the joint state (names `arm`,
//! `pendulum`; positions \[rad\], velocities [rad/s]; the pendulum angle from
//! upright, any multiple of 2π) and the time t \[s\] it belongs to, and returns
//! the motor voltage \[V\]. It is called once per unit sample (1 kHz by
//! default); every T it takes a deadbeat sample.
//!
//! ## State
//!
//! With `observer: model` (default) only the measured angles of the joint
//! state are used; the rates come from [`crate::observer::StateObserver`]
//! (nonlinear prediction with the applied voltage, steady-state Kalman gain).
//! With `observer: none` the joint state's rates are used as they are.
//!
//! ## Actuation delay
//!
//! The unit applies a command at the tick after the sample it answers
//! (`pendulum_sim`'s tick semantics), so the voltage computed from the sample
//! at t_k acts over [t_{k+1}, t_{k+2}]. With `actuation_delay_ticks = d` the
//! controller predicts the state d ticks ahead with the nonlinear model over
//! the voltages already sent, and evaluates the law there (at t + d·tick).
//!
//! ## Balance (deadbeat)
//!
//! The plant voltage is `V = −K x + w` every call (the pre-stabilising state
//! feedback at the unit rate), where w is the smoothing element's output,
//! propagated here exactly (matrix exponential) with the deadbeat input u held
//! between deadbeat samples. At a deadbeat sample j of an *episode* (started
//! at a set-point change, at the catch, or when the settled error exceeds
//! `disturbance_threshold`), the remaining horizon M = N − j is re-solved from
//! the measured augmented state ξ = [θ, α, θ̇, α̇, w, ẇ/ωn] (shrinking
//! horizon, so the sequence is feedback): [`Augmented::solve`] while M ≥ 6,
//! the least-squares tail [`Augmented::solve_tail`] for M < 6 (which equals the
//! nominal remainder on the nominal trajectory). After N samples u = u_ss is
//! held. If the bounded problem is infeasible at the catch
//! ([`DeadbeatError::HorizonTooShort`]), u = u_ss is held — the
//! pre-stabilising feedback alone balances — and the episode restarts at the
//! next sample; these are counted.
//!
//! ## Swing-up (Åström & Furuta 2000)
//!
//! Pendulum energy `E = ½ Ĵ_p α̇² + m_p g l_p (cos α − 1)` (0 upright at
//! rest). Arm acceleration `a = sat(k_E (E − E_ref) sign(α̇ cos α)) − k_θ (θ −
//! θ_ref) − k_θ̇ θ̇`, which makes `dE/dt = m_p l_p L_r k_E |E − E_ref| |α̇ cos α|
//! > 0` while E < E_ref (unsaturated, arm terms aside). The arm acceleration
//! is realised by computed torque
//! ([`RotaryPendulum::torque_for_arm_accel`]: the pendulum's reaction
//! compensated — on this rig the pendulum's m_p L_r² is 3/4 of the arm-side
//! inertia, and without it the arm barely moves at the pendulum's frequency)
//! and `V = R_m τ / k_t + k_m θ̇`. When |α|
//! (wrapped) < `catch_angle_deg` the balance controller takes over with the
//! filter initialised so that V is continuous (w = V + K x, ẇ = 0); when
//! |α| > `fall_angle_deg` while balancing, the swing-up resumes.

use nalgebra::{DMatrix, DVector, RowDVector};
use pendulum_model::rotary::{RotaryPendulum, RotaryRig};
use pendulum_model::wrap_pi;
use pendulum_msgs::JointState;

use crate::config::{BalanceMode, DeadbeatConfig};
use crate::design::{Augmented, Target, Weights, AUG_DIM, FILTER_RATE, FILTER_W};
use crate::expm::zoh;
use crate::DeadbeatError;

/// Joint names of the rotary rig, in publishing order.
pub const JOINT_NAMES: [&str; 2] = ["arm", "pendulum"];

/// What the controller is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// Energy swing-up.
    SwingUp,
    /// Deadbeat episode, at deadbeat sample `index` (0..N) of it.
    Deadbeat {
        /// Samples taken in this episode.
        index: usize,
    },
    /// Deadbeat settled: u = u_ss held.
    Hold,
    /// LQ balance (the comparison controller).
    Lq,
}

/// One step's result.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// Motor voltage \[V\] (clamped to the limit).
    pub voltage: f64,
    /// Mode after this step.
    pub mode: ControlMode,
    /// Deadbeat input u held now \[V\] (0 in swing-up and LQ).
    pub u: f64,
    /// Smoothing element output w \[V\].
    pub w: f64,
    /// Whether a deadbeat sample was taken at this step.
    pub deadbeat_sample: bool,
    /// Pendulum energy relative to upright at rest [J].
    pub energy: f64,
}

/// Counters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ControllerStats {
    /// Deadbeat episodes started.
    pub episodes: u64,
    /// Full solves (M ≥ 6).
    pub solves: u64,
    /// Least-squares tail solves (M < 6).
    pub tail_solves: u64,
    /// Solves that failed (held u_ss instead).
    pub failures: u64,
    /// The last failure.
    pub last_failure: Option<String>,
    /// Catches (swing-up → balance).
    pub catches: u64,
    /// Falls (balance → swing-up).
    pub falls: u64,
}

#[derive(Debug, Clone)]
struct Episode {
    index: usize,
}

/// The controller (see the module docs).
#[derive(Debug, Clone)]
pub struct DeadbeatController {
    cfg: DeadbeatConfig,
    model: RotaryPendulum,
    aug: Augmented,
    weights: Weights,
    lq_k: RowDVector<f64>,
    mode: ControlMode,
    /// [w, ẇ/ωn].
    filter: [f64; 2],
    u: f64,
    last_time: Option<f64>,
    last_voltage: f64,
    setpoint: f64,
    pending_setpoint: Option<f64>,
    target: Target,
    episode: Option<Episode>,
    /// The sequence of the last solve (absolute u, V) and the position in it.
    plan: Vec<f64>,
    plan_pos: usize,
    pending_start: bool,
    next_sample: f64,
    filter_zoh: Option<(f64, DMatrix<f64>, DVector<f64>)>,
    /// Voltages computed but not yet applied (oldest first), `actuation_delay_ticks` long.
    in_flight: std::collections::VecDeque<f64>,
    observer: Option<crate::observer::StateObserver>,
    stats: ControllerStats,
}

impl DeadbeatController {
    /// A controller for `rig` with `cfg` (validated here), starting in
    /// swing-up with the arm set-point 0.
    pub fn new(rig: &RotaryRig, cfg: DeadbeatConfig) -> Result<Self, DeadbeatError> {
        cfg.validate()?;
        let model = RotaryPendulum::new(rig).map_err(|e| DeadbeatError::Model(e.to_string()))?;
        let (a, b) = model
            .linearize(0.0)
            .map_err(|e| DeadbeatError::Model(e.to_string()))?;
        let aug = Augmented::new_digital(&a, &b, &cfg.design_params(), cfg.tick_s())?;
        let q = DMatrix::from_diagonal(&DVector::from_column_slice(&cfg.lq_q));
        let r = DMatrix::from_element(1, 1, cfg.lq_r);
        let lq =
            pendulum_model::lqr(&a, &b, &q, &r).map_err(|e| DeadbeatError::Model(e.to_string()))?;
        let lq_k = RowDVector::from_iterator(4, lq.k.row(0).iter().copied());
        let target = aug.arm_target(0.0)?;
        let observer = match cfg.observer {
            crate::config::ObserverKind::Model => Some(crate::observer::StateObserver::new(
                &model,
                cfg.tick_s(),
                cfg.observer_accel_noise,
                cfg.observer_meas_noise,
            )?),
            crate::config::ObserverKind::None => None,
        };
        Ok(DeadbeatController {
            weights: cfg.weights(),
            cfg,
            model,
            aug,
            lq_k,
            mode: ControlMode::SwingUp,
            filter: [0.0; 2],
            u: 0.0,
            last_time: None,
            last_voltage: 0.0,
            setpoint: 0.0,
            pending_setpoint: None,
            target,
            episode: None,
            plan: Vec::new(),
            plan_pos: 0,
            pending_start: false,
            next_sample: 0.0,
            filter_zoh: None,
            in_flight: std::collections::VecDeque::new(),
            observer,
            stats: ControllerStats::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DeadbeatConfig {
        &self.cfg
    }

    /// The augmented plant (pre-stabilising gain, Φ, Γ).
    pub fn augmented(&self) -> &Augmented {
        &self.aug
    }

    /// The LQ gain (1×4) of the comparison controller [V/rad, V s/rad].
    pub fn lq_gain(&self) -> &RowDVector<f64> {
        &self.lq_k
    }

    /// Current mode.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// Counters.
    pub fn stats(&self) -> &ControllerStats {
        &self.stats
    }

    /// The arm set-point in use \[rad\].
    pub fn setpoint(&self) -> f64 {
        self.setpoint
    }

    /// Requests an arm set-point \[rad\]; the deadbeat takes it at its next
    /// sample (starting an episode), the LQ and swing-up at once.
    pub fn set_arm_setpoint(&mut self, theta: f64) -> Result<(), DeadbeatError> {
        if !theta.is_finite() {
            return Err(DeadbeatError::Config(format!(
                "set-point {theta}: not finite"
            )));
        }
        match self.mode {
            ControlMode::Deadbeat { .. } | ControlMode::Hold => self.pending_setpoint = Some(theta),
            _ => {
                self.setpoint = theta;
                self.target = self.aug.arm_target(theta)?;
            }
        }
        Ok(())
    }

    /// Starts in balance (skipping the swing-up), e.g. for a test from near upright.
    pub fn start_balancing(&mut self) {
        self.mode = if self.cfg.balance == BalanceMode::Lq {
            ControlMode::Lq
        } else {
            ControlMode::Hold
        };
        self.filter = [self.target.xi[FILTER_W], 0.0];
        self.u = self.target.u_ss;
        self.episode = None;
        self.next_sample = self.last_time.unwrap_or(0.0);
        self.pending_start = true;
    }

    /// The state `[θ, α, θ̇, α̇]` of a joint state (names `arm`, `pendulum`).
    pub fn state_of(js: &JointState) -> Result<[f64; 4], DeadbeatError> {
        if js.name.len() != 2 || js.name[0] != JOINT_NAMES[0] || js.name[1] != JOINT_NAMES[1] {
            return Err(DeadbeatError::BadState(format!(
                "names {:?}, expected {:?}",
                js.name, JOINT_NAMES
            )));
        }
        if js.position.len() != 2 || js.velocity.len() != 2 {
            return Err(DeadbeatError::BadState(format!(
                "{} positions, {} velocities: expected 2 each",
                js.position.len(),
                js.velocity.len()
            )));
        }
        let x = [
            js.position[0],
            js.position[1],
            js.velocity[0],
            js.velocity[1],
        ];
        if x.iter().any(|v| !v.is_finite()) {
            return Err(DeadbeatError::BadState("non-finite value".into()));
        }
        Ok(x)
    }

    /// One control step at time `t` \[s\] (non-decreasing; a jump back or a gap
    /// over 1 s re-times without integrating the filter over it).
    pub fn step(&mut self, js: &JointState, t: f64) -> Result<StepOutput, DeadbeatError> {
        let x = Self::state_of(js)?;
        if !t.is_finite() {
            return Err(DeadbeatError::BadState(format!("time {t}: not finite")));
        }
        // The state: the model-based observer's, from the measured angles.
        let x = match &mut self.observer {
            Some(o) => o.update([x[0], x[1]], t)?,
            None => x,
        };
        // Actuation delay: the voltage computed now acts `d` ticks later, so
        // the law is evaluated on the state predicted (nonlinear model, RK4)
        // over the voltages already on their way, at t + d·tick.
        let d = self.cfg.actuation_delay_ticks as usize;
        let tick = self.cfg.tick_s();
        let (x, t) = if d == 0 {
            (x, t)
        } else {
            let mut xp = x;
            for i in 0..d {
                let v = self.in_flight.get(i).copied().unwrap_or(0.0);
                for _ in 0..4 {
                    xp = self
                        .model
                        .rk4_step(&xp, v, tick / 4.0)
                        .map_err(|e| DeadbeatError::Model(e.to_string()))?;
                }
            }
            (xp, t + d as f64 * tick)
        };
        let dt = match self.last_time {
            Some(t0) if t > t0 && t - t0 <= 1.0 => t - t0,
            _ => 0.0,
        };
        if dt > 0.0 {
            self.propagate_filter(dt)?;
        }
        if self.last_time.is_some_and(|t0| t < t0 || t - t0 > 1.0) {
            self.next_sample = t;
        }
        self.last_time = Some(t);
        let alpha = wrap_pi(x[1]);
        let xw = [x[0], alpha, x[2], x[3]];
        let energy = self.model.pendulum_energy(alpha, x[3]);
        let limit = self
            .cfg
            .voltage_limit_v
            .min(self.model.rig().motor.voltage_limit);
        let mut sampled = false;

        // Mode transitions.
        match self.mode {
            ControlMode::SwingUp => {
                if alpha.abs() < self.cfg.swing_up.catch_angle_deg.to_radians() {
                    self.stats.catches += 1;
                    self.catch(&xw, t);
                }
            }
            _ => {
                if alpha.abs() > self.cfg.fall_angle_deg.to_radians() {
                    self.stats.falls += 1;
                    self.mode = ControlMode::SwingUp;
                    self.episode = None;
                    self.u = 0.0;
                }
            }
        }

        let voltage = match self.mode {
            ControlMode::SwingUp => self.swing_up_voltage(&xw, energy),
            ControlMode::Lq => {
                if let Some(sp) = self.pending_setpoint.take() {
                    self.setpoint = sp;
                }
                let e = [xw[0] - self.setpoint, xw[1], xw[2], xw[3]];
                -(0..4).map(|i| self.lq_k[i] * e[i]).sum::<f64>()
            }
            ControlMode::Deadbeat { .. } | ControlMode::Hold => {
                let tick = self.cfg.tick_s();
                if t >= self.next_sample - 0.5 * tick {
                    sampled = true;
                    self.deadbeat_sample(&xw)?;
                    self.next_sample += self.cfg.period_s;
                    if self.next_sample <= t {
                        self.next_sample = t + self.cfg.period_s;
                    }
                }
                let kx: f64 = (0..4).map(|i| self.aug.k[i] * xw[i]).sum();
                -kx + self.filter[0]
            }
        };
        let voltage = voltage.clamp(-limit, limit);
        self.last_voltage = voltage;
        // The voltage applied from now to the next step: this one without a
        // delay, else the oldest one in flight.
        let applied_next = if d == 0 {
            voltage
        } else {
            self.in_flight.front().copied().unwrap_or(0.0)
        };
        if let Some(o) = &mut self.observer {
            o.applied(applied_next);
        }
        if d > 0 {
            self.in_flight.push_back(voltage);
            while self.in_flight.len() > d {
                self.in_flight.pop_front();
            }
        }
        Ok(StepOutput {
            voltage,
            mode: self.mode,
            u: self.u,
            w: self.filter[0],
            deadbeat_sample: sampled,
            energy,
        })
    }

    fn catch(&mut self, xw: &[f64; 4], t: f64) {
        self.episode = None;
        if self.cfg.balance == BalanceMode::Lq {
            self.mode = ControlMode::Lq;
            return;
        }
        // Voltage continuity: w = V + K x, filter at rest; u held at w until
        // the first deadbeat sample (now).
        let kx: f64 = (0..4).map(|i| self.aug.k[i] * xw[i]).sum();
        self.filter = [self.last_voltage + kx, 0.0];
        self.u = self.filter[0];
        self.mode = ControlMode::Hold;
        self.next_sample = t;
        self.pending_start = true;
    }

    fn weighted_error(&self, xw: &[f64; 4]) -> f64 {
        let t = &self.target.xi;
        (xw[0] - t[0])
            .abs()
            .max(xw[1].abs())
            .max((xw[2] * self.cfg.disturbance_rate_weight_s).abs())
            .max((xw[3] * self.cfg.disturbance_rate_weight_s).abs())
    }

    fn deadbeat_sample(&mut self, xw: &[f64; 4]) -> Result<(), DeadbeatError> {
        if let Some(sp) = self.pending_setpoint.take() {
            self.setpoint = sp;
            self.target = self.aug.arm_target(sp)?;
            self.episode = Some(Episode { index: 0 });
            self.stats.episodes += 1;
        }
        if self.episode.is_none()
            && (self.pending_start || self.weighted_error(xw) > self.cfg.disturbance_threshold)
        {
            self.episode = Some(Episode { index: 0 });
            self.stats.episodes += 1;
        }
        self.pending_start = false;
        let n = self.cfg.horizon;
        let Some(ep) = self.episode.clone() else {
            self.u = self.target.u_ss;
            self.mode = ControlMode::Hold;
            return Ok(());
        };
        let mut xi = DVector::zeros(AUG_DIM);
        for i in 0..4 {
            xi[i] = xw[i];
        }
        xi[FILTER_W] = self.filter[0];
        xi[FILTER_RATE] = self.filter[1];
        let e = &xi - &self.target.xi;
        let remaining = n - ep.index;
        // Re-solve from the measured state while at least `resolve_min` samples
        // remain (the first sample always solves); below that follow the plan
        // of the last solve (or, with `resolve_tail`, re-solve the tail by
        // least squares).
        let resolve_min = self.cfg.resolve_min_horizon.clamp(AUG_DIM, n);
        let result = if remaining >= resolve_min || ep.index == 0 || self.plan.is_empty() {
            self.stats.solves += 1;
            self.aug
                .solve(
                    &e,
                    remaining,
                    self.target.u_ss,
                    &self.weights,
                    self.cfg.input_limit_v,
                )
                .inspect(|seq| {
                    self.plan = seq.u.clone();
                    self.plan_pos = 0;
                })
        } else if self.cfg.resolve_tail && remaining < AUG_DIM {
            self.stats.tail_solves += 1;
            self.aug.solve_tail(&e, remaining, self.target.u_ss)
        } else {
            self.plan_pos += 1;
            Ok(crate::design::Sequence {
                u: vec![self
                    .plan
                    .get(self.plan_pos)
                    .copied()
                    .unwrap_or(self.target.u_ss)],
                u_ss: self.target.u_ss,
                terminal_error: f64::NAN,
                bounded: false,
                exact: false,
            })
        };
        match result {
            Ok(seq) => {
                let mut u = seq.u.first().copied().unwrap_or(self.target.u_ss);
                if let Some(l) = self.cfg.input_limit_v {
                    u = u.clamp(-l, l);
                }
                self.u = u;
                let index = ep.index + 1;
                if index >= n {
                    self.episode = None;
                    self.mode = ControlMode::Hold;
                } else {
                    self.episode = Some(Episode { index });
                    self.mode = ControlMode::Deadbeat { index };
                }
            }
            Err(err) => {
                // Hold the steady input; restart the episode at the next sample.
                self.stats.failures += 1;
                self.stats.last_failure = Some(err.to_string());
                self.u = self.target.u_ss;
                self.episode = Some(Episode { index: 0 });
                self.mode = ControlMode::Deadbeat { index: 0 };
            }
        }
        Ok(())
    }

    fn propagate_filter(&mut self, dt: f64) -> Result<(), DeadbeatError> {
        let stale = self
            .filter_zoh
            .as_ref()
            .is_none_or(|(d, _, _)| (d - dt).abs() > 1e-12);
        if stale {
            let (wn, z) = (self.cfg.omega_n, self.cfg.zeta);
            let a = DMatrix::from_row_slice(2, 2, &[0.0, wn, -wn, -2.0 * z * wn]);
            let b = DMatrix::from_row_slice(2, 1, &[0.0, wn]);
            let (p, g) = zoh(&a, &b, dt)?;
            self.filter_zoh = Some((dt, p, g.column(0).into_owned()));
        }
        if let Some((_, p, g)) = &self.filter_zoh {
            let f = self.filter;
            self.filter = [
                p[(0, 0)] * f[0] + p[(0, 1)] * f[1] + g[0] * self.u,
                p[(1, 0)] * f[0] + p[(1, 1)] * f[1] + g[1] * self.u,
            ];
        }
        Ok(())
    }

    fn swing_up_voltage(&self, xw: &[f64; 4], energy: f64) -> f64 {
        let s = &self.cfg.swing_up;
        let (alpha, td, ad) = (xw[1], xw[2], xw[3]);
        let de = energy - s.energy_offset;
        let dir = (ad * alpha.cos()).signum();
        let a_e = (s.energy_gain * de * dir).clamp(-s.max_accel, s.max_accel);
        let a = a_e - s.arm_gain * (xw[0] - self.setpoint) - s.arm_rate_gain * td;
        let tau = self.model.torque_for_arm_accel(xw, a);
        self.model.voltage_for_torque(tau, td)
    }
}
