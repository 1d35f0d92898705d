"""Mission execution and steering, the way an ArduPilot Rover drives a waypoint mission.

Mission logic (ArduPilot's AP_Mission): seq 0 is home and is never driven; NAV commands
(MAV_CMD < 95, here NAV_WAYPOINT and other positional NAV commands) are driven one at a time;
DO commands are run when the NAV command before them becomes active (so a DO_CHANGE_SPEED
between waypoints j-1 and j takes effect while the rover drives *to* j-1), and DO commands
before the first NAV command run at start. MISSION_CURRENT is the active NAV command.
DO_SET_REVERSE (param1 1 / 0) makes the rover drive backwards / forwards to the next waypoint
(Rover's AUTO mode): a waypoint after which the direction changes is a stop (a cusp), reached
like the last one, and steering in reverse is the same pure pursuit with the heading turned
round.

A waypoint is reached (MISSION_ITEM_REACHED) when the rover is within ``wp_radius_m`` of it or has
crossed its finish line; the last one only at its finish line (the rover brakes to stop on it, as
ArduPilot's S-curve navigation ends on the destination). ArduPilot's finish line is perpendicular
to the leg at the waypoint; here it is the bisector of the corner the waypoint makes (perpendicular
to the leg for the last waypoint and, to within the corner angle, for the dense waypoints of an
arc), so a corner cut by the turning radius still counts, as ArduPilot's "fast waypoints" do. Each
waypoint is reached in turn, none skipped: one reach per update, and a leg starts only once the
previous waypoint is reached.

Steering is pure pursuit (the L1 family): the carrot is ``lookahead`` metres along the
remaining polyline (the current leg, then the next waypoints) from the rover's projection
onto it, and the commanded curvature is 2 sin(alpha) / distance to the carrot. On a circle
this has no steady-state error; corners are rounded by the car's turning radius. Speed is the
mission speed (DO_CHANGE_SPEED, else the default), limited so the rover can stop at the last
waypoint with ``stop_decel_mps2``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from link.mavlink.items import GLOBAL_FRAMES, Cmd, MissionItem

NAV_LAST = 95  # MAV_CMD_NAV_LAST: commands below it are navigation commands
DO_SET_REVERSE = 194  # MAV_CMD_DO_SET_REVERSE: param1 1 = backwards, 0 = forwards
_FINAL_TOLERANCE_M = 0.02  # the last waypoint counts this close before its finish line

ToEnu = Callable[[float, float], tuple[float, float]]


@dataclass(frozen=True)
class FollowerConfig:
    wp_radius_m: float = 0.25  # WP_RADIUS: well below the plan's ~0.9 m arc waypoint spacing
    default_speed_mps: float = 0.8  # WP_SPEED, until a DO_CHANGE_SPEED
    lookahead_min_m: float = 0.6
    lookahead_time_s: float = 1.0  # lookahead = max(min, speed x time)
    stop_decel_mps2: float = 0.5  # braking assumed when approaching the last waypoint
    min_speed_mps: float = 0.05

    def __post_init__(self) -> None:
        if not self.wp_radius_m > 0:
            raise ValueError("wp_radius_m must be positive")
        if not self.default_speed_mps > 0:
            raise ValueError("default_speed_mps must be positive")


def is_nav(item: MissionItem) -> bool:
    return item.command < NAV_LAST and item.frame in GLOBAL_FRAMES


@dataclass(frozen=True)
class Event:
    kind: str  # "current" | "reached" | "speed" | "reverse" | "complete" | "text"
    seq: int = -1
    value: float = 0.0
    text: str = ""


@dataclass
class _Leg:
    seq: int  # mission index of the destination
    origin: tuple[float, float]
    dest: tuple[float, float]


def _unit(dx: float, dy: float) -> tuple[float, float] | None:
    n = math.hypot(dx, dy)
    return None if n < 1e-9 else (dx / n, dy / n)


def project_onto_polyline(p: np.ndarray, pts: np.ndarray) -> tuple[int, float, float]:
    """(segment, fraction, distance) of the point of ``pts`` nearest to ``p``."""
    a, b = pts[:-1], pts[1:]
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.where(L2 > 0, np.einsum("ij,ij->i", p - a, d) / np.where(L2 > 0, L2, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[:, None] * d
    dist = np.hypot(*(q - p).T)
    i = int(np.argmin(dist))
    return i, float(t[i]), float(dist[i])


def point_along(pts: np.ndarray, seg: int, frac: float, distance: float) -> tuple[np.ndarray, bool]:
    """The point ``distance`` metres along ``pts`` from (seg, frac); True if clamped at the end."""
    a = pts[seg] + frac * (pts[seg + 1] - pts[seg])
    left = distance
    for j in range(seg, len(pts) - 1):
        b = pts[j + 1]
        step = float(np.hypot(*(b - a)))
        if step >= left:
            return a + (b - a) * (left / step if step > 0 else 0.0), False
        left -= step
        a = b
    return pts[-1].copy(), True


def pure_pursuit(pose: tuple[float, float, float], target: np.ndarray) -> tuple[float, float]:
    """(curvature, alpha): the arc tangent to the heading through ``target``."""
    x, y, yaw = pose
    dx, dy = float(target[0]) - x, float(target[1]) - y
    ld = math.hypot(dx, dy)
    if ld < 1e-6:
        return 0.0, 0.0
    alpha = math.atan2(dy, dx) - yaw
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    return 2.0 * math.sin(alpha) / ld, alpha


class MissionExecutor:
    """AUTO mode's mission state: which item is active, when it is reached, the speed."""

    def __init__(self, config: FollowerConfig | None = None, *, home_at_zero: bool = True) -> None:
        self.config = config or FollowerConfig()
        self.home_at_zero = home_at_zero
        self.items: list[MissionItem] = []
        self._xy: dict[int, tuple[float, float]] = {}
        self.speed_mps = self.config.default_speed_mps
        self.speed_override = False  # a DO_CHANGE_SPEED is in force (WP_SPEED changes no more)
        self.reverse = False  # DO_SET_REVERSE in force: drive backwards
        self.current = 1 if home_at_zero else 0
        self.running = False
        self.complete = False
        self._leg: _Leg | None = None

    # -- the mission -------------------------------------------------------------------

    def load(self, items: Sequence[MissionItem], to_enu: ToEnu) -> None:
        """A new mission (after an upload). Stops a running mission, as ArduPilot restarts."""
        self.items = list(items)
        self._xy = {i: to_enu(it.lat, it.lon) for i, it in enumerate(self.items) if is_nav(it)}
        self.running = False
        self.complete = False
        self._leg = None
        first = 1 if self.home_at_zero else 0
        self.current = min(max(self.current, first), max(len(self.items) - 1, first))

    @property
    def first_seq(self) -> int:
        return 1 if self.home_at_zero else 0

    @property
    def has_mission(self) -> bool:
        return any(is_nav(it) for it in self.items[self.first_seq :])

    def nav_seqs(self) -> list[int]:
        return [i for i in range(self.first_seq, len(self.items)) if i in self._xy]

    def _next_nav(self, start: int) -> int | None:
        for i in range(max(start, self.first_seq), len(self.items)):
            if i in self._xy:
                return i
        return None

    def _run_do(self, start: int, stop: int) -> list[Event]:
        events: list[Event] = []
        for i in range(start, stop):
            it = self.items[i]
            if it.command == Cmd.DO_CHANGE_SPEED and it.param2 > 0:
                self.change_speed(float(it.param2))
                events.append(Event("speed", i, self.speed_mps))
            elif it.command == DO_SET_REVERSE:
                self.reverse = it.param1 >= 0.5
                events.append(Event("reverse", i, float(self.reverse)))
        return events

    def _reverse_into(self, seq: int, reverse: bool) -> bool:
        """The direction on the leg into NAV item ``seq``: set by the DO_SET_REVERSE among
        the DO items that follow it (they run when it becomes active), else ``reverse``."""
        nxt = self._next_nav(seq + 1)
        for i in range(seq + 1, nxt if nxt is not None else len(self.items)):
            if self.items[i].command == DO_SET_REVERSE:
                reverse = self.items[i].param1 >= 0.5
        return reverse

    def _stops_at(self, seq: int) -> bool:
        """NAV item ``seq`` is the last, or the direction changes there (a cusp)."""
        nxt = self._next_nav(seq + 1)
        return nxt is None or self._reverse_into(nxt, self.reverse) != self.reverse

    def _activate(self, seq: int, origin: tuple[float, float]) -> list[Event]:
        """Make NAV item ``seq`` the active one and run the DO commands that follow it."""
        self.current = seq
        self._leg = _Leg(seq, origin, self._xy[seq])
        nxt = self._next_nav(seq + 1)
        events = [Event("current", seq)]
        events += self._run_do(seq + 1, nxt if nxt is not None else len(self.items))
        return events

    def start(self, seq: int | None, position: tuple[float, float]) -> list[Event]:
        """Start (or resume) at ``seq`` (default: the current item) from ``position``."""
        seq = self.current if seq is None else seq
        seq = max(seq, self.first_seq)
        self.complete = False
        nav = self._next_nav(seq)
        if nav is None:
            self.running = False
            return [Event("text", text="No Mission. Can't set AUTO.")]
        self.running = True
        events = self._run_do(seq, nav)  # DO commands before the first NAV run at once
        return events + self._activate(nav, position)

    def change_speed(self, speed_mps: float) -> None:
        """DO_CHANGE_SPEED (item or command): this speed until :meth:`reset_speed`."""
        self.speed_mps = speed_mps
        self.speed_override = True

    def reset_speed(self) -> None:
        """Back to the default speed (WP_SPEED), as when AUTO is entered."""
        self.speed_mps = self.config.default_speed_mps
        self.speed_override = False

    def stop(self) -> None:
        self.running = False
        self._leg = None

    def set_current(self, seq: int, position: tuple[float, float]) -> list[Event]:
        """DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT: restart from ``seq`` if running."""
        if self.running:
            return self.start(seq, position)
        self.current = seq
        return [Event("current", seq)]

    # -- driving -----------------------------------------------------------------------

    def _polyline(self, max_points: int = 12) -> tuple[np.ndarray, bool]:
        """Current leg + following waypoints driven in the same direction; True if it ends
        where the rover must stop (the mission's last NAV item, or a cusp)."""
        assert self._leg is not None
        pts = [self._leg.origin, self._leg.dest]
        i = self._leg.seq
        ends = True
        while True:
            nxt = self._next_nav(i + 1)
            if nxt is None or self._reverse_into(nxt, self.reverse) != self.reverse:
                break
            if len(pts) >= max_points:
                ends = False
                break
            pts.append(self._xy[nxt])
            i = nxt
        return np.asarray(pts, dtype=float), ends

    def _passed(self, p: tuple[float, float]) -> bool:
        leg = self._leg
        assert leg is not None
        ox, oy = leg.origin
        dx, dy = leg.dest
        u1 = _unit(dx - ox, dy - oy)
        nxt = self._next_nav(leg.seq + 1)
        if self._stops_at(leg.seq) and u1 is not None:
            # The last waypoint or a cusp: brake to a stop on it (ArduPilot's S-curves end
            # there too).
            return (p[0] - dx) * u1[0] + (p[1] - dy) * u1[1] >= -_FINAL_TOLERANCE_M
        if math.hypot(p[0] - dx, p[1] - dy) <= self.config.wp_radius_m:
            return True
        u2 = None
        if nxt is not None:
            nx, ny = self._xy[nxt]
            u2 = _unit(nx - dx, ny - dy)
        n = u1 if u2 is None else (u2 if u1 is None else _unit(u1[0] + u2[0], u1[1] + u2[1]))
        if n is None:  # a U-turn: the corner's bisector is the leg's own perpendicular
            n = u1
        if n is None:
            return True  # zero-length leg with nowhere to go: at the waypoint already
        return (p[0] - dx) * n[0] + (p[1] - dy) * n[1] >= 0.0

    def update(
        self, pose: tuple[float, float, float], speed: float
    ) -> tuple[float, float, list[Event]]:
        """(speed command, curvature command, events) for the rover's estimated pose."""
        if not self.running or self._leg is None:
            return 0.0, 0.0, []
        events: list[Event] = []
        p = (pose[0], pose[1])
        if self._passed(p):
            leg = self._leg
            events.append(Event("reached", leg.seq))
            nxt = self._next_nav(leg.seq + 1)
            if nxt is None:
                self.running, self.complete, self._leg = False, True, None
                events.append(Event("complete", leg.seq))
                events.append(Event("text", text="Mission Complete"))
                return 0.0, 0.0, events
            events += self._activate(nxt, leg.dest)
        cfg = self.config
        pts, ends = self._polyline()
        seg, frac, _ = project_onto_polyline(np.asarray(p), pts)
        look = max(cfg.lookahead_min_m, cfg.lookahead_time_s * abs(speed))
        target, _ = point_along(pts, seg, frac, look)
        if self.reverse:
            # backwards: pursue with the heading turned round; the body's curvature is the
            # motion's with the sign flipped (yaw rate = speed x curvature, speed < 0)
            kappa, alpha = pure_pursuit((pose[0], pose[1], pose[2] + math.pi), target)
            kappa = -kappa
        else:
            kappa, alpha = pure_pursuit(pose, target)
        v = self.speed_mps
        if ends:  # brake for the last waypoint or the cusp: distance left along the polyline
            here = pts[seg] + frac * (pts[seg + 1] - pts[seg])
            rest = np.vstack([here, pts[seg + 1 :]])
            remaining = float(np.sum(np.hypot(*np.diff(rest, axis=0).T)))
            v = min(v, math.sqrt(2.0 * cfg.stop_decel_mps2 * remaining))
        if abs(alpha) > math.pi / 2:
            v = min(v, 0.3 * self.speed_mps)  # target behind: creep round on full lock
        v = max(v, cfg.min_speed_mps)
        return (-v if self.reverse else v), kappa, events
