"""Trajectory measures with closed-form answers: offsets on straights and arcs, time shifts,
speed errors, heading offsets, smoothing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _synthetic import arc_chain, synthetic_plan, write_synthetic_run

from planner.geometry import distance_to_polyline
from planner.params import RobotParams
from replay.analysis import analyze
from replay.logformat import read_run_log
from replay.trajectory import (
    Track,
    ate,
    plan_pose_at,
    planned_path,
    project,
    rpe,
    rts_smooth,
    window_motion,
)

ROBOT = RobotParams()
STRAIGHT = arc_chain([("S", 40.0)])
ARCS = arc_chain([("L", math.pi * 2.0), ("R", math.pi * 2.0), ("L", math.pi)])  # R = 2 arcs
MIXED = arc_chain([("S", 15.0), ("L", math.pi * 2.0), ("S", 10.0), ("R", math.pi), ("S", 8.0)])


def test_plan_timing_follows_the_speed_profile() -> None:
    pp = planned_path(arc_chain([("S", 10.0), ("L", math.pi * 2.0)]), ROBOT)
    assert pp.length == pytest.approx(10.0 + 2 * math.pi, abs=1e-3)
    # one piece at each straight/arc join may be classed either way (docs/metrics.md)
    assert pp.duration == pytest.approx(10.0 / 0.8 + 2 * math.pi / 0.4, abs=0.1)
    q = plan_pose_at(pp, np.array([-1.0, 5.0 / 0.8, 1e6]))
    np.testing.assert_allclose(q[0], [0, 0, 0], atol=1e-12)  # waits at the start
    np.testing.assert_allclose(q[1, :2], [5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(q[2, :2], pp.poses[-1, :2])  # and at the end


@pytest.mark.parametrize("poses", [STRAIGHT, ARCS, MIXED], ids=["straight", "arcs", "mixed"])
def test_projection_is_the_exact_nearest_point_and_signed_left(poses: np.ndarray) -> None:
    pp = planned_path(poses, ROBOT)
    rng = np.random.default_rng(3)
    pts = pp.poses[rng.integers(0, len(pp.poses), 500), :2] + rng.normal(0, 0.7, (500, 2))
    proj = project(pts, pp)
    np.testing.assert_allclose(
        np.abs(proj.cross_track), distance_to_polyline(pts, pp.poses), atol=1e-12
    )
    # offset a point to the left of the path at a sample: positive cross-track
    k = np.arange(5, len(pp.poses) - 5, 37)
    yaw = pp.poses[k, 2]
    left = pp.poses[k, :2] + 0.1 * np.column_stack([-np.sin(yaw), np.cos(yaw)])
    np.testing.assert_allclose(project(left, pp).cross_track, 0.1, atol=1e-4)
    np.testing.assert_allclose(
        project(left - 0.2 * np.column_stack([-np.sin(yaw), np.cos(yaw)]), pp).cross_track,
        -0.1,
        atol=1e-4,
    )


def _run(tmp_path, poses, **kw):
    plan = synthetic_plan(poses, np.zeros((0, 2)))
    path = tmp_path / f"run{len(list(tmp_path.iterdir()))}.mcap"
    write_synthetic_run(path, plan, **kw)
    return read_run_log(path)


@pytest.mark.parametrize("poses", [STRAIGHT, ARCS, MIXED], ids=["straight", "arcs", "mixed"])
@pytest.mark.parametrize("offset", [0.10, -0.10])
@pytest.mark.parametrize("smooth", [False, True])
def test_constant_lateral_offset_reads_as_cross_track_and_ate(tmp_path, poses, offset, smooth):
    log = _run(tmp_path, poses, lateral_offset_m=offset)
    s = analyze(log, smooth=smooth).summary
    # Unsmoothed, the only error is the chord's sagitta h^2 / 8R (h = 0.05 m, R = 2 m) on arcs;
    # the smoother also rounds off the plan's instant speed steps at straight/arc joins.
    tol = 2e-4 if not smooth else 2e-3
    assert s["cross_track_rmse_m"] == pytest.approx(0.10, abs=tol)
    assert s["cross_track_mean_m"] == pytest.approx(offset, abs=tol)
    assert s["ate_rmse_m"] == pytest.approx(0.10, abs=tol)
    assert s["ate_median_m"] == pytest.approx(0.10, abs=tol)
    assert s["time_offset_s"] == pytest.approx(1000.0, abs=0.01)
    if not smooth:
        assert s["cross_track_max_m"] == pytest.approx(0.10, abs=tol)
        assert s["ate_max_m"] == pytest.approx(0.10, abs=tol)


@pytest.mark.parametrize("shift", [2.5, -1.3])
def test_time_shift_is_recovered_and_costs_no_cross_track(tmp_path, shift):
    log = _run(tmp_path, MIXED, time_shift_s=shift, clock_start_s=500.0)
    s = analyze(log, smooth=False).summary
    assert s["time_offset_s"] == pytest.approx(500.0 + shift, abs=1e-3)
    assert s["cross_track_max_m"] < 1e-6
    assert s["ate_rmse_m"] < 1e-3


def test_noise_is_reduced_by_smoothing_and_the_shift_still_found(tmp_path):
    log = _run(tmp_path, MIXED, time_shift_s=4.0, noise_m=0.03, seed=7)
    raw = analyze(log, smooth=False).summary
    smooth = analyze(log, smooth=True).summary
    assert raw["cross_track_rmse_m"] == pytest.approx(0.03, rel=0.15)  # one axis of the noise
    assert smooth["cross_track_rmse_m"] < 0.6 * raw["cross_track_rmse_m"]
    assert smooth["ate_rmse_m"] < 0.6 * raw["ate_rmse_m"]
    assert smooth["time_offset_s"] == pytest.approx(1004.0, abs=0.05)


def test_rts_smoother_matches_a_straight_line_and_a_circle_without_noise():
    t = np.arange(0, 60, 0.1)
    line = np.column_stack([0.8 * t, 0.3 * t])
    xy, v = rts_smooth(t, line)
    np.testing.assert_allclose(xy, line, atol=1e-6)
    np.testing.assert_allclose(v[5:-5], np.tile([0.8, 0.3], (len(t) - 10, 1)), atol=1e-4)
    circle = 2.0 * np.column_stack([np.cos(0.2 * t), np.sin(0.2 * t)])  # 0.4 m/s on R = 2
    xy, _ = rts_smooth(t, circle)
    err = np.abs(np.hypot(*xy.T) - 2.0)  # centripetal 0.08 m/s^2 the CV model does not know
    assert err[20:-20].max() < 1e-3 and err.max() < 3e-3


def test_rts_smoother_handles_dropouts():
    t = np.concatenate([np.arange(0, 10, 0.1), np.arange(15, 25, 0.1)])
    rng = np.random.default_rng(0)
    truth = np.column_stack([0.5 * t, np.zeros_like(t)])
    xy, _ = rts_smooth(t, truth + rng.normal(0, 0.02, truth.shape))
    assert np.sqrt(np.mean((xy - truth) ** 2)) < 0.015


def test_a_slow_vehicle_has_ate_but_no_rpe_or_cross_track():
    """Driving the path exactly but 10 % slow: only the time-aligned ATE sees it."""
    pp = planned_path(MIXED, ROBOT)
    t = np.arange(0, pp.duration / 0.9, 0.1)
    q = plan_pose_at(pp, 0.9 * t)
    track = Track(t=t, xy=q[:, :2], yaw=q[:, 2], speed=np.full(len(t), 0.72))
    proj = project(track.xy, pp, track.yaw)
    assert np.abs(proj.cross_track).max() < 1e-9
    for delta in (1.0, 10.0):
        trans, rot = rpe(track, proj, delta)
        assert len(trans) > 100 and trans.max() < 1e-6 and rot.max() < 1e-6
    err = ate(t, track.xy, pp, 0.0)
    assert err.max() > 1.0  # 10 % of the way behind, by the end


def test_rpe_of_a_bent_track():
    """A track that turns 0.1 rad more than a straight plan, at one point: RPE over 1 m sees the
    kink in the pairs spanning it, and nothing elsewhere."""
    pp = planned_path(STRAIGHT, ROBOT)
    x = np.arange(0.0, 30.0, 0.05)
    kink = x > 15.0
    xy = np.column_stack([x, np.where(kink, (x - 15.0) * np.tan(0.1), 0.0)])
    yaw = np.where(kink, 0.1, 0.0)
    track = Track(t=x / 0.8, xy=xy, yaw=yaw, speed=np.full(len(x), 0.8))
    trans, rot = rpe(track, project(xy, pp, yaw), 1.0)
    spans = (x[: len(rot)] > 14.0) & (x[: len(rot)] <= 15.0)
    assert rot[spans].max() == pytest.approx(0.1, abs=1e-9)
    assert rot[~spans].max() < 1e-9 and trans[~spans][:200].max() < 1e-9


def test_heading_is_matched_to_the_branch_being_driven_at_a_crossing(tmp_path):
    """The path crosses itself at right angles; at the crossing the nearest point is
    ambiguous, but the heading error stays that of the branch being driven."""
    loop = arc_chain([("S", 10.0), ("L", 1.5 * math.pi * 2.0), ("S", 10.0)])  # crosses at (8, 0)
    log = _run(tmp_path, loop, yaw_offset_rad=math.radians(1.0))
    s = analyze(log, smooth=False).summary
    assert s["heading_max_deg"] == pytest.approx(1.0, abs=0.05)
    assert s["rpe_1m_rot_rmse_deg"] < 0.05


def test_rpe_is_zero_for_a_parallel_offset_on_a_straight(tmp_path):
    log = _run(tmp_path, STRAIGHT, lateral_offset_m=0.1)
    s = analyze(log, smooth=False).summary
    assert s["rpe_1m_rmse_m"] < 1e-6 and s["rpe_10m_rmse_m"] < 1e-6
    assert s["rpe_1m_pairs"] > 100


def test_heading_error_of_a_crabbing_vehicle(tmp_path):
    """A vehicle whose logged yaw is 2 degrees off the path direction."""
    log = _run(tmp_path, MIXED, yaw_offset_rad=math.radians(2.0))
    s = analyze(log, smooth=False).summary
    assert s["heading_mean_deg"] == pytest.approx(2.0, abs=1e-3)
    assert s["heading_rmse_deg"] == pytest.approx(2.0, abs=1e-3)
    assert s["heading_max_deg"] == pytest.approx(2.0, abs=0.05)


def test_window_motion_ignores_gnss_noise_when_standing():
    t = np.arange(0, 20, 0.1)
    rng = np.random.default_rng(1)
    xy = rng.normal(0, 0.01, (len(t), 2))
    speed, _ = window_motion(t, xy)
    assert np.percentile(speed, 95) < 0.1
    speed, head = window_motion(t, np.column_stack([0.4 * t, 0.4 * t]))
    np.testing.assert_allclose(speed, 0.4 * math.sqrt(2), rtol=1e-9)
    np.testing.assert_allclose(head, math.pi / 4)


def _spur() -> tuple[np.ndarray, np.ndarray]:
    """East 10 m, a spur on east (3 m in, 3 m back out, yaw east throughout), 0.1 m on, then
    a right quarter turn and 5 m south: what planner/spurs.py makes."""
    step = 0.05
    lead = arc_chain([("S", 13.0)])  # the last 3 m are the spur's way in
    n = int(round(3.0 / step))
    out = lead[-2 : -n - 2 : -1].copy()  # back out to (10, 0), still facing east
    on = arc_chain([("S", 0.1), ("R", math.pi), ("S", 5.0)], start=(10.0, 0.0, 0.0))
    poses = np.vstack([lead, out, on[1:]])
    rev = np.zeros(len(poses) - 1, dtype=bool)
    rev[len(lead) - 1 : len(lead) - 1 + len(out)] = True
    return poses, rev


def test_reverse_samples_match_the_reverse_leg_and_time_at_the_reverse_speed():
    poses, rev = _spur()
    pp = planned_path(poses, ROBOT, rev)
    assert pp.backwards.sum() == rev.sum()
    dt = np.diff(pp.t)[pp.backwards]
    np.testing.assert_allclose(dt, 0.05 / ROBOT.v_curved_mps)  # reverse at the slow speed
    out = pp.poses[:-1][pp.backwards]  # on the way out: same line, same yaw as the way in
    yaw = out[:, 2]
    proj = project(out[:, :2] + [0.01, 0.0], pp, yaw, np.ones(len(out), dtype=bool))
    assert pp.backwards[proj.segment].all()  # the leg being driven, not the one beside it
    assert np.all(np.diff(proj.s) >= 0)  # progress along the plan while backing out
    proj_in = project(out[:, :2] + [0.01, 0.0], pp, yaw, np.zeros(len(out), dtype=bool))
    assert not pp.backwards[proj_in.segment].any()
    np.testing.assert_allclose(proj.cross_track, proj_in.cross_track)


@pytest.mark.parametrize("log_yaw", [True, False], ids=["heading", "course only"])
def test_analysis_of_a_spur_run_is_sensible_on_the_reverse_leg(tmp_path, log_yaw):
    poses, rev = _spur()
    plan = synthetic_plan(poses, np.zeros((0, 2)), reverse=rev)
    assert plan["path"]["reverse_runs"]
    path = tmp_path / "spur.mcap"
    write_synthetic_run(path, plan, log_yaw=log_yaw)
    s = analyze(read_run_log(path), smooth=False).summary
    assert s["cross_track_max_m"] < 0.01
    assert s["heading_max_deg"] < 1.0  # no 180° from the body facing against its travel
    assert s["ate_median_m"] < 0.07  # the plan's timing, reverse speed included
