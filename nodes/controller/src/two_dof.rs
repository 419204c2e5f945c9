//! The 2-DOF swing-up controller of paper 1 (Fig. 8–9): feedforward u*(t) plus time-varying
//! LQ feedback `u = u*(τ) − K(τ) (x − x*(τ))` along a planned transition, then the constant LQR
//! at the target equilibrium; a feedforward-only mode for comparison; and a safe stop.
//!
//! Time τ is the plan time: the joint state's stamp minus the stamp at which the run started.
//! State x = [y, θ1…θN, ẏ, θ̇1…θ̇N, ∫y] (2N+3); the controller integrates ∫y itself from the
//! estimated y (from the start of the run).
//!
//! ## Modes
//!
//! | mode | output | leaves for |
//! |---|---|---|
//! | `Idle` | disarmed, u = 0 | `Hold` on [`TwoDof::hold`]; `Feedforward` / `TwoDof` on [`TwoDof::start`] |
//! | `Hold` | −K_h (x − x*(0)): balance at the plan's start | `Feedforward` / `TwoDof` on [`TwoDof::start`]; `SafeStop` on a rail or angle limit |
//! | `Feedforward` | u*(τ) | `Balance` at τ ≥ T; `SafeStop` on a rail or divergence limit |
//! | `TwoDof` | u*(τ) − K(τ)(x − x*(τ)) | same |
//! | `Balance` | −K_f (x − x_target) | `SafeStop` on a rail or angle limit |
//! | `SafeStop` | brakes the cart to rest (|u| ≤ the rig's limit), then disarmed | `Idle` on [`TwoDof::reset`] |
//!
//! The safe stop is entered when the cart comes within `rail_margin` of the rail end, when the
//! tracking error ‖x − x*‖ (angles only, wrapped) exceeds `max_tracking_error` while tracking,
//! when a joint leaves `max_balance_angle` of the target in balance (of the start in hold), or
//! on [`TwoDof::stop`].

use pendulum_model::{wrap_pi, CartPendulum, Scheme};
use pendulum_msgs::{JointState, Plan};

/// Errors of building a reference or stepping the controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TwoDofError {
    /// The plan's arrays do not fit together.
    #[error("plan: {0}")]
    BadPlan(String),
    /// A joint state that cannot be used.
    #[error("bad joint state: {0}")]
    BadState(String),
}

/// A planned trajectory to track: x*(t), u*(t), K(t) on a time grid, and the final LQR gain.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    n: usize,
    times: Vec<f64>,
    states: Vec<f64>,
    inputs: Vec<f64>,
    gains: Vec<f64>,
    final_gain: Vec<f64>,
    scheme: Scheme,
    /// With [`Reference::with_model`]: the points' states and f(x_j, u_j) as rows, for the
    /// scheme's own state interpolant (cubic Hermite for Hermite–Simpson).
    cubic: Option<Rows>,
}

/// Plan states and their derivatives f(x_j, u_j), one row per point.
type Rows = (Vec<Vec<f64>>, Vec<Vec<f64>>);

/// The reference at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct RefPoint {
    /// x*(τ) (2N+3).
    pub x: Vec<f64>,
    /// u*(τ) [m/s²].
    pub u: f64,
    /// K(τ) (2N+3).
    pub k: Vec<f64>,
}

impl Reference {
    /// A reference from plan arrays: `times` (P, increasing from 0), `states` (P × n
    /// row-major), `inputs` (P), `gains` (P × n row-major), `final_gain` (n).
    pub fn new(
        times: Vec<f64>,
        states: Vec<f64>,
        inputs: Vec<f64>,
        gains: Vec<f64>,
        final_gain: Vec<f64>,
        state_dim: usize,
        scheme: Scheme,
    ) -> Result<Self, TwoDofError> {
        let p = times.len();
        let n = state_dim;
        let bad = |m: String| Err(TwoDofError::BadPlan(m));
        if p < 2 || n < 5 || !(n - 3).is_multiple_of(2) {
            return bad(format!("{p} points of state dimension {n}"));
        }
        if states.len() != p * n || inputs.len() != p || gains.len() != p * n {
            return bad(format!(
                "{p} points need {} states, {p} inputs and {} gains; got {}, {} and {}",
                p * n,
                p * n,
                states.len(),
                inputs.len(),
                gains.len()
            ));
        }
        if final_gain.len() != n {
            return bad(format!(
                "final gain has {} entries, expected {n}",
                final_gain.len()
            ));
        }
        let all = times
            .iter()
            .chain(&states)
            .chain(&inputs)
            .chain(&gains)
            .chain(&final_gain);
        if all.into_iter().any(|v| !v.is_finite()) {
            return bad("non-finite value".into());
        }
        if times[0].abs() > 1e-12 || times.windows(2).any(|w| w[1] <= w[0]) {
            return bad("times must start at 0 and increase".into());
        }
        if scheme == Scheme::HermiteSimpson && p.is_multiple_of(2) {
            return bad(format!(
                "{p} points: Hermite–Simpson plans have 2N+1 (with midpoints)"
            ));
        }
        Ok(Reference {
            n,
            times,
            states,
            inputs,
            gains,
            final_gain,
            scheme,
            cubic: None,
        })
    }

