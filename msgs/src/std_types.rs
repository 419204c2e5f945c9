//! The standard ROS 2 message types the nodes use, with their definitions (as in ROS 2 Jazzy,
//! comments dropped, nested types fully qualified).

use serde::{Deserialize, Serialize};

use crate::{MsgDef, RosMessage};

/// `builtin_interfaces/msg/Time`.
pub static TIME_DEF: MsgDef = MsgDef {
    package: "builtin_interfaces",
    name: "Time",
    text: "int32 sec\nuint32 nanosec\n",
    deps: &[],
};

/// `std_msgs/msg/String`.
pub static STRING_DEF: MsgDef = MsgDef {
    package: "std_msgs",
    name: "String",
    text: "string data\n",
    deps: &[],
};

/// `std_msgs/msg/Header`.
pub static HEADER_DEF: MsgDef = MsgDef {
    package: "std_msgs",
    name: "Header",
    text: "builtin_interfaces/Time stamp\nstring frame_id\n",
    deps: &[&TIME_DEF],
};

/// `sensor_msgs/msg/JointState`.
pub static JOINT_STATE_DEF: MsgDef = MsgDef {
    package: "sensor_msgs",
    name: "JointState",
    text: "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    deps: &[&HEADER_DEF],
};

/// `rosgraph_msgs/msg/Clock`.
pub static CLOCK_DEF: MsgDef = MsgDef {
    package: "rosgraph_msgs",
    name: "Clock",
    text: "builtin_interfaces/Time clock\n",
    deps: &[&TIME_DEF],
};

/// `diagnostic_msgs/msg/KeyValue`.
pub static KEY_VALUE_DEF: MsgDef = MsgDef {
    package: "diagnostic_msgs",
    name: "KeyValue",
    text: "string key\nstring value\n",
    deps: &[],
};

/// `diagnostic_msgs/msg/DiagnosticStatus`.
pub static DIAGNOSTIC_STATUS_DEF: MsgDef = MsgDef {
    package: "diagnostic_msgs",
    name: "DiagnosticStatus",
    text: "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\nbyte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n",
    deps: &[&KEY_VALUE_DEF],
};

/// `diagnostic_msgs/msg/DiagnosticArray`.
pub static DIAGNOSTIC_ARRAY_DEF: MsgDef = MsgDef {
    package: "diagnostic_msgs",
    name: "DiagnosticArray",
    text: "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n",
    deps: &[&HEADER_DEF, &DIAGNOSTIC_STATUS_DEF],
};

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since an epoch (ROS time or sim time).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, 0..1e9.
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the epoch (saturating at the `i32` seconds range).
    pub fn from_nanos(ns: i64) -> Self {
        let sec = ns.div_euclid(1_000_000_000);
        let nanosec = ns.rem_euclid(1_000_000_000) as u32;
        Time {
            sec: sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            nanosec,
        }
    }

    /// Nanoseconds since the epoch.
    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }

    /// From seconds since the epoch (rounded to the nanosecond).
    pub fn from_secs_f64(s: f64) -> Self {
        Self::from_nanos((s * 1e9).round() as i64)
    }

    /// Seconds since the epoch.
    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

impl RosMessage for Time {
    const DEF: &'static MsgDef = &TIME_DEF;
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time stamp.
    pub stamp: Time,
    /// Frame (here: the rig name).
    pub frame_id: String,
}

impl RosMessage for Header {
    const DEF: &'static MsgDef = &HEADER_DEF;
}

/// `sensor_msgs/msg/JointState`: names, positions [m or rad], velocities [m/s or rad/s],
/// efforts (empty here).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp: the sampling instant the state belongs to.
    pub header: Header,
    /// Joint names (`cart`, `theta1`, …).
    pub name: Vec<String>,
    /// Positions [m] for prismatic joints, [rad] for revolute ones.
    pub position: Vec<f64>,
    /// Velocities [m/s], [rad/s].
    pub velocity: Vec<f64>,
    /// Efforts [N], [N m] (empty when not measured).
    pub effort: Vec<f64>,
}

impl RosMessage for JointState {
    const DEF: &'static MsgDef = &JOINT_STATE_DEF;
}

/// `rosgraph_msgs/msg/Clock`: the simulation time, published on `/clock`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    /// Current simulation time.
    pub clock: Time,
}

impl RosMessage for Clock {
    const DEF: &'static MsgDef = &CLOCK_DEF;
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value, as text.
    pub value: String,
}

