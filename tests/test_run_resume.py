"""Interrupted missions against `mission sim`: Ctrl-C or kill -9, then `mission run --resume`;
and a tool that misses weeds at random, finished by a revisit pass.

Each test starts `mission sim` and `mission run` as subprocesses on loopback (the helpers of
tests/test_run_loop.py: lockstep, bounded, every process stopped) with a small plan. The
second run continues on the same simulator, so the rover stands where the first one left it,
armed in HOLD after Ctrl-C (or still driving after kill -9, until the GCS failsafe holds it).
What the tool really extracted is the simulator's STOPPED summary; the chain result is
`mission analyze` over both logs.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from test_run_loop import (
    PY,
    ROOT,
    RUN_WALL_S,
    Proc,
    _make_plan,
    drive_to_end,
    run_argv,
    simulator,
    truth,
)

from replay.logformat import read_run_log

pytestmark = pytest.mark.slow


def _first_triggers(log: Path) -> int:
    """Weeds triggered so far in a log being written (0 while it cannot be read yet)."""
    try:
        rl = read_run_log(log)
    except Exception:  # noqa: BLE001 - not written yet, or cut in the middle of a chunk
        return 0
    return int((rl.triggers["attempt"] == 1).sum()) if len(rl.triggers) else 0


def _step_until_triggers(sim: Proc, log: Path, n: int, timeout: float) -> bool:
    """Let the simulator run in short wall slices (SIGCONT ... SIGSTOP) until the run's log
    holds ``n`` first triggers; True with the simulator stopped there, False on timeout.

    Each count is read while the simulator stands: in lockstep the run's clock stands with
    it (mission/run/clock.py, ``hold``), so however slowly this test reads on a busy
    machine, the run cannot drive on past the count before the test acts. The stop lasts
    longer than the log's flush interval (0.5 s), so what was done is on disk when read; the
    simulator's clock slips instead of catching up after a stop (link/sim/clock.py)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        os.kill(sim.p.pid, signal.SIGCONT)
        time.sleep(0.4)
        os.kill(sim.p.pid, signal.SIGSTOP)
        settle = time.monotonic() + 0.8
        while time.monotonic() < settle:
            if _first_triggers(log) >= n:
                return True
            time.sleep(0.1)
    os.kill(sim.p.pid, signal.SIGCONT)
    return False


