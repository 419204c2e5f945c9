"""The swing-up scenario end to end on the triple pendulum (paper 1's experiment), in lockstep
through DDS: planner node (latched plan, on-disk cache), estimator, 2-DOF controller started by
itself, simulator and recorder as separate processes; then the bag's swing-up summary and
`pendulum compare` against the recorded plan."""
import json
import os
import subprocess

import harness


def test_triple_pendulum_swings_up_and_the_run_compares_with_its_plan(tmp_path):
    env = dict(os.environ, RUN_ID="swing", BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1",
               ROS_DOMAIN_ID=str(harness.new_domain()), PENDULUM_PLAN_CACHE=str(tmp_path / "cache"),
               BALANCE="5")
    # Lockstep through DDS (every node a process, the simulator ticking on each answer):
    # the run does not depend on the scheduler.
    env["LOCKSTEP"] = "1"
    r = harness.run_script([harness.ROOT / "launch-scripts" / "swingup-sim"], env=env, timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    summary = json.loads((tmp_path / "swing.summary.json").read_text())
    s = summary["swingup"]
    assert s is not None, out
    assert s["final_mode"] == "balance", out
    assert s["balanced_for_s"] > 4.5, s
    assert max(s["max_error_after_t_deg"].values()) < 2.0, s
    assert s["max_abs_y_m"] < 0.5, s
    assert all(v == 0 for v in summary["sequence_gaps"].values()), summary
    assert summary["messages"]["/cart_pendulum/plan"] == 1
    assert summary["messages"]["/cart_pendulum/controller/status"] > 5000

    # The plan was cached: a second planner start loads it instead of solving.
    cached = list((tmp_path / "cache").glob("*.json"))
    assert len(cached) == 1, cached

    c = subprocess.run([str(harness.BIN / "pendulum"), "compare", str(tmp_path / "swing.mcap"),
                        "--out", str(tmp_path / "cmp")], capture_output=True, text=True)
    assert c.returncode == 0, c.stdout + c.stderr
    cmp = json.loads((tmp_path / "cmp.json").read_text())
    assert cmp["reference"].startswith("plan recorded in")
    sig = cmp["runs"][0]["signals"]
    # Tracked: within 10 deg of the plan throughout (no departure), a few degrees RMS.
    assert sig["theta1"]["departed_at_s"] is None and sig["theta1"]["rms"] < 5.0, sig
    assert (tmp_path / "cmp.png").stat().st_size > 10_000
    assert (tmp_path / "cmp.svg").read_text().startswith("<svg")
