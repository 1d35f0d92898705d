"""The analysis against answers computed by hand, not by the code under test.

The synthetic runs of tests/_synthetic.py are driven with the same ``planned_path`` and
``plan_pose_at`` the analysis measures with, so a timing or straight/curved classification bug
there would cancel out. Here the path, its timing and every fix are written in closed form:
10 m east at v_straight, then a quarter circle of radius R to the left at v_curved, driven d to
the left of the plan (on the arc: radius R - d) and tau late.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _synthetic import ORIGIN, synthetic_plan

from geodesy import TopocentricFrame
from planner.params import RobotParams
from replay.analysis import analyze
from replay.logformat import RunLogWriter, read_run_log
from replay.trajectory import ate, plan_pose_at, planned_path

ROBOT = RobotParams()
R, L = ROBOT.turning_radius_m, 10.0
V_S, V_C = ROBOT.v_straight_mps, ROBOT.v_curved_mps
T_STRAIGHT = L / V_S  # 12.5 s
T_ARC = (math.pi / 2 * R) / V_C  # 7.85 s
H = 0.01  # plan sample spacing, m


def plan_poses() -> np.ndarray:
    """The plan's path, sampled every H metres, written out directly."""
    s = np.arange(0.0, L, H)
    straight = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    phi = np.linspace(0.0, math.pi / 2, math.ceil(math.pi / 2 * R / H) + 1)
    arc = np.column_stack([L + R * np.sin(phi), R - R * np.cos(phi), phi])
    return np.vstack([straight, arc])


def driven(u: np.ndarray, d: float) -> np.ndarray:
    """True pose (N, 3) at plan time u, driven d to the left of the path."""
    u = np.clip(u, 0.0, T_STRAIGHT + T_ARC)
    on_arc = u > T_STRAIGHT
    phi = np.where(on_arc, V_C * (u - T_STRAIGHT) / R, 0.0)
    x = np.where(on_arc, L + (R - d) * np.sin(phi), V_S * u)
    y = np.where(on_arc, R - (R - d) * np.cos(phi), d)
    return np.column_stack([x, y, phi])


def write_run(
    path, plan, *, d: float, tau: float, start: float = 100.0, rate_hz: float = 10.0
) -> None:
    frame = TopocentricFrame(*ORIGIN)
    t = start + np.arange(0.0, tau + T_STRAIGHT + T_ARC + 3.0, 1.0 / rate_hz)
    pose = driven(t - start - tau, d)
    lat, lon, alt = frame.to_geodetic(pose[:, 0], pose[:, 1])
    with RunLogWriter(path, plan=plan, clock=lambda: start) as log:
        for k in range(len(t)):
            log.fix(lat[k], lon[k], alt[k], horizontal_accuracy_m=0.01, t=t[k])
            log.telemetry(
                lat=lat[k],
                lon=lon[k],
                alt=alt[k],
                x=pose[k, 0],
                y=pose[k, 1],
                yaw=pose[k, 2],
                heading_deg=90.0 - math.degrees(pose[k, 2]),
                ground_speed_mps=0.0,
                mission_seq=0,
                mode="AUTO",
                armed=True,
                gps_fix_type=6,
                satellites=20,
                t=t[k],
            )


def test_plan_timing_is_the_closed_form_speed_profile() -> None:
    pp = planned_path(plan_poses(), ROBOT)
    assert pp.length == pytest.approx(L + math.pi / 2 * R, abs=1e-4)
    assert pp.duration == pytest.approx(T_STRAIGHT + T_ARC, abs=1e-3)
    u = np.array([0.0, 4.0, T_STRAIGHT, T_STRAIGHT + 2.0, T_STRAIGHT + T_ARC])
    np.testing.assert_allclose(plan_pose_at(pp, u), driven(u, 0.0), atol=2e-4)


@pytest.mark.parametrize("d, tau", [(0.0, 3.0), (0.05, 3.0), (-0.08, 0.7)])
def test_time_offset_cross_track_ate_distance_by_hand(tmp_path, d: float, tau: float) -> None:
    plan = synthetic_plan(plan_poses(), np.zeros((0, 2)))
    path = tmp_path / "run.mcap"
    write_run(path, plan, d=d, tau=tau)
    s = analyze(read_run_log(path), smooth=False).summary
    assert s["trajectory_source"] == "fix"
    assert s["time_offset_s"] == pytest.approx(100.0 + tau, abs=2e-3)
    # d to the left everywhere, in step with the plan: every error is exactly |d|
    assert s["cross_track_mean_m"] == pytest.approx(d, abs=1e-4)
    assert s["cross_track_max_m"] == pytest.approx(abs(d), abs=1e-4)
    assert s["ate_rmse_m"] == pytest.approx(abs(d), abs=1e-4)
    assert s["ate_max_m"] == pytest.approx(abs(d), abs=1e-3)
    assert s["heading_max_deg"] == pytest.approx(0.0, abs=0.2)
    arc_driven = math.pi / 2 * (R - d)
    assert s["distance_m"] == pytest.approx(L + arc_driven, abs=1e-3)
    assert s["straight_m"] == pytest.approx(L, abs=0.1)  # split within one 0.1 s sample
    assert s["curved_m"] == pytest.approx(arc_driven, abs=0.1)
    assert s["field_time_s"] == pytest.approx(T_STRAIGHT + T_ARC, abs=0.5)


def test_a_vehicle_too_fast_on_the_arc_has_the_ate_the_plan_timing_predicts() -> None:
    """Driving the arc at v_straight instead of v_curved: at every instant the ATE is the
    distance between where the vehicle is and where the speed profile says it should be."""
    pp = planned_path(plan_poses(), ROBOT)
    t = np.arange(0.0, T_STRAIGHT + T_ARC + 3.0, 0.1)
    u_fast = np.where(t > T_STRAIGHT, T_STRAIGHT + (t - T_STRAIGHT) * V_S / V_C, t)
    xy = driven(u_fast, 0.0)[:, :2]
    expected = np.hypot(*(xy - driven(t, 0.0)[:, :2]).T)
    assert expected.max() == pytest.approx(2 * R * math.sin(math.pi / 8), abs=0.05)  # pi/4 ahead
    np.testing.assert_allclose(ate(t, xy, pp, 0.0), expected, atol=5e-4)
