//! # pendulum_planner
//!
//! Trajectory planning for the N-link cart pendulum (docs/planning.md, paper 1 eq. 4–6):
//! transitions between any two rest equilibria by direct collocation
//! ([`collocation`]: Hermite–Simpson or trapezoidal, free final time) solved by a sparse
//! SQP ([`sqp`]: QP sub-problems by a warm-started primal-dual active-set method on one
//! reused LDLᵀ (clarabel's QDLDL) with clarabel's interior-point solver as the fallback and
//! for the elastic QP, exact Lagrangian Hessian from forward-mode AD with inertia
//! correction (or its convexified form), filter line search with an ℓ1-merit fallback,
//! elastic feasibility restoration).
//!
//! No clocks, no threads; the one piece of I/O is [`store::FsPlanStore`], the on-disk plan
//! cache the binary hands to the node.
//!
//! ## Node `pendulum-planner` ([`node::PlannerNode`])
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/plan` | `pendulum_msgs/msg/Plan` | pub | at start-up, then one per request | reliable, transient-local, keep-last 1 (latched) |
//! | `/<ns>/plan_request` | `pendulum_msgs/msg/Plan` (empty `times`) | sub | operator | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz (not while solving) | reliable, volatile, keep-last 10 |
//!
//! `<ns>` defaults to `cart_pendulum`. At start the node plans (or loads from the cache) the
//! transition of its command line and publishes it; a late subscriber still gets the last
//! plan. A `Plan` message with empty `times` on `plan_request` asks for another transition:
//! its `from_equilibrium`, `to_equilibrium`, `input_weight`, and, when valid, `intervals` (≥ 2)
//! and `scheme`, replace those of the start-up request; a request that cannot be planned is
//! logged (`request A -> B rejected: …`) and the node goes on. Requests are latched too: a
//! planner that starts while a requester's last request stands serves it right after its
//! start-up plan, and `/plan` then holds that answer. With `--once` it publishes the start-up
//! plan, waits `--linger` seconds and exits (serving no requests).
//!
//! Cache ([`store`]): `<dir>/<key>.json`, key = hash of the planner version, the rig file
//! text, the request and the LQ weights ([`plan::cache_key`]); only converged plans are
//! stored; an unreadable entry is ignored and replaced, a failed write is logged and the plan
//! published anyway. dir = `--cache-dir`, else `$PENDULUM_PLAN_CACHE`, else
//! `$XDG_CACHE_HOME/pendulum/plans`, else `~/.cache/pendulum/plans`.
//!
//! Solving blocks the node's handler, for up to about a minute on the triple: acceptable, as
//! the planner is a process of its own and no loop waits on it (meanwhile it answers nothing,
//! publishes no diagnostics and notices a shutdown request only when the solve is done).

#![warn(missing_docs)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod collocation;
pub mod node;
pub mod plan;
pub mod planner;
pub mod sqp;
pub mod store;
pub mod tvlqr;
pub mod verify;
