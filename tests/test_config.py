"""mission.config: robot TOML files and --set overrides onto planner.params."""

from __future__ import annotations

import dataclasses
import re
import tomllib

import pytest

from mission.config import default_robot_toml, load_params, params_from_dict, params_to_dict
from mission.errors import InputError
from planner.params import PlanParams


def all_fields():
    defaults = PlanParams()
    for section in dataclasses.fields(PlanParams):
        sub = getattr(defaults, section.name)
        for f in dataclasses.fields(sub):
            yield section.name, f.name, getattr(sub, f.name)


def test_robot_toml_equals_code_defaults_exactly():
    params = load_params(default_robot_toml())
    assert params == PlanParams()
    for section, key, default in all_fields():
        value = getattr(getattr(params, section), key)
        assert type(value) is type(default), f"{section}.{key}"


def test_robot_toml_lists_every_field_with_a_sourced_comment():
    text = default_robot_toml().read_text(encoding="utf-8")
    doc = tomllib.loads(text)
    expected = {(s, k) for s, k, _ in all_fields()}
    listed = {(s, k) for s, table in doc.items() for k in table}
    assert listed == expected
    assignments = [ln for ln in text.splitlines() if re.match(r"^\s*\w+\s*=", ln)]
    assert len(assignments) == len(expected)
    for line in assignments:
        _, _, comment = line.partition("#")
        assert re.search(r"ch6 T1|ch7 T1|§\d|ours|Alg\. 5|fitted", comment), line


def test_no_file_gives_defaults():
    assert load_params() == PlanParams()


def changed_value(default):
    if isinstance(default, bool):
        return (not default), str(not default).lower()
    if isinstance(default, int):
        return default + 1, str(default + 1)
    if isinstance(default, float):
        # a change that stays in range: weights live in [0, 1], the margin below half the tool
        new = default / 2.0 if default < 1.0 else default + 1.25
        return new, repr(new)
    if isinstance(default, tuple):
        new = (*default, 0.5)
        return new, "[" + ", ".join(repr(v) for v in new) + "]"
    new = "ccw" if default != "ccw" else "cw"
    return new, f'"{new}"'


@pytest.mark.parametrize(("section", "key", "default"), list(all_fields()))
def test_each_override_changes_only_its_field(section, key, default):
    value, text = changed_value(default)
    params = load_params(None, [f"{section}.{key}={text}"])
    assert getattr(getattr(params, section), key) == value
    base = params_to_dict(PlanParams())
    got = params_to_dict(params)
    base[section][key] = list(value) if isinstance(value, tuple) else value
    assert got == base


def test_override_beats_file_and_int_is_accepted_for_float(tmp_path):
    robot = tmp_path / "robot.toml"
    robot.write_text("[robot]\nturning_radius_m = 2.5\nv_straight_mps = 1\n", encoding="utf-8")
    params = load_params(robot, ["robot.turning_radius_m=3"])
    assert params.robot.turning_radius_m == 3.0 and type(params.robot.turning_radius_m) is float
    assert params.robot.v_straight_mps == 1.0 and type(params.robot.v_straight_mps) is float
    assert params.robot.tool_width_m == PlanParams().robot.tool_width_m  # missing key: default
    assert params.behavioral == PlanParams().behavioral


def test_bare_word_override_for_string_field():
    assert (
        load_params(None, ["behavioral.behavior2_direction=cw"]).behavioral.behavior2_direction
        == "cw"
    )


