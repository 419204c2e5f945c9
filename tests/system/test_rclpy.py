"""Real ROS 2 on the other side: an rclpy node (ROS 2 Jazzy, Fast DDS) with pendulum_msgs built
from msgs/ by ament/rosidl, against the Rust nodes (ros2-client on RustDDS).

- what a ROS user sees of a balance run: every joint state the recorder recorded (none lost),
  the graph (node names, one type per topic, the QoS rclpy reports), /diagnostics from every
  loop node and each node's start-up line on /rosout;
- operator commands by std_msgs/String and the ROS 2 parameters of the controller (list,
  describe, get; a set applied while idle, refused with a reason while armed, out of range or
  read-only);
- a lockstep swing-up (single pendulum): the plan, samples, commands and controller status
  decoded with the built pendulum_msgs, /clock with one type in the graph, one /clock per
  sample, and rclpy's own clock (use_sim_time) following it;
- the reverse direction: what rclpy publishes, the recorder records field for field.
"""
import math

from mcap_ros2.reader import read_ros2_messages
from rcl_interfaces.msg import Log, ParameterEvent, ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter as RclpyParameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from builtin_interfaces.msg import Time as RosTime
from diagnostic_msgs.msg import DiagnosticArray
from pendulum_msgs.msg import ControllerStatus, Plan, RcpCommand, RcpSample
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

import harness
import rclpy_harness as rh

SINGLE = harness.ROOT / "nodes" / "model" / "rigs" / "single.yaml"
NS = "/cart_pendulum"
TYPES = {
    f"{NS}/rcp/sample": "pendulum_msgs/msg/RcpSample",
    f"{NS}/rcp/command": "pendulum_msgs/msg/RcpCommand",
    f"{NS}/joint_states": "sensor_msgs/msg/JointState",
    f"{NS}/sim/true_state": "sensor_msgs/msg/JointState",
    f"{NS}/controller/status": "pendulum_msgs/msg/ControllerStatus",
    f"{NS}/controller/command": "std_msgs/msg/String",
    f"{NS}/plan": "pendulum_msgs/msg/Plan",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/rosout": "rcl_interfaces/msg/Log",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
}


def ns(t):
    return t.sec * 1_000_000_000 + t.nanosec


def recorded(bag, topic):
    return [m.ros_msg for m in read_ros2_messages(str(bag), topics=[topic])]


def stop_all(*procs):
    """SIGINT in order; returns the exit codes."""
    return [p.stop() for p in procs]


