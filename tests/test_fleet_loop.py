"""A fleet of two driven end to end: `mission plan --robots 2`, `mission sim --robots 2` and
one `mission run` per robot, each on its own links and log (issue 19).

Like tests/test_run_loop.py: every process is a subprocess on loopback, bounded in wall time
and stopped at the end; the truth (what each simulated tool extracted, how close the rovers
came) comes from the simulator, the removal from each run's log through `mission analyze`.
"""

from __future__ import annotations

import json
import signal
import subprocess

import numpy as np
import pytest

from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from tests.test_run_loop import PY, RUN_WALL_S, Proc, run_argv

pytestmark = pytest.mark.slow


def _survey(tmp_path):
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    pts = [(x, y) for y in (0.0, 3.0) for x in np.arange(2.0, 35.0, 4.0)]
    lines = ["id,lat,lon,sigma"]
    for i, (x, y) in enumerate(pts):
        lat, lon, _ = frame.to_geodetic(x, y)
        lines.append(f"F{i},{lat:.9f},{lon:.9f},0.02")
    path = tmp_path / "survey.csv"
    path.write_text("\n".join(lines) + "\n")
    return path, len(pts)


def test_two_robots_share_the_field_and_keep_apart(tmp_path):
    survey, n = _survey(tmp_path)
    out = tmp_path / "fleet"
    argv = ["plan", str(survey), "--planner", "graph", "--robots", "2", "--out-dir", str(out)]
    assert mission([*argv, "-q"]) == 0
    sim = Proc(
        [PY, "-m", "mission", "sim", "--robots", "2", "--fleet", str(out), "--mavlink",
         "udpin:127.0.0.1:0", "--can", "slcan-server:127.0.0.1:0", "--speedup", "20",
         "--wait-for-companion", "--exit-when-done", "--duration", "3000"]
    )  # fmt: skip
    runs: list[Proc] = []
    try:
        # all READY lines come in one write, once every rover listens
        ready = [sim.readline(90.0)]
        ready.append(sim.p.stdout.readline() if ready[0] else "")
        assert all(r.startswith("READY robot=") for r in ready), (ready, sim.stop())
        fields = [dict(f.split("=", 1) for f in r.split()[1:]) for r in ready]
        assert [f["sysid"] for f in fields] == ["1", "2"]
        assert fields[0]["mavlink"] != fields[1]["mavlink"] and fields[0]["can"] != fields[1]["can"]
        for k, f in enumerate(fields, start=1):
            log = tmp_path / f"run-{k}.mcap"
            runs.append(Proc(run_argv(f["mavlink"], f["can"], out / f"robot-{k}.json", log)))
        codes = [r.wait(RUN_WALL_S) for r in runs]
        sim.wait(60)
    finally:
        for r in runs:
            r.stop()
        sim.stop(signal.SIGTERM)
    assert codes == [0, 0], [r.err[-2000:] for r in runs]
    stopped = {
        ln.split(" ", 2)[1]: json.loads(ln.split(" ", 2)[2])
        for ln in sim.out.splitlines()
        if ln.startswith("STOPPED robot=")
    }
    assert sorted(stopped) == ["robot=1", "robot=2"]
    truth = [stopped["robot=1"], stopped["robot=2"]]
    assert all(t["reason"] == "mission complete" for t in truth)
    fleet = json.loads(next(ln for ln in sim.out.splitlines() if ln.startswith("FLEET "))[6:])
    approach = fleet["closest_approach"]
    assert approach["ok"] and approach["closest"]["distance_m"] >= approach["separation_m"] == 3.0

    # the field's result: each robot's log analysed, the outcomes summed
    planned = extracted = 0
    for k in (1, 2):
        a = subprocess.run(
            [PY, "-m", "mission", "analyze", str(tmp_path / f"run-{k}.mcap"), "--json"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert a.returncode == 0, a.stderr
        res = json.loads(a.stdout)
        res = res[0] if isinstance(res, list) else res
        assert res["weeds_extracted"] == len(truth[k - 1]["tool"]["extracted_weeds"])
        planned += res["weeds_planned"]
        extracted += res["weeds_extracted"]
    assert planned == n
    assert extracted >= n - 1  # RTK noise may cost one
    # the same in one call over both logs: the mission's result, weeds matched by id
    a = subprocess.run(
        [PY, "-m", "mission", "analyze", *(str(tmp_path / f"run-{k}.mcap") for k in (1, 2))]
        + ["--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert a.returncode == 0, a.stderr
    whole = json.loads(a.stdout)["mission"]
    assert whole["weeds_planned"] == planned and whole["weeds_extracted"] == extracted
    assert whole["weeds_extracted_twice"] == 0 and whole["triggers_after_extracted"] == 0
