"""The README's "From ROS 2" section, run as written: the wheels into a venv (here the test
venv, where they are already installed), pendulum_msgs built (here: the cached build), a
balance run, and the rclpy stand-ins for `ros2 topic echo`, `ros2 param` and `/rosout`."""
import os
import re
import subprocess

import harness


def readme_block():
    text = (harness.ROOT / "README.md").read_text()
    section = text.split("\n## From ROS 2\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, re.S)
    assert len(blocks) == 1, len(blocks)
    return blocks[0]


def test_readme_from_ros2_section_runs(tmp_path):
    venv = harness.ROOT / "tests" / ".venv"
    env = dict(os.environ, VENV=str(venv), ROS_DOMAIN_ID=str(harness.new_domain()),
               BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1")
    script = tmp_path / "from-ros2.sh"
    # Every command, stopping at the first that fails.
    script.write_text("set -euo pipefail\n" + readme_block())
    r = subprocess.run(["bash", str(script)], cwd=harness.ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    out = r.stdout
    assert r.returncode == 0, out + r.stderr
    # echo: two joint states, as rclpy prints them.
    assert out.count("sensor_msgs.msg.JointState(") == 2, out
    assert "name=['cart', 'theta1', 'theta2', 'theta3']" in out
    # param list / describe / get / set (refused while balancing).
    for name in ("  mode", "  rate_hz", "  state_timeout_s", "  max_rate", "  use_sim_time"):
        assert f"\n{name}\n" in out, out
    assert "Parameter name: state_timeout_s\n  Type: double\n  Description: safe stop" in out
    assert "    Min value: 0.001\n    Max value: 1.0" in out
    assert "Double value is: 1000.0" in out
    assert "Setting parameter failed: state_timeout_s can only change while the controller is idle" in out
    # /rosout: records of the nodes under their logger names.
    assert re.search(r"\[INFO\] \[[0-9.]+\] \[cart_pendulum\.(sim|estimator|controller)\]: ", out), out
    assert "balance-sim: passed" in out or "balance-sim failed" in out  # its own test checks it
