"""`mission sim` inputs: the true weed positions, matched to the plan's weed list by id."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mission.commands.sim import _true_weeds
from mission.errors import InputError
from mission.geo import EnuFrame, Origin


def test_truth_is_matched_by_id_and_may_differ_from_the_plan(tmp_path: Path) -> None:
    frame = EnuFrame(Origin(45.0, 7.0))
    lat, lon, _ = frame.to_geodetic([1.0, 10.0], [2.0, -3.0])
    truth = {
        "weeds": [
            {"id": "b", "lat": float(lat[1]), "lon": float(lon[1])},
            {"id": "a", "lat": float(lat[0]), "lon": float(lon[0])},
        ]
    }
    f = tmp_path / "truth.json"
    f.write_text(json.dumps(truth))
    got = _true_weeds(str(f), frame, ["a", "b", "c"])  # the plan lists a, b, c
    assert set(got) == {0, 1}  # "c" has no truth: the tool can never extract it
    assert got[0] == pytest.approx((1.0, 2.0), abs=1e-6)
    assert got[1] == pytest.approx((10.0, -3.0), abs=1e-6)
    assert list(_true_weeds(str(f), frame, None)) == [0, 1]  # no plan: file order
    with pytest.raises(InputError, match="none of the plan's weed ids"):
        _true_weeds(str(f), frame, ["x"])
    f.write_text(json.dumps({"weeds": [{"id": "a"}]}))
    with pytest.raises(InputError, match="lat and lon"):
        _true_weeds(str(f), frame, None)


def test_the_simulated_car_turns_tighter_than_the_plan_by_the_steering_reserve(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import link.sim.app
    from mission.cli import build_parser
    from mission.commands import sim

    seen = {}
    monkeypatch.setattr(link.sim.app, "serve", lambda o, *a, **k: seen.setdefault("o", o) and 0)
    robot = tmp_path / "robot.toml"
    robot.write_text("[robot]\nturning_radius_m = 3.0\nsteering_reserve = 0.1\n")
    args = build_parser().parse_args(
        [
            "sim",
            "--origin",
            "45.0,7.0",
            "--robot",
            str(robot),
            "--start-lat",
            "45.0",
            "--start-lon",
            "7.0",
        ]
    )
    sim.run(args)
    assert seen["o"].robot.turning_radius_m == pytest.approx(2.7)  # 3 m planned, 10 % reserve
