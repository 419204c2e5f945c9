"""Replay equivalence: the same balance run in lockstep through DDS (every node its own
process, the simulator ticking on each answer) and in one process on
`pendulum_runtime::Lockstep` (`pendulum-container --lockstep`, no DDS) records byte-identical
message streams. The nodes are the same libraries either way; only the executor differs."""
import subprocess

import harness
from test_balance import run_balance

TOPICS = (
    "/cart_pendulum/rcp/sample",
    "/cart_pendulum/rcp/command",
    "/cart_pendulum/joint_states",
    "/cart_pendulum/sim/true_state",
    "/cart_pendulum/controller/status",
    "/clock",
)


def test_lockstep_over_dds_and_in_one_process_record_the_same_bytes(tmp_path):
    # Through DDS: the balance-sim launch script in lockstep (recorder, estimator,
    # controller, simulator: four processes).
    r, dds_bag = run_balance(tmp_path, "dds", LOCKSTEP=1, DURATION=8, NOISE=1, THETA1_DEG=5,
                             TF=0)
    assert r.returncode == 0, r.stdout + r.stderr
    # In one process: the same nodes with the same arguments as the script gives them.
    rig = str(harness.RIG)
    one_bag = tmp_path / "one.mcap"
    p = subprocess.run(
        [str(harness.BIN / "pendulum-container"), "--lockstep",
         "::", "recorder", "--out", str(one_bag),
         "::", "estimator", "--rig", rig, "--rate", "1000",
         "::", "controller", "--rig", rig, "--rate", "1000", "--autostart", "balance",
         "::", "sim", "--rig", rig, "--rate", "1000", "--duration", "8", "--theta", "5,0,0",
         "--noise", "1", "--lockstep"],
        capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    a, b = harness.payloads(dds_bag, TOPICS), harness.payloads(one_bag, TOPICS)
    for t in TOPICS:
        assert len(a[t]) >= 8000, (t, len(a[t]))
        assert len(a[t]) == len(b[t]), (t, len(a[t]), len(b[t]))
        first_diff = next((i for i, (x, y) in enumerate(zip(a[t], b[t])) if x != y), None)
        assert first_diff is None, f"{t}: message {first_diff} differs"
