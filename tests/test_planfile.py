"""plan.json writing helpers: readable layout that round-trips exactly, and strict reading."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mission.errors import InputError
from mission.planfile import dumps_plan, load_plan, write_plan


def test_dumps_round_trips_and_puts_each_pose_on_one_line() -> None:
    plan = {
        "format": "weed-mission-plan",
        "version": 1,
        "path": {"poses": [[0.0, 1.5, 0.25], [0.05, 1.5, 0.25]]},
        "weeds": [{"id": "a", "x": 1.0}],
        "empty": [],
        "names": ["x", "y"],
        "nan": float("nan"),
    }
    text = dumps_plan(plan)
    back = json.loads(text)
    assert back["path"] == plan["path"] and back["weeds"] == plan["weeds"] and back["nan"] is None
    lines = [line.strip() for line in text.splitlines()]
    assert "[0.0,1.5,0.25]," in lines  # one pose per line
    assert '{"id": "a", "x": 1.0}' in lines  # one record per line


def test_write_plan_is_atomic(tmp_path: Path, monkeypatch) -> None:
    """A failure after the new bytes were written (at the rename) keeps the old plan whole."""
    target = tmp_path / "plan.json"
    target.write_text("old")

    def fail_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr("mission.atomic.os.replace", fail_replace)
    with pytest.raises(OSError):
        write_plan(target, {"format": "weed-mission-plan", "version": 1})
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]  # no temp file left


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("{not json", "not valid JSON"),
        ('{"format": "other"}', "not a weed-mission plan"),
        ('{"format": "weed-mission-plan", "version": 9}', "version"),
        ('{"format": "weed-mission-plan", "version": 1, "origin": {}}', "robot"),
    ],
)
def test_load_plan_rejects_bad_files_naming_them(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "p.json"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        load_plan(f)
    assert needle in str(err.value) and "p.json" in str(err.value)
    assert err.value.exit_code == 2
