"""The kill matrix: one node killed with SIGKILL in the middle of a run, then the safe state
asserted from the recording (or, where the recording's source died, from the unit's own
record) and the surviving nodes finishing their run (exit code 0).

| victim | where |
|---|---|
| simulator | `test_killed_simulator_leaves_the_loop_running_and_the_recording_whole` |
| estimator | `test_faults.py` (safe stop within the state timeout) |
| controller (simulator) | `test_killed_controller_trips_the_simulators_watchdog_and_a_restart_stays_off` |
| controller (bridge) | `test_bridge.py::test_controller_killed_trips_the_watchdog_within_its_ticks_latched_until_cleared` |
| recorder | `test_dead_peer.py` |
| bridge | `test_killed_bridge_trips_the_units_watchdog_and_the_loop_survives` |
| vunit | `test_bridge.py::test_vunit_killed_and_restarted_bridge_reports_and_reconnects` |
| planner | `test_killed_planner_after_its_plan_the_swingup_still_succeeds` |

The real-time rows assert on what the units count (ticks since the last applied command), not
on wall-clock timing; their waits are for events, with margins of seconds."""
import os
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

import harness

RIG = harness.RIG
TRIPPED, ARMED = 1, 8
SIM_WATCHDOG = 100  # the simulator's default --watchdog-ticks
RT = ["--rt-priority", "50"]


def recorded(path, *topics):
    """{topic: [message, ...]} in log-time order, read through the summary index."""
    out = {t: [] for t in topics}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, m in reader.iter_decoded_messages(topics=list(topics)):
            out[ch.topic].append(m)
    return out


def stop_all(*procs):
    codes = {}
    for p in procs:
        try:
            codes[p.name] = p.stop(timeout=20)
        except AssertionError:
            p.kill()
            codes[p.name] = None
    return codes


# The hanging equilibrium: stable, so a loop whose outputs are latched off stays near it and a
# restarted controller finds it there (within its 30° fault bound) whenever it starts.
HANGING = ["--equilibrium", "down-down-down"]


def balance_loop(tmp_path, domain, bag, duration, hanging=False):
    """Recorder, estimator, controller (balancing from its first joint state) and a real-time
    simulator started last, θ1 = 2° off upright (or, `hanging`, 2° off hanging)."""
    rec = harness.Proc("recorder", ["pendulum-recorder", "--out", bag], domain, tmp_path)
    rec.wait_for_output("recording")
    est = harness.Proc("estimator", ["pendulum-estimator", "--rig", RIG, *RT], domain, tmp_path)
    ctl = harness.Proc("controller", ["pendulum-controller", "--rig", RIG, "--autostart",
                                      "balance", *(HANGING if hanging else []), *RT],
                       domain, tmp_path)
    theta = "-178,0,0" if hanging else "2,0,0"
    sim = harness.Proc("sim", ["pendulum-sim", "--rig", RIG, "--duration", duration,
                               f"--theta={theta}", "--wait-subscribers", 3, "--rt-priority",
                               "60"], domain, tmp_path)
    sim.wait_for_output("starting", timeout=60)
    return rec, est, ctl, sim


def test_killed_controller_trips_the_simulators_watchdog_and_a_restart_stays_off(tmp_path):
    domain = harness.new_domain()
    bag = tmp_path / "run.mcap"
    rec, est, ctl, sim = balance_loop(tmp_path, domain, bag, 120, hanging=True)
    ctl2 = None
    try:
        time.sleep(2.0)
        ctl.kill()  # SIGKILL: no goodbye
        time.sleep(1.0)
        # A restarted controller, told to balance by --autostart (not an operator's start). It
        # commands (armed: the pendulum hangs within its bound) from its first joint state on;
        # the simulator is stopped 5 s after that.
        ctl2 = harness.Proc("controller2", ["pendulum-controller", "--rig", RIG, "--autostart",
                                            "balance", *HANGING, *RT], domain, tmp_path)
        ctl2.wait_for_output("autostart at", timeout=60)
        time.sleep(5.0)
        assert sim.stop(timeout=30) == 0, sim.output()
        codes = stop_all(ctl2, est, rec)
        assert codes == {"controller2": 0, "estimator": 0, "recorder": 0}, codes
    finally:
        for p in (sim, ctl, est, rec) + ((ctl2,) if ctl2 else ()):
            p.kill()
    assert "1 watchdog trips" in sim.output(), sim.output()
    m = recorded(bag, "/cart_pendulum/rcp/sample", "/cart_pendulum/rcp/command")
    samples = sorted(m["/cart_pendulum/rcp/sample"], key=lambda s: s.sequence)
    commands = m["/cart_pendulum/rcp/command"]
    assert [s.sequence for s in samples] == list(range(1, len(samples) + 1)), "no gap"
    assert len(samples) > 5000, len(samples)
    # The first controller's commands: their sequence numbers rise until the kill; the
    # restarted one counts from 1 again.
    restart = next(i for i in range(1, len(commands))
                   if commands[i].sequence < commands[i - 1].sequence)
    first, second = commands[:restart], commands[restart:]
    assert any(c.flags & 1 for c in first), "the first controller armed"
    trip = next(s for s in samples if s.status & TRIPPED)
    # The unit's own record: the last command it applied (the recorder may miss the dead
    # controller's last ones), and the tick that first reported it.
    last = trip.last_command_sequence
    applied = next(s.sequence for s in samples if s.last_command_sequence == last)
    d = trip.sequence - applied
    print(f"watchdog tripped at sample {trip.sequence}, {d} ticks after the last command "
          f"({last}) was applied; {len(second)} commands from the restarted controller")
    # Then exactly 100 ticks without a command.
    assert d == SIM_WATCHDOG, d
    assert not any(s.status & TRIPPED for s in samples if s.sequence < trip.sequence)
    # Latched off to the end, though the restarted controller commands (and arms) all along.
    after = [s for s in samples if s.sequence >= trip.sequence]
    assert all(s.status & TRIPPED and not s.status & ARMED for s in after)
    assert len(second) > 1000 and any(c.flags & 1 for c in second)
    assert not any(c.flags & 2 for c in second), "an autostart does not clear the watchdog"


