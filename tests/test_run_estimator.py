"""The tool-pose Kalman filter: converges on noisy fixes, follows turns, rejects jumps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.run.estimator import ToolEstimator, wrap_pi


def _drive(
    est: ToolEstimator,
    *,
    kappa: float,
    speed: float = 0.8,
    sigma: float = 0.02,
    seconds: float = 20.0,
    rate_hz: float = 10.0,
    seed: int = 0,
):
    """A rover on a constant-curvature arc sends fixes and headings to ``est``.

    Returns the RMS errors (after a settling second) of the filter's prediction to each fix
    time, made before the fix is given, and of the raw fixes themselves.
    """
    rng = np.random.default_rng(seed)
    x = y = yaw = 0.0
    dt = 1.0 / rate_hz
    pred_err, fix_err = [], []
    for k in range(int(seconds * rate_hz)):
        t = k * dt
        zx, zy = x + rng.normal(0, sigma), y + rng.normal(0, sigma)
        if t > 1.0:
            px, py, pyaw = est.predict_antenna(t)
            pred_err.append(math.hypot(px - x, py - y))
            fix_err.append(math.hypot(zx - x, zy - y))
            assert abs(wrap_pi(pyaw - yaw)) < math.radians(3)
        est.update_fix(t, zx, zy, sigma)
        est.update_heading(t, wrap_pi(yaw + rng.normal(0, 0.005)))
        ds = speed * dt
        if kappa == 0:
            x += ds * math.cos(yaw)
            y += ds * math.sin(yaw)
        else:
            x += (math.sin(yaw + kappa * ds) - math.sin(yaw)) / kappa
            y -= (math.cos(yaw + kappa * ds) - math.cos(yaw)) / kappa
            yaw = wrap_pi(yaw + kappa * ds)
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    return rms(pred_err), rms(fix_err)


@pytest.mark.parametrize("kappa", [0.0, 0.5])
@pytest.mark.parametrize("seed", [0, 1])
def test_prediction_to_the_next_fix_beats_the_fix_itself(kappa, seed):
    est = ToolEstimator()
    pred, raw = _drive(est, kappa=kappa, seed=seed)
    assert pred < 0.75 * raw, (pred, raw)
    assert est.speed == pytest.approx(0.8, abs=0.05)


def test_tool_centre_is_ahead_of_the_antenna_along_the_heading():
    est = ToolEstimator(antenna_to_tool_m=0.5)
    est.update_heading(0.0, math.pi / 2)
    est.update_fix(0.0, 10.0, 20.0, 0.01)
    x, y, yaw = est.predict_pose(0.0)
    assert (x, y) == pytest.approx((10.0, 20.5), abs=1e-6)
    cov = est.tool_covariance()
    assert cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(cov) >= -1e-12)


def test_a_gnss_jump_is_rejected_then_followed_if_it_persists():
    est = ToolEstimator()
    _drive(est, kappa=0.0, seconds=5.0)
    t = est.t
    before = est.predict_antenna(t)
    assert est.update_fix(t + 0.1, before[0] + 3.0, before[1], 0.02) is False
    assert est.rejected_fixes == 1
    accepted = [
        est.update_fix(t + 0.1 * (k + 2), before[0] + 3.0, before[1], 0.02)
        for k in range(est.config.max_rejects)
    ]
    assert accepted[-1] is True and est.restarts == 1
    assert est.predict_antenna(est.t)[0] == pytest.approx(before[0] + 3.0, abs=0.05)


def test_heading_wraps_across_pi():
    est = ToolEstimator()
    est.update_heading(0.0, math.pi - 0.01)
    est.update_fix(0.0, 0.0, 0.0, 0.02)
    for k in range(1, 20):
        est.update_heading(0.1 * k, -math.pi + 0.01)
    _, _, yaw = est.predict_pose(2.0)
    assert abs(wrap_pi(yaw - math.pi)) < 0.02


def test_fix_age_and_uninitialised_prediction():
    est = ToolEstimator()
    assert est.fix_age(5.0) == math.inf
    with pytest.raises(RuntimeError):
        est.predict_pose(0.0)
    est.update_fix(1.0, 0.0, 0.0, 0.02)
    assert est.fix_age(1.5) == pytest.approx(0.5)
