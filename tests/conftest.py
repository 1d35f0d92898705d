"""Session options: ``--cpu-hogs N`` (or ``CPU_HOGS=N``) runs the tests with N CPU-bound
processes beside them, the load under which the closed loop must still hold (``make
test-load``, docs/run.md). The hogs are started once for the session and always killed.
$MISSION_SIGNING_KEY is removed for every test (see below). SIGINT is made to interrupt
again where the run was started with it ignored (see pytest_configure)."""

from __future__ import annotations

import os
import signal

import pytest

from mission.simproc import cpu_hogs


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--cpu-hogs",
        type=int,
        default=int(os.environ.get("CPU_HOGS", "0") or 0),
        metavar="N",
        help="run the session with N CPU-bound hog processes (default $CPU_HOGS or 0)",
    )


@pytest.fixture(scope="session", autouse=True)
def _session_cpu_hogs(request: pytest.FixtureRequest):
    n = int(request.config.getoption("--cpu-hogs"))
    if n <= 0:
        yield 0
        return
    with cpu_hogs(n):
        yield n


def pytest_configure(config: pytest.Config) -> None:
    # A run started in the background of a shell without job control (`make test &`, a CI
    # step) inherits SIGINT ignored, and so does every process the tests start: the Ctrl-C
    # tests' `mission run` would never see their SIGINT (it drove on and exited 0, or was
    # killed after the grace). Python's own handler again, which the children get too.
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_report_header(config: pytest.Config) -> str | None:
    n = int(config.getoption("--cpu-hogs"))
    return f"cpu hogs: {n} CPU-bound processes run beside the tests" if n > 0 else None


SIGNING_ENV = "MISSION_SIGNING_KEY"  # read by mission upload / run / sim (link/sim/app.py)


@pytest.fixture(autouse=True)
def _no_signing_key_from_the_developer(monkeypatch: pytest.MonkeyPatch) -> None:
    """A developer with $MISSION_SIGNING_KEY exported would get a signing `mission sim` (the
    simulators inherit the environment) and every unsigned test link would fail; a test that
    wants the variable sets it itself (monkeypatch.setenv)."""
    monkeypatch.delenv(SIGNING_ENV, raising=False)
