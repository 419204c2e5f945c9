//! The live view: the rig's topics forwarded, as they arrive, to the Foxglove app over the
//! Foxglove WebSocket protocol, so that a run can be watched without a ROS 2 installation.
//!
//! The node logic is [`LiveNode`]: every topic a recording holds
//! ([`pendulum_recorder::node::recorded_topics`]) an input, each message handed to a
//! [`LiveSink`] as its CDR bytes (with the 4-byte encapsulation header, exactly as on the
//! wire and in a recording) on a channel whose schema is the message's `ros2msg` definition
//! (name `pkg/msg/Type`, the full `.msg` text with dependencies), message encoding `cdr` —
//! what the Foxglove app decodes for ROS 2 data. No sockets, no threads, no clock here: the
//! sink with the WebSocket server is the wiring's ([`cli`](mod@cli), feature `cli`).
//!
//! ## Node `pendulum-foxglove`
//!
//! Subscribes to every topic of the node set under `/<ns>/` (default `cart_pendulum`) with
//! the QoS its publishers offer, publishes only its own `/diagnostics` (messages forwarded,
//! viewers connected). Topics, types and rates are those of the recorder (its crate doc has
//! the table): `rcp/sample`, `rcp/command`, `joint_states`, `sim/true_state`,
//! `controller/status`, `deadbeat/signals` at the loop rate (1–2 kHz), `/clock` per tick in
//! lockstep, `/diagnostics` at 1 Hz per node, `plan` and `robot_description` latched, `/tf`
//! at 100 Hz per tree. The log time of each forwarded message is the node's clock (ROS
//! time). It is not a loop node: normal scheduling; a viewer that cannot keep up loses
//! messages in the server, never holds up the loop (the loop's publishers drop for a
//! lagging reader).
//!
//! The server listens on `127.0.0.1:8765` by default (`--host`, `--port`); in the Foxglove
//! app: *Open connection* → *Foxglove WebSocket* → `ws://localhost:8765`. The launch
//! scripts start it with `VIEW=1`.

pub mod node;

#[cfg(feature = "cli")]
pub mod cli;

pub use node::{LiveError, LiveNode, LiveSink};
