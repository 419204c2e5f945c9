//! # pendulum_runtime — the node contract and the lockstep executor
//!
//! Every pendulum node is a library type implementing [`Node`]: it declares its inputs and
//! outputs ([`Ports`]: topic, [`MsgKind`], [`Qos`]) and timer slots, and reacts to messages,
//! timers and idleness through a [`Context`] that carries the time. A node reads no clock,
//! does no I/O and starts no thread, so the same node runs unchanged under three executors:
//!
//! - one node per process on DDS (`pendulum_ros::exec`, the node binaries' short mains);
//! - several nodes in one process on DDS, messages between them handed over in process and
//!   still published for everyone else (`pendulum_ros::exec::Container`, as a ROS 2
//!   component container);
//! - the whole node set in one process on a simulated clock ([`Lockstep`]), deterministic,
//!   for `pendulum sweep`, replays and tests; and one node on a [`bench::Bench`] in unit tests.
//!
//! Also here, because every loop node needs them and none needs DDS for them: [`topics`]
//! (topic names), [`qos`] (named QoS profiles), [`stats`] (bounded-memory histograms) and
//! [`rt`] (SCHED_FIFO, mlockall, the CPU idle-latency request, affinity).

pub mod bench;
pub mod cli;
pub mod launch;
pub mod lockstep;
pub mod message;
pub mod node;
pub mod params;
pub mod qos;
pub mod rt;
pub mod stats;
pub mod topics;

pub use launch::{Launch, Wait};
pub use lockstep::{Lockstep, LockstepError, NodeId, RunEnd};
pub use message::{Message, MsgKind, Payload};
pub use node::{AnyNode, Context, Every, Finish, Node, Origin, Port, Ports, Report};
pub use params::{ParamDecl, ParamRange, ParamValue};
pub use qos::Qos;
