"""Price of shortest Dubins joins, lean and vectorised: what the search evaluates millions of.

:func:`planner.dubins.shortest` returns full solutions (words and segments, with careful
round-off handling) for building paths; the search only needs, per pair, the length of the
shortest word, how much of it is arc, and how many of its arcs are sharp. This computes
exactly that. It picks the word by length, like ``dubins.shortest``, so the price is that of
the path that will be built; near-ties may pick another word of equal length, which changes
nothing that matters here.

The search prices tens of millions of joins on a large survey. Two things make it cheaper,
both without changing a single value:

* the angles of large arrays are reduced by ``x - 2 pi floor(x / 2 pi)``, not ``np.mod``
  (10x faster per element; small arrays keep ``np.mod``, fewer calls). The same value:
  both subtract the same multiple of the same float 2 pi once, except where the floor of
  the rounded quotient is off by one, within an ulp of a full turn, which the snap turns
  into zero either way;
* with no curved weight and no turn penalty (dense surveys: the cost is the length) only
  the length is kept, with no arc or sharp-arc bookkeeping.
"""

from __future__ import annotations

import numpy as np

_TWO_PI = 2.0 * np.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_SNAP = 1e-9  # rad: an arc this close to a full turn is a round-off zero turn
_FLOOR_MIN = 512  # arrays at least this large are reduced by floor, smaller ones by np.mod


def _m(x: np.ndarray) -> np.ndarray:
    """x mod 2 pi in [-_SNAP, 2 pi - _SNAP): a round-off "full turn" comes out as ~0."""
    if x.size < _FLOOR_MIN:  # three numpy calls beat six on small arrays (call overhead)
        return np.mod(x + _SNAP, _TWO_PI) - _SNAP
    y = x + _SNAP
    k = np.floor(y * _INV_TWO_PI)
    k *= _TWO_PI
    y -= k
    y -= _SNAP
    return y


