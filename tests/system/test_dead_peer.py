"""A subscriber that dies does not stop the publishers: its DDS participant stays matched for
the 52 s of RustDDS's participant lease, longer than an 8192-sample send window lasts at the
simulator's rate, and the publishing loops must go on with everyone else served
(docs/reliability.md)."""
import time

from mcap.reader import make_reader

import harness

RATE = 2000
DURATION = 12.0


def test_killed_recorder_stops_nobody_and_the_other_recording_is_complete(tmp_path):
    domain = harness.new_domain()
    rig = harness.RIG
    kept = tmp_path / "kept.mcap"
    procs = []
    try:
        kept_rec = harness.Proc("recorder", ["pendulum-recorder", "--out", kept], domain, tmp_path)
        victim = harness.Proc("victim", ["pendulum-recorder", "--out", tmp_path / "victim.mcap"],
                              domain, tmp_path)
        procs += [kept_rec, victim]
        kept_rec.wait_for_output("recording")
        victim.wait_for_output("recording")
        procs.append(harness.Proc("estimator", ["pendulum-estimator", "--rig", rig, "--rate", RATE],
                                  domain, tmp_path))
        procs.append(harness.Proc("controller", ["pendulum-controller", "--rig", rig, "--rate", RATE,
                                                 "--autostart", "balance"], domain, tmp_path))
        # Lockstep: the simulator ticks once per command, as fast as the loop goes (faster
        # than real time), so the dead reader's unacknowledged samples pile up quickly.
        sim = harness.Proc("sim", ["pendulum-sim", "--rig", rig, "--rate", RATE, "--lockstep",
                                   "--duration", DURATION, "--theta", "2,0,0",
                                   "--wait-subscribers", 4], domain, tmp_path)
        procs.append(sim)
        sim.wait_for_output("starting")
        time.sleep(0.5)
        victim.kill()
        rc = sim.wait(timeout=120)
        out = sim.output()
        assert rc == 0, out
        ticks = int(RATE * DURATION)
        assert f"{ticks} ticks" in out, out
        assert "dropped" not in out, out
        for p in procs[2:4]:
            assert p.stop() == 0, p.output()
        assert kept_rec.stop() == 0, kept_rec.output()
    finally:
        for p in procs:
            p.kill()
    # The victim died early: the other recording has every sample and every command answer.
    samples, answered = [], set()
    from mcap_ros2.decoder import DecoderFactory
    with open(kept, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, m in reader.iter_decoded_messages(
                topics=["/cart_pendulum/rcp/sample", "/cart_pendulum/rcp/command"]):
            if ch.topic.endswith("sample"):
                samples.append(m.sequence)
            else:
                answered.add(m.answers_sample)
    assert samples == list(range(1, ticks + 1)), (len(samples), samples[-3:])
    # The killed recorder died within the first few thousand samples: far more than an
    # 8192-sample window was published after it.
    assert len(answered) >= ticks - 1, len(answered)