impl KeyValue {
    /// A key and any displayable value.
    pub fn new(key: &str, value: impl std::fmt::Display) -> Self {
        KeyValue {
            key: key.to_string(),
            value: value.to_string(),
        }
    }
}

impl RosMessage for KeyValue {
    const DEF: &'static MsgDef = &KEY_VALUE_DEF;
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// `OK`, `WARN`, `ERROR` or `STALE`.
    pub level: u8,
    /// Component name, e.g. `pendulum_sim: rcp`.
    pub name: String,
    /// Human-readable summary.
    pub message: String,
    /// Hardware identifier (rig name, device path).
    pub hardware_id: String,
    /// Counters and values.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// Level: all good.
    pub const OK: u8 = 0;
    /// Level: warning.
    pub const WARN: u8 = 1;
    /// Level: error.
    pub const ERROR: u8 = 2;
    /// Level: stale.
    pub const STALE: u8 = 3;
}

impl RosMessage for DiagnosticStatus {
    const DEF: &'static MsgDef = &DIAGNOSTIC_STATUS_DEF;
}

/// `diagnostic_msgs/msg/DiagnosticArray`, published on `/diagnostics`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp of the report.
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}

impl RosMessage for DiagnosticArray {
    const DEF: &'static MsgDef = &DIAGNOSTIC_ARRAY_DEF;
}

/// `std_msgs/msg/String` (named `StringMsg` in Rust): operator commands such as `start`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename = "String")]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

impl RosMessage for StringMsg {
    const DEF: &'static MsgDef = &STRING_DEF;
}

/// `geometry_msgs/msg/Vector3`.
pub static VECTOR3_DEF: MsgDef = MsgDef {
    package: "geometry_msgs",
    name: "Vector3",
    text: "float64 x\nfloat64 y\nfloat64 z\n",
    deps: &[],
};

/// `geometry_msgs/msg/Quaternion` (the default is the identity, as in ROS).
pub static QUATERNION_DEF: MsgDef = MsgDef {
    package: "geometry_msgs",
    name: "Quaternion",
    text: "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    deps: &[],
};

/// `geometry_msgs/msg/Transform`.
pub static TRANSFORM_DEF: MsgDef = MsgDef {
    package: "geometry_msgs",
    name: "Transform",
    text: "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    deps: &[&VECTOR3_DEF, &QUATERNION_DEF],
};

/// `geometry_msgs/msg/TransformStamped`.
pub static TRANSFORM_STAMPED_DEF: MsgDef = MsgDef {
    package: "geometry_msgs",
    name: "TransformStamped",
    text: "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    deps: &[&HEADER_DEF, &TRANSFORM_DEF],
};

/// `tf2_msgs/msg/TFMessage`.
pub static TF_MESSAGE_DEF: MsgDef = MsgDef {
    package: "tf2_msgs",
    name: "TFMessage",
    text: "geometry_msgs/TransformStamped[] transforms\n",
    deps: &[&TRANSFORM_STAMPED_DEF],
};

/// `geometry_msgs/msg/Vector3` [m] (a translation here).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl RosMessage for Vector3 {
    const DEF: &'static MsgDef = &VECTOR3_DEF;
}

/// `geometry_msgs/msg/Quaternion`: a rotation, `w` the scalar part (unit norm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w (scalar part).
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation, as the `.msg` default.
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl RosMessage for Quaternion {
    const DEF: &'static MsgDef = &QUATERNION_DEF;
}

/// `geometry_msgs/msg/Transform`: the child frame's pose in the parent frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Child origin in the parent frame [m].
    pub translation: Vector3,
    /// Child orientation in the parent frame.
    pub rotation: Quaternion,
}

impl RosMessage for Transform {
    const DEF: &'static MsgDef = &TRANSFORM_DEF;
}

/// `geometry_msgs/msg/TransformStamped`: one edge of a TF tree.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp; `frame_id`: the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent frame.
    pub transform: Transform,
}

impl RosMessage for TransformStamped {
    const DEF: &'static MsgDef = &TRANSFORM_STAMPED_DEF;
}

/// `tf2_msgs/msg/TFMessage` (named `TfMessage` in Rust), published on `/tf`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename = "TFMessage")]
pub struct TfMessage {
    /// The transforms, each parent → child.
    pub transforms: Vec<TransformStamped>,
}

impl RosMessage for TfMessage {
    const DEF: &'static MsgDef = &TF_MESSAGE_DEF;
}
