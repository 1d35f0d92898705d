"""Angle normalisation: the one home of the project's angle-wrap functions.

Callers need three ranges, and one of them two ways; each function is the exact formula its
callers always used, so moving here changed no result by a bit. Left inline on purpose: the
exact ``math.remainder(d, 2 pi)`` of a turn between two headings (planner.optimized.corridor,
planner.behavioral.rollout) and the sweep ``np.remainder(., 2 pi)`` of planner.behavioral.turns,
whose 2 pi at round-off :func:`wrap_2pi` would turn into 0 (both would change results in the
last bit). link/sim/follower.py still spells out :func:`wrap_pi_atan2`.

================  ===========  =================================================================
function          range        used for
================  ===========  =================================================================
wrap_angle        [-pi, pi)    planner yaws (Dubins words, paths, validation, replay): vectorised,
                               always a numpy value (``np.float64`` for a scalar)
wrap_pi           (-pi, pi]    MAVLink ATTITUDE.yaw's range; a float for a scalar
wrap_2pi          [0, 2 pi)    compass headings; a float for a scalar
wrap_pi_atan2     [-pi, pi]    scalar filter states (the run-time estimator), lawnmower row
                               headings: ``atan2(sin, cos)``
================  ===========  =================================================================

Edge cases, pinned by tests/test_angles.py: ``wrap_angle(pi) == -pi`` and
``wrap_pi(-pi) == pi``; every ``k * 2 pi`` maps to ``0.0`` in the ``np.mod`` forms (``-0.0``
too, and a tiny negative angle that would round to ``2 pi`` in ``wrap_2pi``); ``wrap_pi_atan2``
keeps ``pi`` and ``-pi`` as they are, keeps the sign of ``-0.0`` and returns multiples of 2 pi
as round-off-sized values (``atan2(sin(2 pi), 1) ~ -2.4e-16``), and may differ from the
``np.mod`` forms in the last bit -- which is why the estimator keeps it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi


def float_if_scalar(v: np.ndarray):
    """A 0-d value as a Python float, anything else unchanged (the link/ helpers' return form)."""
    return float(v) if np.ndim(v) == 0 else v


def wrap_angle(x: ArrayLike) -> np.ndarray:
    """Angle in [-pi, pi): the planner's one normalisation for the yaws it returns."""
    return np.mod(np.asarray(x, dtype=float) + np.pi, TWO_PI) - np.pi


def wrap_pi(angle: ArrayLike):
    """Angle in (-pi, pi] (a float for a scalar)."""
    a = np.asarray(angle, dtype=float)
    return float_if_scalar(np.pi - np.mod(np.pi - a, TWO_PI))


def wrap_2pi(angle: ArrayLike):
    """Angle in [0, 2 pi) (a float for a scalar); round-off that lands on 2 pi becomes 0."""
    a = np.mod(np.asarray(angle, dtype=float), TWO_PI)
    return float_if_scalar(np.where(a >= TWO_PI, 0.0, a))


def wrap_pi_atan2(a: float) -> float:
    """Scalar angle in [-pi, pi] as ``atan2(sin a, cos a)``: the estimator's form, kept because
    it differs from :func:`wrap_pi` in the last bit and the filter's output must not change."""
    return math.atan2(math.sin(a), math.cos(a))