def test_balance_run_as_a_ros_user_sees_it(tmp_path):
    domain = harness.new_domain()
    peer = rh.Peer(domain)
    states = peer.collect(JointState, f"{NS}/joint_states", rh.stream_qos())
    diags = peer.collect(DiagnosticArray, "/diagnostics", rh.keep_all_qos())
    # Transient local: also what was logged before this reader matched the node's writer.
    logs = peer.collect(Log, "/rosout", rh.latched_qos(1000))
    bag = tmp_path / "balance.mcap"
    rec = harness.Proc("recorder", ["pendulum-recorder", "--out", bag], domain, tmp_path)
    rec.wait_for_output("recording")
    est = harness.Proc("estimator", ["pendulum-estimator", "--rig", harness.RIG], domain, tmp_path)
    ctl = harness.Proc("controller", ["pendulum-controller", "--rig", harness.RIG,
                                      "--autostart", "balance"], domain, tmp_path)
    sim = None
    try:
        # Before the first sample, the estimator's writers must have matched our readers: a
        # volatile reader gets what is published after that, nothing before. Our reader
        # matching theirs is not enough (each side matches when it has the other's
        # endpoint data); a /diagnostics report from the estimator shows that its
        # participant has ours (its writers matched our readers, created before it started).
        peer.spin_until(lambda: peer.matched(f"{NS}/joint_states") >= 1, 30,
                        "the estimator's joint_states writer")
        peer.spin_until(lambda: any(s.name == f"{NS}/estimator" for d in diags for s in d.status),
                        30, "a /diagnostics report of the estimator")
        sim = harness.Proc("sim", ["pendulum-sim", "--rig", harness.RIG, "--theta", "3,0,0",
                                   "--duration", "3", "--wait-subscribers", "3"], domain, tmp_path)
        peer.spin_until(lambda: "starting" in sim.output(), 40, "the simulator's start")
        # Node names come from each participant's ros_discovery_info, which rclpy's graph
        # takes in on its own thread.
        want = {(b, NS) for b in ("sim", "estimator", "controller", "recorder")}
        peer.spin_until(lambda: want <= set(peer.node.get_node_names_and_namespaces()), 10,
                        f"the nodes {sorted(want)} in rclpy's graph")
        graph_names = set(peer.node.get_node_names_and_namespaces())
        graph_types = dict(peer.node.get_topic_names_and_types())
        js_pubs = peer.node.get_publishers_info_by_topic(f"{NS}/joint_states")
        js_subs = peer.node.get_subscriptions_info_by_topic(f"{NS}/joint_states")
        rosout_pubs = peer.node.get_publishers_info_by_topic("/rosout")
        peer.spin_while(sim, 60, "the end of the 3 s run")
        assert sim.wait() == 0, sim.output()
        peer.spin_for(0.5)
    finally:
        codes = stop_all(*(p for p in (sim, ctl, est) if p is not None))
        peer.spin_for(0.3)
        rec_code = rec.stop()
        peer.close()
    assert all(c == 0 for c in codes), codes
    assert rec_code == 0, rec.output()

    # The echo: every joint state of the recording, in order, none lost.
    rec_states = recorded(bag, f"{NS}/joint_states")
    assert len(rec_states) >= 2990, len(rec_states)
    assert [ns(m.header.stamp) for m in states] == [ns(m.header.stamp) for m in rec_states]
    assert list(states[-1].name) == ["cart", "theta1", "theta2", "theta3"]
    assert abs(states[-1].position[1]) < 0.05  # balanced near upright

    # The graph.
    for base in ("sim", "estimator", "controller", "recorder"):
        assert (base, NS) in graph_names, graph_names
    for topic, types in graph_types.items():
        assert len(types) == 1, (topic, types)  # one type per topic, /clock too
        if topic in TYPES:
            assert types == [TYPES[topic]], (topic, types)
    for t in (f"{NS}/rcp/sample", f"{NS}/rcp/command", f"{NS}/joint_states", "/diagnostics",
              "/rosout"):
        assert t in graph_types, sorted(graph_types)
    assert [(i.node_name, i.node_namespace) for i in js_pubs] == [("estimator", NS)]
    q = js_pubs[0].qos_profile
    assert q.reliability == ReliabilityPolicy.RELIABLE and q.durability == DurabilityPolicy.VOLATILE
    assert {(i.node_name, i.node_namespace) for i in js_subs} >= {("controller", NS), ("recorder", NS)}
    rosout_nodes = {(i.node_name, i.node_namespace) for i in rosout_pubs}
    assert rosout_nodes >= {("sim", NS), ("estimator", NS), ("controller", NS)}, rosout_nodes
    assert all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in rosout_pubs)

    # /diagnostics: every loop node, by its ROS name.
    names = {s.name for d in diags for s in d.status}
    assert {f"{NS}/sim", f"{NS}/estimator", f"{NS}/controller"} <= names, names

    # /rosout: each node's start-up line, under rcl's logger name of the node.
    for base in ("sim", "estimator", "controller"):
        mine = [m for m in logs if m.name == f"cart_pendulum.{base}"]
        startup = [m for m in mine if m.msg.startswith(f"{NS}/{base}: ")]
        assert startup and startup[0].level == Log.INFO, (base, [m.msg for m in mine][:5])
        assert startup[0].function and startup[0].line > 0
    # Lines logged before the node existed (the controller's LQR design) are there too.
    assert any(m.name == "cart_pendulum.controller" and m.msg.startswith("LQR at") for m in logs)


def set_param(peer, client, name, value):
    req = SetParameters.Request()
    req.parameters = [RclpyParameter(name, value=value).to_parameter_msg()]
    return peer.call(client, req).results[0]


