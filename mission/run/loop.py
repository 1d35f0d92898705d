"""The companion computer's loop: the message pump and the run's lifecycle.

One thread owns the MAVLink socket: it reads every message, keeps the clock, the estimator
(fed by :mod:`.telemetry`) and the vehicle's state (:mod:`.vehicle`), polls the tool client
and acts on what the policies decide: triggers (:mod:`.trigger_policy`), speed
(:mod:`.speed`). Mission transfers (the first upload and each later segment, :mod:`.handover`)
run in a worker thread (:mod:`.uploads`) on a :class:`~mission.run.queuelink.QueueLink` that
the loop feeds, so a segment upload while driving never stops the telemetry or the
triggering. Commands go through :class:`link.mavlink.command.CommandClient`; CAN frames into
the log through :class:`~mission.run.canlog.CanLogger`. Every time is the vehicle's clock
(:class:`~mission.run.clock.VehicleClock`).

The loop never sees ground truth: it estimates where the tool is and asks the tool, which
answers on CAN whether it extracted the weed.
"""

from __future__ import annotations

import contextlib
import queue
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

import can

from link.can.protocol import CameraDetection, Protocol, ToolState, Trigger
from link.can.tool_client import Outcome, ToolClient, TriggerOutcome
from link.deadline import Deadline
from link.mavlink import mavutil
from link.mavlink.command import CommandClient, CommandRefused, Refusal
from link.mavlink.connection import Target
from link.mavlink.errors import LinkError
from link.mavlink.items import Autopilot, MissionResult, MissionType
from link.mavlink.modes import Role
from link.sim import lockstep as lockstep_proto
from mission.errors import MissionError
from mission.geo import EnuFrame
from mission.planfile import plan_origin
from mission.run.canlog import CanLogger, RecordingBus
from mission.run.clock import VehicleClock
from mission.run.cutting import SegmentGate
from mission.run.detections import DetectionBook, apply_changes, on_detection
from mission.run.estimator import ToolEstimator
from mission.run.handover import SegmentHandover
from mission.run.lag import LagMonitor
from mission.run.lockstep import LockstepPeer
from mission.run.queuelink import QueueLink, VehicleLink
from mission.run.revisit import Passes, left_over, revisit_plan
from mission.run.route import Route
from mission.run.settings import LoopConfig
from mission.run.speed import SpeedPolicy, weed_ahead
from mission.run.summary import RunSummary
from mission.run.telemetry import Telemetry
from mission.run.trigger_policy import TriggerDecision, TriggerPolicy
from mission.run.triggers import ToolReach, TriggerScheduler
from mission.run.uploads import Uploads
from mission.run.vehicle import VehicleState
from mission.run.weeds import WeedBook, planned_pass
from planner.params import RobotParams
from planner.plandoc import PlanDocument, as_plan
from replay.logformat import RunLogWriter

__all__ = ["CompanionLoop", "LoopConfig", "RunSummary", "planned_pass"]

mavlink = mavutil.mavlink

_TRANSFER_TYPES = frozenset(
    {
        "MISSION_REQUEST",
        "MISSION_REQUEST_INT",
        "MISSION_ACK",
        "MISSION_COUNT",
        "MISSION_ITEM",
        "MISSION_ITEM_INT",
        "MISSION_CURRENT",
        "STATUSTEXT",
        "COMMAND_ACK",
    }
)


