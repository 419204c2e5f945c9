//! # pendulum_bridge — the LW-RCP02 bridge, its protocol, the cart drive and a virtual unit
//!
//! The LW-RCP02 (paper 1, Table 1; SPEC §6) samples the rig every Ts (1 kHz default, 2 kHz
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
//! * [`bridge`]: the bridge's logic (unit frames ↔ ROS messages, the drive, counters).
//! * [`plant`] and [`unit`](mod@unit): the virtual unit: the plant model driven through the BLDC drive
//!   chain (duty → current limit → torque → belt → cart mass and friction, the links'
//!   reaction) with the unit's tick semantics and latching watchdog.
//! * [`config`]: the bridge's YAML config (channel map, scaling, drive, watchdog).
//! * [`transport`]: raw termios serial, pty, and the helpers the binaries use (the only I/O).
//!
//! ## Node `pendulum-bridge`
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | pub | the unit's (1–2 kHz) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | sub | one per sample | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz | reliable, volatile, keep-last 10 |
//!
//! `<ns>` defaults to `cart_pendulum`. Diagnostics (`pendulum_bridge: lw-rcp02`): connected,
//! sessions, samples, `sequence_gaps`, `crc_errors`, `rejected_frames`, `late_commands`,
//! `bad_commands`, `overruns`, `watchdog_trips`, `watchdog_tripped`, `held_setpoints`,
//! `stale_ticks`, `overtaken_samples`, `lost_sample_answers`, `repeated_samples` (copies dropped),
//! the granted link options (`link_repeat`, `compact_samples`, `compact_commands`), and p50/p99/max of `unit_latency` (the unit-measured time from sample k to
//! the arrival of the command answering it) and `controller_latency` (sample received →
//! controller command received, on the host).
//!
//! ## Binary `pendulum-vunit`
//!
//! The virtual unit: not a ROS node; it speaks the protocol on a pty (prints the path, like a
//! `/dev/ttyACM*`, optionally symlinked to a stable name) or on UDP, owns the clock, and is
//! backed by [`VirtualUnit`].
//!
//! ## Hardware
//!
//! `pendulum-bridge --serial /dev/ttyACM0 --rig … --config nodes/bridge/config/bldc-drive.yaml`
//! against a unit that speaks protocol version 1 (revision 1.1 for the shipped config's `link:`
//! options; `link: {}` for a 1.0 unit).

#![warn(missing_docs)]

pub mod bridge;
pub mod cobs;
pub mod config;
pub mod drive;
pub mod plant;
pub mod protocol;
pub mod transport;
pub mod unit;

pub use bridge::{Bridge, BridgeError, BridgeStats, Latencies, Percentiles};
pub use config::{BridgeConfig, LinkConfig};
pub use drive::{CartDrive, DriveConfig, DriveOutput, Feedforward};
pub use plant::{CartDynamics, DriveChain, DrivenPlant};
pub use protocol::{
    CommandFrame, CompactSample, DecodeError, Frame, LinkOptions, SampleFrame, StreamDecoder,
};
pub use unit::{UnitConfig, VirtualUnit};
