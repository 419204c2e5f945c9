#!/usr/bin/env python3
"""Writes golden CDR payloads (hex) of the sample messages in ../samples/mod.rs.

The bytes come from Cyclone DDS's Python IDL serializer: an implementation independent of
the Rust crates, with the ROS 2 DDS type names (types in tests/system/pendulum_idl.py). Run
with a Python that has the `cyclonedds` package (tests/run's venv does):

    tests/.venv/bin/python msgs/tests/golden/make_golden.py
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests" / "system"))

from pendulum_idl import (  # noqa: E402
    Clock, ControllerStatus, DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, Plan, RcpCommand,
    RcpSample, String, Time,
)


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
    yield "Plan", Plan(
        header, "triple-table2", "0123456789abcdef", "down-down-down", "up-up-up",
        "hermite-simpson", 0.1, 1, "converged", True, 2.5, 2, 1, [0.0, 1.25, 2.5],
        [0.0, -3.0, 0.1, -1.5, 0.0, 0.0], [1.0, -2.5, 0.0], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        [7.0, -8.0], '{"from":"down-down-down"}')
    yield "JointState", JointState(
        header, ["cart", "theta1", "theta2", "theta3"], [0.01, -3.25, 0.5, -0.25],
        [0.1, 2.0, -1.0, 0.0], [1.0])
    yield "Clock", Clock(time)
    yield "DiagnosticArray", DiagnosticArray(header, [DiagnosticStatus(
        1, "pendulum_sim: rcp", "1 bad command", "sim",
        [KeyValue("bad_commands", "1"), KeyValue("late", "0")])])
    yield "ControllerStatus", ControllerStatus(
        header, "two-dof", 1.25, 3.8, 0.0125, -4.5, True, "start requested")
    yield "String", String("start")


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