class CompanionLoop:
    """Drives one mission; :meth:`run` returns the summary (raises MissionError on failure)."""

    def __init__(
        self,
        link: VehicleLink | None,
        target: Target | None,
        plan: PlanDocument | Mapping[str, Any],
        log_path: str,
        config: LoopConfig | None = None,
        *,
        retries: int = 10,
        timeout_s: float = 10.0,
        out: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
        robot: RobotParams | None = None,
    ) -> None:
        self.cfg = cfg = config or LoopConfig()
        self.plan = plan = as_plan(plan)  # the typed document (a dict is read into one)
        self.link, self.target = link, target
        self.log_path = log_path
        self.out = out
        # (``robot``: the plan's, read by the caller before it connects: checking it takes a
        # while, and the constructor runs while the vehicle's first HEARTBEAT is fresh)
        robot = robot or plan.robot.robot
        self.tool_width = robot.tool_width_m
        self.tool_length = robot.tool_length_m
        self.antenna_to_tool = robot.antenna_to_tool_m
        self.frame = EnuFrame(plan_origin(plan))
        self.clock = VehicleClock(cfg.rate, fixed=cfg.rate is not None)
        self.estimator = ToolEstimator(self.antenna_to_tool)
        self.weeds = WeedBook(plan)
        self.route = Route(plan.waypoints)
        reach = ToolReach(self.tool_width, self.tool_length, cfg.extraction_time_s, cfg.margin_m)
        self.scheduler = TriggerScheduler(self.weeds.xy, reach)
        self._robot = robot
        self.camera = DetectionBook(plan, robot)  # area targets wait for the camera
        self.scheduler.held[self.camera.area] = True
        self._proto = Protocol()
        self.triggers = TriggerPolicy(
            cfg,
            self.scheduler,
            self.weeds,
            self.route,
            self.estimator,
            tool_width_m=self.tool_width,
            tool_length_m=self.tool_length,
            lateral_range=self._proto.signal_range(Trigger, "lateral_offset_m"),
            along_range=self._proto.signal_range(Trigger, "along_track_m"),
        )
        self.speed = SpeedPolicy(cfg.weed_speed_mps)
        self.summary = RunSummary(weeds=len(self.weeds), reachable=self.weeds.reachable)
        autopilot = target.autopilot if target is not None else Autopilot.ARDUPILOTMEGA
        self.vehicle = VehicleState(autopilot=autopilot)
        self.commands = CommandClient(self._send, target, self.now, self._command_wait)
        self.handover = SegmentHandover(
            self._send, target, self.now, self._event, on_switched=self._count_upload
        )
        self._qlink = QueueLink(link)
        self._ls = LockstepPeer(enabled=cfg.lockstep)
        self.lag = LagMonitor()
        self.uploads = Uploads(
            self._qlink,
            target,
            self._ls,
            self.clock.now,
            self._pump,
            self._event,
            retries=retries,
            timeout_s=timeout_s,
            verify=cfg.verify,
        )
        self.telemetry = Telemetry(
            self.frame, self.estimator, self.route, self.vehicle, lambda: self.target_wp, self.now
        )
        self._inner_bus: can.BusABC | None = None
        self._bus: RecordingBus | None = None
        self.log: RunLogWriter | None = None
        self._opening_events: list[tuple[str, str, str]] = []  # (level, text, name) at log open
        self.tool: ToolClient | None = None
        self._canlog: CanLogger | None = None
        self._complete = False
        self._segments_stop = False  # --segments N ended the run part-way (no revisit then)
        self._started_t: float | None = None  # vehicle time of the start (None: not driving)
        self._tool_fault = False
        self._stopping = False
        # Interrupted missions and revisit passes (docs/run.md, "Interrupted missions"):
        self.takeover = False  # a vehicle armed in HOLD, standing, may be taken over (--resume)
        self.continues: tuple[str, ...] = ()  # the logs of the runs this one continues
        self.acceptance_radius_m: float | None = None  # the plan check's, for revisit plans
        self.passes = Passes(revisits=cfg.revisits)
        self._pass_t: float | None = None  # vehicle time the current pass started

    # ------------------------------------------------------------------ clock

    def now(self) -> float:
        return self.clock.now()

    def log_time(self) -> float:
        """The log's clock: the vehicle clock, shifted to Unix time when the vehicle says."""
        return self.now() + (self.vehicle.epoch_offset_s or 0.0)

    @property
    def target_wp(self) -> int:
        """The plan waypoint the rover heads for."""
        return self.handover.target_wp

    @target_wp.setter
    def target_wp(self, wp: int) -> None:
        self.handover.target_wp = wp

    def set_plan(
        self, plan: PlanDocument | Mapping[str, Any], extracted_before: frozenset[str] = frozenset()
    ) -> None:
        """Follow ``plan`` from now on: a plan for the rest of this mission (mission.replan:
        the same weeds in the same order). Weeds reported extracted, by this run, an earlier
        one (``extracted_before``) or as the plan lists them, are never triggered again."""
        self.plan = plan = as_plan(plan)
        self.weeds.replan(plan, extracted_before)
        self.route.replace(plan.waypoints)
        for i in range(len(self.weeds)):
            if not self.weeds.may_trigger(i):
                self.scheduler.fired[i] = True
        if not self.driving:  # (a revisit pass keeps the run's own count)
            self.summary.reachable = self.weeds.reachable

    @property
    def driving(self) -> bool:
        """The mission was started (triggering is live)."""
        return self._started_t is not None

    # ------------------------------------------------------------------ messages

    def _send(self, msg) -> None:
        """Send to the vehicle (the next lockstep report covers it)."""
        assert self.link is not None
        self.link.send(msg)
        self._ls.dirty = True

    def _pump(self, wall_timeout: float = 0.0005, max_msgs: int = 200) -> None:
        """Send queued transfer messages, read and handle what arrived (bounded).

        In lockstep (mission/run/lockstep.py) first the report of the step just handled, and
        reading stops at the next step's end (its LS_SYNC): one vehicle step per call."""
        assert self.link is not None
        # (in lockstep, between steps only: what the worker answers to a step's messages,
        # and the report that covers it, go out once the whole step has been handled)
        boundary = not (self._ls.active and self._ls.mid_step)
        tr = self.uploads.transfer
        if boundary and tr is not None:
            self.uploads.done(tr)
        while boundary:
            try:
                self._send(self._qlink.outbox.get_nowait())
            except queue.Empty:
                break
        if boundary and self._ls.active:
            self._ls.report(self.link.send, self._bus.tx_count if self._bus is not None else 0)
        self._ls.step_done = False
        msg = self.link.recv(wall_timeout)
        n = 0
        while msg is not None and n < max_msgs:
            self.handle(msg)
            n += 1
            if self._ls.step_done:
                break
            msg = self.link.recv(0.0)
        self._poll_tool()

    def handle(self, msg) -> None:
        """One message from the link: the clock, then its handler, then a waiting worker."""
        assert self.target is not None
        if msg.get_srcSystem() != self.target.system:
            return
        mtype = msg.get_type()
        if self._ls.handled():
            self.clock.hold(False)
            self._event("warning", "lockstep lost (the simulator runs free); following its clock")
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and not (self._ls.synced and mtype != "NAMED_VALUE_INT"):
            # (in lockstep the clock moves at each step's end, its LS_SYNC, only)
            self.clock.observe(tb / 1000.0)
            self._ls.observed(int(tb))
            if self._started_t is not None:  # while driving: how late is the loop?
                self.lag.handled(tb / 1000.0, self.clock.now())
        handler = self._HANDLERS.get(mtype)
        if handler is not None:
            handler(self, msg)
        else:
            telemetry = self._TELEMETRY.get(mtype)
            if telemetry is not None:
                telemetry(self.telemetry, msg)
        # after the handler: a worker woken by this message sees the state it changed
        tr = self.uploads.transfer
        if tr is not None and tr.uses_link and not tr.done and mtype in _TRANSFER_TYPES:
            self._qlink.feed(msg)

    def _on_heartbeat(self, msg) -> None:
        if msg.get_srcComponent() == self.target.component:
            self.vehicle.on_heartbeat(msg, self.now())

    def _on_system_time(self, msg) -> None:
        if self.log is None:
            self.vehicle.on_system_time(msg)

    def _on_named_value_float(self, msg) -> None:
        name = lockstep_proto.msg_name(msg)
        if name == lockstep_proto.ADVERT:
            self._ls.on_advert(float(msg.value))
        if name == "SIM_SPEED" and msg.value > 0 and self.cfg.rate is None:
            if self.vehicle.sim_speed != msg.value:
                self.vehicle.sim_speed = float(msg.value)
                self.clock.set_rate(self.vehicle.sim_speed)  # a prior: slips show in the rate

    def _on_named_value_int(self, msg) -> None:
        if not self._ls.active or lockstep_proto.msg_name(msg) != lockstep_proto.SYNC:
            return
        if not self._ls.synced:
            self.clock.hold()
            self.summary.lockstep = True
            self._event("info", f"lockstep with the simulator (delay {self._ls.delay_s:g} s)")
        bus = self._bus if self.tool is not None else None
        self._ls.on_sync(
            int(msg.time_boot_ms), int(msg.value), (lambda: bus.rx_count) if bus else None
        )

    def _on_statustext(self, msg) -> None:
        text = self.vehicle.on_statustext(msg)
        self.commands.observe(msg)
        self._event("info", f"vehicle: {text}")

    def _on_command_ack(self, msg) -> None:
        self.commands.observe(msg)
        self.speed.observe(msg)

    def _on_mission_current(self, msg) -> None:
        seq = int(msg.seq)
        self.handover.on_current(msg, self.vehicle.mission_seq, self.driving)
        if seq != self.vehicle.mission_seq:
            self.vehicle.mission_seq = seq
            if self.log is not None:
                self.log.mission_current(seq, t=self.log_time())
        self.handover.follow(seq)

    def _on_mission_item_reached(self, msg) -> None:
        seq = int(msg.seq)
        if self.log is not None:
            self.log.mission_reached(seq, t=self.log_time())
        if self.handover.on_reached(seq, self.driving):
            self._complete = True

    def _on_mission_ack(self, msg) -> None:
        accepted = (
            int(msg.type) == MissionResult.ACCEPTED
            and int(getattr(msg, "mission_type", 0) or 0) == MissionType.MISSION
        )
        self.handover.on_ack(msg, accepted)

    _HANDLERS: dict[str, Callable[[CompanionLoop, Any], None]] = {
        "HEARTBEAT": _on_heartbeat,
        "SYSTEM_TIME": _on_system_time,
        "NAMED_VALUE_FLOAT": _on_named_value_float,
        "NAMED_VALUE_INT": _on_named_value_int,
        "STATUSTEXT": _on_statustext,
        "COMMAND_ACK": _on_command_ack,
        "MISSION_CURRENT": _on_mission_current,
        "MISSION_ITEM_REACHED": _on_mission_item_reached,
        "MISSION_ACK": _on_mission_ack,
    }

    _TELEMETRY: dict[str, Callable[[Telemetry, Any], None]] = {
        "GPS_RAW_INT": Telemetry.on_gps_raw_int,
        "ATTITUDE": Telemetry.on_attitude,
        "GLOBAL_POSITION_INT": Telemetry.on_global_position_int,
    }

    def _event(self, level: str, text: str, *, echo: bool | None = None) -> None:
        """Log an event; warnings and errors are also printed unless ``echo`` is False."""
        if self.log is not None:
            self.log.event(level, text, t=self.log_time())
        if echo or (echo is None and level in ("warning", "error")):
            self.out(f"mission run: {level}: {text}")

    def _count_upload(self) -> None:
        self.summary.uploads += 1

    # ------------------------------------------------------------------ the tool

    def _pose_now(self) -> tuple[float, float, float] | None:
        est = self.estimator
        return est.predict_pose(self.now()) if est.initialised else None

    def _on_camera(self, msg: Any, _t: float) -> None:
        if isinstance(msg, CameraDetection):
            moved = on_detection(
                self.camera, msg, self._pose_now(), self.scheduler, self.log, self.log_time()
            )
            self._repass(moved)

    def _repass(self, moved: list[int]) -> None:
        """Weeds the camera moved: their planned pass is the leg closest to the new estimate."""
        if moved:
            self.weeds.planned_wp[moved] = planned_pass(self.plan, self.scheduler.xy[moved])

    def _on_outcome(self, o: TriggerOutcome) -> None:
        self.summary.outcomes[o.outcome.value] += 1
        if o.outcome == Outcome.MISSED and 0 <= o.weed_index < len(self.weeds):
            # maybe its track was a neighbour's: the camera's association reconsidered
            self.camera.changed.clear()
            if self.camera.on_missed(o.weed_index):
                self._repass(apply_changes(self.camera, self.scheduler))
        if o.outcome == Outcome.EXTRACTED and 0 <= o.weed_index < len(self.weeds):
            self.camera.on_extracted(o.weed_index)
        if o.outcome == Outcome.EXTRACTED and self.passes.records:
            self.passes.records[-1].extracted += 1
        if self.weeds.record(o):
            self.triggers.rearm(o.weed_index)
        if o.t_acked is not None and o.sends == 1:
            self.triggers.round_trip(o.t_acked - o.t_sent)
        if o.outcome == Outcome.NO_ACK and self._canlog is not None:
            tool = self.tool
            state = "ready" if tool is None or tool.tool_state is None else tool.tool_state.name
            self._canlog.no_ack(o, state.lower())
        if o.outcome == Outcome.FAULT:
            self._tool_fault = True
            self._event("error", f"tool FAULT on weed {o.weed_id}: {o.detail}")
        elif o.outcome != Outcome.EXTRACTED:
            self._event("warning", f"weed {o.weed_id}: {o.outcome.value} ({o.detail})", echo=False)

    def _poll_tool(self) -> None:
        if self.tool is None:
            return
        if self._ls.active and self._ls.synced:
            # exactly the frames the tool had delivered by the step handled (lockstep)
            limit = max(self._ls.can_expected - self.tool.frames_read, 0)
            self.tool.poll(max_frames=limit, wait_wall_s=0.5)
        else:
            self.tool.poll()

    def _lockstep_delay(self) -> float | None:
        ls = self._ls
        return ls.delay_s if ls.active and ls.synced and ls.delay_s is not None else None

    def _maybe_trigger(self, now: float) -> None:
        tool = self.tool
        if tool is None or self._tool_fault or self._started_t is None:
            return
        decision = self.triggers.decide(
            tool,
            now,
            target_wp=self.target_wp,
            bus_error=self._bus.error if self._bus is not None else None,
            lockstep_delay_s=self._lockstep_delay(),
        )
        self._apply(tool, decision)

    def _apply(self, tool: ToolClient, d: TriggerDecision) -> None:
        """Send what the trigger policy decided, and book it."""
        s = self.summary
        if d.paused is not None:
            s.pauses += 1
            self._event("warning", f"triggering paused: {d.paused}", echo=False)
        if d.resumed_after_s is not None:
            s.paused_s += d.resumed_after_s
            self._event(
                "info",
                f"triggering resumed after {d.resumed_after_s:.1f} s",
                echo=d.resumed_after_s >= 1.0,
            )
        if d.ack_timeout_s is not None:
            tool.ack_timeout_s = d.ack_timeout_s
        errors: tuple[type[Exception], ...] = (
            (ValueError, RuntimeError) if d.ahead else (ValueError,)
        )
        ids = self.weeds.ids
        for send in d.sends:
            wid = ids[send.index]
            if not self.weeds.may_trigger(send.index):
                # the policies never pick a weed reported extracted; this is the last guard
                self.scheduler.mark_fired(send.index)
                self._event("error", f"trigger for {wid} not sent: it was reported extracted")
                continue
            if send.refresh:
                if tool.refresh(wid, lateral_offset_m=send.lateral_m, along_track_m=send.along_m):
                    s.refreshes += 1
                continue
            try:
                tool.trigger(wid, lateral_offset_m=send.lateral_m, along_track_m=send.along_m)
            except errors as exc:
                self._event("warning", f"trigger for {wid} not sent: {exc}")
                continue
            s.triggered += 1
            if not d.ahead:
                continue
            late = self.lag.trigger_late_s(send.along_m, d.speed_mps, self.cfg.extraction_time_s)
            if late > 0:
                self._event(
                    "warning",
                    f"late trigger: weed {wid} {1000 * late:.0f} ms late "
                    f"({1000 * send.along_m:.0f} mm to go)",
                    echo=False,
                )
            if send.watch:
                self.triggers.watch(send.index)

    # ------------------------------------------------------------------ speed, commands

    def manage_speed(self, now: float) -> None:
        """Pass weeds at ``weed_speed_mps`` (see LoopConfig), the plan's speed elsewhere:
        send what the speed policy decides (fire-and-forget, the ACK goes back to it)."""
        est = self.estimator
        if not est.initialised or self._stopping:
            return
        wp = self.target_wp

        def slow_here() -> bool:
            if self.route.reversing(wp, est.speed):
                return False
            return weed_ahead(
                est.predict_pose(now),
                self.scheduler,
                self.weeds.xy,
                self.weeds.done,
                approach_m=self.cfg.approach_m,
                tool_width_m=self.tool_width,
                tool_length_m=self.tool_length,
            )

        cmd = self.speed.decide(
            now, plan_speed=self.route.plan_speed(wp), speed=est.speed, slow_here=slow_here
        )
        if cmd is not None:
            # ground speed; throttle unchanged
            self.commands.send(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, cmd.speed_mps, -1.0)

    def _command_wait(self) -> None:
        """One step of waiting for a COMMAND_ACK: the loop runs on (the rover may drive)."""
        self._pump(0.002)
        if self._started_t is not None and not self._stopping:
            self._maybe_trigger(self.now())

    def hold(self, reason: str) -> bool:
        """Stop the vehicle (HOLD); True if it acknowledged."""
        self._stopping = True
        try:
            self.commands.set_mode(Role.HOLD, "switch to HOLD", lambda: self.vehicle.mode)
            self._event("warning", f"vehicle set to HOLD: {reason}")
            return True
        except (MissionError, LinkError) as exc:
            self._event("error", f"could not set HOLD ({exc}); stop the vehicle by hand")
            return False

    # ------------------------------------------------------------------ transfers

    def _first_upload(self) -> None:
        """Upload the whole plan, or its first segment (mission.run.uploads)."""
        segments = self.uploads.first(self.plan, self.cfg.capacity, self._segment_gate)
        self.handover.begin(segments)
        self.summary.segments = len(segments)
        self.summary.uploads = 1
        n = len(segments)
        self._event(  # (printed: at field scale the first minute is the start's work)
            "info",
            f"uploaded and verified {len(segments[0].items)} items"
            + (f" (segment 1 of {n})" if n > 1 else ""),
            echo=True,
        )

    def _maybe_next_segment(self) -> None:
        self.uploads.step(self.handover, lambda: self.estimator.speed)

    # ------------------------------------------------------------------ the run

    def _sync(self) -> None:
        """Wait for the vehicle's clock (wall time: nothing else to go by) and a GNSS fix
        (vehicle time once the clock runs; the wall bound stays as a safety net)."""
        end = time.monotonic() + self.cfg.sync_timeout_s
        deadline: Deadline | None = None
        while time.monotonic() < end or (deadline is not None and not deadline.expired()):
            self._pump(0.01)
            if (
                self.clock.synced
                and self.estimator.initialised
                and self.vehicle.heartbeat_t is not None
            ):
                return
            if deadline is None and self.clock.synced:
                deadline = Deadline(self.now, self.cfg.sync_timeout_s)
        what = "a GNSS fix (GPS_RAW_INT)" if self.clock.synced else "telemetry"
        raise MissionError(f"no {what} from the vehicle within {self.cfg.sync_timeout_s:g} s")

    def _max_time(self) -> float:
        if self.cfg.max_time_s is not None:
            return self.cfg.max_time_s
        ft = float(self.plan.metrics.get("field_time_s", 0.0) or 0.0)
        n = self.handover.count
        return 3.0 * ft + 120.0 + 60.0 * max(n - 1, 0)  # uploads take time

    def _segment_gate(self, ardupilot: bool) -> SegmentGate:
        """What each segment passes before it leaves (mission.run.cutting): its items as
        sent are the validated mission's; a forced run logs the findings instead."""
        return SegmentGate(self.plan, ardupilot=ardupilot, force=self.summary.forced)

    def note_forced(self, verdict: str) -> None:
        """The plan failed the plan check and ``--force`` drives it anyway: say so in the
        summary and, first thing, in the log (/events, name ``certify``, docs/mcap-topics.md)."""
        self.summary.forced = True
        self.summary.validation = verdict
        self._opening_events.append(
            ("warning", f"plan fails validation; driven anyway (--force): {verdict}", "certify")
        )

    def preflight(self) -> None:
        """Before anything is opened or written: the vehicle is idle, its clock and GNSS on.
        A run refused here (a vehicle still armed in AUTO, say) leaves the simulator's
        lockstep at once, rather than after the simulator's wait for a lost peer: a later
        run (a resume) then finds the simulated time moving, and its failsafes acting."""
        try:
            self._preflight()
        except BaseException:
            assert self.link is not None
            with contextlib.suppress(LinkError, OSError):
                self._ls.detach(self.link.send)
            raise

    def _preflight(self) -> None:
        self._pump(0.01)
        if self.vehicle.heartbeat_t is None:
            self._sync_heartbeat()
        if self.vehicle.armed and not (self.takeover and self.vehicle.in_mode(Role.HOLD)):
            raise MissionError(
                f"the vehicle is armed ({self.vehicle.mode_name}): another "
                "mission is running or someone is driving it; disarm it first"
            )
        self._sync()
        if self.vehicle.armed:
            self._take_over()

    def _take_over(self) -> None:
        """A resumed run: the vehicle the interrupted run left armed in HOLD is taken over,
        once it is seen standing (half a second of vehicle time, bounded); one that moves or
        is in another mode is refused as any armed vehicle is."""
        deadline = Deadline(self.now, 0.5, 10.0)
        while not deadline.expired():
            self._pump(0.01)
            still = abs(self.estimator.speed) < 0.05
            if not (self.vehicle.armed and self.vehicle.in_mode(Role.HOLD) and still):
                if not self.vehicle.armed:
                    return  # disarmed meanwhile: an ordinary start
                raise MissionError(
                    f"the vehicle is armed ({self.vehicle.mode_name}) and "
                    f"{'moving' if not still else 'not in HOLD'}: another mission is running or "
                    "someone is driving it; stop it first"
                )
        self._opening_events.append(
            ("info", "took over the vehicle the interrupted run left armed in HOLD", "mission")
        )
        self.out("mission run: taking over the vehicle left armed in HOLD")

    def run(self, bus: can.BusABC) -> RunSummary:
        """Drive the mission with the tool on ``bus`` (the caller opened it and shuts it)."""
        assert self.link is not None
        wall0 = time.monotonic()
        if not self.estimator.initialised:
            self.preflight()
        self._inner_bus = bus
        self.log = RunLogWriter(
            self.log_path,
            plan=self.plan.to_dict(),
            clock=self.log_time,
            generator="weed-mission mission run",
            continues=self.continues,
        )
        self.summary.log = str(self.log_path)
        self.telemetry.log = self.log
        for level, text, name in self._opening_events:
            self.log.event(level, text, name=name, t=self.log_time())
        try:
            return self._run_logged()
        finally:
            self.summary.wall_time_s = time.monotonic() - wall0
            self.summary.lag_max_s = self.lag.stats.max_s
            self.summary.late_triggers = self.lag.stats.late_triggers
            with contextlib.suppress(LinkError, OSError):
                self._ls.detach(self.link.send)  # the simulator runs free from here
            tool, self.tool = self.tool, None
            if tool is not None:
                tool.close()
                assert self._bus is not None
                self._bus.shutdown()
            self._event("info", f"run ended: {self.summary.end}")
            self.log.close()

    def _fix_ok(self) -> bool:
        """A 3D (or better) GNSS fix, fresh: what the autopilot's GPS pre-arm check wants."""
        fresh = self.estimator.fix_age(self.now()) <= self.cfg.stale_after_s
        return self.vehicle.fix_type >= 3 and fresh

    def _arm(self, tries: int = 3) -> None:
        """Arm once the GNSS fix is good; retry a refusal that came from a fix lost meanwhile.

        An autopilot refuses to arm without a fix (ArduPilot: "PreArm: GPS 1: Bad fix"), and a
        receiver can drop out for a moment at any time; so the loop waits (bounded by
        ``sync_timeout_s`` of wall time) for a fresh fix, and a refusal the command client
        finds to be about the GNSS (:class:`~link.mavlink.command.Refusal`) is retried once
        the fix is back, at most ``tries`` times. Any other refusal is final.
        """
        if self.vehicle.armed:
            return  # taken over armed (a resumed run, see _take_over)
        for attempt in range(tries):
            deadline = Deadline(self.now, self.cfg.sync_timeout_s)
            if not self._fix_ok():
                self._event("info", "waiting for a GNSS fix before arming")
            while not self._fix_ok():
                if deadline.expired():
                    raise MissionError(
                        f"no GNSS fix to arm with within {self.cfg.sync_timeout_s:g} s "
                        f"(fix type {self.vehicle.fix_type})"
                    )
                self._pump(0.01)
            try:
                self.commands.command(
                    mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                    1.0,
                    what="arm",
                    done=lambda: self.vehicle.armed,
                )
                return
            except CommandRefused as exc:
                if attempt + 1 >= tries or exc.reason != Refusal.GNSS:
                    raise
                self._event("warning", f"{exc}; arming again once the GNSS fix is back")
                self._pump(0.05)  # let the fix that was refused show up here first

    def _sync_heartbeat(self) -> None:
        end = time.monotonic() + self.cfg.sync_timeout_s
        while self.vehicle.heartbeat_t is None and time.monotonic() < end:
            self._pump(0.01)

    def _run_logged(self) -> RunSummary:
        assert self.target is not None and self.log is not None and self._inner_bus is not None
        s = self.summary
        self._event(
            "info",
            f"connected to {self.target.name}; plan with {len(self.weeds)} "
            f"weeds, {len(self.plan.waypoints)} waypoints",
        )
        self._canlog = CanLogger(
            self.log, self._proto, self.weeds.wid, self._pose_now, self.log_time
        )
        self._bus = bus = RecordingBus(self._inner_bus, self._canlog.on_frame)
        self.tool = ToolClient(
            bus,
            self.weeds.ids,
            clock=self.now,
            ack_timeout_s=self.cfg.ack_timeout_s,
            max_resends=self.cfg.max_resends,
            result_timeout_s=self.cfg.result_timeout_s,
            armed=True,
            on_outcome=self._on_outcome,
        )
        self.tool.on_message = self._on_camera
        try:
            self._first_upload()
            self._wait_tool_alive()
            self._arm()
            self.vehicle.armed = True  # acknowledged; the next HEARTBEAT will say so too
            self._started_t = self.now()  # triggering is live while the start is confirmed
            self.commands.command(
                mavlink.MAV_CMD_MISSION_START,
                0.0,
                0.0,
                what="start the mission",
                done=lambda: self.vehicle.armed and self.vehicle.in_mode(Role.MISSION),
            )
            self._event("info", "armed; mission started")
            kind = "resume" if self.continues else "plan"
            self._begin_pass(kind, left_over(self.weeds), self.continues)
            self._drive()
            # (--segments stops part-way on purpose: the rest is not missed, no revisit)
            while not self._segments_stop and self._revisit():
                self._drive()
        except KeyboardInterrupt:
            s.end = (
                "interrupted: vehicle stopped (HOLD)"
                if self.hold("interrupted")
                else "interrupted: HOLD NOT CONFIRMED, stop the vehicle by hand"
            )
            self._finish_counts()
            raise
        except (MissionError, LinkError) as exc:
            if self._started_t is not None:
                self.hold(str(exc))
            s.end = f"failed: {exc}"
            self._finish_counts()
            raise MissionError(str(exc)) from None
        except Exception as exc:  # a bug: still stop the vehicle before reporting it
            if self._started_t is not None:
                self.hold(f"internal error: {exc!r}")
            s.end = f"internal error: {exc!r}"
            raise
        self._finish_counts()
        return s

    def _begin_pass(self, kind: str, todo: list[int], continues: tuple[str, ...] = ()) -> None:
        """A pass over the field starts: in the log (/mission/pass) and the summary."""
        assert self.log is not None
        ids = [self.weeds.ids[i] for i in todo]
        rec = self.passes.begin(kind, len(ids))
        self._pass_t = self.now()
        self.log.mission_pass(
            rec.number, kind, ids, len(self.plan.waypoints), continues, t=self.log_time()
        )
        self._event(
            "info",
            f"pass {rec.number} ({kind}): {len(ids)} weeds to visit"
            + (f", continuing {', '.join(continues)}" if continues else ""),
        )

    def _revisit(self) -> bool:
        """At the end of a pass: another one for the weeds the plan covers that are not
        reported extracted, planned from here (mission.run.revisit), if ``--revisit`` allows
        one and any are left. False when the run ends here."""
        if self.passes.revisits_left <= 0 or self._tool_fault:
            return False
        todo = left_over(self.weeds)
        pose = self._pose_now()
        if not todo or pose is None or self.target is None:
            return False
        # (the area targets the camera refined are revisited where it saw them, as points)
        plan = self.camera.refined_plan(self.plan, self._robot, self.frame)
        try:
            rest, why = revisit_plan(
                plan,
                self.weeds,
                pose,
                ardupilot=self.target.is_ardupilot,
                acceptance_radius_m=self.acceptance_radius_m,
            )
        except (MissionError, ValueError) as exc:
            self._event("warning", f"no revisit pass: {exc}")
            return False
        if why is not None:  # (--force was for the plan given, not for one made here)
            self._event("warning", f"no revisit pass: its plan fails validation: {why}")
            return False
        self.set_plan(rest)
        tool = self.tool
        for i in todo:
            if tool is not None and not tool.allow_again(self.weeds.ids[i]):
                continue  # (still waiting for its answer: drained before, so not expected)
            self.weeds.again(i)
            self.scheduler.fired[i] = False
        self.triggers.to_refresh.clear()
        planned = [i for i in todo if self.weeds.ids[i] not in self.weeds.unreachable]
        self._begin_pass("revisit", planned)
        self.handover = SegmentHandover(
            self._send, self.target, self.now, self._event, on_switched=self._count_upload
        )
        # As at the run's start: HOLD, upload, MISSION_START (ArduPilot ignores a switch to
        # AUTO while in AUTO, so a finished mission is left for HOLD first)
        self.commands.set_mode(
            Role.HOLD, "switch to HOLD for the revisit pass", lambda: self.vehicle.mode
        )
        uploads = self.summary.uploads
        self._first_upload()
        self.summary.uploads += uploads
        self._complete = False  # (after the upload: nothing of the last pass's end counts)
        self.commands.command(
            mavlink.MAV_CMD_MISSION_START,
            0.0,
            0.0,
            what="start the revisit pass",
            done=lambda: self.vehicle.armed and self.vehicle.in_mode(Role.MISSION),
        )
        self._pass_t = self.now()
        return True

    def _wait_tool_alive(self) -> None:
        tool = self.tool
        assert tool is not None
        deadline = Deadline(self.now, self.cfg.sync_timeout_s)
        while not deadline.expired() and not tool.tool_alive():
            self._pump(0.002)
        if not tool.tool_alive():
            raise MissionError(
                "no heartbeat from the extraction tool on CAN (is it powered and "
                "on the bus given with --can?)"
            )
        if tool.tool_state == ToolState.FAULT:
            raise MissionError(f"the extraction tool reports FAULT ({tool.tool_fault.name})")

    def _drive(self) -> None:
        assert self._started_t is not None
        s, v = self.summary, self.vehicle
        limit = (self._pass_t or self._started_t) + self._max_time()
        while True:
            self._pump(0.0005)
            now = self.now()
            self.triggers.tick(now)
            self._maybe_trigger(now)
            self.manage_speed(now)
            if not self._complete and self.handover.stopped_at_end(
                now, v.mission_seq, self.estimator, self.route
            ):
                self._complete = True
            self._maybe_next_segment()
            if self._segments_done():
                n = self.cfg.max_segments
                self.hold(f"drove the first {n} segments (--segments {n})")
                self._drain_tool()
                s.end = f"stopped after {n} of {self.handover.count} segments (--segments)"
                s.ok = True
                self._segments_stop = True
                return
            if self.tool is not None and self.tool.tool_state == ToolState.FAULT:
                self._tool_fault = True
            if self._tool_fault and self.cfg.hold_on_tool_fault:
                self.hold("the extraction tool is in FAULT")
                raise MissionError("the extraction tool reported FAULT; vehicle stopped")
            if self._complete:
                self._drain_tool()
                s.end = "mission complete"
                s.ok = True
                return
            if v.heartbeat_t is not None and now - v.heartbeat_t > self.cfg.link_lost_s:
                raise MissionError(
                    f"no HEARTBEAT from the vehicle for {now - v.heartbeat_t:.0f} s: link lost"
                )
            if now > limit:
                raise MissionError(f"the mission did not end within {self._max_time():.0f} s")
            if not v.armed and v.heartbeat_t is not None and v.heartbeat_t > self._started_t + 1.0:
                raise MissionError("the vehicle disarmed during the mission")

    def _segments_done(self) -> bool:
        """``max_segments`` segments driven: the rover has taken up the one after them."""
        n = self.cfg.max_segments
        return n is not None and self.handover.seg.index >= n

    def _drain_tool(self) -> None:
        """Let the last triggers finish, and the tool answer any it was given up on
        (``no_ack``, it may still act), so the log holds every answer the tool sent. Bounded
        by the client's own budget on the vehicle clock (30 s of wall as a safety net)."""
        tool = self.tool
        if tool is None:
            return
        budget = (tool.max_resends + 1) * tool.ack_timeout_s + tool.result_timeout_s
        deadline = Deadline(self.now, budget + 0.5, 30.0)
        while not tool.settled() and not deadline.expired():
            self._pump(0.001)

    def _finish_counts(self) -> None:
        s = self.summary
        if self.tool is not None:
            s.resends = self.tool.stats.resends
        s.not_triggered = int((~self.scheduler.fired).sum())
        if self.camera.area.any():
            s.camera = {**self.camera.counts(), "not_detected": self.camera.not_detected()}
        s.extracted_reachable = self.weeds.extracted_reachable()
        if self._started_t is not None:
            s.field_time_s = self.now() - self._started_t
        s.paused_s += self.triggers.end_pause(self.now())
        s.passes = [r.as_dict() for r in self.passes.records]
        s.continues = list(self.continues)
