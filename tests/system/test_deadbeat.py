"""Issue 6 end to end: launch-scripts/deadbeat-sim (rotary simulator, estimator,
pendulum-deadbeat and recorder as separate processes, lockstep), the scenario's figures of
merit from its own summary, and its MCAP read back with mcap-ros2-support."""
import json
import os
import subprocess

import harness

TOPICS = {
    "/rotary_pendulum/rcp/sample": "pendulum_msgs/msg/RcpSample",
    "/rotary_pendulum/rcp/command": "pendulum_msgs/msg/RcpCommand",
    "/rotary_pendulum/joint_states": "sensor_msgs/msg/JointState",
    "/rotary_pendulum/sim/true_state": "sensor_msgs/msg/JointState",
    "/rotary_pendulum/deadbeat/signals": "sensor_msgs/msg/JointState",
}


def test_deadbeat_sim_swings_up_catches_steps_and_rejects_a_tap(tmp_path):
    e = dict(os.environ, RUN_ID="db", BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1",
             ROS_DOMAIN_ID=str(harness.new_domain()))
    r = subprocess.run([str(harness.ROOT / "launch-scripts" / "deadbeat-sim")], env=e,
                       cwd=harness.ROOT, capture_output=True, text=True, timeout=600)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert (tmp_path / "db.png").stat().st_size > 10_000
    s = json.loads((tmp_path / "db.summary.json").read_text())
    db, lq = s["deadbeat"], s["lq"]
    print(json.dumps(s, indent=1))
    # Swing-up from hanging, caught, never fell, held.
    for m in (db, lq):
        assert m["catch_s"] is not None and m["catch_s"] < 5.0, m
        assert m["falls"] == 0, m
        assert m["final_alpha_rad"] < 0.02, m
    # The arm step (0.5 rad) without steady-state error (encoder: 0.8 mrad per count).
    assert db["step_final_error_rad"] < 0.005, db
    # The deadbeat settles the step in about N*T = 0.8 s, faster than the LQR.
    assert db["step_settle_s"] < 1.2 and db["step_settle_s"] < lq["step_settle_s"], (db, lq)
    # After the tap, from N*T (plus one period) on, every recorded plant sample — 50 per
    # deadbeat period, so between samples too — is within 10 % of the tap's peak |alpha|.
    assert db["impulse_residual_rad"] < 0.1 * db["impulse_peak_alpha_rad"], db

    from mcap_ros2.reader import read_ros2_messages

    counts, last = {}, {}
    for m in read_ros2_messages(str(tmp_path / "db-deadbeat.mcap")):
        t = m.channel.topic
        counts[t] = counts.get(t, 0) + 1
        last[t] = m.ros_msg
        assert m.schema.name == TOPICS.get(t, m.schema.name)
        if t == "/rotary_pendulum/joint_states" and counts[t] == 1:
            assert list(m.ros_msg.name) == ["arm", "pendulum"]
    for t in TOPICS:
        assert counts.get(t, 0) >= 12_000, (t, counts)
    # pendulum-tf ran: the rotary URDF (latched) and both TF trees are in the bag, and the
    # rotary layout (foxglove/rotary.json) reads only what the bag has.
    from test_tf import layout_paths, resolve

    assert counts.get("/rotary_pendulum/robot_description") == 1, counts
    assert '<joint name="pendulum" type="continuous">' in last["/rotary_pendulum/robot_description"].data
    assert counts.get("/tf", 0) > 1000, counts
    layout = json.loads((harness.ROOT / "foxglove" / "rotary.json").read_text())
    paths, urdf_topics = layout_paths(layout)
    assert urdf_topics == {"/rotary_pendulum/robot_description"}
    for p in paths:
        topic = max((t for t in last if p.startswith(t + ".")), key=len, default=None)
        assert topic is not None, f"{p}: no such topic in the bag ({sorted(last)})"
        resolve(last[topic], p[len(topic):])
