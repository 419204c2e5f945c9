//! Rust types of the `pendulum_msgs` ROS 2 interface package, and of the standard ROS 2 types
//! the pendulum nodes use.
//!
//! The `.msg` files in `msgs/msg/` are the source of truth; the structs here follow them field
//! for field (checked by `tests/msg_files.rs`, which parses every `.msg` file and compares it with
//! the fields the struct serialises). Standard types (`builtin_interfaces/Time`,
//! `std_msgs/Header`, `sensor_msgs/JointState`, `rosgraph_msgs/Clock`, `diagnostic_msgs/*`,
//! `geometry_msgs/{Vector3, Quaternion, Transform, TransformStamped}`, `tf2_msgs/TFMessage`) carry
//! their ROS definitions as text constants, which are checked the same way.
//!
//! Serialisation is serde; on the wire (DDS) and in MCAP files a message is CDR (XCDR1),
//! little-endian, behind the 4-byte encapsulation header `00 01 00 00` ([`to_cdr`],
//! [`from_cdr`]). Fixed-size arrays (`int32[8]`) are Rust arrays, unbounded sequences (`float64[]`)
//! are `Vec`s.
//!
//! Every type implements [`RosMessage`], which names it for DDS (`pkg::msg::dds_::Name_`), for
//! MCAP/rosbag2 (`pkg/msg/Name`) and gives its full `ros2msg` schema text with dependencies
//! ([`RosMessage::schema_text`]).

use serde::{de::DeserializeOwned, Deserialize, Serialize};

pub mod io;
pub mod rotary_io;
pub mod std_types;
pub use std_types::{
    Clock, DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, Quaternion, StringMsg,
    TfMessage, Time, Transform, TransformStamped, Vector3,
};

/// A ROS 2 message definition: its package, name, `.msg` text and direct dependencies.
#[derive(Debug)]
pub struct MsgDef {
    /// Package, e.g. `sensor_msgs`.
    pub package: &'static str,
    /// Type name, e.g. `JointState`.
    pub name: &'static str,
    /// The `.msg` text (field lines and constants; comments allowed).
    pub text: &'static str,
    /// Message types this one's fields use directly.
    pub deps: &'static [&'static MsgDef],
}

impl MsgDef {
    /// `pkg/Type`, the form used in `MSG:` lines of a `ros2msg` schema.
    pub fn short_name(&self) -> String {
        format!("{}/{}", self.package, self.name)
    }

    /// `pkg/msg/Type`, the MCAP schema name and the rosbag2 type name.
    pub fn full_name(&self) -> String {
        format!("{}/msg/{}", self.package, self.name)
    }

    /// All dependencies, transitively, depth-first in field order, each once.
    pub fn all_deps(&self) -> Vec<&'static MsgDef> {
        fn walk(d: &MsgDef, out: &mut Vec<&'static MsgDef>) {
            for &dep in d.deps {
                if !out.iter().any(|o| std::ptr::eq(*o, dep)) {
                    out.push(dep);
                    walk(dep, out);
                }
            }
        }
        let mut out = Vec::new();
        walk(self, &mut out);
        out
    }

    /// The `ros2msg` schema text as rosbag2 writes it: this type's text, then for each
    /// dependency a line of 80 `=`, a line `MSG: pkg/Type`, and its text.
    pub fn schema_text(&self) -> String {
        let mut s = String::from(self.text.trim_end());
        s.push('\n');
        for dep in self.all_deps() {
            s.push_str(&"=".repeat(80));
            s.push('\n');
            s.push_str(&format!("MSG: {}\n", dep.short_name()));
            s.push_str(dep.text.trim_end());
            s.push('\n');
        }
        s
    }
}

/// A Rust type that is a ROS 2 message.
pub trait RosMessage: Serialize + DeserializeOwned + Clone + Send + 'static {
    /// Its definition.
    const DEF: &'static MsgDef;

    /// The DDS type name ROS 2 uses, e.g. `sensor_msgs::msg::dds_::JointState_`.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::DEF.package, Self::DEF.name)
    }

    /// The rosbag2 / MCAP type name, e.g. `sensor_msgs/msg/JointState`.
    fn type_name() -> String {
        Self::DEF.full_name()
    }

    /// The full `ros2msg` schema text with dependencies (docs/recording.md).
    fn schema_text() -> String {
        Self::DEF.schema_text()
    }
}

/// The CDR encapsulation header of little-endian plain CDR (XCDR1), as ROS 2 writes it.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Errors of CDR encoding and decoding.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The bytes are too short to hold the encapsulation header.
    #[error("CDR payload of {0} bytes is shorter than the 4-byte encapsulation header")]
    TooShort(usize),
    /// The encapsulation is not little- or big-endian plain CDR.
    #[error("unsupported CDR encapsulation {0:02x?} (expected plain CDR, 00 00 or 00 01)")]
    Encapsulation([u8; 2]),
    /// The body does not decode as this type.
    #[error("CDR body does not decode: {0}")]
    Decode(String),
    /// The value does not encode (e.g. a sequence longer than 2^32).
    #[error("CDR encoding failed: {0}")]
    Encode(String),
}