    /// The same reference with x*(τ) interpolated as the plan's collocation scheme does
    /// (`pendulum_model::interp`: cubic Hermite through the knot states and ẋ = f(x, u) of
    /// `model` for Hermite–Simpson, the quadratic for trapezoidal) instead of linearly.
    /// `model` must be the rig the plan was made for. Refused if the model does not fit the
    /// plan's state dimension or gives a non-finite derivative.
    pub fn with_model(mut self, model: &CartPendulum) -> Result<Self, TwoDofError> {
        if model.state_dim() != self.n {
            return Err(TwoDofError::BadPlan(format!(
                "the model has {} states, the plan {}",
                model.state_dim(),
                self.n
            )));
        }
        let rows: Vec<Vec<f64>> = self.states.chunks(self.n).map(|r| r.to_vec()).collect();
        let mut derivs = Vec::with_capacity(rows.len());
        for (x, &u) in rows.iter().zip(&self.inputs) {
            let mut f = vec![0.0; self.n];
            model
                .derivative_into(x, u, &mut f)
                .map_err(|e| TwoDofError::BadPlan(format!("model: {e}")))?;
            if f.iter().any(|v| !v.is_finite()) {
                return Err(TwoDofError::BadPlan("non-finite model derivative".into()));
            }
            derivs.push(f);
        }
        self.cubic = Some((rows, derivs));
        Ok(self)
    }

    /// The reference of a `pendulum_msgs/Plan`, refused unless it is usable (converged,
    /// verified, with gains), has one input, and was planned for the rig whose file hashes to
    /// `rig_hash` (FNV-1a 64, hex; `None` skips that check).
    pub fn from_plan(plan: &Plan, rig_hash: Option<&str>) -> Result<Self, TwoDofError> {
        if let Some(h) = rig_hash {
            if plan.rig_hash != h {
                return Err(TwoDofError::BadPlan(format!(
                    "the plan is for rig {:?} (file hash {}), this controller runs rig file hash {h}",
                    plan.rig_name, plan.rig_hash
                )));
            }
        }
        if !plan.usable {
            return Err(TwoDofError::BadPlan(format!(
                "plan {} -> {} is not usable (status {})",
                plan.from_equilibrium, plan.to_equilibrium, plan.status
            )));
        }
        if plan.input_dim != 1 {
            return Err(TwoDofError::BadPlan(format!(
                "{} inputs; the cart pendulum has one",
                plan.input_dim
            )));
        }
        let scheme: Scheme = plan.scheme.parse().map_err(TwoDofError::BadPlan)?;
        Reference::new(
            plan.times.clone(),
            plan.states.clone(),
            plan.inputs.clone(),
            plan.gains.clone(),
            plan.final_gain.clone(),
            plan.state_dim as usize,
            scheme,
        )
    }

    /// Duration T [s].
    pub fn duration(&self) -> f64 {
        *self.times.last().expect("at least two points")
    }

    /// State dimension 2N+3.
    pub fn state_dim(&self) -> usize {
        self.n
    }

    /// The final state x*(T) (the target equilibrium).
    pub fn target(&self) -> &[f64] {
        &self.states[self.states.len() - self.n..]
    }

    /// The LQR gain at the target.
    pub fn final_gain(&self) -> &[f64] {
        &self.final_gain
    }

    /// The reference at plan time `tau` [s], clamped to [0, T]. K is interpolated linearly,
    /// u* as the scheme assumed, x* linearly or (after [`Self::with_model`]) as the scheme
    /// assumed. Allocates the point; [`Self::at_into`] reuses one.
    pub fn at(&self, tau: f64) -> RefPoint {
        let mut r = RefPoint {
            x: vec![0.0; self.n],
            u: 0.0,
            k: vec![0.0; self.n],
        };
        self.at_into(tau, &mut r);
        r
    }

    /// [`Self::at`] into `out` (its vectors resized to 2N+3 if they are not, so a point
    /// reused from step to step allocates nothing).
    pub fn at_into(&self, tau: f64, out: &mut RefPoint) {
        let (t, i, s) = self.locate(tau);
        let n = self.n;
        out.x.resize(n, 0.0);
        out.k.resize(n, 0.0);
        let (a, b) = (i * n, (i + 1) * n);
        match &self.cubic {
            Some((rows, derivs)) => {
                self.scheme
                    .state_into(&self.times, rows, derivs, t, &mut out.x);
            }
            None => lerp_into(
                &self.states[a..a + n],
                &self.states[b..b + n],
                s,
                &mut out.x,
            ),
        }
        lerp_into(&self.gains[a..a + n], &self.gains[b..b + n], s, &mut out.k);
        out.u = self.scheme.input_at(&self.times, &self.inputs, t);
    }

