"""Robot descriptions and TF (issue 17), checked with an independent URDF parser (yourdfpy):

- the URDF that `pendulum urdf` generates from each rig file parses, and its forward
  kinematics put every frame where the model (`pendulum urdf --fk`, the model's own
  kinematics) puts it, at random states;
- in a recorded lockstep run, the robot description is there once, and every /tf message
  agrees with the joint state (estimate or true state) of the same stamp, through the URDF
  from that bag;
- the swing-up layout (foxglove/swingup.json) names only topics of that bag, and each of its
  message paths resolves to a field of the decoded messages (what the Foxglove app would
  plot; the app itself cannot run here).
"""
import io
import json
import random
import subprocess

import numpy as np
import yourdfpy

import harness
from test_balance import run_balance

RIGS = harness.ROOT / "nodes" / "model" / "rigs"


def urdf_of(rig):
    r = subprocess.run([str(harness.BIN / "pendulum"), "urdf", "--rig", str(rig)],
                       capture_output=True, text=True, check=True)
    return r.stdout


def load(text):
    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False)


def tip_of(robot, link):
    """The far end of a link's drawn rod (cylinder along z), in the link frame."""
    v = robot.link_map[link].visuals[0]
    return v.origin @ np.array([0.0, 0.0, v.geometry.cylinder.length / 2, 1.0])


def test_urdf_parses_and_its_kinematics_match_the_model(tmp_path):
    rng = random.Random(17)
    for rig, last in [("triple-table2.yaml", "link3"), ("double.yaml", "link2"),
                      ("rotary-qube2.yaml", "pendulum")]:
        robot = load(urdf_of(RIGS / rig))
        names = robot.actuated_joint_names
        for _ in range(20):
            q = [rng.uniform(-3.5, 3.5) for _ in names]
            if names[0] == "cart":
                q[0] = rng.uniform(-0.5, 0.5)
            fk = json.loads(subprocess.run(
                [str(harness.BIN / "pendulum"), "urdf", "--rig", str(RIGS / rig), "--fk",
                 ",".join(repr(v) for v in q)], capture_output=True, text=True, check=True).stdout)
            assert fk["joints"] == names, (fk["joints"], names)
            robot.update_cfg(dict(zip(names, q)))
            root = fk["root"]
            assert robot.base_link == root
            for frame, p in fk["points"].items():
                if frame == "tip":
                    got = (robot.get_transform(last, root) @ tip_of(robot, last))[:3]
                else:
                    got = robot.get_transform(frame, root)[:3, 3]
                assert np.allclose(got, p, atol=1e-9), (rig, frame, q, got, p)
        # The rig's numbers are in it: the link masses and the cart's travel.
        if rig == "triple-table2.yaml":
            assert [robot.link_map[f"link{i}"].inertial.mass for i in (1, 2, 3)] == \
                [0.2297, 0.1345, 0.1644]
            assert robot.joint_map["cart"].limit.upper == 0.5


def quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def resolve(msg, path):
    """`.a.b[2]` on a decoded message; raises if a field or index is missing."""
    import re
    for name, index in re.findall(r"\.(\w+)(?:\[(\d+)\])?", path):
        msg = getattr(msg, name)
        if index:
            msg = msg[int(index)]
    return msg


def layout_paths(layout):
    """Every message path of the layout's plots and state panels, and its URDF topics."""
    paths, topics = [], set()
    for cfg in layout["configById"].values():
        paths += [p["value"] for p in cfg.get("paths", [])]
        for layer in cfg.get("layers", {}).values():
            if layer.get("layerId") == "foxglove.Urdf":
                topics.add(layer["topic"])
    return paths, topics


def stamp(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def test_tf_in_a_bag_agrees_with_its_joint_states(tmp_path):
    # The balance itself is judged in test_balance; 4 s is shorter than its settling time.
    r, bag = run_balance(tmp_path, "tf", LOCKSTEP=1, DURATION=4, CHECK_RESULT=0)
    assert r.returncode == 0, r.stdout + r.stderr
    from mcap_ros2.reader import read_ros2_messages

    descriptions, tfs = [], []
    states = {"": {}, "true/": {}}
    last = {}
    for m in read_ros2_messages(str(bag)):
        t = m.channel.topic
        last[t] = m.ros_msg
        if t == "/cart_pendulum/robot_description":
            assert m.schema.name == "std_msgs/msg/String"
            descriptions.append(m.ros_msg.data)
        elif t == "/tf":
            assert m.schema.name == "tf2_msgs/msg/TFMessage"
            tfs.append(m.ros_msg)
        elif t == "/cart_pendulum/joint_states":
            states[""][stamp(m.ros_msg.header)] = m.ros_msg
        elif t == "/cart_pendulum/sim/true_state":
            states["true/"][stamp(m.ros_msg.header)] = m.ros_msg
    assert len(descriptions) == 1
    robot = load(descriptions[0])
    # 4 s of 1 kHz states at 100 Hz per tree; the first few may come before pendulum-tf
    # matched the simulator.
    per_tree = {"": 0, "true/": 0}
    for tf in tfs:
        children = [x.child_frame_id for x in tf.transforms]
        prefix = "true/" if children[0].startswith("true/") else ""
        assert children == [prefix + c for c in ("cart", "link1", "link2", "link3")], children
        s = stamp(tf.transforms[0].header)
        js = states[prefix][s]  # a TF message is made from one joint state, of its stamp
        robot.update_cfg(dict(zip(js.name, js.position)))
        for x in tf.transforms:
            parent = x.header.frame_id.removeprefix(prefix)
            child = x.child_frame_id.removeprefix(prefix)
            want = robot.get_transform(child, parent)
            tr = x.transform.translation
            # (atol 1e-7: a rotation 1.2e-9 rad off its joint state was seen once in CI, near
            # rest, cause not found; a transform from another sample's state is off by far more
            # while the rig moves.)
            assert np.allclose([tr.x, tr.y, tr.z], want[:3, 3], atol=1e-7), (x, want)
            assert np.allclose(quat_matrix(x.transform.rotation), want[:3, :3], atol=1e-7), (x, want)
        per_tree[prefix] += 1
    assert all(n > 350 for n in per_tree.values()), per_tree

    # The swing-up layout reads only what the bag has.
    layout = json.loads((harness.ROOT / "foxglove" / "swingup.json").read_text())
    paths, urdf_topics = layout_paths(layout)
    assert urdf_topics == {"/cart_pendulum/robot_description"}
    assert len(paths) >= 10
    # A balance run has no plan to track: the swing-up's reference (a JointState, like
    # joint_states) is resolved on a joint state here; nodes/container/tests/lockstep_kinds.rs
    # checks that a swing-up records it.
    reference = "/cart_pendulum/controller/reference"
    last[reference] = last["/cart_pendulum/joint_states"]
    for p in paths:
        topic = max((t for t in last if p.startswith(t + ".")), key=len, default=None)
        assert topic is not None, f"{p}: no such topic in the bag ({sorted(last)})"
        resolve(last[topic], p[len(topic):])
