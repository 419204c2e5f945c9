"""Shared pieces of the system tests: the node binaries as processes, DDS domains, and a
Cyclone DDS participant that speaks the nodes' topics as ROS 2 tools would.

Every test runs inside the loopback-only network namespace that tests/run creates
(launch-scripts/in-netns); each test uses its own DDS domain so that tests never see each
other's traffic.
"""
import itertools
import os
import signal
import subprocess
import time
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release"
RIG = ROOT / "nodes" / "model" / "rigs" / "triple-table2.yaml"

# Cyclone DDS: use the loopback interface, with multicast (the namespace has only lo).
os.environ.setdefault(
    "CYCLONEDDS_URI",
    "<CycloneDDS><Domain><General><Interfaces>"
    '<NetworkInterface name="lo" multicast="true"/>'
    "</Interfaces></General></Domain></CycloneDDS>",
)

_domains = itertools.count(int(os.environ.get("PENDULUM_TEST_DOMAIN_BASE", "40")))


def run_script(args, env, timeout):
    """Runs a launch script in its own process group, like subprocess.run(capture_output,
    text); on a timeout the whole group is killed (the script's SIGKILL alone would leave
    its node processes running, at real-time priority, into the next tests)."""
    p = subprocess.Popen([str(a) for a in args], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def in_netns() -> bool:
    return os.environ.get("PENDULUM_IN_NETNS") == "1"


def payloads(bag, topics):
    """The CDR payloads of each of `topics` in recording `bag`, per topic in file order (the
    order the recorder wrote them): what the byte-identical replay checks compare."""
    out = {t: [] for t in topics}
    with open(bag, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic in out:
                out[channel.topic].append(message.data)
    return out


def new_domain() -> int:
    return next(_domains)


class Proc:
    """A node binary running as its own process, its output in a log file."""

    def __init__(self, name, args, domain, log_dir, env=None, prefix=None):
        """`prefix`: a command the binary runs under, e.g. `["ip", "netns", "exec", "a"]`."""
        self.name = name
        self.log_path = Path(log_dir) / f"{name}.log"
        e = dict(os.environ)
        e["ROS_DOMAIN_ID"] = str(domain)
        e.update(env or {})
        if not (BIN / args[0]).exists():
            raise AssertionError(f"{BIN / args[0]} is missing: build with cargo build --release")
        self.log = open(self.log_path, "w")
        self.p = subprocess.Popen(
            list(prefix or []) + [str(BIN / args[0])] + [str(a) for a in args[1:]],
            stdout=self.log, stderr=subprocess.STDOUT, env=e, cwd=ROOT,
        )

    def wait_for_output(self, text, timeout=20.0):
        end = time.time() + timeout
        while time.time() < end:
            if text in self.output():
                return True
            if self.p.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{self.name} did not print {text!r}:\n{self.output()}")

    def output(self):
        self.log.flush()
        return self.log_path.read_text()

    def wait(self, timeout=60.0):
        try:
            rc = self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            raise AssertionError(f"{self.name} did not finish in {timeout} s:\n{self.output()}")
        return rc

    def stop(self, timeout=20.0):
        """SIGINT, then wait; returns the exit code."""
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
        return self.wait(timeout)

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()


def stream_qos():
    """The nodes' stream QoS: reliable, volatile, keep-last 1000."""
    from cyclonedds.core import Policy, Qos

    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=100_000_000),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1000),
    )


def default_qos():
    """/clock and /diagnostics: reliable, volatile, keep-last 10."""
    from cyclonedds.core import Policy, Qos

    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=100_000_000),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
    )


def ros_topic(name):
    """ROS topic /a/b as DDS sees it: rt/a/b."""
    return "rt" + name


def take(reader, n=1000):
    """Valid samples only (Cyclone also returns InvalidSample markers, e.g. when a writer
    goes away)."""
    from cyclonedds.idl import IdlStruct

    return [s for s in reader.take(N=n) if isinstance(s, IdlStruct)]
