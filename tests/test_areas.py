"""Area targets (drone surveys): the sweep lattice's proof, the problem, the region check."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import Polygon

from planner.areacheck import check_regions
from planner.areas import expand_areas, lattice, lattice_cells
from planner.params import PlanParams, RobotParams
from planner.pipeline import run_planner
from planner.problem import confidence_radius, make_problem
from planner.registry import PLANNERS, get_planner
from planner.types import Pose

ROBOT = RobotParams()


def test_confidence_radius_is_the_rayleigh_quantile():
    assert confidence_radius(np.array([1.0]), 0.95)[0] == pytest.approx(2.4477, abs=1e-4)
    assert confidence_radius(np.array([0.3]), 0.99)[0] == pytest.approx(0.3 * 3.0349, abs=1e-4)
    # the level is what it says: the share of 2-D Gaussian draws inside the radius
    rng = np.random.default_rng(1)
    d = np.hypot(*rng.normal(size=(2, 200_000)))
    assert np.mean(d <= confidence_radius(np.array([1.0]), 0.95)[0]) == pytest.approx(
        0.95, abs=3e-3
    )


def test_every_point_of_a_disk_is_near_one_of_its_sweep_points():
    w, a, r_s = lattice(ROBOT)
    reach = ROBOT.tool_half_width_m - ROBOT.tracking_margin_m
    assert r_s > 0 and math.hypot(w / 2, a / 2) + r_s <= reach
    rng = np.random.default_rng(7)
    for _ in range(30):
        cx, cy = rng.uniform(-20, 20, 2)
        rho = rng.uniform(0.05, 2.0)
        cells = np.array(lattice_cells(cx, cy, rho, w, a), dtype=float)
        g = np.stack([cells[:, 1] * a, (cells[:, 0] + 0.5) * w], axis=1)
        t = rng.uniform(0, 2 * np.pi, 4000)
        r = rho * np.sqrt(rng.uniform(0, 1, 4000))
        r[:400] = rho  # the rim
        q = np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1)
        d = np.hypot(q[:, None, 0] - g[None, :, 0], q[:, None, 1] - g[None, :, 1]).min(axis=1)
        assert d.max() <= math.hypot(w / 2, a / 2) + 1e-9


FIELD = Polygon([(0, 0), (30, 0), (30, 16), (0, 16)])
START = Pose(2.0, 8.0, 0.0)


def _problem(sigma, robot=ROBOT):
    xy = np.array([[10.0, 8.0], [15.0, 5.0], [20.0, 11.0]])
    return make_problem(["a", "b", "c"], xy, np.asarray(sigma, float), FIELD, START, robot)


def test_uncertain_weeds_become_area_targets_and_small_ones_stay_points():
    p = _problem([0.02, 0.3, 5.0])
    assert p.weeds.area_mask.tolist() == [False, True, False]
    assert p.weeds.region[1] == pytest.approx(0.3 * math.sqrt(-2 * math.log(0.01)))
    assert [(u.weed_id, u.reason) for u in p.unreachable] == [("c", "uncertainty")]
    off = _problem([0.02, 0.3, 5.0], replace(ROBOT, area_confidence=0.0))
    assert off.weeds.region is None
    assert [u.weed_id for u in off.unreachable] == ["b", "c"]
    rtk = _problem([0.02, 0.02, 0.0])
    assert rtk.weeds.region is None and expand_areas(rtk, ROBOT) is None


@pytest.mark.parametrize("name", list(PLANNERS))
def test_a_planner_called_directly_refuses_area_targets_clearly(name):
    """A planner plans point weeds; an area target reaches it only expanded into sweep points
    (run_planner), so a direct call says what to do instead of failing on a negative r_i."""
    with pytest.raises(ValueError, match=r"area targets \(b\).*run_planner.*area_confidence"):
        get_planner(name)(_problem([0.02, 0.3, 0.02]), PlanParams())
    out = run_planner(_problem([0.02, 0.3, 0.02]), PlanParams(), name)  # through the pipeline
    assert out.validation is not None and out.validation.ok


def test_region_check_needs_every_pass_and_the_camera():
    p = _problem([0.02, 0.3, 0.02])
    rho = float(p.weeds.region[1])
    w, _, _ = lattice(ROBOT)

    def passes(offsets, yaw=0.0):
        x = np.arange(12.0, 18.0, 0.05)
        return np.vstack(
            [
                np.stack([x, np.full_like(x, 5.0 + dy), np.full_like(x, yaw)], axis=1)
                for dy in offsets
            ]
        )

    reach = ROBOT.tool_half_width_m - ROBOT.tracking_margin_m
    n = math.ceil(2 * rho / (2 * reach))
    full = [-rho + reach * (2 * k + 1) for k in range(n)]
    assert check_regions(passes(full), p.weeds, ROBOT).swept.all()
    gap = check_regions(passes(full[:-1]), p.weeds, ROBOT)
    assert not gap.swept[0] and gap.tool_missed[0] > 0 and gap.camera_missed[0] == 0
    # the camera looks 5 m behind: the passes end before it reaches the region's front
    blind = check_regions(passes(full), p.weeds, replace(ROBOT, camera_offset_m=-5.0))
    assert blind.tool_missed[0] == 0 and blind.camera_missed[0] > 0


@pytest.mark.parametrize("planner", ["behavioral", "optimized", "graph", "lawnmower"])
def test_every_planner_sweeps_the_regions(planner):
    p = _problem([0.02, 0.3, 0.25])
    out = run_planner(p, PlanParams(), planner)
    assert out.validation.ok, out.validation.summary()
    assert out.metrics.coverage == 1.0
    areas = out.result.trace["areas"]
    assert areas["weeds"] == 2 and areas["sweep_points"] > 0
    assert areas["extra_length_m"] > 0 and areas["passes"] >= 2
    # the planner planned the point weed; the regions were swept by the rows after it
    assert {m for mem in out.result.targets.members for m in mem} == {0}
    # the validator is the judge: the same path without its sweeps fails it
    from planner.validate import validate

    bare = validate(replace(out.result.path, poses=out.result.path.poses[:5]), p, PlanParams(), [])
    assert "unswept" in bare.counts()


def test_the_executed_legs_must_sweep_the_regions_too():
    from planner.legs import validate_legs

    p = _problem([0.02, 0.3, 0.02])
    rho = float(p.weeds.region[1])
    reach = ROBOT.tool_half_width_m - ROBOT.tracking_margin_m
    n = math.ceil(2 * rho / (2 * reach))
    ys = [5.0 - rho + reach * (2 * k + 1) for k in range(n)]

    def legs(rows):
        pts = []
        for k, y in enumerate(rows):  # one straight leg per row, alternating direction
            xs = (12.0, 18.0) if k % 2 == 0 else (18.0, 12.0)
            pts += [(xs[0], y), (xs[1], y)]
        xy = np.array(pts)
        return validate_legs(xy, np.zeros(len(xy) - 1, bool), p, PlanParams(), [])

    assert "leg_unswept" not in {x.kind for x in legs(ys).violations}
    short = legs(ys[:-1])
    assert [x.index for x in short.violations if x.kind == "leg_unswept"] == [1]


def test_obstacles_leave_area_targets_to_their_sweep_points():
    """The obstacle reachability step skips area targets (their r_i <= 0 listed every drone
    fix "outside_field" once obstacles were given): one beside an obstacle is swept, one
    whose whole disk lies in the grown obstacle is listed unreachable by its sweep points."""
    from shapely.geometry import box

    from planner.obstacles.cspace import mark_unreachable

    params = PlanParams()
    xy = np.array([[10.0, 8.0], [15.0, 5.0], [22.0, 8.0]])
    obstacle = box(20.0, 6.0, 24.0, 10.0)  # b's disk is clear of it, c's inside it
    sigma = np.array([0.02, 0.3, 0.3])
    p = make_problem(["a", "b", "c"], xy, sigma, FIELD, START, ROBOT, obstacle)
    assert p.weeds.area_mask.tolist() == [False, True, True]
    marked = mark_unreachable(p, params)
    assert marked.unreachable == ()
    out = run_planner(marked, params, "behavioral")
    assert out.validation.ok, out.validation.summary()
    assert out.metrics.coverage == 1.0
    assert [u.weed_id for u in out.result.unreachable] == ["c"]


def test_a_fleet_lists_area_targets_unreachable_instead_of_failing():
    """A fleet's strips split point weeds; its area targets are listed unreachable with the
    point-weed reason (r_i <= 0), never planned by a planner that would refuse them."""
    from planner.fleet.plan import areas_unplanned

    p = _problem([0.02, 0.3, 0.02])
    out = areas_unplanned(p)
    assert [(u.weed_id, u.reason) for u in out.unreachable] == [("b", "uncertainty")]
    assert "fleet" in out.unreachable[0].detail
    assert areas_unplanned(out) is out  # nothing left to list