def test_operator_commands_and_parameters(tmp_path):
    domain = harness.new_domain()
    peer = rh.Peer(domain)
    commands = peer.collect(RcpCommand, f"{NS}/rcp/command", rh.keep_all_qos())
    logs = peer.collect(Log, "/rosout", rh.latched_qos(1000))
    operator = peer.node.create_publisher(String, f"{NS}/controller/command", rh.default_qos())
    node = f"{NS}/controller"
    srv = {n: peer.node.create_client(t, f"{node}/{n}") for n, t in (
        ("list_parameters", ListParameters), ("describe_parameters", DescribeParameters),
        ("get_parameters", GetParameters), ("set_parameters", SetParameters))}
    sim_srv = {n: peer.node.create_client(t, f"{NS}/sim/{n}") for n, t in (
        ("get_parameters", GetParameters), ("set_parameters", SetParameters))}
    est_get = peer.node.create_client(GetParameters, f"{NS}/estimator/get_parameters")
    events = peer.collect(ParameterEvent, "/parameter_events", rh.keep_all_qos())
    status = peer.collect(ControllerStatus, f"{NS}/controller/status", rh.keep_all_qos())
    diags = peer.collect(DiagnosticArray, "/diagnostics", rh.keep_all_qos())

    bag = tmp_path / "parameters.mcap"
    rec = harness.Proc("recorder", ["pendulum-recorder", "--out", bag], domain, tmp_path)
    rec.wait_for_output("recording")
    est = harness.Proc("estimator", ["pendulum-estimator", "--rig", harness.RIG], domain, tmp_path)
    # No autostart: nothing moves until `start`.
    ctl = harness.Proc("controller", ["pendulum-controller", "--rig", harness.RIG], domain, tmp_path)
    # Upright at rest stays upright (no noise) until the controller takes over.
    sim = harness.Proc("sim", ["pendulum-sim", "--rig", harness.RIG, "--theta", "0,0,0",
                               "--duration", "60", "--wait-subscribers", "2"], domain, tmp_path)

    def said(text):
        return any(m.name == "cart_pendulum.controller" and text in m.msg for m in logs)

    try:
        peer.spin_until(lambda: len(commands) >= 200, 60, "200 commands")
        assert all(c.flags & RcpCommand.FLAG_ARM == 0 for c in commands)  # idle: outputs off

        # Parameters: list, describe, get.
        names = peer.call(srv["list_parameters"], ListParameters.Request()).result.names
        assert set(names) >= {"mode", "rig", "rate_hz", "state_timeout_s", "max_rate",
                              "use_sim_time"}, names
        d = peer.call(srv["describe_parameters"], DescribeParameters.Request(
            names=["rate_hz", "state_timeout_s", "use_sim_time"])).descriptors
        assert [x.name for x in d] == ["rate_hz", "state_timeout_s", "use_sim_time"]
        assert d[0].read_only and d[0].type == ParameterType.PARAMETER_DOUBLE
        assert (d[0].floating_point_range[0].from_value, d[0].floating_point_range[0].to_value) == (1.0, 2000.0)
        assert not d[1].read_only and "idle" in d[1].additional_constraints
        assert d[1].description.startswith("safe stop")
        assert d[2].read_only and d[2].type == ParameterType.PARAMETER_BOOL
        v = peer.call(srv["get_parameters"], GetParameters.Request(
            names=["mode", "rate_hz", "use_sim_time", "no_such"])).values
        assert (v[0].type, v[0].string_value) == (ParameterType.PARAMETER_STRING, "balance")
        assert v[1].double_value == 1000.0 and v[2].bool_value is False
        assert v[3].type == ParameterType.PARAMETER_NOT_SET

        # Sets: applied while idle; refused with a reason otherwise.
        r = set_param(peer, srv["set_parameters"], "state_timeout_s", 0.05)
        assert r.successful, r.reason
        r = set_param(peer, srv["set_parameters"], "rate_hz", 500.0)
        assert not r.successful and "read-only" in r.reason, r.reason
        r = set_param(peer, srv["set_parameters"], "max_rate", 5000.0)
        assert not r.successful and "outside [0.1, 1000]" in r.reason, r.reason
        r = set_param(peer, srv["set_parameters"], "max_rate", "fast")
        assert not r.successful and "of type double" in r.reason, r.reason
        r = set_param(peer, srv["set_parameters"], "no_such", 1.0)
        assert not r.successful and "not a parameter" in r.reason, r.reason
        # An LQ weight: the gain is redesigned (the new K on /rosout).
        d = peer.call(srv["describe_parameters"], DescribeParameters.Request(
            names=["q_theta1", "r"])).descriptors
        assert [x.name for x in d] == ["q_theta1", "r"] and not d[1].read_only
        peer.spin_until(lambda: gain_reports(diags, node), 20, "the controller's diagnostics")
        r_old, k_old = gain_reports(diags, node)[0]
        assert r_old == 1.0
        r = set_param(peer, srv["set_parameters"], "r", 10.0)
        assert r.successful, r.reason
        peer.spin_until(lambda: said("r = 10: LQR at"), 20, "the redesigned gain")
        peer.spin_until(lambda: gain_reports(diags, node)[-1][0] == 10.0, 20,
                        "the new gain on /diagnostics")

        # The simulator's and the estimator's parameters: timing and filter read-only, the
        # simulated encoder noise settable while the simulator runs.
        v = peer.call(sim_srv["get_parameters"], GetParameters.Request(
            names=["rate_hz", "lockstep", "watchdog_ticks", "encoder_noise_counts",
                   "param_error"])).values
        assert (v[0].double_value, v[1].bool_value, v[2].integer_value, v[3].double_value,
                v[4].double_value) == (1000.0, False, 100, 0.0, 0.0), v
        r = set_param(peer, sim_srv["set_parameters"], "rate_hz", 500.0)
        assert not r.successful and "read-only" in r.reason, r.reason
        r = set_param(peer, sim_srv["set_parameters"], "encoder_noise_counts", 0.5)
        assert r.successful, r.reason
        # The change is announced on /parameter_events, as an rclcpp node announces it.
        peer.spin_until(lambda: any(
            e.node == f"{NS}/sim" and [(p.name, p.value.double_value) for p in
                                       e.changed_parameters] == [("encoder_noise_counts", 0.5)]
            for e in events), 20, "the simulator's parameter event")
        v = peer.call(sim_srv["get_parameters"], GetParameters.Request(
            names=["encoder_noise_counts"])).values
        assert v[0].double_value == 0.5
        r = set_param(peer, sim_srv["set_parameters"], "encoder_noise_counts", 0.0)
        assert r.successful, r.reason
        v = peer.call(est_get, GetParameters.Request(names=["filter", "rate_hz"])).values
        assert (v[0].string_value, v[1].double_value) == ("kinematic", 1000.0), v

        # start: the controller arms and balances.
        operator.publish(String(data="start"))
        peer.spin_until(lambda: said('"start" -> balance'), 20, "the controller's start")
        peer.spin_until(lambda: commands[-1].flags & RcpCommand.FLAG_ARM, 20, "armed commands")
        r = set_param(peer, srv["set_parameters"], "max_rate", 50.0)
        assert not r.successful and "only change while the controller is idle" in r.reason, r.reason
        assert "it is balance" in r.reason, r.reason
        # A tap on the pendulum (the simulator's fault injection): the new gain at work.
        r = set_param(peer, sim_srv["set_parameters"], "tap_rad_s", 0.2)
        assert r.successful, r.reason
        peer.spin_until(lambda: sum(1 for s in status if s.armed and abs(s.u) > 1e-3) >= 300,
                        30, "300 balancing commands after the tap")

        # stop: safe stop; reset: idle, outputs off again.
        operator.publish(String(data="stop"))
        peer.spin_until(lambda: said('"stop" -> safe-stop'), 20, "the safe stop")
        operator.publish(String(data="reset"))
        peer.spin_until(lambda: said('"reset" -> idle'), 20, "the reset")
        peer.spin_until(lambda: commands[-1].flags & RcpCommand.FLAG_ARM == 0, 20, "outputs off")
        r = set_param(peer, srv["set_parameters"], "max_rate", 50.0)
        assert r.successful, r.reason
        v = peer.call(srv["get_parameters"], GetParameters.Request(
            names=["state_timeout_s", "max_rate"])).values
        assert (v[0].double_value, v[1].double_value) == (0.05, 50.0)
        assert said("parameter state_timeout_s set to 0.05")
        # One event per accepted set, none for the refused ones.
        peer.spin_until(lambda: sum(1 for e in events if e.node == node) >= 3, 20,
                        "the controller's three parameter events")
        assert [[p.name for p in e.changed_parameters] for e in events if e.node == node] == [
            ["state_timeout_s"], ["r"], ["max_rate"]]
    finally:
        codes = stop_all(sim, ctl, est)
        peer.spin_for(0.3)
        rec_code = rec.stop()
        peer.close()
    assert all(c == 0 for c in codes), (codes, ctl.output())
    assert rec_code == 0, rec.output()

    # The recording shows which gain ran: the controller's /diagnostics carry the gain in use
    # and its weights (r = 1 until the set, r = 10 after), and the recorded commands follow
    # the new gain, not the old.
    gains = gain_reports(recorded(bag, "/diagnostics"), node)
    assert all(g in ((1.0, k_old), gains[-1]) for g in gains), gains
    assert gains[-1][0] == 10.0 and gains[-1][1] != k_old
    k_new = gains[-1][1]
    logged = next(m.msg for m in logs if m.name == "cart_pendulum.controller"
                  and "r = 10: LQR at" in m.msg)
    assert max(abs(a - b) for a, b in zip(parse_list(logged.split("K = ")[1].split("]")[0]),
                                          k_new)) <= 5e-4, (logged, k_new)
    assert balance_law_residual(bag, k_new) < 1e-9
    assert balance_law_residual(bag, k_old) > 1e-3


