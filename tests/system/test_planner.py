"""The planner node as a ROS 2 peer sees it: a late-joining subscriber still gets the latched
plan (reliable, transient-local), a plan request on `plan_request` is answered with a new
plan, a bad request is refused without stopping the node, and a second start with the same
rig and problem answers from the on-disk cache with the same plan."""
import math
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

import harness
from pendulum_idl import Header, Plan, Time

SINGLE = harness.ROOT / "nodes" / "model" / "rigs" / "single.yaml"


def latched_qos():
    """The planner's plan QoS: reliable, transient-local, keep-last 1."""
    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=100_000_000),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )


def wait_plans(reader, n, timeout=15.0):
    got = []
    end = time.time() + timeout
    while len(got) < n and time.time() < end:
        got += harness.take(reader, 10)
        time.sleep(0.05)
    return got


def request(frm, to):
    """A plan request: a Plan message with empty times (see the planner's crate doc)."""
    return Plan(
        header=Header(Time(0, 0), "python"), rig_name="", rig_hash="", from_equilibrium=frm,
        to_equilibrium=to, scheme="", input_weight=0.1, intervals=30, status="", usable=False,
        duration=0.0, state_dim=0, input_dim=0, times=[], states=[], inputs=[], gains=[],
        final_gain=[], problem_json="")


def check_plan(p, frm, to):
    assert p.from_equilibrium == frm and p.to_equilibrium == to, (p.from_equilibrium, p.to_equilibrium)
    assert p.usable, p.status
    assert p.state_dim == 5 and p.input_dim == 1  # single link: y, θ1, ẏ, θ̇1, ∫y
    k = len(p.times)
    assert k == 2 * 30 + 1, k  # Hermite–Simpson, 30 intervals: knots and midpoints
    assert all(b > a for a, b in zip(p.times, p.times[1:]))
    assert math.isclose(p.times[-1], p.duration, rel_tol=1e-12)
    assert len(p.states) == k * 5 and len(p.inputs) == k and len(p.gains) == k * 5
    assert len(p.final_gain) == 5
    assert all(abs(u) <= 30.0 + 1e-9 for u in p.inputs)
    assert all(math.isfinite(v) for v in p.states + p.gains)


def test_latched_plan_requests_and_cache(tmp_path):
    domain = harness.new_domain()
    env = {"PENDULUM_PLAN_CACHE": str(tmp_path / "cache")}
    args = ["pendulum-planner", "--rig", SINGLE, "--R", "0.1", "--intervals", "30"]
    dp = DomainParticipant(domain)
    q = latched_qos()
    planner = harness.Proc("planner", args, domain, tmp_path, env=env)
    try:
        # Joins only after the plan was published.
        planner.wait_for_output("down -> up: converged", timeout=60)
        plans = DataReader(dp, Topic(dp, harness.ros_topic("/cart_pendulum/plan"), Plan, qos=q), qos=q)
        got = wait_plans(plans, 1)
        assert len(got) == 1, planner.output()
        first = got[0]
        check_plan(first, "down", "up")
        assert first.states[1] == -math.pi and first.states[-4] == 0.0  # θ1 from −π to 0

        writer = DataWriter(dp, Topic(dp, harness.ros_topic("/cart_pendulum/plan_request"), Plan, qos=q), qos=q)
        # A bad request is refused by name; the node keeps serving.
        writer.write(request("sideways", "up"))
        planner.wait_for_output("request sideways -> up rejected", timeout=30)
        writer.write(request("up", "down"))
        got = wait_plans(plans, 1, timeout=60)
        assert len(got) == 1, planner.output()
        check_plan(got[0], "up", "down")
        assert planner.p.poll() is None, planner.output()
    finally:
        assert planner.stop() == 0, planner.output()

    # Second start: the start-up plan comes from the cache, identical. On a domain of its own:
    # the request writer above still holds its latched up -> down request, which a planner
    # started on that domain serves at once, and the plan topic keeps only the last plan.
    domain2 = harness.new_domain()
    dp2 = DomainParticipant(domain2)
    again = harness.Proc("planner-again", args, domain2, tmp_path, env=env)
    try:
        again.wait_for_output("down -> up from cache", timeout=30)
        plans2 = DataReader(dp2, Topic(dp2, harness.ros_topic("/cart_pendulum/plan"), Plan, qos=q), qos=q)
        got = [p for p in wait_plans(plans2, 1) if p.from_equilibrium == "down"]
        assert len(got) == 1, again.output()
        assert (got[0].times, got[0].states, got[0].inputs, got[0].gains) == \
            (first.times, first.states, first.inputs, first.gains)
        assert "iterations" not in again.output()  # nothing was solved
    finally:
        assert again.stop() == 0, again.output()
