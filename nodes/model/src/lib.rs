//! # pendulum_model
//!
//! Pure-math models of the N-link (N = 1..=5) inverted pendulum on a cart
//! (paper 1: Choi, Ju, Jeong, Lee 2022; docs/model.md), rig files,
//! integrators, linearisation and continuous-time LQR. No I/O except reading a
//! rig file, no clocks, no threads; bad input gives errors (or NaN where
//! documented), never panics.
//!
//! ## Coordinates
//!
//! * Input `u = ÿ` [m/s^2]: the cart acceleration is prescribed (the cart is
//!   velocity-servoed on the rig), so the cart mass does not enter.
//! * `y` \[m\]: cart position along the rail, from the rail centre.
//! * `θ_1` \[rad\]: link 1 from the upward vertical; `θ_i` (i > 1): link i
//!   relative to link i−1. θ = 0 is all links upright (unstable).
//! * Absolute angles `φ = S θ` (S lower-triangular ones). A positive angle
//!   leans the link towards +y: the point at distance s along link i is at
//!   `(y + Σ_{k<i} L_k sin φ_k + s sin φ_i,  Σ_{k<i} L_k cos φ_k + s cos φ_i)`.
//!   So a positive u makes the links fall back (θ̈ < 0 near upright).
//! * Joint friction `−c_i θ̇_i` acts on the relative joint rates.
//!
//! ## State layout (length 2N+3)
//!
//! `x = [y, θ_1 … θ_N, ẏ, θ̇_1 … θ̇_N, ∫y dt]` in m, rad, m/s, rad/s, m·s;
//! for the triple pendulum that is paper 1's
//! `[y, θ1, θ2, θ3, ẏ, θ̇1, θ̇2, θ̇3, ∫y]`. `ẋ = [ẏ, θ̇, u, θ̈, y]`.
//!
//! ## Modules
//!
//! * [`rig`]: YAML rig files ([`rig::Rig`]); the shipped ones are in `rigs/`
//!   and embedded in [`rig::builtin`].
//! * [`chain`]: [`chain::CartPendulum`] dynamics, energy, equilibria,
//!   analytic and finite-difference linearisation.
//! * [`ad`]: the [`Scalar`] trait the dynamics are written in, first-order forward-mode
//!   dual numbers ([`Dual`]) for exact Jacobians and second-order ones ([`Dual2`]) for
//!   Hessians.
//! * [`integrate`]: fixed-step RK4 and adaptive Dormand–Prince 5(4).
//! * [`interp`]: a collocation plan between its points, as its scheme interpolates it.
//! * [`mod@lqr`]: continuous algebraic Riccati equation and LQR gain.
//! * [`rotary`]: the rotary (Furuta) pendulum with a DC motor (paper 2), its
//!   rig file ([`rotary::RotaryRig`], `rigs/rotary-qube2.yaml`), energy and
//!   linearisation.

#![warn(missing_docs)]

pub mod ad;
pub mod angle;
pub mod chain;
pub mod integrate;
pub mod interp;
pub mod lqr;
pub mod rig;
pub mod rng;
pub mod rotary;

pub use ad::{Dual, Dual2, Scalar};
pub use angle::{wrap_deg, wrap_pi};
pub use chain::{
    AccelDerivatives, AccelGradient, CartPendulum, Equilibrium, LinkPose, ModelError, LOCAL_VARS,
};
pub use integrate::{
    dopri5, dopri5_at, rk4, rk4_step, rk4_step_into, Dopri5Options, Dopri5Output, Dopri5Stats,
    IntegrateError,
};
pub use interp::Scheme;
pub use lqr::{care, care_residual, lqr, CareSolution, LqrError, LqrGain};
pub use rig::{CartLimits, LinkParams, Rig, RigError, Sensors, MAX_LINKS};
pub use rng::SplitMix64;
pub use rotary::{RotaryError, RotaryPendulum, RotaryRig};