def gain_reports(diagnostics, node):
    """(r, gain) of each /diagnostics report of the balance controller `node`, in order."""
    reports = [{v.key: v.value for v in s.values} for d in diagnostics for s in d.status
               if s.name == node]
    return [(float(rep["r"]), parse_list(rep["gain"])) for rep in reports if "gain" in rep]


def secs(t):
    """A stamp in seconds, computed as `pendulum_msgs::Time::as_secs_f64` computes it."""
    return float(t.sec) + float(t.nanosec) * 1e-9


def parse_list(text):
    """`[a, b, …]` (or `a, b, …`) as floats."""
    return [float(v) for v in text.strip("[] ").split(",")]


def balance_law_residual(bag, k):
    """How far the recorded balance commands are from u = −K (x − x_eq) − k_∫ ∫y dt at the
    upright equilibrium (x_eq = 0), with the gain K = `k` (length 2N+3, the last entry on ∫y):
    the largest mismatch [m/s²] over consecutive armed steps. The integral's value is not
    published; its increment is, y·dt, so the check is on the change of u + K x between two
    consecutive joint states, which must equal −k_∫ y dt, with dt as the controller takes it
    (the difference of the stamps in seconds as doubles: at 1.8e9 s since the epoch that
    difference is good to about 2e-7 s, which moves ∫y by more than the tolerance)."""
    states = recorded(bag, f"{NS}/joint_states")
    index = {ns(m.header.stamp): i for i, m in enumerate(states)}
    steps = [m for m in recorded(bag, f"{NS}/controller/status")
             if m.armed and m.mode == "balance"]
    worst, pairs = 0.0, 0
    prev = None
    for st in steps:
        i = index[ns(st.header.stamp)]
        js = states[i]
        x = list(js.position) + list(js.velocity)
        n = len(js.position) - 1
        for j in range(1, n + 1):
            x[j] = math.remainder(x[j], 2 * math.pi)
        e = st.u + sum(kj * xj for kj, xj in zip(k, x))
        if prev is not None and prev[0] == i - 1:
            dt = min(max(secs(js.header.stamp) - secs(states[i - 1].header.stamp), 0.0), 0.1)
            worst = max(worst, abs((e - prev[1]) + k[2 * n + 2] * js.position[0] * dt))
            pairs += 1
        prev = (i, e)
    # The live wait saw 300 armed commands; n consecutive steps make n − 1 pairs, and how many
    # more steps the recording holds depends on when the stop arrived: 100 pairs keep the
    # check far from vacuous without counting on that.
    assert pairs >= 100, pairs
    return worst


