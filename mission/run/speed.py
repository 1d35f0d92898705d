"""When to slow the rover for a weed: a policy that returns decisions, never sends.

The loop passes weeds at ``LoopConfig.weed_speed_mps`` and drives the plan's speed elsewhere
(docs/run.md). The command is fire-and-forget from the loop (it must not stop the
triggering): :class:`SpeedPolicy` says when to send it (again), the loop sends it and reports
the vehicle's ACK back; so the policy is tested without a link.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from link.mavlink import mavutil
from mission.run.triggers import TriggerScheduler, offsets

mavlink = mavutil.mavlink

RESEND_S = 0.3  # vehicle seconds between sends of an unacknowledged (or unheeded) command
TOO_FAST_MPS = 0.05  # faster than asked by this much in a weed's approach: ask again


@dataclass(frozen=True)
class SpeedCommand:
    """Send MAV_CMD_DO_CHANGE_SPEED (ground speed) with this speed."""

    speed_mps: float
    for_weed: bool  # slowing for a weed (False: back to the plan's speed)


class SpeedPolicy:
    def __init__(self, weed_speed_mps: float | None) -> None:
        self.cap = weed_speed_mps
        self.commanded: float | None = None  # the speed last commanded (None: the plan's)
        self.acked = True
        self.sent_t = -math.inf  # vehicle time of the last command

    def decide(
        self, now: float, *, plan_speed: float, speed: float, slow_here: Callable[[], bool]
    ) -> SpeedCommand | None:
        """The command to send now, if any. ``speed`` is the rover's (the filter's);
        ``slow_here()`` says a weed is in the approach and the rover drives forwards.

        Re-sent every RESEND_S until acknowledged, and again while in a weed's approach the
        rover is still faster than asked (a mission DO_CHANGE_SPEED item met on the way sets
        the plan's speed back)."""
        cap = self.cap
        if cap is None:
            return None
        want: float | None = None
        if plan_speed > cap and slow_here():
            want = cap
        resend = now - self.sent_t >= RESEND_S
        if want == self.commanded:
            too_fast = want is not None and speed > want + TOO_FAST_MPS
            if self.acked and not (too_fast and resend):
                return None
            if not resend:
                return None
        target = want if want is not None else plan_speed
        if target <= 0:
            return None
        self.commanded, self.acked, self.sent_t = want, False, now
        return SpeedCommand(target, want is not None)

    def observe(self, msg: Any) -> None:
        """A COMMAND_ACK for DO_CHANGE_SPEED (whatever its result): stop re-sending."""
        if msg.get_type() == "COMMAND_ACK" and int(msg.command) == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.acked = True


def weed_ahead(
    pose: tuple[float, float, float],
    scheduler: TriggerScheduler,
    weeds_xy: np.ndarray,
    done: np.ndarray,
    *,
    approach_m: float,
    tool_width_m: float,
    tool_length_m: float,
) -> bool:
    """A planned weed not yet answered for lies between the tool and ``approach_m`` ahead."""
    x, y, yaw = pose
    idx = scheduler.candidates_all((x, y), approach_m + tool_width_m)
    if len(idx) == 0:
        return False
    along, lateral = offsets((x, y, yaw), weeds_xy[idx])
    near = (
        (along >= -tool_length_m / 2.0)
        & (along <= approach_m)
        & (np.abs(lateral) <= tool_width_m / 2.0)
    )
    return bool(np.any(near & ~done[idx]))
