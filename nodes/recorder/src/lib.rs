//! MCAP recordings of the pendulum topics, as ROS 2 tools read them (docs/recording.md), the recorder
//! node that makes them, and the tools to check and repair them. No DDS, no clock: time is
//! passed in, and the node writes to the sink it is given.
//!
//! What a recording holds:
//!
//! - Header profile `ros2`, library `pendulum_recorder/<version> (mcap-rust)`.
//! - One schema per message type: name `pkg/msg/Type` (e.g. `sensor_msgs/msg/JointState`),
//!   encoding `ros2msg`, data the full `.msg` text with dependencies
//!   ([`RosMessage::schema_text`](pendulum_msgs::RosMessage::schema_text)).
//! - One channel per topic: message encoding `cdr`, metadata `offered_qos_profiles` (the
//!   rosbag2 YAML of the publishers' QoS, [`pendulum_runtime::Qos::offered_qos_yaml`]).
//! - Messages: CDR with its 4-byte encapsulation header, exactly as on the wire. `log_time` is
//!   the receive time on the recorder's clock [ns] (ROS time, i.e. since the Unix epoch, on
//!   DDS; simulation time in lockstep); `publish_time` the header stamp [ns] for stamped
//!   types, else the log time; `sequence` the DDS writer's sequence number of the sample
//!   (truncated to 32 bits), so that samples lost between publisher and recorder show as gaps
//!   ([`GapTracker`]) — or, for messages handed over in process, where nothing is lost, the
//!   message's number on its topic (1, 2, 3, …).
//! - Metadata records: `run` (scenario, rig, command line, namespace, start time … as given
//!   to the recorder) at the start, `recording` (per-topic message, gap, duplicate and
//!   publisher counts, duration, stop reason) at the end.
//! - zstd-compressed chunks, each closed at most [`FLUSH_PERIOD_NS`] of log time after it
//!   opened, so that a killed recorder loses at most that much (plus, in the binary, the
//!   chunks its writer thread has queued and not yet written: none unless the disk stalls);
//!   [`recover`] turns such a cut-off file into a finished, indexed one.
//!
//! Modules: [`writer`] ([`BagWriter`], [`Sink`]), [`node`] ([`RecorderNode`]), [`gaps`]
//! ([`GapTracker`]), [`read`] ([`read_bag`], [`Bag`]), [`recover`](mod@recover)
//! ([`recover()`]), [`scan`] (the linear record reader both use, which stops cleanly at the
//! first truncated or corrupt record); with feature `cli`, [`cli`](mod@cli) (the recorder's
//! arguments; it opens the output file) and [`spool`] ([`spool::SpoolSink`]: the file I/O on
//! a writer thread).
//!
//! ## Node `pendulum-recorder`
//!
//! Subscribes to every topic of the node set under `/<ns>/` (default `cart_pendulum`), each
//! with the QoS its publishers offer but a keep-last depth of at least
//! [`node::RECORDER_DEPTH`] (2 s of a 2 kHz stream: a starved recorder loses nothing its
//! publishers still hold); it publishes only its own `/diagnostics`. The channels' metadata
//! carry the publishers' QoS (the table).
//!
//! | topic | type | rate | QoS |
//! |---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | 1–2 kHz | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | one per sample | same |
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` | one per sample | same |
//! | `/<ns>/sim/true_state` | `sensor_msgs/msg/JointState` | one per sample (simulator only) | same |
//! | `/clock` | `rosgraph_msgs/msg/Clock` | one per tick (lockstep simulator only) | reliable, volatile, keep-last 1000 |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | 1 Hz per node | same |
//! | `/<ns>/plan` | `pendulum_msgs/msg/Plan` | per plan | reliable, transient-local, keep-last 1 |
//! | `/<ns>/controller/status` | `pendulum_msgs/msg/ControllerStatus` | one per command | reliable, volatile, keep-last 1000 |
//! | `/<ns>/controller/command` | `std_msgs/msg/String` | operator | reliable, volatile, keep-last 10 |
//! | `/<ns>/deadbeat/signals` | `sensor_msgs/msg/JointState` | one per command (rotary) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/robot_description` | `std_msgs/msg/String` | once (`pendulum-tf`) | reliable, transient-local, keep-last 1 |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | 100 Hz per tree (`pendulum-tf`) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/controller/reference` | `sensor_msgs/msg/JointState` | 100 Hz while the swing-up tracks its plan | reliable, volatile, keep-last 1000 |
//!
//! Each message is written as it arrives; a chunk that messages wait in is finished
//! [`FLUSH_PERIOD_NS`] after the last flush, also when no more come. On SIGINT/SIGTERM (or
//! `--duration`) the node writes the `recording` metadata record, finishes and syncs the
//! file and prints the per-topic counts (`N messages, G gaps (M missing), D duplicates, P
//! publishers`). A write error ends the recording (exit code 1); what was flushed stays in the
//! file. The file I/O runs on a writer thread behind a bounded queue ([`spool`]), so that a
//! stalled disk does not stall reception; chunk compression stays on the reception thread.
//! The node is not a loop node: by default it runs at normal priority; `--rt-priority 10`
//! (the launch scripts' choice in real time) puts its reception between normal work and
//! loops at SCHED_FIFO 50.

use std::path::{Path, PathBuf};

#[cfg(feature = "cli")]
pub mod cli;
pub mod gaps;
pub mod node;
pub mod read;
pub mod recover;
pub mod scan;
#[cfg(feature = "cli")]
pub mod spool;
pub mod writer;

