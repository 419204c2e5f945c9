//! # pendulum_bag — analysis of run recordings
//!
//! What the tools compute from a recording (an MCAP file written by `pendulum-recorder`,
//! docs/recording.md), in one place: the `pendulum` CLI (`bag summary`, `bag plot`,
//! `compare`) and `pendulum-deadbeat-report` parse their arguments, call this crate, and
//! print or write what it returns. The crate reads recordings and nothing else: no printing,
//! no file writing, no clocks. Errors are [`BagError`]s, each naming what is wrong.
//!
//! ## Modules
//!
//! Each module uses only the ones listed before it (a DAG; `lib.rs` holds [`BagError`]):
//!
//! * [`read`]: reading a recording into memory ([`read_bag`], [`Bag`]; the recorder's reader,
//!   re-exported), per-topic sequence gaps ([`sequence_gaps`]), optional topics.
//! * [`run`]: the decoded topics of one cart-pendulum rig ([`Run`]), its namespace
//!   ([`namespace`]), joints by name ([`joint`]) and the control's scale ([`control_scale`]).
//! * [`signals`]: a run's signals on plan time ([`RunSignals`]: y, ẏ, θi, u) and a plan's on
//!   a 1 ms grid ([`plan_signals`]).
//! * [`compare`](mod@compare): runs against a plan or another run ([`compare()`], [`Comparison`],
//!   [`compare_signal`]) and the swing-up figures ([`swingup_summary`]).
//! * [`summary`]: the run summary of `pendulum bag summary` ([`summarise`], [`Summary`],
//!   [`to_text`], [`balance_failures`], [`rms_error`]).
//! * [`rotary`]: the rotary (Furuta) pendulum's series ([`RunSeries`]) and figures of merit
//!   ([`metrics`], [`Metrics`]) of `pendulum-deadbeat-report`.
//! * [`plot`]: the figures: a cart run ([`figure`]), a comparison ([`comparison_figure`]),
//!   rotary runs ([`rotary_figure`]).
//!
//! ## Units and time
//!
//! SI throughout: seconds, metres, radians, m/s² (the cart acceleration u), volts (the rotary
//! motor). Degrees only where a name says so (`_deg`, and the angle signals of a comparison,
//! θi in degrees). Times are header stamps, in seconds from an origin each module states: the
//! first `rcp/sample` (summary, plot), the controller's first tracking status (comparison:
//! plan time), the first true state (rotary).
//!
//! ## Topics read
//!
//! | topic | type | read by |
//! |---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | [`run`]: time origin, duration, sample sequence gaps |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | [`run`]: the control u (DAC channel × scale) |
//! | `/<ns>/sim/true_state` | `sensor_msgs/msg/JointState` | [`run`] (joints `cart`, `theta1..`), [`rotary`] (`arm`, `pendulum`) |
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` | [`run`]: the estimate, the state when no true state is recorded |
//! | `/<ns>/plan` | `pendulum_msgs/msg/Plan` | [`signals`]: the reference of a swing-up |
//! | `/<ns>/controller/status` | `pendulum_msgs/msg/ControllerStatus` | [`signals`]: plan time origin, controller modes |
//! | `/<ns>/deadbeat/signals` | `sensor_msgs/msg/JointState` | [`rotary`]: voltage, set-point, mode |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | [`summary`]: loop latency, late and bad commands |
//!
//! and the metadata records `run` (`scenario`, `rig`, `accel_dac`, `accel_per_volt`) and
//! `recording` (`<topic>.gaps`, the recorder's own gap counts).

#![warn(missing_docs)]

pub mod compare;
pub mod plot;
pub mod read;
pub mod rotary;
pub mod run;
pub mod signals;
pub mod summary;

pub use compare::{
    compare, compare_signal, swingup_summary, Comparison, Reference, RunComparison, SignalError,
    SwingupSummary,
};
pub use plot::{comparison_figure, figure, rotary_figure, strobe_figure};
pub use read::{
    read_bag, sequence_gaps, Bag, BagChannel, BagMessage, GapStats, GapTracker, ReadError, ScanEnd,
    StopReason, RECORDING_METADATA, RUN_METADATA,
};
pub use rotary::{metrics, Events, Metrics, RunSeries};
pub use run::{control_scale, joint, namespace, Run};
pub use signals::{plan_signals, RunSignals, Signal};
pub use summary::{
    balance_failures, rms_error, summarise, to_text, BalanceLimits, FinalState, Latency, RmsError,
    Summary,
};

use std::path::PathBuf;

/// Errors of the analysis; each names the file, topic or value that is wrong.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The recording cannot be read, or a topic in it is missing, of another type or does not
    /// decode (the recorder's reading error, as it is).
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The recording holds several rig namespaces and none was chosen.
    #[error("{}: several rig namespaces ({}); choose one with --ns", path.display(), found.join(", "))]
    SeveralNamespaces {
        /// The recording.
        path: PathBuf,
        /// The namespaces found, sorted.
        found: Vec<String>,
    },
    /// A value of the `run` metadata record that cannot be used.
    #[error("run metadata {key} = {value:?} is not {expected}")]
    BadMetadata {
        /// The key (`accel_dac`, `accel_per_volt`).
        key: &'static str,
        /// The value as recorded.
        value: String,
        /// What it should be (`a DAC channel 0..4`, `a number`).
        expected: &'static str,
    },
    /// A `/diagnostics` value that should be a number.
    #[error("/diagnostics {key} = {value:?} is not a number")]
    BadDiagnostics {
        /// The key.
        key: String,
        /// The value as recorded (trimmed).
        value: String,
        /// The parse error.
        source: std::num::ParseFloatError,
    },
    /// The plan cannot be used as a reference (not usable, arrays that do not fit).
    #[error(transparent)]
    Plan(#[from] pendulum_controller::two_dof::TwoDofError),
    /// The recording lacks what the analysis needs.
    #[error("{file}: {what}")]
    NoData {
        /// The recording.
        file: String,
        /// What is missing, e.g. `no joint states recorded`.
        what: &'static str,
    },
    /// The rotary pendulum's true-state topic has no message.
    #[error("no true state recorded")]
    NoTrueState,
    /// Nothing to compare: no runs and no plan.
    #[error("no runs to compare")]
    NoRuns,
    /// Decoding the rig's topics for the summary failed (the cause is the source).
    #[error("decoding the run")]
    DecodingRun(#[source] Box<BagError>),
}
