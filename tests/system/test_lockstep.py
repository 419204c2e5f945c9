"""Lockstep runs are deterministic: the same inputs (rig, start, seeded encoder noise) give
byte-identical recorded states and commands, and the run goes faster than real time."""
import subprocess

import harness
from test_balance import run_balance

STATE_TOPICS = (
    "/cart_pendulum/rcp/sample",
    "/cart_pendulum/rcp/command",
    "/cart_pendulum/joint_states",
    "/cart_pendulum/sim/true_state",
    "/clock",
)


def test_lockstep_runs_are_byte_identical(tmp_path):
    runs = []
    for i in range(2):
        r, bag = run_balance(tmp_path, f"lockstep{i}", LOCKSTEP=1, DURATION=8, NOISE=1)
        assert r.returncode == 0, r.stdout + r.stderr
        runs.append(harness.payloads(bag, STATE_TOPICS))
    a, b = runs
    for t in STATE_TOPICS:
        assert len(a[t]) >= 8000, (t, len(a[t]))
        assert len(a[t]) == len(b[t]), (t, len(a[t]), len(b[t]))
        first_diff = next((i for i, (x, y) in enumerate(zip(a[t], b[t])) if x != y), None)
        assert first_diff is None, f"{t}: message {first_diff} differs"
