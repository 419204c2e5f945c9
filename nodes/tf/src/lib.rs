//! # pendulum_tf — robot descriptions and TF
//!
//! - [`urdf`]: plain URDF of the cart pendulum and of the rotary pendulum, generated from
//!   the rig file (lengths, masses, centres of mass, inertias, the rail), so that an
//!   identified rig gets its own (`pendulum urdf --rig R` prints it).
//! - [`frames`]: a joint state to one transform per URDF joint, from the model's forward
//!   kinematics (`pendulum_model`: the one geometry of each plant).
//! - [`node`]: `pendulum-tf`, the publisher node.
//!
//! Why a node of its own, not part of the estimator or simulator: the estimator stays on its
//! 1 kHz budget, the TF runs at its own rate (default 100 Hz), and the same node serves the
//! estimate, the simulator's true state and the hardware. It runs as its own process or in
//! `pendulum-container` (kind `tf`).
//!
//! ## Topics (namespace `/<ns>`, default `/cart_pendulum` or `/rotary_pendulum`)
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` | in | 1 kHz | reliable, volatile, depth 1000 |
//! | `/<ns>/sim/true_state` | `sensor_msgs/msg/JointState` | in (simulator only) | 1 kHz | same |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | out | ≤ 1/`--period` per tree (100 Hz) | same |
//! | `/<ns>/robot_description` | `std_msgs/msg/String` | out, once | latched | reliable, transient-local, depth 1 |
//!
//! Each TF message holds one tree, stamped with its joint state's stamp: the estimate's
//! frames are the URDF link names (`cart`, `link1..N`; `arm`, `pendulum`), the true state's
//! the same prefixed `true/`; both hang from the unprefixed root (`rail`, `base`).

#![warn(missing_docs)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod frames;
pub mod node;
pub mod urdf;

pub use frames::{Plant, TfError};
pub use node::TfNode;
