"""rclpy (ROS 2 Jazzy, Fast DDS) as the other side of the system tests: a real ROS 2 node in
the test process, with pendulum_msgs built from msgs/ (tests/run installs the wheels and
builds the package; see launch-scripts/build-pendulum-msgs).

Fast DDS is kept on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a profile with only
the loopback UDP transport and shared memory, fastdds-loopback.xml); the tests also run in a
loopback-only network namespace, the hard guarantee.
"""
import os
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE",
                      str(Path(__file__).resolve().parent / "fastdds-loopback.xml"))

try:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
except ImportError as e:  # pragma: no cover - a setup error, reported plainly
    raise ImportError(
        f"rclpy is not importable ({e}): run the system tests through tests/run, which "
        "installs ROS 2 Jazzy (tests/requirements-ros.txt) and builds pendulum_msgs") from e
try:
    import pendulum_msgs.msg  # noqa: F401
except ImportError as e:  # pragma: no cover
    raise ImportError(
        f"pendulum_msgs is not importable ({e}): tests/run builds it from msgs/ "
        "(launch-scripts/build-pendulum-msgs) and sources its setup.bash") from e


def stream_qos():
    """The nodes' stream QoS: reliable, volatile, keep-last 1000."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=1000)


def keep_all_qos():
    """Reliable, volatile, keep-all: nothing is overwritten while the test reads."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_ALL)


def default_qos():
    """/diagnostics, /clock, controller/command: reliable, volatile, keep-last 10."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=10)


def latched_qos(depth=1):
    """The plan's QoS (depth 1) and /rosout's (depth 1000): reliable, transient local."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


class Peer:
    """One rclpy node on its own context (so that each test has its own DDS domain)."""

    def __init__(self, domain, name="pytest_peer", parameter_overrides=None):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context,
                                      parameter_overrides=parameter_overrides or [])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.subscriptions = {}

    def collect(self, msg_type, topic, qos):
        """Subscribes `topic`; returns the list its messages are appended to."""
        got = []
        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, got.append, qos)
        return got

    def matched(self, topic):
        """Writers our reader of `topic` has matched (not the graph's count: a writer can be
        in the graph before the two endpoints matched)."""
        return self.subscriptions[topic].get_publisher_count()

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, cond, timeout, what):
        """Spins until `cond()` holds; fails with `what` after `timeout` seconds."""
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}; "
                                     f"{self.graph_report()}")
            self.executor.spin_once(timeout_sec=0.02)

    def graph_report(self):
        """What this participant knows (for a failure message): the nodes in rclpy's graph and,
        per subscribed topic, the publishers in the graph and the writers our reader matched."""
        nodes = sorted(f"{ns}/{n}".replace("//", "/")
                       for n, ns in self.node.get_node_names_and_namespaces())
        topics = []
        for topic, sub in self.subscriptions.items():
            pubs = sorted(f"{i.node_namespace}/{i.node_name}".replace("//", "/")
                          for i in self.node.get_publishers_info_by_topic(topic))
            topics.append(f"{topic}: publishers {pubs}, matched {sub.get_publisher_count()}")
        return f"rclpy's graph: nodes {nodes}; " + "; ".join(topics)

    def spin_while(self, proc, timeout, what):
        """Spins while process `proc` (harness.Proc) runs."""
        self.spin_until(lambda: proc.p.poll() is not None, timeout, what)

    def call(self, client, request, timeout=10.0):
        """Calls a service and spins until the answer comes."""
        assert client.wait_for_service(timeout_sec=timeout), f"{client.srv_name} not available"
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"the answer of {client.srv_name}")
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
