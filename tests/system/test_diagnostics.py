"""/diagnostics: every node reports once per second of its own clock — real time in a real-time
run, simulation time in lockstep — with bounded counters, and nothing floods the topic."""
import json
from collections import defaultdict

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from test_balance import run_balance

NODES = ("/cart_pendulum/sim", "/cart_pendulum/estimator", "/cart_pendulum/controller")


def reports(bag):
    by_node = defaultdict(list)
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, m in reader.iter_decoded_messages(topics=["/diagnostics"]):
            for st in m.status:
                by_node[st.name].append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
    return by_node


def check_once_per_second(by_node, duration):
    for name in NODES:
        stamps = by_node.get(name, [])
        # One per second of the run (plus the time each node ran before the simulator
        # started and its final report at the end).
        assert duration - 1 <= len(stamps) <= duration + 8, (name, len(stamps))
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        # Reports are due on a 1 s grid of the node's clock: one that a loaded machine delays
        # makes the next gap shorter by as much, so the gaps are judged with margin and the
        # grid by the mean. The last report comes when the node stops, at any moment of its
        # second.
        body = gaps[:-1]
        assert all(0.5 <= g <= 1.5 for g in body), (name, [round(g, 3) for g in gaps])
        assert abs(sum(body) / len(body) - 1.0) < 0.01, (name, [round(g, 3) for g in gaps])


def test_every_node_reports_once_per_second_in_real_time(tmp_path):
    # Real time: the balance is reported, not judged against its 1 deg criterion (that runs in
    # lockstep in test_balance); here it must merely stay up, with a wide margin.
    r, bag = run_balance(tmp_path, "diag", DURATION=20, CHECK_RESULT=0)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((tmp_path / "diag.summary.json").read_text())
    assert max(summary["max_abs_theta_deg_after_settle"].values()) < 5.0, summary
    check_once_per_second(reports(bag), 20)


def test_lockstep_reports_are_stamped_in_simulation_time(tmp_path):
    r, bag = run_balance(tmp_path, "diaglock", DURATION=20, LOCKSTEP=1)
    assert r.returncode == 0, r.stdout + r.stderr
    by_node = reports(bag)
    for name in NODES:
        stamps = by_node.get(name, [])
        # Simulation time starts at 0: every stamp is within the run's 20 s.
        assert stamps and all(0.0 <= s <= 20.5 for s in stamps), (name, stamps[:3], stamps[-3:])
        assert 18 <= len(stamps) <= 23, (name, len(stamps))