def test_killed_simulator_leaves_the_loop_running_and_the_recording_whole(tmp_path):
    domain = harness.new_domain()
    bag = tmp_path / "run.mcap"
    rec, est, ctl, sim = balance_loop(tmp_path, domain, bag, 60)
    try:
        time.sleep(2.0)
        sim.kill()
        time.sleep(1.5)
        for p in (rec, est, ctl):
            assert p.p.poll() is None, f"{p.name} keeps running:\n{p.output()}"
        codes = stop_all(ctl, est, rec)
        assert codes == {"controller": 0, "estimator": 0, "recorder": 0}, codes
    finally:
        for p in (sim, ctl, est, rec):
            p.kill()
    for p in (ctl, est, rec):
        assert "panicked" not in p.output(), p.output()
    m = recorded(bag, "/cart_pendulum/rcp/sample", "/cart_pendulum/joint_states",
                 "/cart_pendulum/rcp/command")
    seqs = sorted(s.sequence for s in m["/cart_pendulum/rcp/sample"])
    assert len(seqs) > 1000 and seqs == list(range(1, len(seqs) + 1)), "whole up to the kill"
    # The loop answered what it got, up to the end.
    assert len(m["/cart_pendulum/joint_states"]) >= len(seqs) - 5
    assert max(c.answers_sample for c in m["/cart_pendulum/rcp/command"]) >= seqs[-1] - 5


def test_killed_bridge_trips_the_units_watchdog_and_the_loop_survives(tmp_path):
    domain = harness.new_domain()
    config = harness.ROOT / "nodes" / "bridge" / "config" / "bldc-drive.yaml"
    port = f"127.0.0.1:{47600 + domain}"
    u = harness.Proc("vunit", ["pendulum-vunit", "--rig", RIG, "--rt-priority", "60", "--udp",
                               port, "--theta", "2,0,0", "--hold-until-armed"], domain, tmp_path)
    u.wait_for_output("pendulum-vunit: ", timeout=10)
    est = harness.Proc("estimator", ["pendulum-estimator", "--rig", RIG, *RT], domain, tmp_path)
    ctl = harness.Proc("controller", ["pendulum-controller", "--rig", RIG, "--autostart",
                                      "balance", *RT], domain, tmp_path)
    b = harness.Proc("bridge", ["pendulum-bridge", "--rig", RIG, "--rt-priority", "55", "--udp",
                                port, "--config", config, "--wait-subscribers", 2],
                     domain, tmp_path)
    try:
        u.wait_for_output("plant released", timeout=30)
        time.sleep(1.0)
        assert "TRIPPED" not in u.output(), u.output()
        b.kill()
        u.wait_for_output("watchdog TRIPPED", timeout=10)
        time.sleep(0.5)
        for p in (u, est, ctl):
            assert p.p.poll() is None, f"{p.name} keeps running:\n{p.output()}"
        codes = stop_all(ctl, est, u)
        assert codes == {"controller": 0, "estimator": 0, "vunit": 0}, codes
    finally:
        for p in (b, ctl, est, u):
            p.kill()
    # The unit's record: outputs zero within its watchdog (20 ticks, config/bldc-drive.yaml)
    # of the last command it applied.
    # A tick the unit itself ran late (an overrun) restarts the count (docs in
    # nodes/bridge/src/unit.rs), so the bound grows by the overruns it reports.
    line = next(l for l in u.output().splitlines() if "watchdog TRIPPED" in l)
    at = int(line.split(" at sample ")[1].split()[0])
    applied = int(line.split(" applied at sample ")[1].split(",")[0])
    summary = next(l for l in u.output().splitlines() if " overruns (worst" in l)
    overruns = int(summary.split(" overruns (worst")[0].rsplit(" ", 1)[1])
    print(line, "|", overruns, "overruns")
    assert 1 <= at - applied <= 20 + overruns, (line, summary)


def test_killed_planner_after_its_plan_the_swingup_still_succeeds(tmp_path):
    env = dict(os.environ, RUN_ID="planner-kill", BAGS_DIR=str(tmp_path), PENDULUM_BUILT="1",
               ROS_DOMAIN_ID=str(harness.new_domain()),
               PENDULUM_PLAN_CACHE=str(tmp_path / "cache"), LOCKSTEP="1", PLANNER_KILL="1")
    r = harness.run_script([harness.ROOT / "launch-scripts" / "swingup-sim"], env=env,
                           timeout=600)
    out = r.stdout + r.stderr
    assert "fault injection: planner killed" in out, out
    # The script's own check: every link within 2° of upright for the balance window.
    assert r.returncode == 0, out
    m = recorded(tmp_path / "planner-kill.mcap", "/cart_pendulum/plan")
    assert len(m["/cart_pendulum/plan"]) >= 1, "the plan is in the recording"
