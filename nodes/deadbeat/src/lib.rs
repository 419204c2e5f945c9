//! # pendulum_deadbeat — continuous-time deadbeat control of the rotary pendulum
//!
//! Paper 2 (Kim, Kim, Lee) in modern terms (docs/deadbeat.md): the
//! rotary (Furuta) pendulum ([`pendulum_model::rotary`]) is pre-stabilised by
//! state feedback with chosen poles (default the paper's (s+10)²(s²+4s+16)), a
//! 2nd-order smoothing element `ωn²/(s²+2ζωn s+ωn²)` is put in front of its
//! input, and the augmented 6th-order plant, discretised with a zero-order
//! hold at period T, is driven to its target in N samples by an input
//! sequence that also brings the filter to rest — so the continuous-time
//! error is zero for all t ≥ N·T, between samples too.
//!
//! * [`expm`]: matrix exponential (scaling and squaring, [6/6] Padé) and ZOH.
//! * [`design`]: pole placement, the augmented plant, step/pulse responses,
//!   the paper's `J_k`, and the N-step sequences (unique for N = n+2 = 6,
//!   weighted minimum-norm KKT for N > 6, clarabel with input bounds).
//! * [`controller`]: the shrinking-horizon deadbeat controller with an
//!   Åström–Furuta energy swing-up, as pure logic
//!   ([`controller::DeadbeatController::step`]: joint state and time in, motor
//!   voltage out) — and an LQ balance mode on the same plant for comparison.
//! * [`observer`]: the controller's model-based state observer (rates from
//!   the measured angles and the applied voltage).
//! * [`config`]: the YAML configuration of the `pendulum-deadbeat` node.
//! * [`node`]: the `pendulum-deadbeat` node ([`node::DeadbeatNode`]); with feature `cli`,
//!   [`cli`](mod@cli), its arguments.
//! * with feature `report`, `report_cli`: the arguments of `pendulum-deadbeat-report`, which
//!   prints and writes the figures of merit and the plot of a recorded scenario that
//!   `pendulum_bag::rotary` computes.
//!
//! ## Node `pendulum-deadbeat`
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` (names `arm`, `pendulum`) | sub | one per sample (1 kHz) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub (sequence numbers only) | 1–2 kHz | same |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` (motor voltage as PWM duty) | pub | one per joint state | same |
//! | `/<ns>/deadbeat/signals` | `sensor_msgs/msg/JointState` (named values, see below) | pub | one per joint state | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` (status `/<ns>/deadbeat`: mode, commands, bad states, solves, catches, falls) | pub | 1 Hz of the node clock | reliable, volatile, keep-last 10 |
//!
//! `<ns>` defaults to `rotary_pendulum`. `deadbeat/signals` carries, in `position`:
//! `voltage` \[V\] (commanded motor voltage), `u` \[V\] (deadbeat input held), `w` \[V\]
//! (smoothing element output), `arm_setpoint` \[rad\], `pendulum_energy` [J] (0 upright at
//! rest), `mode` (0 swing-up, 1 deadbeat episode, 2 deadbeat hold, 3 LQ), `deadbeat_sample` (1
//! when a deadbeat sample was taken at this step). Its stamp is the joint state's. The arm
//! set-point schedule (`--setpoint S:RAD,…`) and the run length (`--exit-after S`) count from
//! the first joint state's stamp. Each command names the sample it answers (from
//! `rcp/sample`'s stamps, [`pendulum_controller::SampleIndex`]).
//!
//! No I/O except reading a config file (and, in the report binary, recordings), no clocks, no
//! threads: time is an argument. Bad configuration or input gives a [`DeadbeatError`], never
//! a panic.
//!
//! ## Choices the paper leaves open (docs/deadbeat.md)
//!
//! The paper gives no ωn, ζ or T. The defaults (see [`config::DeadbeatConfig`])
//! are T = 50 ms (a multiple of the unit's 1 ms tick), ωn = 20 rad/s,
//! ζ = 0.9, N = 16: a pendulum disturbance of ~3° settles in N·T = 0.8 s to
//! under 1 % on the nonlinear model, at under 1 V; shorter horizons swing the
//! pendulum further into its nonlinearity (measured figures in
//! `config/deadbeat.yaml`).
//!
//! The controller uses [`Augmented::new_digital`]: the pre-stabilising
//! feedback runs at the unit's tick (1 kHz), and the design models exactly
//! that. With a continuous pre-stabiliser in the design instead, the 1 ms
//! sampling of K alone left 20 % of a 0.05 rad disturbance at N·T on the
//! *linear* plant (the sequences are sensitive); with the digital design the
//! linear plant settles to rounding level.

#![warn(missing_docs)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod config;
pub mod controller;
pub mod design;
pub mod expm;
pub mod node;
pub mod observer;
#[cfg(feature = "report")]
pub mod report_cli;

pub use config::DeadbeatConfig;
pub use controller::{ControlMode, DeadbeatController, StepOutput};
pub use design::{Augmented, DesignParams, Pole, Sequence, Target, Weights};
pub use expm::{expm, zoh, ExpmError};

/// Errors of the deadbeat design and controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeadbeatError {
    /// A configuration value is out of range (names the field).
    #[error("config: {0}")]
    Config(String),
    /// The config file cannot be read or parsed.
    #[error("config file {path}: {message}")]
    ConfigFile {
        /// Path.
        path: String,
        /// Why.
        message: String,
    },
    /// The plant is not controllable from its input (ratio σ_min/σ_max of the
    /// controllability matrix).
    #[error("plant not controllable (σ_min/σ_max = {0:.1e})")]
    Uncontrollable(f64),
    /// The horizon is shorter than the augmented order: the target cannot be
    /// reached exactly in N samples (relative residual of the best attempt).
    #[error("N = {horizon} is infeasible: the minimum is n+2 = {minimum} (relative residual {residual:.2e})")]
    Infeasible {
        /// N given.
        horizon: usize,
        /// n + 2.
        minimum: usize,
        /// ‖J v + Φᴺ e0‖ / ‖Φᴺ e0‖ of the least-squares v (NaN if not tried).
        residual: f64,
    },
    /// The reachability matrix J is (numerically) singular (σ_min/σ_max).
    #[error("J is singular (σ_min/σ_max = {0:.1e})")]
    SingularJ(f64),
    /// A target that no equilibrium realises (e.g. a step of an output with
    /// zero DC gain, paper eq. 17).
    #[error("impossible target: {0}")]
    ImpossibleTarget(String),
    /// With the input bound the target cannot be reached in N samples.
    #[error("N too short for the input bound: {0}")]
    HorizonTooShort(String),
    /// A matrix function failed.
    #[error("matrix exponential: {0}")]
    Expm(#[from] ExpmError),
    /// The model rejected the rig or the state.
    #[error("model: {0}")]
    Model(String),
    /// A joint state that cannot be used (names, lengths, NaN).
    #[error("bad joint state: {0}")]
    BadState(String),
    /// A numerical failure (non-finite result, solver failure).
    #[error("numerical: {0}")]
    Numerical(String),
}
