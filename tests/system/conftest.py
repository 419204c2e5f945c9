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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed test's report ends with the last lines of every node log it wrote (the
    harness writes each process's output to <tmp_path>/<name>.log), so that a failure in CI
    shows what the nodes said."""
    outcome = yield
    report = outcome.get_result()
    tmp = item.funcargs.get("tmp_path") if hasattr(item, "funcargs") else None
    if report.when != "call" or not report.failed or tmp is None:
        return
    for log in sorted(Path(tmp).glob("*.log")):
        lines = log.read_text(errors="replace").splitlines()
        report.sections.append((f"node log {log.name} (last 40 of {len(lines)} lines)",
                                "\n".join(lines[-40:])))