pub use gaps::{GapStats, GapTracker};
pub use node::RecorderNode;
pub use read::{read_bag, Bag, BagChannel, BagMessage};
pub use recover::{recover, RecoverReport};
pub use scan::{ScanEnd, StopReason};
pub use writer::{BagWriter, ChannelId, Sink, FLUSH_PERIOD_NS};

/// MCAP header profile of every recording (rosbags refuses anything else).
pub const PROFILE: &str = "ros2";
/// Schema encoding of the message definitions.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// Channel metadata key of the publisher QoS (rosbag2's name).
pub const QOS_METADATA_KEY: &str = "offered_qos_profiles";
/// Name of the metadata record with the run description (scenario, rig, command line, …).
pub const RUN_METADATA: &str = "run";
/// Name of the metadata record the recorder writes at the end (counts and gaps per topic).
pub const RECORDING_METADATA: &str = "recording";
/// The MCAP library string of files this crate writes.
pub const LIBRARY: &str = concat!(
    "pendulum_recorder/",
    env!("CARGO_PKG_VERSION"),
    " (",
    "mcap-rust",
    ")"
);

/// Errors of writing, reading and recovering recordings; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file cannot be opened or created.
    #[error("{}: cannot open: {source}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The output file exists already (recordings are never overwritten).
    #[error("{}: exists already; not overwriting it", path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// Reading or writing failed.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is empty.
    #[error("{}: empty file (0 bytes), not an MCAP file", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file: starts with {found} instead of the MCAP magic 89 4d 43 41 50 30 0d 0a", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// The first bytes, in hex.
        found: String,
    },
    /// The file ends inside the magic or the header record: nothing is recoverable.
    #[error("{}: cut off inside the MCAP {part} ({len} bytes in the file): nothing to recover", path.display())]
    TruncatedHeader {
        /// The file.
        path: PathBuf,
        /// `magic` or `header record`.
        part: &'static str,
        /// File length [bytes].
        len: u64,
    },
    /// The header record is unreadable (not a header, or does not parse).
    #[error("{}: bad MCAP header record: {detail}", path.display())]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The MCAP library refused an operation.
    #[error("{}: {what}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The MCAP error.
        source: mcap::McapError,
    },
    /// A channel id that was not returned by [`BagWriter::add_topic`].
    #[error("{}: no channel {channel}", path.display())]
    UnknownChannel {
        /// The file.
        path: PathBuf,
        /// The id.
        channel: ChannelId,
    },
    /// The writer was finished (or failed and was closed); nothing more can be written.
    #[error("{}: the recording is finished; cannot write {what}", path.display())]
    Finished {
        /// The file.
        path: PathBuf,
        /// What was being written.
        what: String,
    },
    /// The recording has no channel with this topic.
    #[error("{}: no topic {topic}", path.display())]
    NoTopic {
        /// The file.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
    },
    /// The topic's schema is not the type asked for.
    #[error("{}: topic {topic} has type {found}, not {expected}", path.display())]
    WrongType {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The type asked for.
        expected: String,
        /// The schema name in the file.
        found: String,
    },
    /// A message does not decode as its type.
    #[error("{}: message {index} on {topic} does not decode: {source}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic (0-based).
        index: usize,
        /// The CDR error.
        source: pendulum_msgs::CdrError,
    },
    /// A message does not encode (see [`pendulum_msgs::to_cdr`]).
    #[error("{}: message on {topic} does not encode: {source}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The CDR error.
        source: pendulum_msgs::CdrError,
    },
}

impl BagError {
    pub(crate) fn io(path: &Path, what: impl Into<String>, source: std::io::Error) -> Self {
        BagError::Io {
            path: path.to_path_buf(),
            what: what.into(),
            source,
        }
    }

    pub(crate) fn mcap(path: &Path, what: impl Into<String>, source: mcap::McapError) -> Self {
        BagError::Mcap {
            path: path.to_path_buf(),
            what: what.into(),
            source,
        }
    }
}

/// Creates `path` for writing, refusing to overwrite an existing file.
pub(crate) fn create_new(path: &Path) -> Result<std::fs::File, BagError> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                BagError::Exists {
                    path: path.to_path_buf(),
                }
            } else {
                BagError::Open {
                    path: path.to_path_buf(),
                    source: e,
                }
            }
        })
}

/// Parses `k1=v1,k2=v2` into a map (whitespace around keys and values trimmed; empty items
/// skipped). Errors name the item without `=` or with an empty key.
pub fn parse_key_values(text: &str) -> Result<std::collections::BTreeMap<String, String>, String> {
    let mut out = std::collections::BTreeMap::new();
    for item in text.split(',') {
        let item = item.trim();
        if item.is_empty() {
            continue;
        }
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| format!("{item:?} is not key=value"))?;
        let k = k.trim();
        if k.is_empty() {
            return Err(format!("{item:?} has an empty key"));
        }
        out.insert(k.to_string(), v.trim().to_string());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_values_parse() {
        let m = parse_key_values("scenario=balance, rig = triple ,,x=").unwrap();
        assert_eq!(m["scenario"], "balance");
        assert_eq!(m["rig"], "triple");
        assert_eq!(m["x"], "");
        assert!(parse_key_values("novalue").is_err());
        assert!(parse_key_values("=v").is_err());
    }
}