/// Serialises a message as ROS 2 does: encapsulation header `00 01 00 00`, then the
/// little-endian CDR body (alignment relative to the body's start).
pub fn to_cdr<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)
        .map_err(|e| CdrError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Decodes a CDR payload with encapsulation header (little- or big-endian plain CDR).
pub fn from_cdr<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::TooShort(bytes.len()));
    }
    let body = &bytes[4..];
    let r = match [bytes[0], bytes[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(CdrError::Encapsulation(other)),
    };
    r.map(|(v, _)| v)
        .map_err(|e| CdrError::Decode(e.to_string()))
}

/// `pendulum_msgs/msg/RcpSample` (see `msg/RcpSample.msg`).
pub static RCP_SAMPLE_DEF: MsgDef = MsgDef {
    package: "pendulum_msgs",
    name: "RcpSample",
    text: include_str!("../msg/RcpSample.msg"),
    deps: &[&std_types::HEADER_DEF],
};

/// `pendulum_msgs/msg/RcpCommand` (see `msg/RcpCommand.msg`).
pub static RCP_COMMAND_DEF: MsgDef = MsgDef {
    package: "pendulum_msgs",
    name: "RcpCommand",
    text: include_str!("../msg/RcpCommand.msg"),
    deps: &[&std_types::HEADER_DEF],
};

/// Number of encoder counters, ADC and digital channels of the LW-RCP02 (paper 1, Table 1).
pub const ENCODER_CHANNELS: usize = 8;
/// Number of ADC channels (12-bit).
pub const ADC_CHANNELS: usize = 8;
/// Number of period/duty capture channels.
pub const CAPTURE_CHANNELS: usize = 4;
/// Number of PWM outputs.
pub const PWM_CHANNELS: usize = 7;
/// Number of BLDC PWM outputs.
pub const BLDC_CHANNELS: usize = 2;
/// Number of DAC outputs (14-bit).
pub const DAC_CHANNELS: usize = 4;
/// Number of frequency outputs (up to 40 kHz).
pub const FREQUENCY_CHANNELS: usize = 4;

/// One sample of the I/O unit (or the simulator standing in for it), pushed every Ts.
///
/// Field for field `msg/RcpSample.msg`; units there.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RcpSample {
    /// Stamp: the sampling instant; `frame_id`: the rig name.
    pub header: Header,
    /// Sample counter, +1 per tick.
    pub sequence: u32,
    /// Unit clock at the sampling instant [µs].
    pub unit_time_us: u64,
    /// `STATUS_*` bits.
    pub status: u32,
    /// Sequence of the last command applied at this tick (0: none yet).
    pub last_command_sequence: u32,
    /// Encoder counters [counts].
    pub encoder: [i32; ENCODER_CHANNELS],
    /// 12-bit ADC codes 0..4095.
    pub adc: [u16; ADC_CHANNELS],
    /// Digital inputs, bit i = input i.
    pub digital_in: u8,
    /// Capture: input period [µs], 0 if none.
    pub capture_period_us: [u32; CAPTURE_CHANNELS],
    /// Capture: input high time [µs].
    pub capture_high_us: [u32; CAPTURE_CHANNELS],
}

impl RcpSample {
    /// Outputs forced to zero and latched until the host clears the watchdog.
    pub const STATUS_WATCHDOG_TRIPPED: u32 = 1;
    /// A tick deadline was missed.
    pub const STATUS_OVERRUN: u32 = 2;
    /// No command answered the previous sample in time; the last one stayed applied.
    pub const STATUS_LATE_COMMAND: u32 = 4;
    /// Outputs are enabled.
    pub const STATUS_ARMED: u32 = 8;
    /// The last command received was rejected; the last good one stays applied.
    pub const STATUS_BAD_COMMAND: u32 = 16;
}

impl RosMessage for RcpSample {
    const DEF: &'static MsgDef = &RCP_SAMPLE_DEF;
}

/// One command to the I/O unit (or the simulator standing in for it).
///
/// Field for field `msg/RcpCommand.msg`; units there.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RcpCommand {
    /// Stamp: when the host computed the command; `frame_id`: the rig name.
    pub header: Header,
    /// Command counter, +1 per command.
    pub sequence: u32,
    /// Sequence of the [`RcpSample`] this command answers.
    pub answers_sample: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Signed PWM duties, −1..1.
    pub pwm: [f32; PWM_CHANNELS],
    /// Signed BLDC PWM duties, −1..1.
    pub bldc: [f32; BLDC_CHANNELS],
    /// DAC outputs [V], −10..10.
    pub dac: [f32; DAC_CHANNELS],
    /// Digital outputs, bit i = output i.
    pub digital_out: u8,
    /// Frequency outputs [Hz], 0..40 000, 0 = off.
    pub frequency_hz: [f32; FREQUENCY_CHANNELS],
}