    /// u*(τ) alone [m/s²] (what [`Self::at`] gives as `u`), e.g. at the feedforward lead.
    pub fn u_at(&self, tau: f64) -> f64 {
        let t = tau.clamp(0.0, self.duration());
        self.scheme.input_at(&self.times, &self.inputs, t)
    }

    /// The clamped time t, the interval [i, i+1] of the points containing it and the
    /// fraction s of the way through it.
    fn locate(&self, tau: f64) -> (f64, usize, f64) {
        let t = tau.clamp(0.0, self.duration());
        let p = self.times.len();
        let i = match self.times.partition_point(|&x| x <= t) {
            0 => 0,
            j => (j - 1).min(p - 2),
        };
        let (t0, t1) = (self.times[i], self.times[i + 1]);
        let s = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        (t, i, s)
    }
}

/// `out = a (1 − s) + b s`, element by element.
fn lerp_into(a: &[f64], b: &[f64], s: f64, out: &mut [f64]) {
    for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
        *o = a * (1.0 - s) + b * s;
    }
}

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Outputs off, waiting for a start.
    Idle,
    /// Constant LQR at the plan's start state x*(0), waiting for a start (a transition from
    /// an unstable equilibrium begins balanced there).
    Hold,
    /// Feedforward only: u*(τ).
    Feedforward,
    /// Feedforward plus time-varying LQ feedback.
    TwoDof,
    /// Constant LQR at the target after T.
    Balance,
    /// Braking the cart to rest, then outputs off.
    SafeStop,
}

impl Mode {
    /// Lower-case name (`idle`, `hold`, `feedforward`, `two-dof`, `balance`, `safe-stop`).
    pub fn name(self) -> &'static str {
        match self {
            Mode::Idle => "idle",
            Mode::Hold => "hold",
            Mode::Feedforward => "feedforward",
            Mode::TwoDof => "two-dof",
            Mode::Balance => "balance",
            Mode::SafeStop => "safe-stop",
        }
    }
}

/// Limits of the 2-DOF controller.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoDofLimits {
    /// Largest |u| [m/s²] (the rig's acceleration limit).
    pub u_max: f64,
    /// Rail half-length [m].
    pub rail: f64,
    /// Safe stop when |y| > rail − rail_margin [m].
    pub rail_margin: f64,
    /// Safe stop while tracking when the largest angle error |θ − θ*| exceeds this [rad].
    pub max_tracking_error: f64,
    /// Safe stop in balance when a joint is further than this from the target [rad].
    pub max_balance_angle: f64,
    /// Safe stop braking: u = −ẏ / brake_time, clamped to u_max [s].
    pub brake_time: f64,
    /// Below this |ẏ| [m/s] the safe stop turns the outputs off.
    pub rest_speed: f64,
    /// How far ahead u*(τ) is evaluated [s]: a command computed from the sample at t_k acts
    /// over [t_k+1, t_k+2], so 1.5 sample periods centres the feedforward on that interval.
    pub feedforward_lead: f64,
}

impl TwoDofLimits {
    /// Defaults for a rig with acceleration limit `u_max` and rail half-length `rail`:
    /// 5 cm rail margin, 0.5 rad tracking error, 30° in balance, 50 ms braking, 1 cm/s rest,
    /// no feedforward lead (set it to 1.5 sample periods on a unit with a one-tick delay).
    pub fn for_rig(u_max: f64, rail: f64) -> Self {
        TwoDofLimits {
            u_max,
            rail,
            rail_margin: 0.05,
            max_tracking_error: 0.5,
            max_balance_angle: 30f64.to_radians(),
            brake_time: 0.05,
            rest_speed: 0.01,
            feedforward_lead: 0.0,
        }
    }
}

/// One control decision.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoDofOutput {
    /// Cart acceleration [m/s²].
    pub u: f64,
    /// Outputs armed.
    pub armed: bool,
    /// Mode after this step.
    pub mode: Mode,
    /// Plan time τ [s] (0 when idle).
    pub plan_time: f64,
    /// Largest |angle − reference| [rad] (0 when not tracking).
    pub tracking_error: f64,
}

/// The 2-DOF controller state machine (pure: joint states in, decisions out).
pub struct TwoDof {
    reference: Reference,
    limits: TwoDofLimits,
    n_links: usize,
    names: Vec<String>,
    mode: Mode,
    t0: Option<f64>,
    last_t: Option<f64>,
    int_y: f64,
    reason: String,
    /// The safe stop reached rest and turned the outputs off: they stay off until reset.
    stopped: bool,
    /// Gain of the balance after T, if not the plan's final gain.
    balance_gain: Option<Vec<f64>>,
    /// Gain of the hold at x*(0) (set by [`TwoDof::hold`]).
    hold_gain: Vec<f64>,
    /// The reference at the current plan time (reused from step to step).
    point: RefPoint,
}

/// Largest state dimension 2N+3 of a chain (the controller's state lives on the stack).
const MAX_STATE: usize = 2 * pendulum_model::MAX_LINKS + 3;