def test_lockstep_swingup_clock_and_pendulum_msgs(tmp_path):
    domain = harness.new_domain()
    # rclpy's own clock follows /clock, as any ROS node's with use_sim_time.
    peer = rh.Peer(domain, parameter_overrides=[RclpyParameter("use_sim_time", value=True)])
    plans = peer.collect(Plan, f"{NS}/plan", rh.latched_qos(1))
    samples = peer.collect(RcpSample, f"{NS}/rcp/sample", rh.keep_all_qos())
    commands = peer.collect(RcpCommand, f"{NS}/rcp/command", rh.keep_all_qos())
    status = peer.collect(ControllerStatus, f"{NS}/controller/status", rh.keep_all_qos())
    clock = peer.collect(Clock, "/clock", rh.keep_all_qos())
    env = {"PENDULUM_PLAN_CACHE": str(tmp_path / "cache")}
    planner = harness.Proc("planner", ["pendulum-planner", "--rig", SINGLE, "--intervals", "30"],
                           domain, tmp_path, env=env)
    est = harness.Proc("estimator", ["pendulum-estimator", "--rig", SINGLE, "--await-commands"],
                       domain, tmp_path)
    ctl = harness.Proc("controller", ["pendulum-controller", "--rig", SINGLE, "--mode", "swingup",
                                      "--autostart", "two-dof", "--use-sim-time"], domain, tmp_path)
    sim = None
    try:
        peer.spin_until(lambda: "accepted" in ctl.output(), 120, "the controller's plan")
        sim = harness.Proc("sim", ["pendulum-sim", "--rig", SINGLE, "--lockstep", "--theta", "-180",
                                   "--duration", "4", "--wait-subscribers", "3"], domain, tmp_path)
        peer.spin_until(lambda: "starting" in sim.output(), 40, "the simulator's start")
        clock_types = dict(peer.node.get_topic_names_and_types()).get("/clock")
        clock_pubs = peer.node.get_publishers_info_by_topic("/clock")
        clock_subs = peer.node.get_subscriptions_info_by_topic("/clock")
        peer.spin_while(sim, 120, "the end of the 4 s lockstep run")
        assert sim.wait() == 0, sim.output()
        # The run outpaces this Python reader: what DDS delivered is taken now (keep-all
        # readers: nothing is overwritten meanwhile).
        peer.spin_until(lambda: len(samples) >= 4000 and len(clock) >= 4000, 60,
                        f"4000 samples and /clock messages (have {len(samples)}, {len(clock)})")
        peer.spin_for(0.5)
        sim_now = peer.node.get_clock().now().nanoseconds
    finally:
        codes = stop_all(*(p for p in (sim, ctl, est, planner) if p is not None))
        peer.close()
    assert all(c == 0 for c in codes), codes

    # /clock: one type in the graph (ros2-client's own /clock readers included), one writer.
    assert clock_types == ["rosgraph_msgs/msg/Clock"], clock_types
    assert [(i.node_name, i.topic_type) for i in clock_pubs] == [("sim", "rosgraph_msgs/msg/Clock")]
    assert all(i.topic_type == "rosgraph_msgs/msg/Clock" for i in clock_subs)

    # The plan, decoded with the built pendulum_msgs.
    assert len(plans) == 1
    p = plans[0]
    assert (p.from_equilibrium, p.to_equilibrium, p.usable) == ("down", "up", True), p.status
    assert len(p.times) == 61 and p.state_dim == 5 and p.input_dim == 1
    assert len(p.states) == 61 * 5 and len(p.gains) == 61 * 5 and len(p.final_gain) == 5
    assert math.isclose(p.times[-1], p.duration, rel_tol=1e-12)

    # Samples: every one, in order; /clock: one per sample, in lockstep with them.
    assert [s.sequence for s in samples] == list(range(1, 4001)), (len(samples), samples[-1].sequence)
    stamps = [ns(s.header.stamp) for s in samples]
    assert [ns(c.clock) for c in clock] == stamps
    assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
    assert sim_now == stamps[-1], (sim_now, stamps[-1])
    assert samples[0].encoder.shape == (8,) and samples[0].header.frame_id == "cart_pendulum"

    # Commands answer samples; the controller armed and swung up.
    seqs = set(s.sequence for s in samples)
    assert len(commands) >= 3990 and all(c.answers_sample in seqs for c in commands)
    assert any(c.flags & RcpCommand.FLAG_ARM for c in commands)
    assert commands[0].dac.shape == (4,)
    modes = [st.mode for st in status]
    assert "two-dof" in modes and "balance" in modes, sorted(set(modes))
    assert all(math.isclose(st.plan_duration, p.duration) for st in status if st.mode == "two-dof")


