"""Every numeric parameter has a documented range, checked where the parameters are built;
values a robot cannot have (issue 14: a 1e9 m turning radius, 1e8 orientations, a 1e6 m
headland) are exit-2 errors at once, naming the key and where it was set, not hangs."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import box

from mission.config import default_robot_toml, load_params, param_origin
from mission.errors import InputError
from planner.params import (
    MAX_ITEMS,
    BehavioralParams,
    ParamError,
    PlanParams,
    Range,
    RobotParams,
)
from planner.pipeline import run_planner
from planner.problem import make_problem, turn_room_warnings
from planner.registry import PLANNERS
from planner.types import Pose

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pasture"
DOC = ROOT / "docs" / "configuration.md"


def _sections():
    defaults = PlanParams()
    for section in dataclasses.fields(PlanParams):
        yield section.name, getattr(defaults, section.name)


def _numeric(value) -> bool:
    return not isinstance(value, bool | str)


def test_every_numeric_parameter_has_a_range_holding_its_default():
    for name, sub in _sections():
        numeric = {f.name for f in dataclasses.fields(sub) if _numeric(getattr(sub, f.name))}
        assert set(type(sub).RANGES) == numeric, name  # no key without a range, no stale one
        for key in numeric:
            value = getattr(sub, key)
            for item in value if isinstance(value, tuple) else (value,):
                assert item in type(sub).RANGES[key], (name, key, item)


def _doc_ranges() -> dict[tuple[str, str], str]:
    out, section = {}, None
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^## \[(\w+)\]", line)
        if m:
            section = m.group(1)
        m = re.match(r"^\| `(\w+)` \|[^|]*\|[^|]*\| ([^|]*) \|", line)
        if m and section:
            out[(section, m.group(1))] = m.group(2).strip()
    return out


def test_configuration_doc_states_each_range_as_the_code_checks_it():
    doc = _doc_ranges()
    for name, sub in _sections():
        for f in dataclasses.fields(sub):
            shown = doc[(name, f.name)]
            value = getattr(sub, f.name)
            if not _numeric(value):
                assert shown == "–", (name, f.name, shown)
                continue
            text = type(sub).RANGES[f.name].text()
            want = f"each in {text}, ≤ {MAX_ITEMS} entries" if isinstance(value, tuple) else text
            assert shown.startswith(want), (name, f.name, shown, want)


def test_dense_values_fit_the_ranges_of_the_keys_they_replace():
    """The optimized planner copies dense_* into curved_weight, turn_penalty_m, n_neighbours
    and or_opt_max_chain (dataclasses.replace re-checks them): a legal dense value must be legal there too."""
    ranges = type(PlanParams().optimized).RANGES
    for dense, key in [
        ("dense_curved_weight", "curved_weight"),
        ("dense_turn_penalty_m", "turn_penalty_m"),
        ("dense_n_neighbours", "n_neighbours"),
        ("dense_or_opt_max_chain", "or_opt_max_chain"),
    ]:
        a, b = ranges[dense], ranges[key]
        assert a.lo in b and a.hi in b, (dense, key)


def test_range_ends():
    closed, half_open = Range(0.0, 1.0), Range(0.0, 1.0, "(]")
    assert 0.0 in closed and 1.0 in closed and 1.0000001 not in closed
    assert 0.0 not in half_open and 1.0 in half_open
    assert half_open.text() == "(0, 1]"


@pytest.mark.parametrize(
    ("override", "ok"),
    [
        ("robot.turning_radius_m=50", True),
        ("robot.turning_radius_m=50.01", False),
        ("robot.turning_radius_m=0.25", True),
        ("robot.turning_radius_m=0.2", False),
        ("behavioral.n_orientations=361", True),
        ("behavioral.n_orientations=362", False),
        ("field.headland_margin_m=100", True),
        ("field.headland_margin_m=100.5", False),
        ("obstacles.grid_cell_m=0.000001", False),
        ("optimized.sample_step_m=0.000001", False),
        ("behavioral.turn_growth_m=0.001", False),
        ("robot.tool_width_m=40", True),  # a spot-spraying boom
        ("robot.tool_width_m=40.5", False),
        ("robot.antenna_to_tool_m=-10", True),
        ("robot.antenna_to_tool_m=-11", False),
        ("optimized.corridor_widths_m=[1,2,3,4,5,6,7,8]", True),
        ("optimized.corridor_widths_m=[1,2,3,4,5,6,7,8,9]", False),
        ("optimized.corridor_widths_m=[1.2,500]", False),
    ],
)
def test_bounds_are_inclusive_as_documented(override: str, ok: bool) -> None:
    if ok:
        load_params(None, [override])
        return
    with pytest.raises(InputError) as err:
        load_params(None, [override])
    key = override.partition("=")[0]
    assert err.value.column == key and err.value.file == "--set" and err.value.exit_code == 2


def test_a_file_value_out_of_range_names_the_file_and_line(tmp_path):
    robot = tmp_path / "robot.toml"
    robot.write_text("[robot]\ntool_width_m = 0.6\nturning_radius_m = 1e6\n", encoding="utf-8")
    with pytest.raises(InputError) as err:
        load_params(robot, ["robot.v_straight_mps=1.0"])  # an unrelated --set does not blur it
    assert (err.value.file, err.value.line) == (str(robot), 3)
    assert "robot.turning_radius_m" in str(err.value) and "[0.25, 50]" in str(err.value)
    with pytest.raises(InputError) as err:
        load_params(robot, ["robot.turning_radius_m=1e9"])  # the override is the culprit
    assert err.value.file == "--set" and "1000000000.0" in str(err.value)


def test_param_origin():
    key = "robot.turning_radius_m"
    assert param_origin(key) is None
    assert param_origin(key, None, [f"{key}=3", "robot.tool_width_m=1"]) == ("--set", None)
    lines = default_robot_toml().read_text(encoding="utf-8").splitlines()
    line = 1 + next(n for n, ln in enumerate(lines) if ln.startswith("turning_radius_m"))
    assert param_origin(key, default_robot_toml()) == (str(default_robot_toml()), line)
    assert param_origin("robot.tool_width_m", default_robot_toml(), [f"{key}=3"])[0] != "--set"


def test_a_turning_circle_the_field_barely_holds_is_a_warning_not_a_refusal():
    field = box(0.0, 0.0, 60.0, 20.0)  # largest inscribed circle: radius 10 m
    assert turn_room_warnings(field, PlanParams(robot=RobotParams(turning_radius_m=2.0))) == []
    tight = turn_room_warnings(field, PlanParams(robot=RobotParams(turning_radius_m=9.5)))
    assert len(tight) == 1 and "robot.turning_radius_m = 9.5 m" in tight[0]
    assert "fit in only 3.4 %" in tight[0] and "radius 10.00 m" in tight[0]
    none = turn_room_warnings(field, PlanParams(robot=RobotParams(turning_radius_m=10.5)))
    assert len(none) == 1 and "no circle of that radius fits" in none[0]
    # the behavioral DOTSP tail turns on max(dotsp, R): a larger dotsp radius is checked too
    dotsp = PlanParams(behavioral=BehavioralParams(dotsp_turn_radius_m=12.0))
    (w,) = turn_room_warnings(field, dotsp)
    assert w.startswith("behavioral.dotsp_turn_radius_m") and "12 m" in w
    smaller = PlanParams(
        robot=RobotParams(turning_radius_m=10.5),
        behavioral=BehavioralParams(dotsp_turn_radius_m=3.0),  # below R: R is what counts
    )
    assert [x.split(" ")[0] for x in turn_room_warnings(field, smaller)] == [
        "robot.turning_radius_m"
    ]


STRIP = box(0.0, 0.0, 100.0, 3.0)  # no circle of R = 2 m fits; a straight pass needs none
STRIP_WEEDS = [(x, 1.5) for x in range(5, 96, 10)]


@pytest.mark.parametrize("planner", sorted(PLANNERS))
def test_a_strip_narrower_than_a_turn_plans_a_valid_straight_pass(planner: str):
    xy = np.asarray(STRIP_WEEDS, dtype=float)
    params = PlanParams()
    ids = [f"w{k}" for k in range(len(xy))]
    problem = make_problem(ids, xy, None, STRIP, Pose(1.0, 1.5, 0.0), params.robot)
    out = run_planner(problem, params, planner)
    assert out.validation.ok, out.validation.summary()
    assert out.result.unreachable == [] and out.metrics.coverage == 1.0


def test_the_cli_plans_the_strip_and_warns(tmp_path: Path, capsys):
    from mission.cli import main as mission
    from mission.geo import EnuFrame, Origin

    frame = EnuFrame(Origin.parse("45.80,15.96"))
    x, y = np.asarray(STRIP.exterior.coords).T
    lat, lon, _ = frame.to_geodetic(x, y)
    ring = [[a, b] for a, b in zip(lon.tolist(), lat.tolist(), strict=True)]
    field = tmp_path / "strip.geojson"
    geometry = {"type": "Polygon", "coordinates": [ring]}
    field.write_text(json.dumps({"type": "Feature", "properties": {}, "geometry": geometry}))
    wx, wy = np.asarray(STRIP_WEEDS, dtype=float).T
    lat, lon, _ = frame.to_geodetic(wx, wy)
    survey = tmp_path / "survey.csv"
    rows = [f"w{k},{a:.10f},{b:.10f}" for k, (a, b) in enumerate(zip(lat, lon, strict=True))]
    survey.write_text("id,lat,lon\n" + "\n".join(rows) + "\n", encoding="utf-8")
    out = tmp_path / "plan.json"
    args = ["plan", str(survey), "--field", str(field), "--origin", "45.80,15.96"]
    assert mission([*args, "--start=1,1.5,0", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: robot.turning_radius_m = 2 m: no circle of that radius fits" in err
    plan = json.loads(out.read_text())
    assert plan["validation"]["ok"] and plan["metrics"]["coverage"] == 1.0
    assert any("no circle of that radius fits" in w for w in plan["warnings"])


def _plan_cli(tmp_path: Path, *extra: str, timeout: float = 300.0):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = [sys.executable, "-m", "mission", "plan", str(EXAMPLE / "survey.csv")]
    args += ["--field", str(EXAMPLE / "field.geojson"), "-o", str(tmp_path / "plan.json")]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(
        [*args, *extra], capture_output=True, text=True, timeout=timeout, env=env, cwd=tmp_path
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc, cpu_s


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("robot.turning_radius_m=1e9", "must be in [0.25, 50]"),  # was: a traceback
        ("robot.turning_radius_m=1e6", "must be in [0.25, 50]"),  # was: killed after 24 s
        ("robot.turning_radius_m=1e4", "must be in [0.25, 50]"),  # was: > 180 s
        ("behavioral.n_orientations=100000000", "must be in [1, 361]"),  # was: > 180 s
        ("field.headland_margin_m=1e6", "must be in [0, 100]"),  # was: > 180 s
        ("robot.turning_radius_m=60", "must be in [0.25, 50]"),
    ],
)
def test_issue_cases_exit_2_fast_via_the_cli(tmp_path: Path, override: str, fragment: str):
    proc, cpu_s = _plan_cli(tmp_path, "--set", override)
    key = override.partition("=")[0]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert fragment in proc.stderr and f"'{key}'" in proc.stderr and "--set" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "plan.json").exists()
    # refused before any planning: start-up and reading the inputs only (about 2 s of CPU; the
    # unchecked values planned for minutes). CPU time, not wall: a busy machine slows the
    # wall clock, not the work.
    assert cpu_s < 30.0


def test_robot_toml_comments_give_each_range():
    section = None
    seen = set()
    for line in default_robot_toml().read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\[(\w+)\]", line)
        if m:
            section = m.group(1)
        m = re.match(r"^(\w+)\s*=.*?# (.*)$", line)
        if not (m and section):
            continue
        sub = getattr(PlanParams(), section)
        value = getattr(sub, m.group(1))
        if _numeric(value):
            assert type(sub).RANGES[m.group(1)].text() in m.group(2), line
            seen.add((section, m.group(1)))
    assert seen == {(n, k) for n, sub in _sections() for k in type(sub).RANGES}


def test_a_param_error_escaping_a_command_is_exit_2_without_a_traceback(monkeypatch, capsys):
    """e.g. `mission bench --set robot.turning_radius_m=...` on a field that cannot hold it:
    run_planner raises ParamError, the CLI reports it as bad input."""
    import mission.commands.validate as validate_command
    from mission.cli import main as mission

    def refuse(args):
        raise ParamError("robot.turning_radius_m", "= 49 m: no circle of that radius fits")

    monkeypatch.setattr(validate_command, "run", refuse)
    assert mission(["validate"]) == 2
    err = capsys.readouterr().err
    assert "column 'robot.turning_radius_m'" in err and "no circle" in err


def test_a_plan_file_is_read_against_the_loosened_ranges():
    """Values main accepted (R = 0.2 m, 50 step-back retries, 9 corridor widths) still read
    from a plan; a new plan refuses them; nonsense is refused either way."""
    from mission.config import params_from_dict

    old = {
        "robot": {"turning_radius_m": 0.2, "tool_width_m": 48.0},
        "obstacles": {"step_back_retries": 50},
        "optimized": {"corridor_widths_m": [1.0 + 0.1 * k for k in range(9)]},
    }
    p = params_from_dict(old)
    assert p.robot.turning_radius_m == 0.2 and p.obstacles.step_back_retries == 50
    assert len(p.optimized.corridor_widths_m) == 9
    with pytest.raises(InputError):
        load_params(None, ["obstacles.step_back_retries=50"])
    for section, key, bad in [
        ("robot", "turning_radius_m", 0.0),  # a radius must be > 0
        ("robot", "turning_radius_m", -1.0),
        ("behavioral", "cone_half_angle_deg", 95.0),  # an angle's own limit stays
        ("robot", "steering_reserve", 0.5),
    ]:
        with pytest.raises(InputError) as err:
            params_from_dict({section: {key: bad}})
        assert err.value.column == f"{section}.{key}"
    with pytest.raises(InputError, match="finite"):
        params_from_dict({"robot": {"turning_radius_m": float("nan")}})
    # the loosening is scoped to reading the plan
    with pytest.raises(ParamError):
        RobotParams(turning_radius_m=0.2)


def test_mission_validate_reads_a_plan_written_before_the_ranges(tmp_path: Path, capsys):
    sys.path.insert(0, str(ROOT / "tests"))
    from _plans import plan_dict

    from mission.cli import main as mission
    from mission.geo import Origin

    params = PlanParams()
    xy = np.asarray(STRIP_WEEDS, dtype=float)
    ids = [f"w{k}" for k in range(len(xy))]
    problem = make_problem(ids, xy, None, STRIP, Pose(1.0, 1.5, 0.0), params.robot)
    plan = plan_dict(run_planner(problem, params, "lawnmower"), problem, params, Origin(45.8, 16.0))
    plan["robot"]["obstacles"]["step_back_retries"] = 50  # legal before the ranges
    path = tmp_path / "old.json"
    path.write_text(json.dumps(plan), encoding="utf-8")
    assert mission(["validate", "--plan", str(path)]) == 0, capsys.readouterr().err


def test_replay_reads_an_older_plans_robot_section():
    from planner.plandoc import PlanDocument  # how replay/ reads a logged plan

    plan = {
        "format": "weed-mission-plan", "version": 1, "origin": {"lat": 45.0, "lon": 7.0},
        "field": {"enu": [[0, 0], [1, 0], [1, 1]]}, "start": {"x": 0, "y": 0, "yaw": 0},
        "weeds": [], "path": {"poses": []}, "waypoints": [],
        "robot": {"robot": {"turning_radius_m": 0.2, "tool_width_m": 0.6}},
    }  # fmt: skip
    assert PlanDocument.from_dict(plan).robot.robot.turning_radius_m == 0.2


def test_the_optimized_sweep_lists_are_capped_together():
    from mission.config import params_from_dict

    assert PlanParams().optimized.sweep_plans == 12
    eight = "[0,22.5,45,67.5,90,112.5,135,157.5]"
    load_params(None, [f"optimized.corridor_angles_deg={eight}"])  # 2 x 3 x 8 = 48: the cap
    with pytest.raises(InputError) as err:  # 2 x 4 x 8 = 64
        load_params(
            None,
            [f"optimized.corridor_angles_deg={eight}", "optimized.corridor_widths_m=[1.2,1.8,2.4]"],
        )
    assert err.value.column == "optimized.corridor_widths_m" and "64 corridor sweeps" in str(
        err.value
    )
    angles = [22.5 * k for k in range(8)]
    old = {"optimized": {"corridor_angles_deg": angles, "corridor_widths_m": [1.2, 1.8, 2.4]}}
    assert params_from_dict(old).optimized.sweep_plans == 64  # an existing plan still reads
