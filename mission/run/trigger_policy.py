"""Which triggers to send now: a policy that returns decisions, never talks to the tool.

Around the geometry of :mod:`mission.run.triggers` it keeps what the loop knows over time:
whether triggering is paused (a stale GNSS fix, a silent tool), the CAN round trip (the
trigger's latency and the tool client's ack timeout follow it), the weeds to send once more
with a fresh estimate, and the reverse legs and cusps of the route. :meth:`TriggerPolicy.decide`
returns a :class:`TriggerDecision`; the loop sends its triggers and books the counts, so the
policy is tested with a plain value for the tool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from link.can.protocol import ToolState
from mission.run.estimator import ToolEstimator
from mission.run.route import Route
from mission.run.settings import LoopConfig
from mission.run.triggers import TriggerScheduler
from mission.run.weeds import WeedBook

DECISION_GAP_S = 0.004  # decisions this far apart (vehicle s) are as good as continuous


class ToolView(Protocol):
    """What the policy reads of the tool client (:class:`link.can.tool_client.ToolClient`)."""

    max_resends: int
    ack_timeout_s: float
    tool_state: ToolState | None
    pending: object  # truthy while a trigger waits for its answer

    def tool_alive(self) -> bool: ...


@dataclass(frozen=True)
class TriggerSend:
    """Send weed ``index`` to the tool with these offsets (clamped to the DBC's ranges)."""

    index: int
    lateral_m: float
    along_m: float
    refresh: bool = False  # a re-send of a pending trigger with a fresh estimate (same Seq)
    watch: bool = False  # once sent, send it again when it is ``refresh_m`` ahead


@dataclass(frozen=True)
class TriggerDecision:
    sends: tuple[TriggerSend, ...] = ()
    ahead: bool = False  # for a distance-timed tool (triggered ahead of the weed)
    speed_mps: float = 0.0  # the forward speed the sends were computed for
    paused: str | None = None  # triggering pauses from now on, for this reason
    resumed_after_s: float | None = None  # triggering resumes after a pause this long
    ack_timeout_s: float | None = None  # the tool client's ack timeout from now on


class TriggerPolicy:
    def __init__(
        self,
        cfg: LoopConfig,
        scheduler: TriggerScheduler,
        weeds: WeedBook,
        route: Route,
        estimator: ToolEstimator,
        *,
        tool_width_m: float,
        tool_length_m: float,
        lateral_range: tuple[float, float],
        along_range: tuple[float, float],
    ) -> None:
        self.cfg, self.scheduler, self.weeds = cfg, scheduler, weeds
        self.route, self.estimator = route, estimator
        self.tool_width, self.tool_length = tool_width_m, tool_length_m
        self.lateral_range, self.along_range = lateral_range, along_range
        self.can_rtt: float | None = None  # smoothed CAN ack round trip (vehicle s)
        self.paused_since: float | None = None
        self.step_s = 0.01  # smoothed loop step (vehicle s)
        self.to_refresh: set[int] = set()  # weeds triggered ahead, not refreshed yet
        self._decided_t = -math.inf
        self._last_iter_t: float | None = None

    # -- what the loop tells it ----------------------------------------------------------

    def tick(self, now: float) -> None:
        """One pass of the drive loop (its step feeds the immediate tool's look-ahead)."""
        if self._last_iter_t is not None:
            self.step_s = 0.9 * self.step_s + 0.1 * min(max(now - self._last_iter_t, 0.001), 0.2)
        self._last_iter_t = now

    def round_trip(self, rtt_s: float) -> None:
        """A trigger acked at its first send, ``rtt_s`` after it."""
        if rtt_s >= 0:
            self.can_rtt = rtt_s if self.can_rtt is None else 0.8 * self.can_rtt + 0.2 * rtt_s

    def rearm(self, index: int) -> None:
        """The tool never acted on this weed: it may be triggered again while still ahead."""
        self.scheduler.fired[index] = False

    def watch(self, index: int) -> None:
        self.to_refresh.add(index)

    def end_pause(self, now: float) -> float:
        """The run ends: how long the pause in progress lasted (0 if none)."""
        if self.paused_since is None:
            return 0.0
        paused, self.paused_since = now - self.paused_since, None
        return paused

    def latency(self, lockstep_delay_s: float | None) -> float:
        """Vehicle seconds from deciding a trigger to the tool acting on it.

        The clock follows the least-delayed telemetry, so it already runs with the vehicle;
        what remains is the trigger's way to the tool: half the measured ack round trip
        (the simulator's fixed delay in lockstep). A slow telemetry link (a radio) adds its
        delay through ``extra_latency_s``."""
        if lockstep_delay_s is not None:
            return lockstep_delay_s + self.cfg.extra_latency_s
        can_one_way = 0.5 * self.can_rtt if self.can_rtt is not None else 0.0
        return can_one_way + self.cfg.extra_latency_s

    # -- decisions -----------------------------------------------------------------------

    def decide(
        self,
        tool: ToolView,
        now: float,
        *,
        target_wp: int,
        bus_error: BaseException | None = None,
        lockstep_delay_s: float | None = None,
    ) -> TriggerDecision:
        """What to send now, while driving (the loop asks only with a tool and no fault)."""
        ahead = self.cfg.trigger_ahead_s is not None
        est = self.estimator
        if (tool.pending and not ahead) or not est.initialised:
            return TriggerDecision()
        reason = None
        if est.fix_age(now) > self.cfg.stale_after_s:
            reason = f"no GNSS fix for {est.fix_age(now):.1f} s"
        elif not tool.tool_alive():
            err = bus_error
            reason = f"the tool's bus failed ({err})" if err else "no heartbeat from the tool"
        if reason is not None:
            if self.paused_since is None:
                self.paused_since = now
                return TriggerDecision(paused=reason)
            return TriggerDecision()
        resumed = None
        if self.paused_since is not None:
            resumed, self.paused_since = now - self.paused_since, None
        if now - self._decided_t < DECISION_GAP_S:
            return TriggerDecision(resumed_after_s=resumed)
        if self.route.reversing(target_wp, est.speed):
            # Backwards the predicted track runs against the heading: every weed a reverse leg
            # passes was passed (and triggered) on the way in, and no trigger is computed from
            # a track extrapolated backwards. The spur's weed is triggered on the forward leg.
            return TriggerDecision(resumed_after_s=resumed)
        self._decided_t = now
        # Re-send soon after a missing ack (a spurious re-send costs nothing: the tool
        # answers a duplicate by repeating itself), and fire a little before the centred
        # moment so a re-send still lands in the window; the first send matters most, so
        # the lead is at most an eighth of the window.
        ack_timeout = tool.ack_timeout_s
        new_timeout = None
        if self.can_rtt is not None:
            ack_timeout = new_timeout = min(max(1.5 * self.can_rtt + 0.005, 0.015), 0.3)
        speed = max(est.speed, 0.0)
        latency = self.latency(lockstep_delay_s)
        if ahead:
            sends = self.ahead(
                tool, now, speed, target_wp=target_wp, latency_s=latency, ack_timeout_s=ack_timeout
            )
        else:
            sends = self._immediate(tool, now, speed, latency, ack_timeout)
        return TriggerDecision(
            tuple(sends), ahead, speed, resumed_after_s=resumed, ack_timeout_s=new_timeout
        )

    def _immediate(
        self, tool: ToolView, now: float, speed: float, latency: float, ack_timeout: float
    ) -> list[TriggerSend]:
        """The one weed to trigger at this moment (a tool that acts on receipt)."""
        lead_s = 0.0
        if speed > 1e-3:
            window_s = max(self.tool_length - speed * self.cfg.extraction_time_s, 0.0) / speed
            lead_s = min(0.5 * ack_timeout * tool.max_resends, window_s / 8.0)
        fire = self.scheduler.choose(
            self.estimator.predict_pose,
            now + latency,
            lead_m=speed * lead_s,
            step_s=self.step_s,
            gap_s=self.can_rtt or 0.0,
        )
        if fire is None:
            return []
        self.scheduler.mark_fired(fire.index)
        return [TriggerSend(fire.index, self._lateral(fire.lateral_m), self._along(fire.along_m))]

    def ahead(
        self,
        tool: ToolView,
        now: float,
        speed: float,
        *,
        target_wp: int,
        latency_s: float = 0.0,
        ack_timeout_s: float | None = None,
    ) -> list[TriggerSend]:
        """Every weed that will pass under the tool soon (a distance-timed tool), after the
        refreshes due; each new one is marked fired."""
        assert self.cfg.trigger_ahead_s is not None
        ack = tool.ack_timeout_s if ack_timeout_s is None else ack_timeout_s
        budget_s = (tool.max_resends + 1) * ack  # room for every re-send
        ahead_m = max(speed * max(self.cfg.trigger_ahead_s, 2.0 * budget_s), 0.05)
        if tool.tool_state == ToolState.DISARMED:
            return []  # it would reject them: wait for its heartbeat to say it is armed again
        predict = self.estimator.predict_pose
        t_arrive = now + latency_s
        sends = self._refreshes(t_arrive, speed)
        fires = self.scheduler.ahead(predict, t_arrive, speed, ahead_m)
        room = self.route.forward_room(target_wp, predict(t_arrive)[:2]) if fires else 0.0
        for fire in fires:
            edge = abs(fire.lateral_m) > self.tool_width / 2.0 - self.cfg.edge_m
            if edge and self.weeds.planned_wp[fire.index] > target_wp + 1:
                continue  # at the edge now; its planned pass comes later
            along = fire.along_m
            if along > room:
                # the rover stops at a cusp first and the tool's odometer must not reach
                # the mark on the way back: the tool acts just before the cusp, if the weed
                # is then inside the footprint at all; else it waits for another pass
                if along - room > self.tool_length / 2.0:
                    continue
                along = max(room - self.cfg.cusp_slack_m, 0.0)
            self.scheduler.mark_fired(fire.index)
            along = self._along(along)
            refresh = self.cfg.refresh_m
            watch = refresh is not None and along == fire.along_m and along > refresh
            sends.append(
                TriggerSend(fire.index, self._lateral(fire.lateral_m), along, watch=watch)
            )  # (no watch when clamped to a cusp)
        return sends

    def _refreshes(self, t_arrive: float, speed: float) -> list[TriggerSend]:
        """Each pending trigger whose weed is now ``refresh_m`` ahead, once, with the fresh
        estimate of its distance to go (see LoopConfig.refresh_m)."""
        if not self.to_refresh or self.cfg.refresh_m is None:
            return []
        half = self.tool_length / 2.0
        out = []
        for index in list(self.to_refresh):
            along, lat = self.scheduler.to_centre(
                self.estimator.predict_pose, t_arrive, speed, index
            )
            if along > self.cfg.refresh_m:
                continue
            self.to_refresh.discard(index)
            lo, hi = self.lateral_range
            if along < -half or not lo <= lat <= hi:
                continue  # gone past (or far off): the tool decides with what it has
            out.append(TriggerSend(index, lat, along, refresh=True))
        return out

    def _lateral(self, value: float) -> float:
        lo, hi = self.lateral_range
        return min(max(value, lo), hi)

    def _along(self, value: float) -> float:
        lo, hi = self.along_range
        return min(max(value, lo), hi)