impl TwoDof {
    /// A controller tracking `reference` within `limits`.
    pub fn new(reference: Reference, limits: TwoDofLimits) -> Self {
        let n_links = (reference.state_dim() - 3) / 2;
        let names = crate::joint_names(n_links);
        TwoDof {
            reference,
            limits,
            n_links,
            names,
            mode: Mode::Idle,
            t0: None,
            last_t: None,
            int_y: 0.0,
            reason: "started idle".into(),
            stopped: false,
            balance_gain: None,
            hold_gain: Vec::new(),
            point: RefPoint {
                x: vec![0.0; 2 * n_links + 3],
                u: 0.0,
                k: vec![0.0; 2 * n_links + 3],
            },
        }
    }

    /// Balances after T with `k` (1×(2N+3), u = −k(x − x_target)) instead of the plan's
    /// final gain (the TVLQR's terminal LQR): e.g. a softer LQR with a larger R, so that the
    /// balance does not amplify the estimator's noise as much. Refused (false) if its length
    /// is not 2N+3 or it is not finite.
    pub fn set_balance_gain(&mut self, k: Vec<f64>) -> bool {
        if k.len() != self.reference.state_dim() || k.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.balance_gain = Some(k);
        true
    }

    /// The reference being tracked.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The joint names, cart first (`cart`, `theta1`, …), as the joint states carry them.
    pub fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Why the last mode change happened.
    pub fn reason(&self) -> &str {
        &self.reason
    }

    fn set(&mut self, mode: Mode, reason: String) {
        self.mode = mode;
        self.reason = reason;
        self.stopped = false;
    }

    /// Balances at the plan's start state x*(0) with `k` (1×(2N+3), u = −k(x − x*(0))) until
    /// [`Self::start`]. Only from `Idle`, and refused (false) if `k` is not 2N+3 finite
    /// values.
    pub fn hold(&mut self, k: Vec<f64>) -> bool {
        if self.mode != Mode::Idle
            || k.len() != self.reference.state_dim()
            || k.iter().any(|v| !v.is_finite())
        {
            return false;
        }
        self.hold_gain = k;
        self.last_t = None;
        self.int_y = 0.0;
        self.set(Mode::Hold, "holding at the plan's start".into());
        true
    }

    /// Starts tracking at the next joint state (feedforward only if `feedforward_only`).
    /// Only from `Idle` or `Hold`; returns whether it started.
    pub fn start(&mut self, feedforward_only: bool) -> bool {
        if !matches!(self.mode, Mode::Idle | Mode::Hold) {
            return false;
        }
        let mode = if feedforward_only {
            Mode::Feedforward
        } else {
            Mode::TwoDof
        };
        self.t0 = None;
        self.last_t = None;
        self.int_y = 0.0;
        self.set(mode, "start requested".into());
        true
    }

    /// Brakes to a safe stop (from any mode but `Idle`).
    pub fn stop(&mut self, reason: &str) {
        if self.mode != Mode::Idle && self.mode != Mode::SafeStop {
            self.set(Mode::SafeStop, reason.to_string());
        }
    }

    /// Back to `Idle` (outputs off).
    pub fn reset(&mut self) {
        self.t0 = None;
        self.set(Mode::Idle, "reset".into());
    }

