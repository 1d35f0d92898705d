"""The link-side tools' inputs: the robot's numbers come from the caller, and a bad JSON file
is refused naming the file, line and field with exit 2 (link/jsonio.py)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from link.can import tool_sim
from link.sim import __main__ as link_sim
from link.sim.app import SimOptions, SimRobot
from mission.commands.sim import sim_robot
from planner.params import RobotParams

ROBOT = ["--turning-radius", "2", "--speed", "0.8", "--tool-width", "0.6", "--tool-length", "0.3"]
START = ["--start-lat", "45.0", "--start-lon", "7.0"]


def test_the_simulator_keeps_no_copy_of_the_robots_numbers() -> None:
    assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(SimRobot))
    with pytest.raises(TypeError):
        SimOptions()  # type: ignore[call-arg]  # the robot has to be given
    robot = RobotParams(turning_radius_m=3.0, steering_reserve=0.1)
    sim = sim_robot(robot)  # mission sim: the planner's numbers, the car's R with the reserve
    assert sim.turning_radius_m == pytest.approx(2.7)
    assert (sim.tool_width_m, sim.tool_length_m) == (robot.tool_width_m, robot.tool_length_m)
    assert sim.cruise_speed_mps == robot.v_straight_mps
    assert sim.max_speed_mps == pytest.approx(1.5 * robot.v_straight_mps)


def test_python_m_link_sim_asks_for_the_robot_numbers(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        link_sim.main(START)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--turning-radius" in err and "--tool-width" in err
    assert "robot.toml" in err and "mission sim" in err  # where the numbers come from


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ('{"weeds": [[45.0, 7.0],\n  [45.0 7.0]]}', "line 2"),
        ('{"weed": []}', "field 'weeds': missing"),
        ("[[45.0, 7.0]]", "expected an object with a 'weeds' list"),
        ('{"weeds": {"a": 1}}', "field 'weeds'"),
        ('{"weeds": [[45.0, 7.0], [45.0]]}', "field 'weeds[1]'"),
        ('{"weeds": [[45.0, "7.0"]]}', "field 'weeds[0]'"),
        ('{"weeds": [[45.0, NaN]]}', "field 'weeds[0]'"),
        ('{"weeds": [[95.0, 7.0]]}', "field 'weeds[0]': latitude"),
        ("[" * 5000, "nested too deeply"),
    ],
)
def test_python_m_link_sim_refuses_a_bad_weeds_file(tmp_path: Path, capsys, text, where) -> None:
    f = tmp_path / "weeds.json"
    f.write_text(text)
    assert link_sim.main([*START, *ROBOT, "--weeds", str(f)]) == 2
    err = capsys.readouterr().err
    assert str(f) in err and where in err


def test_python_m_link_sim_names_a_missing_weeds_file(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "none.json"
    assert link_sim.main([*START, *ROBOT, "--weeds", str(missing)]) == 2
    assert f"{missing}: cannot read it" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("doc", "where"),
    [
        ({"pose": [0.0, 0.0]}, "field 'pose'"),
        ({"pose": [0.0, 0.0, "east"]}, "field 'pose'"),
        ({"weeds": [[0.0, 0.1], [0.2, None]]}, "field 'weeds[1]'"),
        ({"weeds": 3}, "field 'weeds'"),
        ([1, 2], "expected an object"),
    ],
)
def test_tool_sim_refuses_a_bad_scenario(tmp_path: Path, capsys, doc, where) -> None:
    f = tmp_path / "scenario.json"
    f.write_text(json.dumps(doc))
    args = ["--can", "virtual:inputs", "--tool-width", "0.6", "--tool-length", "0.3"]
    assert tool_sim.main([*args, "--scenario", str(f)]) == 2  # before any bus is opened
    err = capsys.readouterr().err
    assert str(f) in err and where in err


@pytest.mark.parametrize("digits", [1, 300, 301, 310, 5000])
def test_link_json_reads_integers_as_mission_and_replay_do(tmp_path: Path, digits: int) -> None:
    """link/jsonio.py repeats replay/jsonsafe.py's rule (link/ may not import replay/): an
    integer literal is an int up to INT_DIGITS digits, a float (inf past the float range)
    beyond, alike in both."""
    from link import jsonio
    from replay import jsonsafe

    assert jsonio.INT_DIGITS == jsonsafe.INT_DIGITS
    text = f'{{"v": [{"9" * digits}, -{"9" * digits}]}}'
    f = tmp_path / "n.json"
    f.write_text(text)
    got, want = jsonio.read_json(f)["v"], jsonsafe.loads(text)["v"]
    assert got == want and [type(v) for v in got] == [type(v) for v in want]
