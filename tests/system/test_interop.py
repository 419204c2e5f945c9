"""An independent DDS peer (Cyclone DDS, ROS 2 type names) against the Rust nodes: it reads
`joint_states` and `rcp/sample` as `ros2 topic echo` would, and its `rcp/command`s drive the
simulator, as an rclpy node's would."""
import math
import time

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

import harness
from pendulum_idl import DiagnosticArray, Header, JointState, RcpCommand, RcpSample, Time

ACCEL_PER_VOLT = 3.0  # the default channel map: DAC 0, 3 (m/s^2)/V
CART_COUNTS_PER_M = 100000.0


def command(seq, answers, u, flags=1):
    return RcpCommand(
        header=Header(Time(0, 0), "python"), sequence=seq, answers_sample=answers, flags=flags,
        pwm=[0.0] * 7, bldc=[0.0] * 2, dac=[u / ACCEL_PER_VOLT, 0.0, 0.0, 0.0], digital_out=0,
        frequency_hz=[0.0] * 4)


def test_python_peer_reads_states_and_drives_the_simulator(tmp_path):
    domain = harness.new_domain()
    dp = DomainParticipant(domain)
    q = harness.stream_qos()
    samples = DataReader(dp, Topic(dp, harness.ros_topic("/cart_pendulum/rcp/sample"), RcpSample, qos=q), qos=q)
    states = DataReader(dp, Topic(dp, harness.ros_topic("/cart_pendulum/joint_states"), JointState, qos=q), qos=q)
    dq = harness.default_qos()
    diags = DataReader(dp, Topic(dp, harness.ros_topic("/diagnostics"), DiagnosticArray, qos=dq), qos=dq)
    commands = DataWriter(dp, Topic(dp, harness.ros_topic("/cart_pendulum/rcp/command"), RcpCommand, qos=q), qos=q)

    est = harness.Proc("estimator", ["pendulum-estimator", "--rig", harness.RIG], domain, tmp_path)
    # Hanging at rest (stable), 3 s; waits for two sample subscribers (estimator, us) and a
    # command publisher (us). The unit's watchdog is off: this Python loop may stall for more
    # than its 100 ticks on a loaded machine, and the check below is of y = u t^2 / 2 (the
    # watchdog has its own tests: nodes/simulator/tests/tick.rs, test_kill_matrix.py).
    sim = harness.Proc("sim", ["pendulum-sim", "--rig", harness.RIG, "--theta", "-180,0,0",
                               "--duration", "3", "--wait-subscribers", "2",
                               "--watchdog-ticks", "0"], domain, tmp_path)
    got_samples, got_states, got_diags = [], [], []
    u = 0.05  # m/s^2: 0.225 m in 3 s, inside the rail
    seq = 0
    bad_sent_at = None
    try:
        sim.wait_for_output("starting")
        end = time.time() + 15
        while sim.p.poll() is None and time.time() < end:
            new = harness.take(samples, 100)
            got_samples += new
            if new:
                seq += 1
                # At 1.5 s, one command with a NaN output: the simulator must reject it, count
                # it, and keep applying the last good command.
                if bad_sent_at is None and new[-1].sequence >= 1500:
                    bad = command(seq, new[-1].sequence, u)
                    bad.dac[0] = math.nan
                    commands.write(bad)
                    bad_sent_at = new[-1].sequence
                else:
                    commands.write(command(seq, new[-1].sequence, u))
            got_states += harness.take(states, 100)
            got_diags += harness.take(diags, 10)
            time.sleep(0.002)
        assert sim.wait() == 0, sim.output()
        time.sleep(0.3)
        got_samples += harness.take(samples, 1000)
        got_states += harness.take(states, 1000)
        got_diags += harness.take(diags, 100)
    finally:
        sim.kill()
        est.stop()

    # rcp/sample: every sample, in order, decoded field by field.
    seqs = [s.sequence for s in got_samples]
    assert seqs == list(range(1, 3001)), (seqs[:5], seqs[-5:], len(seqs))
    assert all(s.header.frame_id == "cart_pendulum" for s in got_samples)
    assert got_samples[1].unit_time_us - got_samples[0].unit_time_us == 1000
    # Our commands reached the simulator: it reports applying them.
    applied = [s.last_command_sequence for s in got_samples]
    assert seq > 100 and max(applied) >= seq - 5, (max(applied), seq)
    assert any(s.status & 8 for s in got_samples), "STATUS_ARMED never set"
    assert any(s.status & 16 for s in got_samples), "the bad command was not flagged"

    # The cart accelerated at u throughout (the NaN command kept the last good one): from the
    # first applied command, y = u t^2 / 2. Allow 60 ms of start-up and loop delay.
    first = next(i for i, s in enumerate(got_samples) if s.last_command_sequence > 0)
    t = (len(got_samples) - 1 - first) * 1e-3
    y = got_samples[-1].encoder[0] / CART_COUNTS_PER_M
    y_expected = 0.5 * u * t * t
    assert abs(y - y_expected) < 0.5 * u * (2 * t * 0.06), (y, y_expected)

    # joint_states: names, SI units, one per sample; hanging is theta1 = -pi.
    assert len(got_states) >= 2990, len(got_states)
    js = got_states[-1]
    assert js.name == ["cart", "theta1", "theta2", "theta3"]
    assert abs(js.position[0] - y) < 1e-3
    assert abs(abs(js.position[1]) - math.pi) < 0.1
    assert abs(js.velocity[0] - u * t) < 0.01, (js.velocity[0], u * t)

    # /diagnostics from the simulator counts the bad command.
    sim_diag = [s for d in got_diags for s in d.status if s.name == "/cart_pendulum/sim"]
    assert sim_diag, [s.name for d in got_diags for s in d.status]
    values = {kv.key: kv.value for kv in sim_diag[-1].values}
    assert values["bad_commands"] == "1", values
    assert "not finite" in values["last_bad_command"], values