def _chain(*logs: Path, report: Path | None = None) -> dict:
    extra = ["--report", str(report)] if report is not None else []
    out = subprocess.run(
        [PY, "-m", "mission", "analyze", *map(str, logs), "--json", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    return doc["mission"]


def _interrupt_and_resume(tmp_path: Path, sig: int) -> tuple[dict, dict, Proc, Proc]:
    """Drive about 40 % of the plan, stop `mission run` with ``sig``, resume to the end."""
    plan = _make_plan(tmp_path, n=10)
    log1, log2 = tmp_path / "run-1.mcap", tmp_path / "run-2.mcap"
    # The test decides where to stop with the simulator stopped (_step_until_triggers): at a
    # free-running 20 x (or 5 x) its own lag on a loaded machine once let the run finish.
    with simulator(plan, speedup=5) as (sim, mav, can):
        first = Proc(run_argv(mav, can, plan, log1))
        try:
            stepped = _step_until_triggers(sim, log1, 4, RUN_WALL_S)
            ended = first.p.poll()  # (the simulator stands: the run cannot end meanwhile)
            if sig == signal.SIGKILL:
                first.p.kill()
                first.p.wait(10)
        finally:
            os.kill(sim.p.pid, signal.SIGCONT)
            code1 = first.stop(sig)  # Ctrl-C now (kill -9: already dead, no signal)
        assert stepped, (first.out[-2000:], first.err[-3000:])
        assert ended is None, ("the run ended before it was stopped", first.err[-3000:])
        refusals = 0
        end = time.monotonic() + 120.0
        while True:
            second = Proc(run_argv(mav, can, plan, log2, "--resume", str(log1), "--json"))
            code2 = second.wait(RUN_WALL_S)
            # After kill -9 the rover drives on in AUTO until the simulator's GCS failsafe
            # holds it (docs/run.md): until then a resume is refused, and logs nothing. The
            # failsafe needs a few vehicle seconds without any ground station's HEARTBEAT, and
            # the simulator waits 10 wall seconds for a lockstep peer before it runs free: so
            # leave it alone for 12 s after a refusal.
            if code2 != 1 or "armed (AUTO)" not in second.err or time.monotonic() > end:
                break
            assert not log2.exists()
            refusals += 1
            time.sleep(12.0)
    if sig == signal.SIGKILL:
        assert refusals >= 1  # the killed run left it driving: refused, not taken over
    else:
        assert refusals == 0
    assert code1 == (130 if sig == signal.SIGINT else -signal.SIGKILL), first.err
    assert code2 == 0, second.err
    assert "resuming" in second.err
    return truth(sim), json.loads(second.out), first, second


def test_ctrl_c_at_40_percent_then_resume_finishes_the_field(tmp_path):
    t, summary, first, second = _interrupt_and_resume(tmp_path, signal.SIGINT)
    log1, log2 = tmp_path / "run-1.mcap", tmp_path / "run-2.mcap"
    rl1, rl2 = read_run_log(log1), read_run_log(log2)
    assert not rl1.warnings  # Ctrl-C closed the first log cleanly
    done1 = set(rl1.tool_status["weed_id"][rl1.tool_status["result"] == "extracted"].tolist())
    assert 3 <= len(done1) <= 8  # stopped part-way
    # The interrupted run left the vehicle armed in HOLD: the second run took it over.
    assert "taking over" in second.err
    assert any("took over the vehicle" in e.text for e in rl2.events)
    # The new log names the log it continues, and plans only the rest.
    assert json.loads(rl2.metadata["continues"]) == [str(log1)]
    assert rl2.passes["kind"][0] == "resume" and rl2.passes["continues"][0] == (str(log1),)
    assert set(rl2.passes["weeds"][0]).isdisjoint(done1)
    listed = {u["id"] for u in rl2.plan["unreachable"] if u["reason"] == "extracted"}
    assert listed == done1
    assert summary["continues"] == [str(log1)]
    # No weed extracted in the first run was triggered in the second.
    assert done1.isdisjoint(set(rl2.triggers["weed_id"].tolist()))

    m = _chain(log1, log2, report=tmp_path / "report")
    md = (tmp_path / "report" / "report.md").read_text(encoding="utf-8")
    assert "## Mission" in md and (tmp_path / "report" / "mission-passes.png").exists()
    assert m["weeds_planned"] == 10
    assert m["removal_rate"] >= 0.995, m
    assert m["triggers_after_extracted"] == 0
    # (the simulated tool drops the triggers of a companion gone for good: none is fired
    # by the next run's arming, link/can/tool_sim.py ABANDON_AFTER_S)
    assert m["weeds_extracted_twice"] == 0, m
    assert [r["weeds_extracted"] for r in m["runs"]] == [len(done1), 10 - len(done1)]
    # what the chain reports is what the simulated tool did (a weed the tool was working on
    # at Ctrl-C may have been extracted without its answer logged: the resumed run plans it
    # again, so distinct weeds are compared)
    assert len(t["tool"]["extracted_weeds"]) == m["weeds_extracted"]


def test_kill_9_then_resume_from_the_cut_log(tmp_path):
    t, summary, first, second = _interrupt_and_resume(tmp_path, signal.SIGKILL)
    log1, log2 = tmp_path / "run-1.mcap", tmp_path / "run-2.mcap"
    rl1 = read_run_log(log1)
    assert rl1.warnings and not rl1.complete  # cut: no footer
    m = _chain(log1, log2)
    assert m["removal_rate"] >= 0.995, m
    assert m["triggers_after_extracted"] == 0
    assert m["weeds_extracted_twice"] == 0, m
    assert m["runs"][0]["log_complete"] is False
    # (the GCS failsafe held the rover once the killed run's heartbeat stopped, or it was
    # still driving: either way the second run only starts once it stands in HOLD)
    assert len(t["tool"]["extracted_weeds"]) == m["weeds_extracted"]


def test_random_tool_misses_are_finished_by_one_revisit_pass(tmp_path):
    plan = _make_plan(tmp_path, n=20, spacing=1.6)
    log = tmp_path / "run.mcap"
    # 10 % random misses; with seed 2 the tool's own generator misses 4 of its first 20
    # extractions and none of the next 10 (link/can/tool_sim.py: one draw per weed the tool
    # had under it), and lockstep makes the run repeat: the revisit pass must get all four.
    code, run, sim = drive_to_end(
        plan, log, "--tool-miss-fraction", "0.1", "--seed", "2", run_extra=("--json",)
    )
    assert code == 0, run.err
    t = truth(sim)
    assert t["tool"]["random_misses"] >= 1  # the tool did miss weeds it had under it
    summary = json.loads(run.out)
    kinds = [p["kind"] for p in summary["passes"]]
    assert kinds == ["plan", "revisit"]
    rl = read_run_log(log)
    assert list(rl.passes["pass"]) == [1, 2]
    m = _chain(log)
    before, after = m["passes"][0]["removal_after"], m["passes"][1]["removal_after"]
    assert before < 1.0 and after >= 0.99, m
    assert m["triggers_after_extracted"] == 0 and m["weeds_extracted_twice"] == 0
    # the revisit pass triggered only weeds the first pass did not get
    t2 = rl.passes.t[1]
    first = rl.triggers["attempt"] == 1
    ext = rl.tool_status["result"] == "extracted"
    got = set(rl.tool_status["weed_id"][ext & (rl.tool_status.t < t2)].tolist())
    again = set(rl.triggers["weed_id"][first & (rl.triggers.t >= t2)].tolist())
    assert again and again.isdisjoint(got)
    assert np.all(np.diff(rl.passes.t) > 0)
