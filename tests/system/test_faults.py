"""Fault: the estimator dies in the middle of the triple swing-up (lockstep, every node a
process). The controller must notice from the samples that keep coming without joint states
and go to the safe stop within its state timeout (5 ms of sample time here), brake the cart
and disarm; the recording keeps everything up to the end."""
import json
import os
import subprocess

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

import harness


def stamp(m):
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def test_dead_estimator_mid_swingup_gives_a_safe_stop_within_5_ms(tmp_path):
    env = dict(os.environ, RUN_ID="fault", BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1",
               ROS_DOMAIN_ID=str(harness.new_domain()), PENDULUM_PLAN_CACHE=str(tmp_path / "cache"),
               LOCKSTEP="1", ESTIMATOR_FAULT_AT="1.5", STATE_TIMEOUT_MS="5", CHECK_RESULT="0")
    r = harness.run_script([harness.ROOT / "launch-scripts" / "swingup-sim"], env=env, timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "fault injection: exiting" in out, out

    last_state, first_stop, stop_reason, start = None, None, None, None
    status_after, commands_after, disarmed_at = [], [], None
    with open(tmp_path / "fault.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, m in reader.iter_decoded_messages(
                topics=["/cart_pendulum/joint_states", "/cart_pendulum/controller/status"]):
            if ch.topic.endswith("joint_states"):
                last_state = stamp(m)
            elif m.mode == "two-dof" and start is None:
                start = stamp(m) - m.plan_time
            elif m.mode == "safe-stop":
                if first_stop is None:
                    first_stop, stop_reason = stamp(m), m.reason
                status_after.append(m)
                if not m.armed and disarmed_at is None:
                    disarmed_at = stamp(m)
    # The estimator exited on the sample 1.500 s into the swing-up (the cart moving at about
    # 2 m/s): its last state is 1 ms before.
    assert start is not None, out
    assert abs(last_state - start - 1.499) < 1e-6, (start, last_state)
    assert first_stop is not None, out
    assert "no joint state" in stop_reason, stop_reason
    # The first sample without a state is 1 ms after the last state; the safe stop comes at
    # most 5 ms after that.
    delay = first_stop - (last_state + 0.001)
    print(f"last joint state {last_state:.3f} s, safe stop {first_stop:.3f} s "
          f"({delay * 1e3:.1f} ms after the first sample without a state), "
          f"disarmed at {disarmed_at}")
    assert 0.0 <= delay <= 0.005 + 1e-9, delay
    # It brakes the moving cart (armed, inside the acceleration limit), then disarms.
    assert disarmed_at is not None and disarmed_at > first_stop + 0.01, (first_stop, disarmed_at)
    assert all(abs(m.u) <= 30.0 + 1e-9 for m in status_after)
    assert any(m.armed and abs(m.u) > 1.0 for m in status_after)
    summary = json.loads((tmp_path / "fault.summary.json").read_text())
    assert summary["swingup"]["final_mode"] == "safe-stop", summary["swingup"]
    assert summary["swingup"]["max_abs_y_m"] < 0.5, summary["swingup"]
