"""The path as its pieces (planner.pathcodec, plan version 2) and the poses export (issue 18)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mission.cli import main as mission
from mission.errors import InputError
from mission.planfile import dumps_plan, load_plan
from planner import pathcodec
from planner.plandoc import PlanDocument

DATA = Path(__file__).parent / "data"
V1_PLAN = DATA / "plan_v1_four_weeds.json"


def _path_of(planner: str, n: int = 250, case: int = 4):
    from mission.config import load_params
    from planner.datasets import thesis_problem
    from planner.pipeline import run_planner

    params = load_params(None, [])
    return run_planner(thesis_problem(n, case, params), params, planner).result.path


def _close(got: np.ndarray, want: np.ndarray) -> None:
    assert got.shape == want.shape
    assert np.hypot(*(got[:, :2] - want[:, :2]).T).max() <= pathcodec.TOL_M
    assert np.abs(np.angle(np.exp(1j * (got[:, 2] - want[:, 2])))).max() <= pathcodec.TOL_RAD


@pytest.mark.parametrize("planner", ["behavioral", "optimized", "graph", "lawnmower"])
def test_every_planners_path_is_a_few_runs_that_decode_to_its_samples(planner):
    path = _path_of(planner)
    pieces = pathcodec.encode(path.poses, path.curvature, path.reverse)
    _close(pathcodec.decode(pieces), path.poses)
    assert len(pieces) * 10 < len(path.poses)  # runs of many samples, not sample by sample
    assert set(np.unique(pieces[:, 3])) <= {0.0, 0.5, -0.5}  # R = 2 m: straight or full lock


def test_reverse_spurs_decode_with_negative_steps():
    from test_spurs import CORNER_WEED, L_SHAPE, PARAMS, _problem

    from planner.pipeline import run_planner

    path = run_planner(_problem(L_SHAPE, CORNER_WEED), PARAMS, "behavioral").result.path
    assert path.reverse is not None and path.reverse.any()
    pieces = pathcodec.encode(path.poses, path.curvature, path.reverse)
    _close(pathcodec.decode(pieces), path.poses)
    assert (pieces[:, 4] < 0).any()


def test_a_path_that_fits_no_run_is_written_sample_by_sample_exactly():
    rng = np.random.default_rng(1)
    poses = np.cumsum(rng.random((50, 3)) * 0.05, axis=0)
    poses[:, 2] = np.angle(np.exp(1j * poses[:, 2]))
    pieces = pathcodec.encode(poses, np.full(50, 0.5), None)  # claimed arcs they are not
    assert np.array_equal(pathcodec.decode(pieces), poses)  # bit for bit
    assert (pieces[:, 5] == 1).all()


def test_decoding_follows_the_documented_formula():
    """docs/plan-format.md: sample k of a run is k ds along the arc from its first sample."""
    r = 2.0
    pieces = np.array(
        [
            [1.0, 2.0, 0.0, 0.0, 0.05, 3],  # straight east from (1, 2)
            [1.15, 2.0, 0.0, 1 / r, math.pi / 2 * r / 4, 4],  # a quarter turn left, in 4 steps
            [1.15 + r, 2.0 + r, math.pi / 2, 0.0, -0.1, 2],  # backwards, facing north
        ]
    )
    got = pathcodec.decode(pieces)
    assert got.shape == (9, 3)
    assert np.allclose(got[:3], [[1.0, 2.0, 0.0], [1.05, 2.0, 0.0], [1.1, 2.0, 0.0]])
    a = np.arange(4) * math.pi / 8  # heading after each step of the turn
    turn = np.column_stack([1.15 + r * np.sin(a), 2.0 + r * (1 - np.cos(a)), a])
    assert np.allclose(got[3:7], turn, atol=1e-12)
    assert np.allclose(
        got[7:], [[1.15 + r, 2.0 + r, math.pi / 2], [1.15 + r, 1.9 + r, math.pi / 2]]
    )


def test_a_version_1_plan_file_loads_validates_and_rewrites_unchanged(tmp_path):
    raw = json.loads(V1_PLAN.read_text())
    assert raw["version"] == 1 and "poses" in raw["path"] and "pieces" not in raw["path"]
    doc = load_plan(V1_PLAN)
    assert np.array_equal(doc.path.poses, np.array(raw["path"]["poses"]))
    assert json.loads(dumps_plan(doc)) == raw  # written back as it was: version 1, poses
    assert mission(["validate", "--plan", str(V1_PLAN)]) == 0


def test_a_new_plan_writes_pieces_and_reads_back_the_same_samples(tmp_path):
    out = tmp_path / "plan.json"
    argv = ["plan", str(DATA / "survey_latlon.csv"), "--field", str(DATA / "field.geojson")]
    assert mission([*argv, "-o", str(out), "-q"]) == 0
    raw = json.loads(out.read_text())
    old = json.loads(V1_PLAN.read_text())
    assert raw["version"] == 2 and "poses" not in raw["path"]
    doc = load_plan(out)
    # the same plan as version 1 wrote, path included (to the nanometre)
    _close(doc.path.poses, np.array(old["path"]["poses"]))
    assert raw["waypoints"] == old["waypoints"] and raw["weeds"] == old["weeds"]
    assert json.loads(dumps_plan(doc)) == raw and dumps_plan(doc) == out.read_text()
    assert mission(["validate", "--plan", str(out)]) == 0


def test_a_newer_version_is_refused_naming_it(tmp_path):
    raw = json.loads(V1_PLAN.read_text())
    raw["version"] = 3
    f = tmp_path / "p.json"
    f.write_text(json.dumps(raw))
    with pytest.raises(InputError, match="unsupported plan version 3 .*reads 1 and 2"):
        load_plan(f)


@pytest.mark.parametrize(
    ("pieces", "column"),
    [
        ([[0, 0, 0, 0, 0.05, 0]], "path.pieces[0][5]"),
        ([[0, 0, 0, 0, 0.05, 2], [0, 0, 0, 0, 0.05, 1.5]], "path.pieces[1][5]"),
        ([[0, 0, 0, 0, 0.05]], "path.pieces"),
        ([[0, 0, 0, 0, "a", 2]], "path.pieces"),
        ([[0, 0, 0, 0, float("nan"), 2]], "path.pieces"),
    ],
)
def test_bad_pieces_are_refused_naming_the_field(tmp_path, pieces, column):
    raw = json.loads(V1_PLAN.read_text())
    raw["version"] = 2
    raw["path"] = {"pieces": pieces}
    f = tmp_path / "p.json"
    f.write_text(json.dumps(raw).replace("NaN", "1e999"))
    with pytest.raises(InputError) as err:
        load_plan(f)
    assert column in str(err.value) and err.value.exit_code == 2


def test_a_path_with_both_poses_and_pieces_is_refused(tmp_path):
    raw = json.loads(V1_PLAN.read_text())
    raw["path"]["pieces"] = [[0, 0, 0, 0, 0.05, 2]]
    f = tmp_path / "p.json"
    f.write_text(json.dumps(raw))
    with pytest.raises(InputError, match="both"):
        load_plan(f)


def test_export_poses_writes_every_sample_of_the_plan_frame(tmp_path):
    out = tmp_path / "path.csv"
    assert mission(["export", "--plan", str(V1_PLAN), "--format", "poses", "-o", str(out)]) == 0
    with out.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["x", "y", "yaw"]
    got = np.array(rows[1:], dtype=float)
    want = PlanDocument.from_dict(json.loads(V1_PLAN.read_text())).path.poses
    assert got.shape == want.shape
    assert np.abs(got[:, :2] - want[:, :2]).max() <= 0.5e-6 + 1e-12  # micrometres
    assert np.abs(got[:, 2] - want[:, 2]).max() <= 0.5e-9 + 1e-15
    assert np.hypot(*np.diff(got[:, :2], axis=0).T).max() <= 0.10
