//! # pendulum_planner
//!
//! Trajectory planning for the N-link cart pendulum (SPEC §2–§3, paper 1 eq. 4–6):
//! transitions between any two rest equilibria by direct collocation
//! ([`collocation`]: Hermite–Simpson or trapezoidal, free final time) solved by a sparse
//! SQP ([`sqp`]: QP sub-problems by a warm-started primal-dual active-set method on one
//! reused LDLᵀ (clarabel's QDLDL) with clarabel's interior-point solver as the fallback and
//! for the elastic QP, exact Lagrangian Hessian from forward-mode AD with inertia
//! correction (or its convexified form), filter line search with an ℓ1-merit fallback,
//! elastic feasibility restoration).
//!
//! Pure logic: no I/O, no clocks, no threads. The `pendulum-planner` binary is the thin
//! ROS node around it.

#![warn(missing_docs)]

pub mod collocation;
pub mod plan;
pub mod planner;
pub mod sqp;
pub mod tvlqr;
pub mod verify;
