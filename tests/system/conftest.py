import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import harness  # noqa: E402


def pytest_sessionstart(session):
    # DDS system tests run only inside the loopback-only network namespace (no packet may
    # leave the machine); tests/run takes care of that.
    if not harness.in_netns():
        pytest.exit("run the system tests through tests/run (loopback-only network namespace)", 2)