    /// One step for joint state `js` (its stamp is the time). A bad state is an error and
    /// changes nothing.
    pub fn step(&mut self, js: &JointState) -> Result<TwoDofOutput, TwoDofError> {
        let n = self.n_links;
        // x = [joint state, ∫y] (2N+3), on the stack.
        let mut buf = [0.0; MAX_STATE];
        let Some(x) = buf.get_mut(..2 * n + 3) else {
            return Err(TwoDofError::BadState(format!(
                "a reference of {n} links: at most {}",
                pendulum_model::MAX_LINKS
            )));
        };
        crate::joint_state_into(js, &self.names, &mut x[..2 * n + 2])
            .map_err(TwoDofError::BadState)?;
        let t = js.header.stamp.as_secs_f64();
        if matches!(self.mode, Mode::Feedforward | Mode::TwoDof) && self.t0.is_none() {
            self.t0 = Some(t);
        }
        let dt = self.last_t.map_or(0.0, |l| (t - l).clamp(0.0, 0.1));
        self.last_t = Some(t);
        self.int_y += x[0] * dt;
        x[2 * n + 2] = self.int_y;
        let x = &*x;
        let tau = self.t0.map_or(0.0, |t0| t - t0);
        let lim = self.limits.clone();

        if matches!(
            self.mode,
            Mode::Feedforward | Mode::TwoDof | Mode::Balance | Mode::Hold
        ) && x[0].abs() > lim.rail - lim.rail_margin
        {
            self.set(
                Mode::SafeStop,
                format!(
                    "cart at {:.3} m, within {} m of the rail end",
                    x[0], lim.rail_margin
                ),
            );
        }
        if matches!(self.mode, Mode::Feedforward | Mode::TwoDof) && tau >= self.reference.duration()
        {
            self.set(
                Mode::Balance,
                format!("plan finished at {:.3} s", self.reference.duration()),
            );
        }

        let mut tracking_error = 0.0;
        let (u, armed) = match self.mode {
            Mode::Idle => (0.0, false),
            Mode::Feedforward | Mode::TwoDof => {
                self.reference.at_into(tau, &mut self.point);
                let r = &self.point;
                tracking_error = (1..=n)
                    .map(|i| wrap_pi(x[i] - r.x[i]).abs())
                    .fold(0.0, f64::max);
                let mut u = if lim.feedforward_lead > 0.0 {
                    self.reference.u_at(tau + lim.feedforward_lead)
                } else {
                    r.u
                };
                if self.mode == Mode::TwoDof {
                    for (j, kj) in r.k.iter().enumerate() {
                        let mut d = x[j] - r.x[j];
                        if (1..=n).contains(&j) {
                            d = wrap_pi(d);
                        }
                        u -= kj * d;
                    }
                }
                if tracking_error > lim.max_tracking_error {
                    self.set(
                        Mode::SafeStop,
                        format!(
                            "tracking error {:.3} rad at {tau:.3} s exceeds {} rad",
                            tracking_error, lim.max_tracking_error
                        ),
                    );
                    (self.brake(x), true)
                } else {
                    (u.clamp(-lim.u_max, lim.u_max), true)
                }
            }
            Mode::Balance | Mode::Hold => {
                let hold = self.mode == Mode::Hold;
                if hold {
                    self.reference.at_into(0.0, &mut self.point);
                }
                let target = if hold {
                    &self.point.x[..]
                } else {
                    self.reference.target()
                };
                let dev = (1..=n)
                    .map(|i| wrap_pi(x[i] - target[i]).abs())
                    .fold(0.0, f64::max);
                if dev > lim.max_balance_angle {
                    self.set(
                        Mode::SafeStop,
                        format!(
                            "{:.1} deg from the {} in {}",
                            dev.to_degrees(),
                            if hold { "start" } else { "target" },
                            if hold { "hold" } else { "balance" }
                        ),
                    );
                    (self.brake(x), true)
                } else {
                    let mut u = 0.0;
                    let k = if hold {
                        &self.hold_gain[..]
                    } else {
                        self.balance_gain
                            .as_deref()
                            .unwrap_or(self.reference.final_gain())
                    };
                    for (j, kj) in k.iter().enumerate() {
                        let mut d = x[j] - target[j];
                        if (1..=n).contains(&j) {
                            d = wrap_pi(d);
                        }
                        u -= kj * d;
                    }
                    (u.clamp(-lim.u_max, lim.u_max), true)
                }
            }
            Mode::SafeStop => {
                self.stopped |= x[n + 1].abs() < lim.rest_speed;
                if self.stopped {
                    (0.0, false)
                } else {
                    (self.brake(x), true)
                }
            }
        };
        Ok(TwoDofOutput {
            u,
            armed,
            mode: self.mode,
            plan_time: tau,
            tracking_error,
        })
    }

    /// No joint state came for a sample (the estimator stopped): brake to a safe stop on the
    /// cart position `y` [m] and velocity `ydot` [m/s] measured by other means (the cart
    /// encoder), stamped `t` [s]. Returns the decision (outputs off once at rest, and when idle).
    pub fn state_timeout(&mut self, t: f64, y: f64, ydot: f64, reason: &str) -> TwoDofOutput {
        self.stop(reason);
        let n = self.n_links;
        let mut x = vec![0.0; 2 * n + 3];
        x[0] = y;
        x[n + 1] = ydot;
        if self.mode == Mode::SafeStop && (ydot.abs() < self.limits.rest_speed || !ydot.is_finite())
        {
            self.stopped = true;
        }
        let (u, armed) = match self.mode {
            Mode::SafeStop if !self.stopped => (self.brake(&x), true),
            _ => (0.0, false),
        };
        TwoDofOutput {
            u,
            armed,
            mode: self.mode,
            plan_time: self.t0.map_or(0.0, |t0| t - t0),
            tracking_error: 0.0,
        }
    }

    fn brake(&self, x: &[f64]) -> f64 {
        brake(
            x[self.n_links + 1],
            self.limits.brake_time,
            self.limits.u_max,
        )
    }
}

