"""The main job end to end: launch-scripts/balance-sim (simulator, estimator, controller and
recorder as separate processes), then its MCAP read back with the two readers ROS users have."""
import json
import os
import subprocess

import harness

TOPICS = {
    "/cart_pendulum/rcp/sample": "pendulum_msgs/msg/RcpSample",
    "/cart_pendulum/rcp/command": "pendulum_msgs/msg/RcpCommand",
    "/cart_pendulum/joint_states": "sensor_msgs/msg/JointState",
    "/cart_pendulum/sim/true_state": "sensor_msgs/msg/JointState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def run_balance(tmp_path, run_id, **env):
    e = dict(os.environ, RUN_ID=run_id, BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1",
             ROS_DOMAIN_ID=str(harness.new_domain()))
    e.update({k: str(v) for k, v in env.items()})
    r = harness.run_script([harness.ROOT / "launch-scripts" / "balance-sim"], env=e, timeout=300)
    return r, tmp_path / f"{run_id}.mcap"


def test_balance_sim_stays_up_and_records_everything(tmp_path):
    # Lockstep through DDS: every node a process, the simulator ticking on each answer, so
    # the run (and the 1 deg criterion) does not depend on the scheduler.
    run_id = "balance"
    r, bag = run_balance(tmp_path, run_id, LOCKSTEP=1)
    out = r.stdout + r.stderr
    summary = json.loads((tmp_path / f"{run_id}.summary.json").read_text())
    assert r.returncode == 0, out
    assert (tmp_path / f"{run_id}.png").stat().st_size > 10_000

    # The acceptance figures, from the run's own summary.
    assert summary["max_abs_y_m_after_settle"] < 0.05, summary
    assert max(summary["max_abs_theta_deg_after_settle"].values()) < 1.0, summary
    assert summary["duration_s"] > 19.9, summary
    assert all(v == 0 for v in summary["sequence_gaps"].values()), summary
    assert summary["rcp_sample_sequence_gaps"] == 0, summary

    # mcap-ros2-support decodes every message with the schemas in the file.
    from mcap_ros2.reader import read_ros2_messages

    counts, seqs = {}, []
    for m in read_ros2_messages(str(bag)):
        t = m.channel.topic
        counts[t] = counts.get(t, 0) + 1
        assert m.schema.name == TOPICS.get(t, m.schema.name)
        if t == "/cart_pendulum/rcp/sample":
            seqs.append(m.ros_msg.sequence)
        if t == "/cart_pendulum/joint_states":
            assert list(m.ros_msg.name) == ["cart", "theta1", "theta2", "theta3"]
    for t in TOPICS:
        assert counts.get(t, 0) > 0, (t, counts)
    # 20 s at 1 kHz, every sample recorded, in order, none missing.
    assert seqs == list(range(1, len(seqs) + 1)) and len(seqs) >= 20_000, (len(seqs), seqs[:3])
    assert counts["/cart_pendulum/joint_states"] == len(seqs)
    assert counts["/cart_pendulum/sim/true_state"] == len(seqs)
    assert counts == summary["messages"] or all(counts[k] == summary["messages"][k] for k in counts)

    # rosbags reads the same file (ros2 profile, ros2msg schemas, QoS metadata).
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(TOPICS) <= set(conns), conns.keys()
        n = 0
        last = None
        sample_conn = [conns["/cart_pendulum/rcp/sample"]]
        for conn, _t, raw in reader.messages(connections=sample_conn):
            msg = reader.deserialize(raw, conn.msgtype)
            if last is not None:
                assert msg.sequence == last + 1
            last = msg.sequence
            n += 1
        assert n == len(seqs)
        js_conn = [conns["/cart_pendulum/joint_states"]]
        for conn, _t, raw in reader.messages(connections=js_conn):
            msg = reader.deserialize(raw, conn.msgtype)
            assert len(msg.position) == 4
            break