def test_rclpy_publishes_the_recorder_records(tmp_path):
    domain = harness.new_domain()
    peer = rh.Peer(domain)
    bag = tmp_path / "reverse.mcap"
    rec = harness.Proc("recorder", ["pendulum-recorder", "--out", bag], domain, tmp_path)
    pubs = {
        "cmd": peer.node.create_publisher(RcpCommand, f"{NS}/rcp/command", rh.stream_qos()),
        "js": peer.node.create_publisher(JointState, f"{NS}/joint_states", rh.stream_qos()),
        "st": peer.node.create_publisher(ControllerStatus, f"{NS}/controller/status", rh.stream_qos()),
        "plan": peer.node.create_publisher(Plan, f"{NS}/plan", rh.latched_qos(1)),
        "op": peer.node.create_publisher(String, f"{NS}/controller/command", rh.default_qos()),
    }
    n = 300
    try:
        rec.wait_for_output("recording")
        peer.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 30,
                        "the recorder's readers")
        pubs["plan"].publish(Plan(
            header=Header(frame_id="rclpy"), rig_name="single", rig_hash="abc",
            from_equilibrium="down", to_equilibrium="up", scheme="hermite-simpson",
            input_weight=0.1, intervals=1, status="converged", usable=True, duration=1.0,
            state_dim=2, input_dim=1, times=[0.0, 0.5, 1.0], states=[0.0] * 6,
            inputs=[1.0, 0.0, -1.0], gains=[0.5] * 6, final_gain=[1.0, 2.0], problem_json="{}"))
        # A stream at 100 Hz for 3 s. Our writers matching the recorder's readers does not
        # mean its readers have matched ours yet (volatile readers get nothing from before),
        # so the recording may begin a little after the first message; from there on it must
        # hold every one, field for field.
        for i in range(n):
            h = Header(stamp=RosTime(sec=1, nanosec=i * 1000), frame_id="rclpy")
            c = RcpCommand(header=h, sequence=i + 1, answers_sample=i, flags=RcpCommand.FLAG_ARM)
            c.dac[0] = 0.01 * i
            pubs["cmd"].publish(c)
            pubs["js"].publish(JointState(header=h, name=["cart", "theta1"],
                                          position=[0.001 * i, -math.pi], velocity=[0.0, 0.5]))
            if i % 10 == 0:
                pubs["st"].publish(ControllerStatus(header=h, mode="two-dof", plan_time=0.01 * i,
                                                    plan_duration=2.5, tracking_error=1e-3,
                                                    u=-float(i), armed=True, reason="rclpy"))
            peer.spin_for(0.01)
        pubs["op"].publish(String(data="start"))
        peer.spin_for(1.0)
    finally:
        code = rec.stop()
        peer.close()
    assert code == 0, rec.output()

    cmds = recorded(bag, f"{NS}/rcp/command")
    seqs = [c.sequence for c in cmds]
    assert len(seqs) >= n // 2 and seqs == list(range(seqs[0], n + 1)), seqs[:3]
    c = cmds[-1]
    assert (c.answers_sample, c.flags, c.header.frame_id) == (n - 1, 1, "rclpy")
    assert math.isclose(c.dac[0], 0.01 * (n - 1), rel_tol=1e-6) and list(c.pwm) == [0.0] * 7
    js = recorded(bag, f"{NS}/joint_states")
    assert [ns(m.header.stamp) for m in js] == [ns(m.header.stamp) for m in cmds]
    assert list(js[-1].name) == ["cart", "theta1"] and list(js[-1].velocity) == [0.0, 0.5]
    assert list(js[-1].position) == [0.001 * (n - 1), -math.pi]
    st = recorded(bag, f"{NS}/controller/status")
    us, sent = [s.u for s in st], [-float(i) for i in range(0, n, 10)]
    assert len(us) >= len(sent) // 2 and us == sent[len(sent) - len(us):], us
    assert (st[-1].mode, st[-1].armed, st[-1].reason) == ("two-dof", True, "rclpy")
    plan = recorded(bag, f"{NS}/plan")
    assert len(plan) == 1 and list(plan[0].times) == [0.0, 0.5, 1.0] and plan[0].usable
    assert list(plan[0].final_gain) == [1.0, 2.0] and plan[0].problem_json == "{}"
    assert [s.data for s in recorded(bag, f"{NS}/controller/command")] == ["start"]
