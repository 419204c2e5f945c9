#!/usr/bin/env python3
"""Writes golden CDR payloads (hex) of the sample messages in ../samples.rs.

The bytes come from Cyclone DDS's Python IDL serializer: an implementation independent of
the Rust crates, with the ROS 2 DDS type names. Run from anywhere with a Python that has the
`cyclonedds` package (tests/run's venv does):

    tests/.venv/bin/python msgs/tests/golden/make_golden.py
"""
from dataclasses import dataclass
from pathlib import Path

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


def samples():
    time = Time(1_700_000_123, 456_789_000)
    header = Header(time, "triple")
    yield "Time", time
    yield "Header", header
    yield "RcpSample", RcpSample(
        header, 42, 1_234_567_890_123, 8 | 4, 41,
        [100, -2000, 3, -4, 5, 6, 7, -2_147_483_648],
        [0, 1, 2047, 4095, 10, 20, 30, 40], 0xA5, [1000, 2000, 0, 4], [500, 250, 0, 1])
    yield "RcpCommand", RcpCommand(
        header, 7, 42, 1, [0.5, -0.25, 0.0, 1.0, -1.0, 0.125, 0.75], [-0.5, 0.0625],
        [1.5, -10.0, 10.0, 0.0], 0x3C, [40000.0, 0.0, 1000.5, 1.0])
    yield "JointState", JointState(
        header, ["cart", "theta1", "theta2", "theta3"], [0.01, -3.14159, 0.5, -0.25],
        [0.1, 2.0, -1.0, 0.0], [1.0])
    yield "Clock", Clock(time)
    yield "DiagnosticArray", DiagnosticArray(header, [DiagnosticStatus(
        1, "pendulum_sim: rcp", "1 bad command", "sim",
        [KeyValue("bad_commands", "1"), KeyValue("late", "0")])])


def main():
    here = Path(__file__).resolve().parent
    for name, value in samples():
        data = value.serialize()  # encapsulation header + little-endian CDR body
        hexs = data.hex()
        lines = [hexs[i:i + 64] for i in range(0, len(hexs), 64)]
        (here / f"{name}.hex").write_text("\n".join(lines) + "\n")
        print(f"{name}: {len(data)} bytes")


if __name__ == "__main__":
    main()
