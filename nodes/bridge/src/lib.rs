//! # pendulum_bridge — the LW-RCP02 bridge, its protocol, the cart drive and a virtual unit
//!
//! The LW-RCP02 (paper 1, Table 1; docs/lw-rcp02-protocol.md) samples the rig every Ts (1 kHz default, 2 kHz
//! maximum) and pushes one sample frame per tick over USB (a CDC serial device,
//! `/dev/ttyACM*`); the host answers each with a command frame, applied at the next tick. This
//! crate holds:
//!
//! * [`protocol`]: the wire protocol, version 1, revisions 1.0 and 1.1 (compact frames and
//!   repeated copies, negotiated in the handshake; defined here, `docs/lw-rcp02-protocol.md`),
//!   as a sans-io codec: [`protocol::StreamDecoder`] (COBS byte stream) and
//!   [`protocol::decode_datagram`] (UDP), CRC-32, version byte, handshake (HELLO → INFO with
//!   the sample period and channel counts).
//! * [`drive`]: the host-side cart drive: acceleration set-point → velocity set-point → PI
//!   velocity loop on the cart encoder (anti-windup, rail velocity limit) → BLDC duty.
//! * [`bridge`]: the bridge's protocol logic (unit frames ↔ ROS messages, the drive, the
//!   answer deadline, counters, latency histograms).
//! * [`node`]: [`BridgeNode`], the bridge as a `pendulum_runtime::Node`: the link state
//!   machine (handshake, sample timeout, reopening), the answer-deadline timer, the frames to
//!   send, diagnostics; everything on the node's clock.
//! * [`plant`] and [`unit`](mod@unit): the virtual unit: the plant model driven through the BLDC drive
//!   chain (duty → current limit → torque → belt → cart mass and friction, the links'
//!   reaction) with the unit's tick semantics and latching watchdog.
//! * [`vunit`]: the virtual unit's run on the time its caller passes in: tick pacing,
//!   framing, byte corruption for fault tests, the run's figures.
//! * [`config`]: the bridge's YAML config (channel map, scaling, drive, watchdog).
//! * [`transport`]: raw termios serial, pty, UDP, and the two binaries' links (the only I/O).
//! * `cli` (feature `cli`): the two command lines, the bridge node and the virtual unit they
//!   make.
//!
//! ## Node `pendulum-bridge`
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | pub | the unit's (1–2 kHz) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | sub | one per sample | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz | reliable, volatile, keep-last 10 |
//!
//! `<ns>` defaults to `cart_pendulum`. Diagnostics (status `/<ns>/bridge`): connected,
//! sessions, samples, `sequence_gaps`, `crc_errors`, `rejected_frames`, `late_commands`,
//! `bad_commands`, `overruns`, `watchdog_trips`, `watchdog_tripped`, `held_setpoints`,
//! `stale_ticks`, `overtaken_samples`, `lost_sample_answers`, `repeated_samples` (copies dropped),
//! the granted link options (`link_repeat`, `compact_samples`, `compact_commands`), the link
//! (`link`, `link_state`, `version_errors`, `write_errors`, `link_failures`,
//! `command_gap_max_us`), and `_p50_us`, `_p99_us`, `_p999_us`, `_max_us`, `_count` of
//! `unit_latency` (the unit-measured time from sample k to the arrival of the command
//! answering it), `controller_latency` (sample received → controller command received, on the
//! host) and `deadline_late` (how late the answer deadline was acted on), from bounded
//! histograms; the executor adds its own (`messages_in`, `handler_*_us`, ...).
//! `--stats-every S` also logs those figures over each window of S seconds.
//!
//! ROS parameters (read-only: fixed at start or by the handshake): `link`, `link_kind`,
//! `requested_period_us`, `sample_timeout_s`, `watchdog_ticks`, `host_drive`,
//! `setpoint_timeout_ms`, `answer_deadline_fraction`, the link options asked for
//! (`compact_samples`, `compact_commands`, `repeat`) and granted in the current session
//! (`granted_*`), `use_sim_time`.
//!
//! ## Binary `pendulum-vunit`
//!
//! The virtual unit: not a ROS node; it speaks the protocol on a pty (prints the path, like a
//! `/dev/ttyACM*`, optionally symlinked to a stable name) or on UDP, owns the clock (its main
//! reads it and passes it to [`vunit::Vunit`]), and is backed by [`VirtualUnit`]. It prints
//! the tick lateness and the unit-measured sample → command times (p50, p99, p99.9, max, from
//! bounded histograms) at exit.
//!
//! ## Hardware
//!
//! `pendulum-bridge --serial /dev/ttyACM0 --rig … --config nodes/bridge/config/bldc-drive.yaml`
//! against a unit that speaks protocol version 1 (revision 1.1 for the shipped config's `link:`
//! options; `link: {}` for a 1.0 unit).

#![warn(missing_docs)]

pub mod bridge;
#[cfg(feature = "cli")]
pub mod cli;
pub mod cobs;
pub mod config;
pub mod drive;
pub mod node;
pub mod plant;
pub mod protocol;
pub mod transport;
pub mod unit;
pub mod vunit;

pub use bridge::{Bridge, BridgeError, BridgeStats};
pub use config::{BridgeConfig, LinkConfig};
pub use drive::{CartDrive, DriveConfig, DriveOutput, Feedforward};
pub use node::{BridgeNode, BridgeNodeConfig, LinkKind};
pub use plant::{CartDynamics, DriveChain, DrivenPlant};
pub use protocol::{
    CommandFrame, CompactSample, DecodeError, Frame, LinkOptions, SampleFrame, StreamDecoder,
};
pub use unit::{UnitConfig, VirtualUnit};
pub use vunit::{Framing, Vunit, VunitConfig};
