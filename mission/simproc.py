"""`mission sim` as a child process on free loopback ports, for the demo and the benchmarks.

One place that builds the command line, waits (bounded) for the READY line, and stops the
child, so no caller can hang on a simulator that never starts.
"""

from __future__ import annotations

import contextlib
import json
import select
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path


def sim_argv(plan: Path, speedup: float, *extra: str) -> list[str]:
    """The command line of a simulator that listens on ephemeral loopback ports."""
    return [
        sys.executable, "-m", "mission", "sim", "--plan", str(plan),
        "--mavlink", "udpin:127.0.0.1:0", "--can", "slcan-server:127.0.0.1:0",
        "--speedup", f"{speedup:g}", *extra,
    ]  # fmt: skip


@dataclass
class SimProcess:
    proc: subprocess.Popen
    addresses: dict[str, str]  # from the READY line: mavlink=…, can=…
    stopped: dict = field(default_factory=dict)  # the STOPPED summary, once stopped
    stderr: str = ""  # all it wrote there, once stopped


def _read_ready(proc: subprocess.Popen, timeout_s: float) -> str:
    assert proc.stdout is not None
    end = time.monotonic() + timeout_s
    buf = ""
    while time.monotonic() < end and proc.poll() is None:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            buf = proc.stdout.readline()
            if buf:
                return buf
    return buf


@contextlib.contextmanager
def running_sim(
    argv: list[str], *, cwd: Path | None = None, ready_timeout_s: float = 180.0
) -> Iterator[SimProcess]:
    """Start the simulator, yield it once it is READY, always stop it (SIGTERM, then kill)."""
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=err, text=True)
        sim = SimProcess(proc, {})
        try:
            line = _read_ready(proc, ready_timeout_s)
            if not line.startswith("READY"):
                err.seek(0)
                tail = (err.read().strip().splitlines() or [line.strip() or "no output"])[-1]
                raise RuntimeError(f"the simulator did not start: {tail}")
            sim.addresses = dict(f.split("=", 1) for f in line.split()[1:])
            yield sim
        finally:
            if proc.poll() is None:
                proc.terminate()
            try:
                out, _ = proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
            err.seek(0)
            sim.stderr = err.read()
            stopped = [ln for ln in (out or "").splitlines() if ln.startswith("STOPPED ")]
            if stopped:
                sim.stopped = json.loads(stopped[-1].removeprefix("STOPPED "))


@contextlib.contextmanager
def cpu_hogs(n: int, max_s: float = 3 * 3600.0) -> Iterator[list[subprocess.Popen]]:
    """``n`` CPU-bound processes (a busy loop) while the block runs (``max_s`` at most): the
    load under which the closed loop must still hold (issue 15). Always killed on the way out."""
    # (bounded: a hog whose parent was killed without its finally ends by itself)
    code = f"import time\nend = time.monotonic() + {max_s!r}\nwhile time.monotonic() < end: pass"
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL)
        for _ in range(max(n, 0))
    ]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)


@dataclass
class DriveResult:
    """One plan driven by `mission run` against its own `mission sim`."""

    returncode: int
    stdout: str
    stderr: str
    stopped: dict  # the simulator's STOPPED summary (ground truth)


def drive_plan(
    plan: Path,
    log: Path,
    *,
    speedup: float = 25.0,
    sim_extra: tuple[str, ...] = (),
    run_extra: tuple[str, ...] = (),
    timeout_s: float = 900.0,
    cwd: Path | None = None,
) -> DriveResult:
    """Start a simulator on ``plan`` (its start pose, weeds and robot), in lockstep from time 0,
    drive the plan with `mission run` into ``log`` and stop both: bounded by ``timeout_s`` of
    wall time (the run is killed then), whatever happens."""
    argv = sim_argv(
        plan, speedup, "--exit-when-done", "--wait-for-companion", "--duration", "20000",
        *sim_extra,
    )  # fmt: skip
    with running_sim(argv, cwd=cwd) as sim:
        run = [
            sys.executable, "-m", "mission", "run", sim.addresses["mavlink"],
            "--plan", str(plan), "--can", sim.addresses["can"], "--log", str(log), *run_extra,
        ]  # fmt: skip
        try:
            done = subprocess.run(run, cwd=cwd, capture_output=True, text=True, timeout=timeout_s)
            code, out, err = done.returncode, done.stdout, done.stderr
        except subprocess.TimeoutExpired as exc:  # subprocess.run has killed it
            code, out, err = -9, str(exc.stdout or ""), f"timed out after {timeout_s:g} s"
    return DriveResult(code, out, err, sim.stopped)
