"""Identification end to end on the double pendulum: `launch-scripts/excite-sim` records the
excitation experiments (free swings with the cart held, a multisine cart excitation, a held-out
multisine), every node a separate process (recorder, pendulum-exciter, pendulum-sim, and
pendulum-friction-monitor during the multisine), then `pendulum identify` fits from a start rig
20 % off and `pendulum validate` replays the held-out run."""
import json
import os
import re
import subprocess

import harness


def test_excite_identify_validate(tmp_path):
    env = dict(os.environ, RUN_ID="ident", BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1",
               ROS_DOMAIN_ID=str(harness.new_domain()), RIG="nodes/model/rigs/double.yaml",
               SWING_S="3", MULTISINE_S="6", HELDOUT_S="4")
    r = subprocess.run([str(harness.ROOT / "launch-scripts" / "excite-sim")], env=env,
                       cwd=harness.ROOT, capture_output=True, text=True, timeout=600)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    d = tmp_path / "ident"
    for name in ["swing1", "swing2", "multisine", "heldout"]:
        assert (d / f"{name}.mcap").stat().st_size > 0, name
    # Every identified combination within 2 % of the simulated rig (printed by --truth).
    errors = re.findall(r"^\s+(\S+)\s+\S+ true\s+\S+ \S+\s+error ([+-][0-9.]+) %(.*)$",
                        (d / "identify.txt").read_text(), re.M)
    assert len(errors) == 7, out
    for name, err, note in errors:
        if "not identified" not in note:
            assert abs(float(err)) < 2.0, (name, err)
    rep = json.loads((d / "identify.json").read_text())
    assert rep["sigma_factor"] < 1.2, rep["sigma_factor"]
    assert [p["name"] for p in rep["params"] if not p["identified"]] == ["c2"]
    # The rig file loads (the planner's and controllers' parser) and is physical.
    lin = subprocess.run([str(harness.BIN / "pendulum"), "linearize", "--rig",
                          str(d / "identified.yaml")], capture_output=True, text=True)
    assert lin.returncode == 0, lin.stderr
    # Held out: the identified model follows the whole run, the start rig parts early.
    val = (d / "validate.txt").read_text().splitlines()
    assert "stay within 5 deg throughout" in val[0], val
    assert "part by 5 deg" in val[1], val
    assert (d / "validate.png").read_bytes()[:4] == b"\x89PNG"
    # The friction monitor published its estimate.
    log = (d / "logs" / "multisine.friction-monitor.log").read_text()
    assert re.search(r"\d+ windows", log), log