impl RcpCommand {
    /// Enable the outputs.
    pub const FLAG_ARM: u32 = 1;
    /// Clear a latched watchdog trip.
    pub const FLAG_CLEAR_WATCHDOG: u32 = 2;
    /// Largest DAC output magnitude [V].
    pub const DAC_LIMIT_V: f32 = 10.0;
    /// Largest frequency output [Hz].
    pub const FREQUENCY_LIMIT_HZ: f32 = 40_000.0;
}

impl RosMessage for RcpCommand {
    const DEF: &'static MsgDef = &RCP_COMMAND_DEF;
}

/// `pendulum_msgs/msg/Plan` (see `msg/Plan.msg`).
pub static PLAN_DEF: MsgDef = MsgDef {
    package: "pendulum_msgs",
    name: "Plan",
    text: include_str!("../msg/Plan.msg"),
    deps: &[&std_types::HEADER_DEF],
};

/// A planned equilibrium transition: feedforward trajectory and time-varying LQ gains.
///
/// Field for field `msg/Plan.msg`; units and layouts there.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Stamp: when the plan was made or loaded; `frame_id`: the rig name.
    pub header: Header,
    /// Rig file `name`.
    pub rig_name: String,
    /// FNV-1a 64 (hex) of the rig file text.
    pub rig_hash: String,
    /// Start equilibrium, e.g. `down-down-down`.
    pub from_equilibrium: String,
    /// Target equilibrium, e.g. `up-up-up`.
    pub to_equilibrium: String,
    /// `hermite-simpson` or `trapezoidal`.
    pub scheme: String,
    /// R of ∫(1 + R u²) dt.
    pub input_weight: f64,
    /// Collocation intervals.
    pub intervals: u32,
    /// Solver status.
    pub status: String,
    /// Converged, verified by re-simulation, P(t) positive definite.
    pub usable: bool,
    /// T [s].
    pub duration: f64,
    /// n = 2N+3.
    pub state_dim: u32,
    /// 1.
    pub input_dim: u32,
    /// Plan points [s] (P).
    pub times: Vec<f64>,
    /// P × state_dim, row-major.
    pub states: Vec<f64>,
    /// P × input_dim [m/s^2].
    pub inputs: Vec<f64>,
    /// P × input_dim × state_dim, row-major.
    pub gains: Vec<f64>,
    /// input_dim × state_dim LQR gain at the target.
    pub final_gain: Vec<f64>,
    /// The planner request (JSON).
    pub problem_json: String,
}

impl RosMessage for Plan {
    const DEF: &'static MsgDef = &PLAN_DEF;
}

/// `pendulum_msgs/msg/ControllerStatus` (see `msg/ControllerStatus.msg`).
pub static CONTROLLER_STATUS_DEF: MsgDef = MsgDef {
    package: "pendulum_msgs",
    name: "ControllerStatus",
    text: include_str!("../msg/ControllerStatus.msg"),
    deps: &[&std_types::HEADER_DEF],
};

/// The swing-up controller's state, one per control step (`msg/ControllerStatus.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerStatus {
    /// Stamp of the joint state used; `frame_id`: rig name.
    pub header: Header,
    /// `idle`, `feedforward`, `two-dof`, `balance`, `safe-stop`.
    pub mode: String,
    /// τ [s].
    pub plan_time: f64,
    /// T [s].
    pub plan_duration: f64,
    /// Largest |θi − θi*(τ)| while tracking [rad].
    pub tracking_error: f64,
    /// Commanded cart acceleration [m/s²].
    pub u: f64,
    /// Outputs armed.
    pub armed: bool,
    /// Why the last mode change happened.
    pub reason: String,
}

impl RosMessage for ControllerStatus {
    const DEF: &'static MsgDef = &CONTROLLER_STATUS_DEF;
}

/// Every message type of this crate's package and the standard ones the nodes use.
pub fn all_defs() -> [&'static MsgDef; 17] {
    [
        &RCP_SAMPLE_DEF,
        &RCP_COMMAND_DEF,
        &PLAN_DEF,
        &CONTROLLER_STATUS_DEF,
        &std_types::STRING_DEF,
        &std_types::TIME_DEF,
        &std_types::HEADER_DEF,
        &std_types::JOINT_STATE_DEF,
        &std_types::CLOCK_DEF,
        &std_types::DIAGNOSTIC_ARRAY_DEF,
        &std_types::DIAGNOSTIC_STATUS_DEF,
        &std_types::KEY_VALUE_DEF,
        &std_types::VECTOR3_DEF,
        &std_types::QUATERNION_DEF,
        &std_types::TRANSFORM_DEF,
        &std_types::TRANSFORM_STAMPED_DEF,
        &std_types::TF_MESSAGE_DEF,
    ]
}
