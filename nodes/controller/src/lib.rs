//! # pendulum_controller — LQ balancing of the cart pendulum
//!
//! The paper's balancing controller: the infinite-horizon LQR of the model linearised at an
//! equilibrium (default: all links up), on the augmented state
//! `x = [y, θ1…θN, ẏ, θ̇1…θ̇N, ∫y dt]` (2N+3; 9 for the triple), with `u = −K (x − x_eq)`,
//! clamped to the rig's acceleration limit. K (1×(2N+3)) is computed at start from the rig file
//! by solving the continuous algebraic Riccati equation in the code
//! ([`pendulum_model::lqr`]); the residual is reported. The `∫y` state is integrated here from
//! the estimated cart position, with the time step taken from the state stamps.
//!
//! A safety monitor latches a *fault* — outputs disarmed, u = 0 — when a joint deviates from the
//! equilibrium by more than `max_angle_deg` or the cart leaves `max_cart_fraction` of the
//! rail: a pendulum that has fallen is not chased into the end stops.
//!
//! [`LqBalance::step`] is pure: a joint state in, an acceleration out; [`command`] maps it onto
//! an [`RcpCommand`] through the [`ChannelMap`]. The binary `pendulum-controller` does the ROS
//! I/O.
//!
//! ## Node `pendulum-controller`
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` | sub | one per sample | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub (sequence numbers only) | 1–2 kHz | same |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | pub | one per joint state | same |
//! | `/<ns>/controller/status` | `pendulum_msgs/msg/ControllerStatus` | pub | one per command | reliable, volatile, keep-last 1000 |
//! | `/<ns>/controller/reference` | `sensor_msgs/msg/JointState` | pub (swing-up) | 100 Hz of plan time while tracking the plan: x*(τ), the state's stamp | same |
//! | `/<ns>/plan` | `pendulum_msgs/msg/Plan` | sub (swing-up) | per plan | reliable, transient-local, keep-last 1 |
//! | `/<ns>/controller/command` | `std_msgs/msg/String` | sub | operator: start, stop, reset | reliable, volatile, keep-last 10 |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz | reliable, volatile, keep-last 10 |
//!
//! The controller reads `rcp/sample` only to learn which sample sequence a joint state's stamp
//! belongs to ([`SampleIndex`]), so that each command names the sample it answers.

#[cfg(feature = "cli")]
pub mod cli;
pub mod node;
pub mod two_dof;

use std::collections::VecDeque;

use nalgebra::DMatrix;
use pendulum_model::{wrap_pi, CartPendulum, Equilibrium, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{Header, JointState, RcpCommand, Time};

/// Errors of the controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The model rejected the rig or the equilibrium.
    #[error("model: {0}")]
    Model(String),
    /// The Riccati equation has no stabilising solution for these weights.
    #[error("LQR: {0}")]
    Lqr(String),
    /// Weights of the wrong length or sign.
    #[error("weights: {0}")]
    Weights(String),
    /// A joint state that cannot be used (wrong names, lengths, NaN).
    #[error("bad joint state: {0}")]
    BadState(String),
}

/// LQ weights: Q diagonal (length 2N+3, state order above) and scalar R.
#[derive(Debug, Clone, PartialEq)]
pub struct LqWeights {
    /// Diagonal of Q, ≥ 0.
    pub q: Vec<f64>,
    /// R > 0.
    pub r: f64,
}

impl LqWeights {
    /// Default weights for N links: 100 on y and each angle, 1 on each rate, 10 on ∫y; R = 1.
    pub fn default_for(n_links: usize) -> Self {
        let mut q = vec![100.0; n_links + 1];
        q.extend(std::iter::repeat_n(1.0, n_links + 1));
        q.push(10.0);
        LqWeights { q, r: 1.0 }
    }

    /// The diagonal of Q from comma-separated numbers (`--q 100,100,…`).
    pub fn parse_q(text: &str) -> Result<Vec<f64>, ControlError> {
        text.split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| ControlError::Weights(format!("--q {text:?}: {e}")))
    }
}

/// Controller settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LqConfig {
    /// Equilibrium to balance at.
    pub equilibrium: Equilibrium,
    /// Weights.
    pub weights: LqWeights,
    /// Fault when a joint is further than this from the equilibrium [deg].
    pub max_angle_deg: f64,
    /// Fault when |y| exceeds this fraction of the rail half-length.
    pub max_cart_fraction: f64,
}

impl LqConfig {
    /// Upright balancing with default weights for N links.
    pub fn upright(n_links: usize) -> Self {
        LqConfig {
            equilibrium: Equilibrium::upright(n_links),
            weights: LqWeights::default_for(n_links),
            max_angle_deg: 30.0,
            max_cart_fraction: 0.9,
        }
    }
}

/// What the controller decided for one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Cart acceleration [m/s²] (0 when disarmed).
    pub u: f64,
    /// Whether the outputs are armed (false after a fault).
    pub armed: bool,
}

/// LQ balancing controller of one rig.
pub struct LqBalance {
    n: usize,
    k: Vec<f64>,
    x_eq: Vec<f64>,
    u_limit: f64,
    rail: f64,
    cfg: LqConfig,
    int_y: f64,
    last_t: Option<f64>,
    names: Vec<String>,
    fault: Option<String>,
    residual: f64,
    closed_loop: Vec<(f64, f64)>,
}

impl LqBalance {
    /// Linearises `rig` at the configured equilibrium and solves the LQR.
    pub fn new(rig: &Rig, cfg: LqConfig) -> Result<Self, ControlError> {
        let model = CartPendulum::new(rig).map_err(|e| ControlError::Model(e.to_string()))?;
        let n = model.n_links();
        let dim = model.state_dim();
        if cfg.weights.q.len() != dim {
            return Err(ControlError::Weights(format!(
                "Q has {} entries, the state has {dim}",
                cfg.weights.q.len()
            )));
        }
        if cfg.weights.q.iter().any(|q| !(q.is_finite() && *q >= 0.0))
            || !(cfg.weights.r.is_finite() && cfg.weights.r > 0.0)
        {
            return Err(ControlError::Weights(format!(
                "Q must be finite and >= 0, R finite and > 0 (Q = {:?}, R = {})",
                cfg.weights.q, cfg.weights.r
            )));
        }
        let (a, b) = model
            .linearize(&cfg.equilibrium)
            .map_err(|e| ControlError::Model(e.to_string()))?;
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(cfg.weights.q.clone()));
        let r = DMatrix::from_element(1, 1, cfg.weights.r);
        let g =
            pendulum_model::lqr(&a, &b, &q, &r).map_err(|e| ControlError::Lqr(e.to_string()))?;
        let names = joint_names(n);
        Ok(LqBalance {
            n,
            k: g.k.row(0).iter().copied().collect(),
            x_eq: cfg.equilibrium.state().as_slice().to_vec(),
            u_limit: rig.limits.acceleration,
            rail: rig.limits.position,
            int_y: 0.0,
            last_t: None,
            names,
            fault: None,
            residual: g.residual,
            closed_loop: g
                .closed_loop_eigenvalues
                .iter()
                .map(|c| (c.re, c.im))
                .collect(),
            cfg,
        })
    }

    /// The settings it was designed with.
    pub fn config(&self) -> &LqConfig {
        &self.cfg
    }

    /// The gain K (length 2N+3), u = −K (x − x_eq).
    pub fn gain(&self) -> &[f64] {
        &self.k
    }

    /// Relative residual of the Riccati solution.
    pub fn riccati_residual(&self) -> f64 {
        self.residual
    }

    /// Closed-loop eigenvalues (re, im) [1/s] of the linearised model.
    pub fn closed_loop_eigenvalues(&self) -> &[(f64, f64)] {
        &self.closed_loop
    }

    /// The rig's acceleration limit [m/s²] the output is clamped to.
    pub fn acceleration_limit(&self) -> f64 {
        self.u_limit
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// The ∫y state [m·s].
    pub fn integral(&self) -> f64 {
        self.int_y
    }

    /// Resets the integrator and clears a fault (e.g. after the pendulum was put back).
    pub fn reset(&mut self) {
        self.int_y = 0.0;
        self.last_t = None;
        self.fault = None;
    }

    /// The state vector [y, θ…, ẏ, θ̇…] (2N+2) of a joint state, checked.
    pub fn state_of(&self, js: &JointState) -> Result<Vec<f64>, ControlError> {
        joint_state_vector(js, &self.names).map_err(ControlError::BadState)
    }

    /// One control step for the joint state `js` (its stamp is the time).
    pub fn step(&mut self, js: &JointState) -> Result<ControlOutput, ControlError> {
        let x = self.state_of(js)?;
        let n = self.n;
        let t = js.header.stamp.as_secs_f64();
        let dt = match self.last_t {
            Some(l) => (t - l).clamp(0.0, 0.1),
            None => 0.0,
        };
        self.last_t = Some(t);
        self.int_y += x[0] * dt;

        if self.fault.is_none() {
            let limit = self.cfg.max_angle_deg.to_radians();
            for i in 0..n {
                let dev = wrap_pi(x[1 + i] - self.x_eq[1 + i]);
                if dev.abs() > limit {
                    self.fault = Some(format!(
                        "theta{} is {:.1} deg from the equilibrium (limit {:.1})",
                        i + 1,
                        dev.to_degrees(),
                        self.cfg.max_angle_deg
                    ));
                }
            }
            if x[0].abs() > self.cfg.max_cart_fraction * self.rail {
                self.fault = Some(format!(
                    "cart at {:.3} m (limit {:.3} m)",
                    x[0],
                    self.cfg.max_cart_fraction * self.rail
                ));
            }
        }
        if self.fault.is_some() {
            return Ok(ControlOutput {
                u: 0.0,
                armed: false,
            });
        }
        let mut u = 0.0;
        for (i, &xi) in x.iter().enumerate() {
            let mut d = xi - self.x_eq[i];
            if (1..=n).contains(&i) {
                d = wrap_pi(d);
            }
            u -= self.k[i] * d;
        }
        u -= self.k[2 * n + 2] * (self.int_y - self.x_eq[2 * n + 2]);
        Ok(ControlOutput {
            u: u.clamp(-self.u_limit, self.u_limit),
            armed: true,
        })
    }
}

/// Joint names of an N-link rig in publishing order: `cart`, `theta1`, … `thetaN`.
pub fn joint_names(n_links: usize) -> Vec<String> {
    let mut names = vec!["cart".to_string()];
    names.extend((1..=n_links).map(|i| format!("theta{i}")));
    names
}

/// The state vector [y, θ1…θN, ẏ, θ̇1…θ̇N] (2N+2) of a joint state whose names must be
/// `names` (see [`joint_names`]), with finite positions and velocities; else why not.
pub fn joint_state_vector(js: &JointState, names: &[String]) -> Result<Vec<f64>, String> {
    let mut x = vec![0.0; 2 * names.len()];
    joint_state_into(js, names, &mut x)?;
    Ok(x)
}

/// [`joint_state_vector`] into `out` (length 2·names, else an error), allocation-free.
pub fn joint_state_into(js: &JointState, names: &[String], out: &mut [f64]) -> Result<(), String> {
    if js.name != names {
        return Err(format!("names {:?}, expected {:?}", js.name, names));
    }
    let k = names.len();
    if js.position.len() != k || js.velocity.len() != k {
        return Err(format!(
            "{} positions and {} velocities, expected {k}",
            js.position.len(),
            js.velocity.len()
        ));
    }
    if js
        .position
        .iter()
        .chain(&js.velocity)
        .any(|v| !v.is_finite())
    {
        return Err("non-finite value".into());
    }
    if out.len() != 2 * k {
        return Err(format!("{} state slots for {k} joints", out.len()));
    }
    let (p, v) = out.split_at_mut(k);
    p.copy_from_slice(&js.position);
    v.copy_from_slice(&js.velocity);
    Ok(())
}

/// The command that applies `out` through `map`: `sequence`, the sample it `answers`, and the
/// header of the state it was computed from (its stamp: the sample's instant).
pub fn command(
    map: &ChannelMap,
    out: ControlOutput,
    sequence: u32,
    answers: u32,
    header: &Header,
) -> RcpCommand {
    let mut c = RcpCommand {
        header: header.clone(),
        sequence,
        answers_sample: answers,
        flags: if out.armed { RcpCommand::FLAG_ARM } else { 0 },
        ..RcpCommand::default()
    };
    c.dac[map.accel_dac] = map.accel_to_volts(out.u);
    c
}

/// Sample sequence numbers by stamp, for the last `capacity` samples: a joint state carries the
/// stamp of the sample it was estimated from, and the command must name that sample.
#[derive(Debug, Clone)]
pub struct SampleIndex {
    entries: VecDeque<(Time, u32)>,
    capacity: usize,
}

impl SampleIndex {
    /// An index of the last `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        SampleIndex {
            entries: VecDeque::with_capacity(capacity),
            capacity: capacity.max(1),
        }
    }

    /// Records a sample.
    pub fn insert(&mut self, stamp: Time, sequence: u32) {
        if self.entries.len() == self.capacity {
            self.entries.pop_front();
        }
        self.entries.push_back((stamp, sequence));
    }

    /// The sequence of the sample with `stamp`, newest first.
    pub fn lookup(&self, stamp: Time) -> Option<u32> {
        self.entries
            .iter()
            .rev()
            .find(|(s, _)| *s == stamp)
            .map(|&(_, q)| q)
    }

    /// The sequence of the sample with `stamp` if it is known; otherwise inferred from the
    /// newest known sample and the sample period `period_s` (samples are stamped at their
    /// ticks, so the stamp difference is a whole number of periods up to jitter). `None` if no
    /// sample is known at all. The flag says whether the answer is exact.
    pub fn lookup_or_infer(&self, stamp: Time, period_s: f64) -> Option<(u32, bool)> {
        if let Some(q) = self.lookup(stamp) {
            return Some((q, true));
        }
        let &(s, q) = self.entries.back()?;
        let k = ((stamp.as_nanos() - s.as_nanos()) as f64 * 1e-9 / period_s).round();
        Some((q.wrapping_add(k as i64 as u32), false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Rig {
        Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap()
    }

    fn state(ctrl: &LqBalance, pos: &[f64], t: f64) -> JointState {
        JointState {
            header: Header {
                stamp: Time::from_secs_f64(t),
                frame_id: String::new(),
            },
            name: ctrl.names.clone(),
            position: pos.to_vec(),
            velocity: vec![0.0; pos.len()],
            effort: vec![],
        }
    }

    #[test]
    fn gain_stabilises_the_linear_model() {
        let c = LqBalance::new(&rig(), LqConfig::upright(3)).unwrap();
        assert_eq!(c.gain().len(), 9);
        assert!(c.riccati_residual() < 1e-9, "{}", c.riccati_residual());
        assert!(c.closed_loop_eigenvalues().iter().all(|&(re, _)| re < 0.0));
    }

    #[test]
    fn output_is_minus_k_times_the_deviation_and_clamped() {
        let mut c = LqBalance::new(&rig(), LqConfig::upright(3)).unwrap();
        let js = state(&c, &[0.0, 0.01, 0.0, 0.0], 0.0);
        let out = c.step(&js).unwrap();
        assert!((out.u - (-c.gain()[1] * 0.01)).abs() < 1e-12);
        assert!(out.armed);
        let js = state(&c, &[0.0, 0.3, -0.3, 0.3], 0.001);
        let out = c.step(&js).unwrap();
        assert_eq!(out.u.abs(), 30.0);
    }

    #[test]
    fn a_fallen_pendulum_disarms_and_stays_disarmed() {
        let mut c = LqBalance::new(&rig(), LqConfig::upright(3)).unwrap();
        let out = c.step(&state(&c, &[0.0, 0.6, 0.0, 0.0], 0.0)).unwrap();
        assert!(!out.armed && out.u == 0.0);
        assert!(c.fault().unwrap().contains("theta1"));
        let out = c.step(&state(&c, &[0.0, 0.0, 0.0, 0.0], 0.001)).unwrap();
        assert!(!out.armed, "fault is latched");
        c.reset();
        assert!(c.step(&state(&c, &[0.0; 4], 0.002)).unwrap().armed);
    }

    #[test]
    fn bad_states_are_errors() {
        let mut c = LqBalance::new(&rig(), LqConfig::upright(3)).unwrap();
        let mut js = state(&c, &[0.0; 4], 0.0);
        js.velocity[2] = f64::NAN;
        assert!(matches!(c.step(&js), Err(ControlError::BadState(_))));
        let mut js = state(&c, &[0.0; 4], 0.0);
        js.name.swap(1, 2);
        assert!(matches!(c.step(&js), Err(ControlError::BadState(_))));
        let js = state(&c, &[0.0; 3], 0.0);
        assert!(matches!(c.step(&js), Err(ControlError::BadState(_))));
    }

    #[test]
    fn weights_are_checked() {
        let mut cfg = LqConfig::upright(3);
        cfg.weights.q.pop();
        assert!(matches!(
            LqBalance::new(&rig(), cfg),
            Err(ControlError::Weights(_))
        ));
        let mut cfg = LqConfig::upright(3);
        cfg.weights.r = 0.0;
        assert!(matches!(
            LqBalance::new(&rig(), cfg),
            Err(ControlError::Weights(_))
        ));
    }

    #[test]
    fn sample_index_finds_recent_stamps() {
        let mut idx = SampleIndex::new(4);
        for s in 1..=10u32 {
            idx.insert(Time::from_nanos(s as i64 * 1_000_000), s);
        }
        assert_eq!(idx.lookup(Time::from_nanos(9_000_000)), Some(9));
        assert_eq!(idx.lookup(Time::from_nanos(2_000_000)), None, "evicted");
        // A stamp one period (plus jitter) past the newest sample is inferred as the next one.
        assert_eq!(
            idx.lookup_or_infer(Time::from_nanos(11_000_000 + 200_000), 1e-3),
            Some((11, false))
        );
        assert_eq!(
            idx.lookup_or_infer(Time::from_nanos(9_000_000), 1e-3),
            Some((9, true))
        );
        assert_eq!(
            SampleIndex::new(2).lookup_or_infer(Time::default(), 1e-3),
            None
        );
    }
}