@pytest.mark.parametrize(
    ("body", "line", "fragments"),
    [
        (
            "[robot]\ntool_width_m = 0.5\nturnig_radius_m = 2.0\n",
            3,
            ["robot.turnig_radius_m", "did you mean 'robot.turning_radius_m'"],
        ),
        ("[robto]\nturning_radius_m = 2.0\n", 1, ["[robto]", "did you mean 'robot'"]),
        ("[behavioral]\nn_orientations = 13.5\n", 2, ["behavioral.n_orientations", "integer"]),
        ("[behavioral]\nn_orientations = true\n", 2, ["integer"]),
        ('[robot]\nturning_radius_m = "2"\n', 2, ["robot.turning_radius_m", "number"]),
        ("[robot]\nturning_radius_m = nan\n", 2, ["finite"]),
        ("[behavioral]\nbehavior2_direction = 1\n", 2, ["string"]),
        ("[robot]\nturning_radius_m = \n", 2, ["invalid TOML"]),
        ("turning_radius_m = 2.0\n", 1, ["unknown section"]),
        ("[robot]\nv_curved_mps = 0.4\n[robot.extra]\nx = 1\n", 3, ["robot.extra"]),
    ],
)
def test_bad_robot_file(tmp_path, body, line, fragments):
    robot = tmp_path / "bad.toml"
    robot.write_text(body, encoding="utf-8")
    with pytest.raises(InputError) as err:
        load_params(robot)
    assert err.value.file == str(robot)
    assert err.value.line == line
    for fragment in fragments:
        assert fragment in str(err.value)


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("robot.turnig_radius_m=2", "did you mean 'robot.turning_radius_m'"),
        ("robt.turning_radius_m=2", "did you mean 'robot'"),
        ("robot.turning_radius_m", "section.key=value"),
        ("turning_radius_m=2", "section.key=value"),
        ("robot.turning_radius_m=abc", "not a TOML value"),
        ("robot.turning_radius_m=true", "must be a number"),
        ("behavioral.n_orientations=2.5", "must be an integer"),
    ],
)
def test_bad_override(override, fragment):
    with pytest.raises(InputError) as err:
        load_params(None, [override])
    assert err.value.file == "--set"
    assert fragment in str(err.value)


def test_missing_robot_file(tmp_path):
    with pytest.raises(InputError) as err:
        load_params(tmp_path / "nope.toml")
    assert "nope.toml" in str(err.value)


def test_params_dict_round_trip_and_checks():
    params = load_params(None, ["robot.turning_radius_m=3.5", "behavioral.n_orientations=9"])
    data = params_to_dict(params)
    assert set(data) == {f.name for f in dataclasses.fields(PlanParams)}
    assert params_from_dict(data) == params
    assert params_from_dict({"robot": {"turning_radius_m": 3}}).robot.turning_radius_m == 3.0
    with pytest.raises(InputError, match="robot.bogus"):
        params_from_dict({"robot": {"bogus": 1}})


def test_configuration_doc_lists_every_key_with_its_default():
    doc = (default_robot_toml().parents[1] / "docs" / "configuration.md").read_text(
        encoding="utf-8"
    )
    rows = dict(re.findall(r"^\| `(\w+)` \| `?([^|`]+?)`? \|", doc, flags=re.MULTILINE))
    for _, key, default in all_fields():
        assert key in rows, key
        shown = rows[key].strip().strip('"')
        assert shown == str(default), (key, shown, default)


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("robot.turning_radius_m=0", "robot.turning_radius_m"),
        ("robot.v_curved_mps=0", "robot.v_curved_mps"),
        ("robot.tracking_margin_m=0.3", "robot.tracking_margin_m"),
        ("behavioral.cone_half_angle_deg=95", "behavioral.cone_half_angle_deg"),
        ("behavioral.behavior2_direction='up'", "behavioral.behavior2_direction"),
        ("obstacles.grid_cell_m=-1", "obstacles.grid_cell_m"),
        ("field.headland_margin_m=-2", "field.headland_margin_m"),
        ("robot.tool_width_m=nan", "robot.tool_width_m"),
    ],
)
def test_out_of_range_values_are_input_errors_naming_the_key(override: str, key: str) -> None:
    with pytest.raises(InputError) as err:
        load_params(None, [override])
    assert key in str(err.value) and err.value.exit_code == 2