/// The safe stop's braking acceleration [m/s²] for cart velocity `ydot` [m/s]: to rest in
/// about `brake_time` [s], within ±`u_max`.
pub fn brake(ydot: f64, brake_time: f64, u_max: f64) -> f64 {
    if !ydot.is_finite() {
        return 0.0;
    }
    (-ydot / brake_time).clamp(-u_max, u_max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_msgs::{Header, Time};

    /// A 1-link reference (n = 5): x*(t) = [0, −π + π t, 0, π, 0], u*(t) = t², K = 1s.
    /// The joint states below move θ1 at π rad/s as the reference does.
    fn reference(interp: Scheme) -> Reference {
        let p = 11;
        let times: Vec<f64> = (0..p).map(|i| i as f64 * 0.1).collect();
        let mut states = vec![];
        for &t in &times {
            states.extend([
                0.0,
                -std::f64::consts::PI + std::f64::consts::PI * t,
                0.0,
                std::f64::consts::PI,
                0.0,
            ]);
        }
        let inputs = times.iter().map(|t| t * t).collect();
        Reference::new(
            times,
            states,
            inputs,
            vec![1.0; p * 5],
            vec![2.0; 5],
            5,
            interp,
        )
        .unwrap()
    }

    fn js(t: f64, y: f64, th: f64, v: f64) -> JointState {
        JointState {
            header: Header {
                stamp: Time::from_secs_f64(t),
                frame_id: String::new(),
            },
            name: vec!["cart".into(), "theta1".into()],
            position: vec![y, th],
            velocity: vec![v, std::f64::consts::PI],
            effort: vec![],
        }
    }

    #[test]
    fn interpolation_follows_the_scheme() {
        let lin = reference(Scheme::Trapezoidal);
        let quad = reference(Scheme::HermiteSimpson);
        // u* = t² is exact under quadratic interpolation, not under linear.
        assert!((quad.at(0.25).u - 0.0625).abs() < 1e-12);
        assert!((lin.at(0.25).u - 0.065).abs() < 1e-12);
        assert!(
            (lin.at(0.55).x[1] - (-std::f64::consts::PI + 0.55 * std::f64::consts::PI)).abs()
                < 1e-12
        );
        // Clamped outside [0, T].
        assert_eq!(lin.at(-1.0).u, 0.0);
        assert!((lin.at(5.0).u - 1.0).abs() < 1e-12);
    }

    #[test]
    fn at_into_and_u_at_give_what_at_gives() {
        let model = CartPendulum::new(
            &pendulum_model::Rig::from_yaml_str(pendulum_model::rig::builtin::SINGLE).unwrap(),
        )
        .unwrap();
        let quad = reference(Scheme::HermiteSimpson);
        for r in [
            reference(Scheme::Trapezoidal),
            quad.clone(),
            quad.with_model(&model).unwrap(),
        ] {
            // One point reused for every τ, starting from the wrong size.
            let mut p = RefPoint {
                x: vec![],
                u: 0.0,
                k: vec![7.0; 9],
            };
            for j in -3..=110 {
                let tau = j as f64 * 0.0097;
                let want = r.at(tau);
                r.at_into(tau, &mut p);
                assert_eq!(p, want, "tau {tau}");
                assert_eq!(r.u_at(tau).to_bits(), want.u.to_bits());
            }
        }
    }

    #[test]
    fn bad_plans_are_rejected() {
        let ok = || {
            (
                vec![0.0, 1.0, 2.0],
                vec![0.0; 15],
                vec![0.0; 3],
                vec![0.0; 15],
                vec![0.0; 5],
            )
        };
        let (t, s, i, g, f) = ok();
        assert!(Reference::new(t, s, i, g, f, 5, Scheme::HermiteSimpson).is_ok());
        let (t, s, i, g, _) = ok();
        assert!(Reference::new(t, s, i, g, vec![0.0; 4], 5, Scheme::Trapezoidal).is_err());
        let (_, s, i, g, f) = ok();
        assert!(Reference::new(vec![0.0, 2.0, 1.0], s, i, g, f, 5, Scheme::Trapezoidal).is_err());
        let (t, mut s, i, g, f) = ok();
        s[3] = f64::NAN;
        assert!(Reference::new(t, s, i, g, f, 5, Scheme::Trapezoidal).is_err());
        let (t, s, i, g, f) = ok();
        assert!(Reference::new(
            t[..2].to_vec(),
            s[..10].to_vec(),
            i[..2].to_vec(),
            g[..10].to_vec(),
            f,
            5,
            Scheme::HermiteSimpson
        )
        .is_err());
    }

    #[test]
    fn modes_run_idle_track_balance() {
        let mut c = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        let idle = c.step(&js(10.0, 0.0, -std::f64::consts::PI, 0.0)).unwrap();
        assert_eq!((idle.mode, idle.armed, idle.u), (Mode::Idle, false, 0.0));
        assert!(c.start(false));
        assert!(!c.start(true), "only from idle");
        // On the reference: u = u*.
        let o = c.step(&js(10.0, 0.0, -std::f64::consts::PI, 0.0)).unwrap();
        assert_eq!(o.mode, Mode::TwoDof);
        assert!(o.armed && o.u.abs() < 1e-12);
        // Off the reference by 0.1 rad at τ = 0.5: u = u* − K (x − x*) = 0.25 − 0.1.
        let th = -std::f64::consts::PI + 0.5 * std::f64::consts::PI + 0.1;
        let o = c.step(&js(10.5, 0.0, th, 0.0)).unwrap();
        assert!((o.plan_time - 0.5).abs() < 1e-9);
        assert!((o.u - (0.25 - 0.1)).abs() < 1e-9, "{}", o.u);
        assert!((o.tracking_error - 0.1).abs() < 1e-9);
        // After T: balance about the target with the final gain.
        let o = c.step(&js(11.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(o.mode, Mode::Balance);
        assert!(c.reason().contains("plan finished"));
    }

    /// Hold balances at x*(0) with its own gain (u = −k (x − x*(0)), k = 3 on θ1 only
    /// here), leaves for tracking on start, and takes only gains of the plan's size.
    #[test]
    fn hold_balances_at_the_start_until_started() {
        let mut c = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        assert!(!c.hold(vec![1.0; 4]), "wrong length");
        assert!(!c.hold(vec![f64::NAN; 5]), "not finite");
        assert_eq!(c.mode(), Mode::Idle);
        assert!(c.hold(vec![0.0, 3.0, 0.0, 0.0, 0.0]));
        assert!(!c.hold(vec![0.0; 5]), "only from idle");
        let pi = std::f64::consts::PI;
        // At the start x*(0) = [0, −π, 0, π, 0] but for θ1 + 0.1 and θ̇1 = π: u = −3 · 0.1,
        // whatever the time (the plan has not started).
        for t in [0.0, 5.0, 50.0] {
            let o = c.step(&js(t, 0.0, -pi + 0.1, 0.0)).unwrap();
            assert_eq!((o.mode, o.armed, o.plan_time), (Mode::Hold, true, 0.0));
            assert!((o.u + 0.3).abs() < 1e-12, "{}", o.u);
        }
        // 40° off the start: safe stop (the 30° bound of balance).
        let mut d = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        d.hold(vec![0.0; 5]);
        let o = d.step(&js(0.0, 0.0, -pi + 0.7, 0.0)).unwrap();
        assert_eq!(o.mode, Mode::SafeStop);
        assert!(
            d.reason().contains("from the start in hold"),
            "{}",
            d.reason()
        );
        // Started from hold: the plan time counts from the next state.
        assert!(c.start(false));
        let o = c.step(&js(60.0, 0.0, -pi, 0.0)).unwrap();
        assert_eq!((o.mode, o.plan_time), (Mode::TwoDof, 0.0));
        let o = c.step(&js(60.5, 0.0, -pi / 2.0, 0.0)).unwrap();
        assert!((o.plan_time - 0.5).abs() < 1e-9);
    }

    #[test]
    fn feedforward_only_ignores_the_error_until_the_bound() {
        let mut c = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        c.start(true);
        c.step(&js(0.0, 0.0, -std::f64::consts::PI, 0.0)).unwrap();
        let th = -std::f64::consts::PI + 0.5 * std::f64::consts::PI + 0.3;
        let o = c.step(&js(0.5, 0.0, th, 0.0)).unwrap();
        assert_eq!(o.mode, Mode::Feedforward);
        assert!((o.u - 0.25).abs() < 1e-9);
        let o = c.step(&js(0.6, 0.0, th + 0.7, 0.4)).unwrap();
        assert_eq!(o.mode, Mode::SafeStop);
        assert!(c.reason().contains("tracking error"), "{}", c.reason());
        assert!(o.armed && o.u < 0.0, "brakes the moving cart: {}", o.u);
    }

    #[test]
    fn safe_stop_near_the_rail_end_brakes_then_disarms() {
        let mut c = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        c.start(false);
        let o = c.step(&js(0.0, 0.46, -std::f64::consts::PI, 1.0)).unwrap();
        assert_eq!(o.mode, Mode::SafeStop);
        assert_eq!(o.u, -20.0, "−ẏ / 50 ms");
        let o = c
            .step(&js(0.001, 0.46, -std::f64::consts::PI, 0.005))
            .unwrap();
        assert!(!o.armed && o.u == 0.0);
        c.reset();
        assert_eq!(c.mode(), Mode::Idle);
    }

    #[test]
    fn a_missing_estimator_brakes_on_the_cart_encoder() {
        let mut c = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        c.start(false);
        c.step(&js(0.0, 0.0, -std::f64::consts::PI, 0.0)).unwrap();
        let o = c.state_timeout(0.006, 0.1, 0.5, "no joint state for 5 ms");
        assert_eq!(o.mode, Mode::SafeStop);
        assert!(o.armed && (o.u + 10.0).abs() < 1e-12, "{o:?}");
        assert!(c.reason().contains("no joint state"));
        let o = c.state_timeout(0.5, 0.12, 0.0, "no joint state for 5 ms");
        assert!(!o.armed && o.u == 0.0);
    }

    #[test]
    fn feedforward_lead_evaluates_u_ahead() {
        let mut lim = TwoDofLimits::for_rig(30.0, 0.5);
        lim.feedforward_lead = 0.1;
        let mut c = TwoDof::new(reference(Scheme::HermiteSimpson), lim);
        c.start(true);
        c.step(&js(0.0, 0.0, -std::f64::consts::PI, 0.0)).unwrap();
        let th = -std::f64::consts::PI + 0.5 * std::f64::consts::PI;
        let o = c.step(&js(0.5, 0.0, th, 0.0)).unwrap();
        assert!((o.u - 0.36).abs() < 1e-12, "u*(0.6) = 0.36, got {}", o.u);
    }

    fn plan_msg() -> Plan {
        let r = reference(Scheme::HermiteSimpson);
        Plan {
            rig_name: "test".into(),
            rig_hash: "00ff".into(),
            scheme: "hermite-simpson".into(),
            usable: true,
            status: "converged".into(),
            duration: r.duration(),
            state_dim: 5,
            input_dim: 1,
            times: r.times.clone(),
            states: r.states.clone(),
            inputs: r.inputs.clone(),
            gains: r.gains.clone(),
            final_gain: r.final_gain.clone(),
            ..Plan::default()
        }
    }

    #[test]
    fn plans_are_checked_before_use() {
        let p = plan_msg();
        let r = Reference::from_plan(&p, Some("00ff")).unwrap();
        assert_eq!(r, reference(Scheme::HermiteSimpson));
        let e = Reference::from_plan(&p, Some("1234")).unwrap_err();
        assert!(e.to_string().contains("is for rig \"test\""), "{e}");
        let mut q = p.clone();
        q.usable = false;
        q.status = "iteration limit".into();
        assert!(Reference::from_plan(&q, None)
            .unwrap_err()
            .to_string()
            .contains("not usable"));
        let mut q = p;
        q.scheme = "euler".into();
        assert!(Reference::from_plan(&q, None).is_err());
    }

    #[test]
    fn bad_states_change_nothing() {
        let mut c = TwoDof::new(
            reference(Scheme::Trapezoidal),
            TwoDofLimits::for_rig(30.0, 0.5),
        );
        c.start(false);
        let mut s = js(0.0, 0.0, 0.0, 0.0);
        s.velocity[1] = f64::NAN;
        assert!(c.step(&s).is_err());
        assert_eq!(c.mode(), Mode::TwoDof);
    }
}

#[cfg(test)]
mod cubic_tests {
    use super::*;
    use pendulum_model::{dopri5, rig::builtin, Dopri5Options, Rig};

    /// With the model, x*(τ) between plan points follows the dynamics to the scheme's
    /// order: on a single-pendulum trajectory integrated exactly (Dormand–Prince, u = 2 m/s²
    /// constant) and sampled every 20 ms as a Hermite–Simpson plan, the cubic interpolant
    /// is far closer to the true state at the quarter points than the linear one, and both
    /// are exact at the points. A model of another size is refused.
    #[test]
    fn cubic_interpolant_follows_the_dynamics() {
        let rig = Rig::from_yaml_str(builtin::SINGLE).unwrap();
        let model = CartPendulum::new(&rig).unwrap();
        let n = model.state_dim();
        let opts = Dopri5Options {
            rtol: 1e-12,
            atol: 1e-12,
            ..Default::default()
        };
        let x0 = nalgebra::DVector::from_vec(vec![0.0, 0.3, 0.0, 0.0, 0.0]);
        let truth = |t: f64| {
            if t == 0.0 {
                return x0.clone();
            }
            dopri5(
                |_, x: &nalgebra::DVector<f64>| model.derivative(x, 2.0),
                0.0,
                &x0,
                t,
                &opts,
            )
            .unwrap()
            .0
        };
        let p = 21;
        let times: Vec<f64> = (0..p).map(|j| j as f64 * 0.01).collect();
        let states: Vec<f64> = times
            .iter()
            .flat_map(|&t| truth(t).iter().copied().collect::<Vec<_>>())
            .collect();
        let linear = Reference::new(
            times.clone(),
            states,
            vec![2.0; p],
            vec![0.0; p * n],
            vec![0.0; n],
            n,
            Scheme::HermiteSimpson,
        )
        .unwrap();
        let cubic = linear.clone().with_model(&model).unwrap();
        let (mut worst_lin, mut worst_cub) = (0.0f64, 0.0f64);
        for k in 0..40 {
            let t = 0.005 * k as f64 + 0.0025;
            let x = truth(t);
            let (a, b) = (linear.at(t).x, cubic.at(t).x);
            for i in 0..n {
                worst_lin = worst_lin.max((a[i] - x[i]).abs());
                worst_cub = worst_cub.max((b[i] - x[i]).abs());
            }
        }
        println!("worst error between points: linear {worst_lin:.2e}, cubic {worst_cub:.2e}");
        assert!(worst_cub < 1e-5, "{worst_cub:e}");
        assert!(
            worst_cub < worst_lin / 100.0,
            "{worst_cub:e} vs {worst_lin:e}"
        );
        for (j, &t) in times.iter().enumerate().step_by(2) {
            let x = cubic.at(t).x;
            let want = truth(t);
            assert!((0..n).all(|i| (x[i] - want[i]).abs() < 1e-12), "knot {j}");
        }
        let double = CartPendulum::new(&Rig::from_yaml_str(builtin::DOUBLE).unwrap()).unwrap();
        assert!(linear.with_model(&double).is_err());
    }
}