def dubins_price(
    q0: np.ndarray,
    q1: np.ndarray,
    radius: float,
    curved_weight: float,
    turn_penalty: float,
    turn_min_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(cost, length) of the shortest Dubins join of each pair (broadcast over leading axes).

    cost = length + curved_weight * arc length + turn_penalty * (arcs turning >= turn_min).
    """
    if curved_weight == 0.0 and turn_penalty == 0.0:
        length = _length(q0, q1, radius)
        return length, length
    return _price_full(q0, q1, radius, curved_weight, turn_penalty, turn_min_rad)


def _length(q0: np.ndarray, q1: np.ndarray, radius: float) -> np.ndarray:
    """Length of the shortest Dubins join of each pair: the words of :func:`_price_full`
    with only their lengths kept (no arc or sharp-arc bookkeeping)."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    dx = q1[..., 0] - q0[..., 0]
    dy = q1[..., 1] - q0[..., 1]
    d = np.hypot(dx, dy) / radius
    phi = np.arctan2(dy, dx)
    a = _m(q0[..., 2] - phi)
    b = _m(q1[..., 2] - phi)
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
    best = np.full(d.shape, np.inf)

    def keep(t: np.ndarray, p: np.ndarray, q: np.ndarray) -> None:
        t += p
        t += q
        np.minimum(best, t, out=best)

    vx, vy = d + sa - sb, cb - ca  # LSL
    p = np.hypot(vx, vy)
    th = np.where(p < 1e-9, b, np.arctan2(vy, vx))
    keep(_m(th - a), p, _m(b - th))
    vx, vy = d - sa + sb, ca - cb  # RSR
    p = np.hypot(vx, vy)
    th = np.where(p < 1e-9, b, np.arctan2(vy, vx))
    keep(_m(a - th), p, _m(th - b))
    vx, vy = d + sa + sb, -ca - cb  # LSR
    c2 = vx * vx + vy * vy
    p = np.sqrt(np.maximum(c2 - 4.0, 0.0))
    th = np.arctan2(vy, vx) - np.arctan2(-2.0, p)
    keep(np.where(c2 >= 4.0, _m(th - a), np.inf), p, _m(th - b))
    vx, vy = d - sa - sb, ca + cb  # RSL
    c2 = vx * vx + vy * vy
    p = np.sqrt(np.maximum(c2 - 4.0, 0.0))
    th = np.arctan2(vy, vx) - np.arctan2(2.0, p)
    keep(np.where(c2 >= 4.0, _m(a - th), np.inf), p, _m(b - th))
    if np.any(d < 4.0 + 2.0):  # RLR / LRL: only close pairs can use them
        vx, vy = d - sa + sb, ca - cb
        c2 = vx * vx + vy * vy
        p = _m(_TWO_PI - np.arccos(np.clip(1.0 - c2 / 8.0, -1.0, 1.0)))
        t = _m(a - np.arctan2(vy, vx) + p / 2.0)
        q = _m(a - b - t + p)
        keep(np.where(c2 <= 16.0, t, np.inf), p, q)
        vx, vy = d + sa - sb, cb - ca
        c2 = vx * vx + vy * vy
        p = _m(_TWO_PI - np.arccos(np.clip(1.0 - c2 / 8.0, -1.0, 1.0)))
        t = _m(np.arctan2(vy, vx) - a + p / 2.0)
        q = _m(b - a - t + p)
        keep(np.where(c2 <= 16.0, t, np.inf), p, q)
    return best * radius


def _price_full(
    q0: np.ndarray,
    q1: np.ndarray,
    radius: float,
    curved_weight: float,
    turn_penalty: float,
    turn_min_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(cost, length) with arc length and sharp arcs tracked word by word (energy surveys;
    the stacked form's gathers cost more than they save here)."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    dx = q1[..., 0] - q0[..., 0]
    dy = q1[..., 1] - q0[..., 1]
    d = np.hypot(dx, dy) / radius
    phi = np.arctan2(dy, dx)
    a = _m(q0[..., 2] - phi)
    b = _m(q1[..., 2] - phi)
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)

    best_len = np.full(d.shape, np.inf)
    best_arc = np.zeros(d.shape)
    best_sharp = np.zeros(d.shape)

    def keep(t: np.ndarray, p: np.ndarray, q: np.ndarray, middle_is_arc: bool) -> None:
        length = t + p + q
        better = length < best_len
        arc = length if middle_is_arc else t + q
        sharp = (t >= turn_min_rad).astype(float) + (q >= turn_min_rad)
        if middle_is_arc:
            sharp = sharp + (p >= turn_min_rad)
        np.copyto(best_len, length, where=better)
        np.copyto(best_arc, arc, where=better)
        np.copyto(best_sharp, sharp, where=better)

    # LSL / RSR: outer tangents, always feasible
    # (coincident circles: the tangent direction is undefined, the word is one arc b - a)
    vx, vy = d + sa - sb, cb - ca
    p = np.hypot(vx, vy)
    th = np.where(p < 1e-9, b, np.arctan2(vy, vx))
    keep(_m(th - a), p, _m(b - th), False)
    vx, vy = d - sa + sb, ca - cb
    p = np.hypot(vx, vy)
    th = np.where(p < 1e-9, b, np.arctan2(vy, vx))
    keep(_m(a - th), p, _m(th - b), False)
    # LSR / RSL: inner tangents, need centre distance >= 2
    vx, vy = d + sa + sb, -ca - cb
    c2 = vx * vx + vy * vy
    p = np.sqrt(np.maximum(c2 - 4.0, 0.0))
    th = np.arctan2(vy, vx) - np.arctan2(-2.0, p)
    t = np.where(c2 >= 4.0, _m(th - a), np.inf)
    keep(t, p, _m(th - b), False)
    vx, vy = d - sa - sb, ca + cb
    c2 = vx * vx + vy * vy
    p = np.sqrt(np.maximum(c2 - 4.0, 0.0))
    th = np.arctan2(vy, vx) - np.arctan2(2.0, p)
    t = np.where(c2 >= 4.0, _m(a - th), np.inf)
    keep(t, p, _m(b - th), False)
    # RLR / LRL: only close pairs (centre distance <= 4) can use them
    near = d < 4.0 + 2.0
    if near.any():
        vx, vy = d - sa + sb, ca - cb
        c2 = vx * vx + vy * vy
        p = _m(_TWO_PI - np.arccos(np.clip(1.0 - c2 / 8.0, -1.0, 1.0)))
        t = _m(a - np.arctan2(vy, vx) + p / 2.0)
        q = _m(a - b - t + p)
        keep(np.where(c2 <= 16.0, t, np.inf), p, q, True)
        vx, vy = d + sa - sb, cb - ca
        c2 = vx * vx + vy * vy
        p = _m(_TWO_PI - np.arccos(np.clip(1.0 - c2 / 8.0, -1.0, 1.0)))
        t = _m(np.arctan2(vy, vx) - a + p / 2.0)
        q = _m(b - a - t + p)
        keep(np.where(c2 <= 16.0, t, np.inf), p, q, True)

    length = best_len * radius
    cost = length + curved_weight * best_arc * radius + turn_penalty * best_sharp
    return cost, length
