"""The live view: `pendulum-foxglove` serves the rig's topics over the Foxglove WebSocket
protocol (github.com/foxglove/ws-protocol; the SDK's server negotiates the subprotocol
`foxglove.sdk.v1`: JSON serverInfo/advertise/subscribe, binary message data). A client
written here from the protocol — the `websockets` package, not the Foxglove SDK the server is
built on — connects during a run, finds `joint_states` among the advertised channels,
subscribes and decodes what it receives with the schema the server advertised (through
mcap-ros2-support's ros2msg/CDR decoder, the one ROS users read MCAP files with)."""
import json
import math
import re
import struct

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.sync.client import connect

import harness

NS = "/cart_pendulum"
RATE = 1000
SUBSCRIPTION = 7


def test_live_view_forwards_joint_states_a_foxglove_client_decodes(tmp_path):
    domain = harness.new_domain()
    procs = []
    try:
        view = harness.Proc("view", ["pendulum-foxglove", "--port", 0], domain, tmp_path)
        procs.append(view)
        view.wait_for_output("live view on ws://")
        port = int(re.search(r"live view on ws://127\.0\.0\.1:(\d+)", view.output()).group(1))
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                     open_timeout=10) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            channels = {}
            while f"{NS}/joint_states" not in channels:
                m = json.loads(ws.recv(timeout=10))
                if m["op"] == "serverInfo":
                    assert m["name"] == "pendulum", m
                if m["op"] == "advertise":
                    channels.update({c["topic"]: c for c in m["channels"]})
            js = channels[f"{NS}/joint_states"]
            assert (js["encoding"], js["schemaName"], js["schemaEncoding"]) == (
                "cdr", "sensor_msgs/msg/JointState", "ros2msg")
            assert channels[f"{NS}/rcp/sample"]["schemaName"] == "pendulum_msgs/msg/RcpSample"
            decode = DecoderFactory().decoder_for("cdr", Schema(
                id=1, name=js["schemaName"], encoding="ros2msg", data=js["schema"].encode()))
            ws.send(json.dumps({"op": "subscribe",
                                "subscriptions": [{"id": SUBSCRIPTION, "channelId": js["id"]}]}))

            procs.append(harness.Proc("estimator", ["pendulum-estimator", "--rig", harness.RIG,
                                                    "--rate", RATE], domain, tmp_path))
            procs.append(harness.Proc("controller", ["pendulum-controller", "--rig", harness.RIG,
                                                     "--rate", RATE, "--autostart", "balance"],
                                      domain, tmp_path))
            sim = harness.Proc("sim", ["pendulum-sim", "--rig", harness.RIG, "--rate", RATE,
                                       "--duration", 3, "--theta", "2,0,0",
                                       "--wait-subscribers", 3], domain, tmp_path)
            procs.append(sim)
            received = []
            while len(received) < 200:
                frame = ws.recv(timeout=20)
                if isinstance(frame, str):
                    continue  # more advertisements, status
                op, sub, log_time = struct.unpack_from("<BIQ", frame)
                assert (op, sub) == (1, SUBSCRIPTION), (op, sub)
                received.append((log_time, decode(frame[13:])))
            assert sim.wait(timeout=60) == 0, sim.output()
    finally:
        codes = [p.stop() for p in procs]
        for p in procs:
            p.kill()
    assert all(c == 0 for c in codes), [p.output() for p in procs]
    names = ["cart", "theta1", "theta2", "theta3"]
    assert all(list(m.name) == names for _, m in received), received[0]
    # The joint states of one balance run, in order, each decoded whole.
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in received]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all(len(m.position) == 4 and all(math.isfinite(v) for v in m.position)
               for _, m in received)
    # The server's log time is the node's clock at reception: ROS time, after the stamp.
    assert all(t >= s for (t, _), s in zip(received, stamps))
    assert "messages forwarded to the live view" in view.output()
