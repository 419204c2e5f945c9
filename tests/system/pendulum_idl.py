"""ROS 2 message types as Cyclone DDS IDL structs, under the DDS type names ROS 2 uses
(`pkg::msg::dds_::Name_`). With these, a Python Cyclone DDS participant reads and writes the
nodes' topics as `ros2 topic echo` or an rclpy node would (docs/ros2-interop.md).

Field for field as `msgs/msg/*.msg` and the standard ROS definitions.
"""
from dataclasses import dataclass

import cyclonedds.idl as idl
import cyclonedds.idl.types as t


@dataclass
class Time(idl.IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32
    nanosec: t.uint32


@dataclass
class Header(idl.IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class RcpSample(idl.IdlStruct, typename="pendulum_msgs::msg::dds_::RcpSample_"):
    header: Header
    sequence: t.uint32
    unit_time_us: t.uint64
    status: t.uint32
    last_command_sequence: t.uint32
    encoder: t.array[t.int32, 8]
    adc: t.array[t.uint16, 8]
    digital_in: t.uint8
    capture_period_us: t.array[t.uint32, 4]
    capture_high_us: t.array[t.uint32, 4]


@dataclass
class RcpCommand(idl.IdlStruct, typename="pendulum_msgs::msg::dds_::RcpCommand_"):
    header: Header
    sequence: t.uint32
    answers_sample: t.uint32
    flags: t.uint32
    pwm: t.array[t.float32, 7]
    bldc: t.array[t.float32, 2]
    dac: t.array[t.float32, 4]
    digital_out: t.uint8
    frequency_hz: t.array[t.float32, 4]


@dataclass
class Plan(idl.IdlStruct, typename="pendulum_msgs::msg::dds_::Plan_"):
    header: Header
    rig_name: str
    rig_hash: str
    from_equilibrium: str
    to_equilibrium: str
    scheme: str
    input_weight: t.float64
    intervals: t.uint32
    status: str
    usable: bool
    duration: t.float64
    state_dim: t.uint32
    input_dim: t.uint32
    times: t.sequence[t.float64]
    states: t.sequence[t.float64]
    inputs: t.sequence[t.float64]
    gains: t.sequence[t.float64]
    final_gain: t.sequence[t.float64]
    problem_json: str


@dataclass
class JointState(idl.IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: t.sequence[str]
    position: t.sequence[t.float64]
    velocity: t.sequence[t.float64]
    effort: t.sequence[t.float64]


@dataclass
class Clock(idl.IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
class KeyValue(idl.IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(idl.IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte
    name: str
    message: str
    hardware_id: str
    values: t.sequence[KeyValue]


@dataclass
class DiagnosticArray(idl.IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: t.sequence[DiagnosticStatus]


@dataclass
class String(idl.IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class ControllerStatus(idl.IdlStruct, typename="pendulum_msgs::msg::dds_::ControllerStatus_"):
    header: Header
    mode: str
    plan_time: t.float64
    plan_duration: t.float64
    tracking_error: t.float64
    u: t.float64
    armed: bool
    reason: str
