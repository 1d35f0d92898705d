"""The companion computer's loop: upload, arm, start, follow, trigger, log, finish.

One thread owns the MAVLink socket: it reads every message, keeps the clock, the estimator
and the mission state, polls the tool client and fires triggers. Mission transfers (the
first upload and each later segment) run in a worker thread on a
:class:`~mission.run.queuelink.QueueLink` that the loop feeds, so a segment upload while
driving never stops the telemetry or the triggering. Every time is the vehicle's clock
(:class:`~mission.run.clock.VehicleClock`).

The loop never sees ground truth: it estimates where the tool is and asks the tool, which
answers on CAN whether it extracted the weed.
"""

from __future__ import annotations

import contextlib
import math
import queue
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from link.can.protocol import Protocol, ProtocolError, ToolState, ToolStatus, Trigger
from link.can.tool_client import Outcome, ToolClient, TriggerOutcome
from link.mavlink import mavutil
from link.mavlink.connection import MavLink, Target
from link.mavlink.errors import LinkError, TransferError
from link.mavlink.heading import plan_yaw_from_heading_deg, plan_yaw_from_mavlink_yaw
from link.mavlink.items import MissionItem, MissionResult, MissionType
from link.mavlink.mission_client import MissionClient, RttEstimator
from link.sim import lockstep as lockstep_proto
from mission.errors import MissionError
from mission.geo import EnuFrame
from mission.planfile import plan_origin
from mission.run.canlog import RecordingBus
from mission.run.clock import VehicleClock
from mission.run.estimator import ToolEstimator
from mission.run.lag import Deadline, LagMonitor
from mission.run.lockstep import LockstepPeer
from mission.run.queuelink import QueueLink
from mission.run.segments import Segment, plan_segments
from mission.run.triggers import ToolReach, TriggerScheduler, offsets
from replay.logformat import RunLogWriter

mavlink = mavutil.mavlink

ROVER_MODES = {
    0: "MANUAL",
    1: "ACRO",
    3: "STEERING",
    4: "HOLD",
    5: "LOITER",
    6: "FOLLOW",
    7: "SIMPLE",
    10: "AUTO",
    11: "RTL",
    12: "SMART_RTL",
    15: "GUIDED",
}
MODE_HOLD, MODE_AUTO = 4, 10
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


@dataclass(frozen=True)
class LoopConfig:
    extraction_time_s: float = 0.2  # the tool's actuation time (busy per weed)
    margin_m: float = 0.03  # kept clear of the footprint's along-track edges
    stale_after_s: float = 0.5  # no GNSS fix for this long: triggering pauses
    ack_timeout_s: float = 0.05  # first guess; adapted to the measured CAN round trip
    max_resends: int = 2
    result_timeout_s: float = 10.0  # after the ack (the tool may wait for its weed to arrive)
    # The tool times each extraction from the trigger's along-track distance (its own
    # odometer): triggers go out this long (vehicle seconds at the current speed) before the
    # weed reaches the footprint. None: a tool that acts on receipt, triggered at the moment.
    trigger_ahead_s: float | None = 0.25
    # Speed while a weed comes under the tool (None: the plan's speed throughout). The
    # rover travels v x extraction_time while the tool works, so the slower it passes a
    # weed, the more estimate error the footprint absorbs: 0.6 m/s leaves 90 mm either side
    # for the 0.3 m x 0.2 s tool, against 70 mm at 0.8 (GNSS alone: 20 mm 1-sigma). Sent as
    # MAV_CMD_DO_CHANGE_SPEED when a weed is ``approach_m`` ahead, the plan's speed after.
    weed_speed_mps: float | None = 0.6
    approach_m: float = 0.8  # m ahead of the tool centre: room to slow down first
    # A weed that would pass within this of the footprint's side is left for its planned pass
    # when that is still to come (an incidental pass on a neighbouring leg must not use up
    # the weed's one trigger on a likely miss). About 3 sigma of the lateral estimate error.
    edge_m: float = 0.05
    extra_latency_s: float = 0.0  # added to the measured link latency (e.g. a GNSS delay)
    # A weed beyond a cusp (the end of a reverse spur's forward leg) is triggered for this
    # far before the cusp: the rover may turn back a little short of it (ArduPilot's and the
    # simulator's finish-line tolerance, 2 cm) and the estimate is good to ~2 cm, so the tool's
    # odometer reaches the mark before the rover backs out (it counts distance, not direction).
    cusp_slack_m: float = 0.05
    # A trigger sent ahead carries a distance predicted along a track extrapolated from the
    # current turn rate; where the track changes curvature (a row start after a U-turn) that
    # prediction is centimetres off. When the weed is this close ahead of the tool centre the
    # loop sends the trigger once more with its fresh estimate (same Seq: a refresh), which a
    # distance-timed tool uses if it has not started on the weed. None: no refresh.
    refresh_m: float | None = 0.3
    capacity: int | None = None  # mission items the vehicle holds (None: ask it)
    verify: bool = True
    sync_timeout_s: float = 10.0  # wall seconds to wait for telemetry before starting
    link_lost_s: float = 10.0  # vehicle seconds without HEARTBEAT before giving up
    max_time_s: float | None = None  # vehicle seconds for the whole mission (None: from plan)
    hold_on_tool_fault: bool = True
    rate: float | None = None  # vehicle clock rate if known (else SIM_SPEED, else measured)
    lockstep: bool = True  # report progress to a simulator that offers lockstep


@dataclass
class RunSummary:
    weeds: int = 0
    reachable: int = 0
    triggered: int = 0
    outcomes: Counter = field(default_factory=Counter)
    resends: int = 0
    refreshes: int = 0
    not_triggered: int = 0
    segments: int = 1
    uploads: int = 0
    paused_s: float = 0.0
    pauses: int = 0
    field_time_s: float = 0.0
    wall_time_s: float = 0.0
    late_triggers: int = 0  # reached the tool after it should have started (mission/run/lag.py)
    lag_max_s: float = 0.0  # the loop's largest lag behind a message's stamp, vehicle s
    lockstep: bool = False  # the simulator waited for the loop (docs/run.md)
    extracted_reachable: int | None = None  # reachable weeds the tool reports extracted
    end: str = ""
    ok: bool = False
    log: str = ""
    validation: str = "valid"  # the plan check's verdict (mission.certify), first line
    forced: bool = False  # driven although the plan failed it (--force)

    def as_dict(self) -> dict[str, Any]:
        """The summary as JSON-ready values (``mission run --json``)."""
        return {
            "end": self.end,
            "ok": self.ok,
            "weeds": self.weeds,
            "reachable": self.reachable,
            "triggered": self.triggered,
            "outcomes": dict(self.outcomes),
            "not_triggered": self.not_triggered,
            "resends": self.resends,
            "refreshes": self.refreshes,
            "segments": self.segments,
            "uploads": self.uploads,
            "pauses": self.pauses,
            "paused_s": round(self.paused_s, 3),
            "field_time_s": round(self.field_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "extracted_reachable": self.extracted_reachable,
            "late_triggers": self.late_triggers,
            "lag_max_s": round(self.lag_max_s, 3),
            "lockstep": self.lockstep,
            "log": self.log,
            "validation": self.validation,
            "forced": self.forced,
        }

    def removal_pct(self) -> float:
        """Reachable weeds the tool reports extracted, % of the plan's reachable weeds (an
        unreachable weed the tool happened to get on the way does not count)."""
        ext = self.extracted_reachable
        if ext is None:
            ext = self.outcomes.get("extracted", 0)
        return 100.0 * min(ext, self.reachable) / self.reachable if self.reachable else 100.0

    def lines(self) -> list[str]:
        o = self.outcomes
        ext = o.get("extracted", 0)
        rate = self.removal_pct() if self.reachable else 0.0
        return [
            f"mission run: {self.end}",
            f"  weeds {self.weeds} ({self.reachable} reachable), triggered {self.triggered}, "
            f"extracted {ext} ({rate:.1f} % of reachable, as the tool reports)",
            f"  missed {o.get('missed', 0)}, fault {o.get('fault', 0)}, no ack "
            f"{o.get('no_ack', 0)}, never triggered {self.not_triggered}, re-sends "
            f"{self.resends}",
            f"  field time {self.field_time_s:.1f} s (vehicle clock), wall {self.wall_time_s:.1f} s, "
            f"segments {self.segments}, uploads {self.uploads}",
            f"  triggering paused {self.pauses} times, {self.paused_s:.1f} s in all",
            f"  late triggers {self.late_triggers}, largest lag {1000 * self.lag_max_s:.0f} ms "
            f"(vehicle clock){', lockstep with the simulator' if self.lockstep else ''}",
            f"  log {self.log}",
            *([f"  FORCED: the plan failed validation ({self.validation})"] if self.forced else []),
        ]


class _Transfer:
    """One mission transfer in a worker thread; ``error`` holds what it raised."""

    def __init__(self, name: str, fn: Callable[[], Any]) -> None:
        self.name = name
        self.error: BaseException | None = None
        self.result: Any = None
        self._fn = fn
        self.thread = threading.Thread(target=self._run, name=f"transfer {name}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.result = self._fn()
        except BaseException as exc:  # reported to the loop, which decides
            self.error = exc

    @property
    def done(self) -> bool:
        return not self.thread.is_alive()


class CompanionLoop:
    """Drives one mission; :meth:`run` returns the summary (raises MissionError on failure)."""

    def __init__(
        self,
        link: MavLink,
        target: Target,
        plan: dict[str, Any],
        log_path: str,
        config: LoopConfig | None = None,
        *,
        retries: int = 10,
        timeout_s: float = 10.0,
        out: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
    ) -> None:
        self.cfg = config or LoopConfig()
        self.link, self.target, self.plan = link, target, plan
        self.log_path = log_path
        self.out = out
        self._retries, self._timeout_s = retries, timeout_s
        robot = plan["robot"].get("robot", {})
        self.tool_width = float(robot.get("tool_width_m", 0.6))
        self.tool_length = float(robot.get("tool_length_m", 0.3))
        self.antenna_to_tool = float(robot.get("antenna_to_tool_m", 0.0))
        self.frame = EnuFrame(plan_origin(plan))
        self.clock = VehicleClock(self.cfg.rate, fixed=self.cfg.rate is not None)
        self.estimator = ToolEstimator(self.antenna_to_tool)
        weeds = plan["weeds"]
        self.weed_ids = [str(w["id"]) for w in weeds]
        self.weeds_xy = np.array([[w["x"], w["y"]] for w in weeds], dtype=float).reshape(-1, 2)
        self.scheduler = TriggerScheduler(
            self.weeds_xy,
            ToolReach(
                self.tool_width, self.tool_length, self.cfg.extraction_time_s, self.cfg.margin_m
            ),
        )
        self._done_weeds = np.zeros(len(self.weeds_xy), dtype=bool)  # the tool answered
        self._planned_wp = _planned_pass(plan, self.weeds_xy)  # waypoint of the closest pass
        # reverse spurs: the leg from waypoint k is driven backwards (yaw unchanged)
        self._reverse_from = np.array(
            [bool(w.get("reverse", False)) for w in plan["waypoints"]], dtype=bool
        )
        self._wp_xy = np.array([[w["x"], w["y"]] for w in plan["waypoints"]], dtype=float).reshape(
            -1, 2
        )
        self._rejections: Counter = Counter()  # REJECTED answers per weed index
        self._unreachable = {str(u["id"]) for u in plan.get("unreachable", [])}
        self._extracted: set[str] = set()  # weed ids the tool reported extracted
        self.summary = RunSummary(
            weeds=len(weeds),
            reachable=len(weeds) - len({u["id"] for u in plan.get("unreachable", [])}),
        )
        self._qlink = QueueLink(link, self.clock)
        self._ls = LockstepPeer(enabled=self.cfg.lockstep)
        self.lag = LagMonitor()
        self._transfer: _Transfer | None = None
        self._proto = Protocol()
        self._inner_bus: can.BusABC | None = None
        self._bus: RecordingBus | None = None
        self._attempts: Counter = Counter()
        self.log: RunLogWriter | None = None
        self._opening_events: list[tuple[str, str, str]] = []  # (level, text, name) at log open
        self.tool: ToolClient | None = None
        # vehicle state
        self.armed = False
        self.mode = -1
        self.heartbeat_t: float | None = None
        self.mission_seq = -1
        self.fix_type = 0
        self.satellites = 0
        self.sim_speed: float | None = None
        self.epoch_offset_s: float | None = None
        self._last_gpi: Any = None
        self.statustexts: list[str] = []
        # mission state
        self.segments: list[Segment] = []
        self.seg: Segment | None = None
        self.target_wp = 0
        self._next_seg_uploading = False
        self._complete = False
        self._started_t: float | None = None
        self._paused_since: float | None = None
        self._tool_fault = False
        self._can_rtt: float | None = None
        self._last_iter_t: float | None = None
        self._step_s = 0.01
        self._acks: list = []
        self._decided_t = -math.inf
        self._to_refresh: set[int] = set()  # weeds triggered ahead, not refreshed yet
        self._stopping = False
        self._handover_wp = 0
        self._speed_cmd: float | None = None  # the speed last commanded (None: the plan's)
        self._speed_acked = True
        self._speed_sent = -math.inf  # vehicle time of the last DO_CHANGE_SPEED
        self._retarget_seq: int | None = None  # mission seq the rover must head for now
        self._retarget_sent = -math.inf  # vehicle time of the last MISSION_SET_CURRENT for it
        self._seg_done = False  # the active (not last) segment ran out before the next came
        self._still_since: float | None = None
        self._committed = threading.Event()  # the worker's upload of the next segment ended
        self._switched = threading.Event()  # ... and the loop reads the new numbering

    # ------------------------------------------------------------------ clock

    def now(self) -> float:
        return self.clock.now()

    def log_time(self) -> float:
        """The log's clock: the vehicle clock, shifted to Unix time when the vehicle says."""
        return self.now() + (self.epoch_offset_s or 0.0)

    # ------------------------------------------------------------------ messages

    def _send(self, msg) -> None:
        """Send to the vehicle (the next lockstep report covers it)."""
        self.link.send(msg)
        self._ls.dirty = True

    def _pump(self, wall_timeout: float = 0.0005, max_msgs: int = 200) -> None:
        """Send queued transfer messages, read and handle what arrived (bounded).

        In lockstep (mission/run/lockstep.py) first the report of the step just handled, and
        reading stops at the next step's end (its LS_SYNC): one vehicle step per call."""
        # (in lockstep, between steps only: what the worker answers to a step's messages,
        # and the report that covers it, go out once the whole step has been handled)
        boundary = not (self._ls.active and self._ls.mid_step)
        if boundary and self._transfer is not None:
            self._transfer_done(self._transfer)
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
            self._handle(msg)
            n += 1
            if self._ls.step_done:
                break
            msg = self.link.recv(0.0)
        self._poll_tool()

    def _from_target(self, msg) -> bool:
        return msg.get_srcSystem() == self.target.system

    def _handle(self, msg) -> None:
        if not self._from_target(msg):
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
        handler = getattr(self, f"_on_{mtype.lower()}", None)
        if handler is not None:
            handler(msg)
        # after the handler: a worker woken by this message sees the state it changed
        if self._transfer is not None and not self._transfer.done and mtype in _TRANSFER_TYPES:
            self._qlink.feed(msg)

    def _on_heartbeat(self, msg) -> None:
        if msg.get_srcComponent() != self.target.component:
            return
        self.heartbeat_t = self.now()
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.mode = int(msg.custom_mode)

    def _on_system_time(self, msg) -> None:
        if msg.time_unix_usec and self.epoch_offset_s is None and self.log is None:
            self.epoch_offset_s = msg.time_unix_usec / 1e6 - msg.time_boot_ms / 1000.0

    def _on_named_value_float(self, msg) -> None:
        name = lockstep_proto.msg_name(msg)
        if name == lockstep_proto.ADVERT:
            self._ls.on_advert(float(msg.value))
        if name == "SIM_SPEED" and msg.value > 0 and self.cfg.rate is None:
            if self.sim_speed != msg.value:
                self.sim_speed = float(msg.value)
                self.clock.set_rate(self.sim_speed)  # a prior: slips show in the measured rate

    def _on_named_value_int(self, msg) -> None:
        if not self._ls.active or lockstep_proto.msg_name(msg) != lockstep_proto.SYNC:
            return
        if not self._ls.synced:
            self.clock.hold()
            self._qlink.vehicle_timeout_s = 0.25  # the worker's timeouts, on the vehicle clock
            self.summary.lockstep = True
            self._event("info", f"lockstep with the simulator (delay {self._ls.delay_s:g} s)")
        bus = self._bus if self.tool is not None else None
        self._ls.on_sync(
            int(msg.time_boot_ms), int(msg.value), (lambda: bus.rx_count) if bus else None
        )

    def _on_statustext(self, msg) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\x00")
        self.statustexts.append(text)
        self._event("info", f"vehicle: {text}")

    def _on_gps_raw_int(self, msg) -> None:
        self.fix_type = int(msg.fix_type)
        self.satellites = int(msg.satellites_visible)
        if msg.fix_type < 3:
            return
        t = msg.time_usec / 1e6 if msg.time_usec < 1e12 else self.now()
        lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0
        x, y, _ = self.frame.to_enu(lat, lon)
        h_acc = getattr(msg, "h_acc", 0) or 0
        sigma = h_acc / 1000.0 if h_acc > 0 else (msg.eph / 100.0 if msg.eph != 65535 else 1.0)
        speed = msg.vel / 100.0 if msg.vel != 65535 else None
        if speed is not None:
            speed *= self._speed_sign(msg.cog)
        self.estimator.update_fix(t, float(x), float(y), sigma, speed)
        if self.log is not None:
            self.log.fix(lat, lon, alt, horizontal_accuracy_m=sigma, t=self._lt(t))
            if self.estimator.initialised:
                ex, ey, eyaw = self.estimator.predict_pose(self.estimator.t)
                self.log.estimate(ex, ey, eyaw, self.estimator.tool_covariance(), t=self._lt(t))

    def _speed_sign(self, cog_cdeg: int) -> float:
        """-1 while the rover reverses, else +1: the filter's speed is along the heading.

        The receiver's ground speed is a magnitude; its course over ground flips by 180° on a
        reverse leg while the heading (the vehicle's yaw) does not. Without a course (slow,
        near a cusp) the plan's direction for the leg the rover is on decides."""
        if cog_cdeg != 65535 and self.estimator.initialised:
            course = float(plan_yaw_from_heading_deg(cog_cdeg / 100.0))
            yaw = float(self.estimator.state[2])
            return -1.0 if math.cos(course - yaw) < 0.0 else 1.0
        return -1.0 if self._leg_reverse() else 1.0

    def _leg_reverse(self) -> bool:
        """The plan drives the leg the rover is on (to ``target_wp``) backwards."""
        k = self.target_wp - 1
        return 0 <= k < len(self._reverse_from) and bool(self._reverse_from[k])

    def _reversing(self) -> bool:
        """On a reverse leg, or moving backwards (the filter's signed speed)."""
        return self._leg_reverse() or self.estimator.speed < -0.02

    def _forward_room(self, tool_xy: tuple[float, float]) -> float:
        """Distance the tool still drives forwards before the next cusp (inf: no cusp near).

        At the end of a forward leg into a reverse spur the rover stops: a weed beyond that
        stop never comes under the tool centre on this pass, and the tool's odometer (a
        magnitude) would go on counting on the way back."""
        n = len(self._wp_xy)
        k = self.target_wp
        if not 1 <= k < n or self._reverse_from[k - 1]:
            return math.inf
        room = math.hypot(*(self._wp_xy[k] - np.asarray(tool_xy)))
        for j in range(k, min(k + 4, n - 1)):  # a look-ahead is well under a few legs
            if self._reverse_from[j]:
                return room
            room += math.hypot(*(self._wp_xy[j + 1] - self._wp_xy[j]))
        return math.inf

    def _on_attitude(self, msg) -> None:
        self.estimator.update_heading(
            msg.time_boot_ms / 1000.0, float(plan_yaw_from_mavlink_yaw(msg.yaw))
        )

    def _on_global_position_int(self, msg) -> None:
        self._last_gpi = msg
        if self.log is None:
            return
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        x, y, _ = self.frame.to_enu(lat, lon)
        hdg = msg.hdg / 100.0 if msg.hdg != 65535 else math.nan
        yaw = float(plan_yaw_from_heading_deg(hdg)) if math.isfinite(hdg) else math.nan
        self.log.telemetry(
            lat=lat,
            lon=lon,
            alt=msg.alt / 1000.0,
            x=float(x),
            y=float(y),
            yaw=yaw,
            heading_deg=hdg,
            ground_speed_mps=math.hypot(msg.vx, msg.vy) / 100.0,
            mission_seq=self.mission_seq,
            mode=ROVER_MODES.get(self.mode, str(self.mode)),
            armed=self.armed,
            gps_fix_type=self.fix_type,
            satellites=self.satellites,
            t=self._lt(msg.time_boot_ms / 1000.0),
        )

    def _on_mission_current(self, msg) -> None:
        seq = int(msg.seq)
        if self._next_seg_uploading and self._shows_next_segment(msg):
            self._switch_segment()
        if self._retarget_seq is not None:
            self._retarget(seq)
        if seq != self.mission_seq:
            self.mission_seq = seq
            if self.log is not None:
                self.log.mission_current(seq, t=self.log_time())
        if self.seg is not None:
            wp = self.seg.waypoint_of(seq)
            if wp is not None:
                self.target_wp = wp

    def _shows_next_segment(self, msg) -> bool:
        """The vehicle runs the segment being uploaded: MISSION_CURRENT counts its items and
        points at its start (the vehicle restarts a replaced mission at its first item),
        which the old segment, driven past its handover, never does. MISSION_CURRENT streams
        at the telemetry rate, so the switch is seen at once even when the MISSION_ACK is
        lost, and the rover is put back on its leg before it has turned for the seam."""
        seg = self.seg
        if seg is None or seg.last or self._started_t is None:
            return False
        nxt = self.segments[seg.index + 1]
        total = getattr(msg, "total", None)
        seam_seq = nxt.waypoint_seqs[0]
        return (
            total is not None
            and int(total) == len(nxt.items)
            and int(msg.seq) <= seam_seq
            and seg.seq_of(seg.handover) > seam_seq
            and self.mission_seq > seam_seq
        )

    def _retarget(self, seq: int) -> None:
        """After a handover: MISSION_SET_CURRENT until the rover heads where it was heading.

        Sent from the loop, the moment the vehicle switched, and again for every
        MISSION_CURRENT that still shows an earlier item (at most every 20 ms of wall time),
        so neither a lost message nor a busy transfer worker sends the rover back to the
        seam it has already passed."""
        target = self._retarget_seq
        if target is None:
            return
        if seq >= target:
            self._retarget_seq = None
            return
        now = self.now()
        if now - self._retarget_sent >= 0.02:
            self._retarget_sent = now
            self._send(
                mavlink.MAVLink_mission_set_current_message(
                    self.target.system, self.target.component, target
                )
            )

    def _on_mission_item_reached(self, msg) -> None:
        seq = int(msg.seq)
        if self.log is not None:
            self.log.mission_reached(seq, t=self.log_time())
        seg = self.seg
        if seg is not None and self._started_t is not None and seq == seg.waypoint_seqs[-1]:
            if seg.last:
                self._complete = True
            else:
                self._seg_done = True
                self._event(
                    "warning",
                    f"segment {seg.index + 1} ended before the next one "
                    "was uploaded; the rover waits for it",
                )

    def _on_mission_ack(self, msg) -> None:
        # The vehicle switches to an uploaded mission when it acknowledges it: so does the
        # loop, at the same message, so later MISSION_CURRENTs are read in the new numbering.
        if (
            self._next_seg_uploading
            and int(msg.type) == MissionResult.ACCEPTED
            and int(getattr(msg, "mission_type", 0) or 0) == MissionType.MISSION
        ):
            self._switch_segment()

    def _switch_segment(self) -> None:
        """The next segment is the vehicle's mission now (its ACK, or the client confirmed
        the upload by reading the list back when the ACK was lost)."""
        if self._next_seg_uploading:
            assert self.seg is not None
            old, nxt = self.seg, self.segments[self.seg.index + 1]
            # where the rover must go on: the waypoint it was heading for (or, if it stopped
            # at the end of the old segment, the one after it)
            self._handover_wp = max(old.stop if self._seg_done else self.target_wp, nxt.first)
            self.seg = nxt
            if self._handover_wp > nxt.first:
                self._retarget_seq = nxt.seq_of(min(self._handover_wp, nxt.stop - 1))
                self._retarget_sent = -math.inf
                self._retarget(-1)
            self._next_seg_uploading = False
            self.summary.uploads += 1
            self._event(
                "info",
                f"segment {nxt.index + 1}/{len(self.segments)} active "
                f"(waypoints {nxt.first}..{nxt.stop - 1})",
            )
        self._switched.set()

    def _lt(self, t: float) -> float:
        return t + (self.epoch_offset_s or 0.0)

    def _event(self, level: str, text: str, *, echo: bool | None = None) -> None:
        """Log an event; warnings and errors are also printed unless ``echo`` is False."""
        if self.log is not None:
            self.log.event(level, text, t=self.log_time())
        if echo or (echo is None and level in ("warning", "error")):
            self.out(f"mission run: {level}: {text}")

    # ------------------------------------------------------------------ CAN

    def _on_frame(self, direction: str, frame: can.Message) -> None:
        log = self.log
        if log is None:
            return
        t = self.log_time()
        log.can_frame(
            direction, frame.arbitration_id, bytes(frame.data), extended=frame.is_extended_id, t=t
        )
        try:
            msg = self._proto.decode(frame)
        except ProtocolError:
            return
        if isinstance(msg, Trigger) and direction == "tx":
            key = (msg.weed_index, msg.seq)
            self._attempts[key] += 1
            x, y, yaw = (
                self.estimator.predict_pose(self.now())
                if self.estimator.initialised
                else (math.nan,) * 3
            )
            log.trigger(
                weed_index=msg.weed_index,
                weed_id=self._wid(msg.weed_index),
                can_seq=msg.seq,
                attempt=self._attempts[key],
                lateral_mm=msg.lateral_offset_m * 1000.0,
                along_mm=msg.along_track_m * 1000.0,
                x=x,
                y=y,
                yaw=yaw,
                t=t,
            )
        elif isinstance(msg, ToolStatus) and direction == "rx":
            log.tool_status(
                weed_index=msg.weed_index,
                weed_id=self._wid(msg.weed_index),
                can_seq=msg.seq,
                state=msg.state.name.lower(),
                result=msg.result.name.lower(),
                fault=msg.fault.name.lower(),
                t=t,
            )

    def _wid(self, index: int) -> str:
        return self.weed_ids[index] if 0 <= index < len(self.weed_ids) else f"#{index}"

    def _on_outcome(self, o: TriggerOutcome) -> None:
        self.summary.outcomes[o.outcome.value] += 1
        if o.outcome == Outcome.EXTRACTED:
            self._extracted.add(o.weed_id)
        if 0 <= o.weed_index < len(self._done_weeds):
            if o.outcome == Outcome.REJECTED and self._rejections[o.weed_index] < 3:
                # the tool never acted on it: the weed may be triggered again while it is
                # still ahead (honest, no ground truth involved), a few times at most
                self._rejections[o.weed_index] += 1
                self.scheduler.fired[o.weed_index] = False
            else:
                self._done_weeds[o.weed_index] = True  # no need to pass it slowly any more
        if o.t_acked is not None:
            rtt = o.t_acked - o.t_sent if o.sends == 1 else None
            if rtt is not None and rtt >= 0:
                self._can_rtt = rtt if self._can_rtt is None else 0.8 * self._can_rtt + 0.2 * rtt
        if o.outcome == Outcome.NO_ACK and self.log is not None:
            self.log.tool_status(
                weed_index=o.weed_index,
                weed_id=o.weed_id,
                can_seq=o.seq,
                state="ready"
                if self.tool is None or self.tool.tool_state is None
                else self.tool.tool_state.name.lower(),
                result="no_ack",
                fault="none",
                t=self.log_time(),
            )
        if o.outcome == Outcome.FAULT:
            self._tool_fault = True
            self._event("error", f"tool FAULT on weed {o.weed_id}: {o.detail}")
        elif o.outcome != Outcome.EXTRACTED:
            self._event("warning", f"weed {o.weed_id}: {o.outcome.value} ({o.detail})", echo=False)

    # ------------------------------------------------------------------ commands

    def _command(
        self,
        command: int,
        *params: float,
        what: str,
        done: Callable[[], bool] | None = None,
        tries: int = 10,
    ) -> None:
        """COMMAND_LONG until its COMMAND_ACK; MissionError if refused or unanswered.

        ``done`` tells from the HEARTBEAT that the command took effect, so a lost ack does
        not make us send a command twice that is not idempotent (MISSION_START restarts).
        Between tries 1.5 s of vehicle time passes (a heartbeat period and then some; 10 s of
        wall time at most, a safety net against a vehicle that stopped).
        """
        p = (list(params) + [0.0] * 7)[:7]
        for attempt in range(tries):
            if attempt and done is not None and done():
                return
            self._acks = []
            self._send(
                mavlink.MAVLink_command_long_message(
                    self.target.system, self.target.component, command, attempt, *p
                )
            )
            deadline = Deadline(self.now, 1.5, 10.0)
            while not deadline.expired():
                self._pump(0.002)
                if self._started_t is not None and not self._stopping:
                    self._maybe_trigger(self.now())  # the rover may be driving meanwhile
                for ack in self._acks:
                    if int(ack.command) != command:
                        continue
                    if int(ack.result) == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    self._await_statustext()  # the reason may follow the ack
                    texts = "; ".join(self.statustexts[-2:])
                    raise MissionError(
                        f"the vehicle refused to {what} (MAV_RESULT "
                        f"{int(ack.result)}){': ' + texts if texts else ''}"
                    )
        if done is not None and done():
            return
        raise MissionError(f"no answer from the vehicle to '{what}' after {tries} tries")

    def _await_statustext(self) -> None:
        """A refusal's STATUSTEXT may come with or just after its COMMAND_ACK: read on for a
        moment (0.2 s of vehicle time, 1 s of wall at most) so the reason is known."""
        n = len(self.statustexts)
        deadline = Deadline(self.now, 0.2, 1.0)
        while len(self.statustexts) == n and not deadline.expired():
            self._pump(0.002)

    def _on_command_ack(self, msg) -> None:
        self._acks.append(msg)
        if int(msg.command) == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self._speed_acked = True

    def _plan_speed(self) -> float:
        """The planned speed of the leg the rover is on (a waypoint's speed holds from it on)."""
        wps = self.plan["waypoints"]
        k = min(max(self.target_wp - 1, 0), len(wps) - 1)
        return float(wps[k].get("speed_mps", 0.0) or 0.0)

    def _manage_speed(self, now: float) -> None:
        """Pass weeds at ``weed_speed_mps`` (see LoopConfig), the plan's speed elsewhere.

        The command is fire-and-forget from the loop (it must not stop the triggering):
        re-sent every 0.3 s of vehicle time until acknowledged, and again while in a weed's
        approach the rover is still faster than asked (a mission DO_CHANGE_SPEED item met on
        the way sets the plan's speed back)."""
        cap = self.cfg.weed_speed_mps
        if cap is None or not self.estimator.initialised or self._stopping:
            return
        plan_v = self._plan_speed()
        want: float | None = None
        if plan_v > cap and not self._reversing() and self._weed_ahead(now):
            want = cap
        resend = now - self._speed_sent >= 0.3
        if want == self._speed_cmd:
            too_fast = want is not None and self.estimator.speed > want + 0.05
            if self._speed_acked and not (too_fast and resend):
                return
            if not resend:
                return
        speed = want if want is not None else plan_v
        if speed <= 0:
            return
        self._speed_cmd, self._speed_acked, self._speed_sent = want, False, now
        self._send(
            mavlink.MAVLink_command_long_message(
                self.target.system,
                self.target.component,
                mavlink.MAV_CMD_DO_CHANGE_SPEED,
                0,
                1.0,  # ground speed
                speed,
                -1.0,  # throttle unchanged
                0,
                0,
                0,
                0,
            )
        )

    def _weed_ahead(self, now: float) -> bool:
        """A planned weed not yet extracted lies between the tool and ``approach_m`` ahead."""
        x, y, yaw = self.estimator.predict_pose(now)
        half = self.tool_length / 2.0
        idx = self.scheduler.candidates_all((x, y), self.cfg.approach_m + self.tool_width)
        if len(idx) == 0:
            return False
        along, lateral = offsets((x, y, yaw), self.weeds_xy[idx])
        near = (
            (along >= -half)
            & (along <= self.cfg.approach_m)
            & (np.abs(lateral) <= self.tool_width / 2.0)
        )
        return bool(np.any(near & ~self._done_weeds[idx]))

    def _set_mode(self, mode: int, what: str) -> None:
        self._command(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            mode,
            what=what,
            done=lambda: self.mode == mode,
        )

    def hold(self, reason: str) -> bool:
        """Stop the vehicle (HOLD); True if it acknowledged."""
        self._stopping = True
        try:
            self._set_mode(MODE_HOLD, "switch to HOLD")
            self._event("warning", f"vehicle set to HOLD: {reason}")
            return True
        except (MissionError, LinkError) as exc:
            self._event("error", f"could not set HOLD ({exc}); stop the vehicle by hand")
            return False

    # ------------------------------------------------------------------ transfers

    def _client(self) -> MissionClient:
        # In lockstep a round trip costs a few loop steps of wall time, more on a busy
        # machine: a retransmission timeout of at least 0.2 s of wall (and 0.25 s of vehicle
        # time, see QueueLink) keeps a slow machine from causing retransmissions.
        rtt = RttEstimator(min_s=0.2) if self._ls.active else None
        return MissionClient(
            self._qlink,
            self.target,
            retries=self._retries,
            timeout_s=self._timeout_s,
            rtt=rtt,
            progress=False,
        )

    def _start_transfer(self, name: str, fn: Callable[[MissionClient], Any]) -> _Transfer:
        self._qlink.drain_inbox()
        client = self._client()
        self._qlink.started()
        self._transfer = _Transfer(name, lambda: fn(client))
        return self._transfer

    def _transfer_done(self, tr: _Transfer) -> bool:
        """Has the worker ended? In lockstep first let it react to what it was fed, so the
        answer is the same in the same vehicle step on any machine."""
        if self._ls.active:
            self._qlink.settle(0.05, done=lambda: tr.done)
        return tr.done

    def _wait_transfer(self, tr: _Transfer, wall_limit: float = 600.0) -> Any:
        end = time.monotonic() + wall_limit
        while not self._transfer_done(tr) and time.monotonic() < end:
            self._pump(0.002)
        if not tr.done:
            raise MissionError(f"{tr.name}: no end after {wall_limit:g} s")
        if tr.error is not None:
            raise tr.error
        return tr.result

    def _upload_and_verify(self, client: MissionClient, items: list[MissionItem]) -> None:
        client.upload(items, MissionType.MISSION)
        if self.cfg.verify:
            diffs = client.verify(items, MissionType.MISSION)
            if diffs:
                raise MissionError("verification failed: " + "; ".join(diffs[:3]))

    def _first_upload(self) -> None:
        """Upload the whole plan, or its first segment when the vehicle holds fewer items.

        The vehicle's capacity is what it says after refusing (ArduPilot's "Only N items are
        supported"); if that message is lost, the segment size is halved until one fits.
        """
        ardupilot = self.target.is_ardupilot
        whole = plan_segments(self.plan, 10**9, ardupilot=ardupilot)[0]
        capacity = self.cfg.capacity if self.cfg.capacity is not None else len(whole.items)
        for _ in range(12):
            try:
                segments = plan_segments(self.plan, capacity, ardupilot=ardupilot)
            except ValueError as exc:
                raise MissionError(str(exc)) from None
            self._certify_segments(segments, ardupilot)
            first = segments[0]
            tr = self._start_transfer(
                "upload", lambda c, f=first: self._upload_and_verify(c, list(f.items))
            )
            try:
                self._wait_transfer(tr)
                break
            except TransferError as exc:
                if exc.result != MissionResult.NO_SPACE:
                    raise
                told = exc.capacity is not None and exc.capacity < len(first.items)
                capacity = exc.capacity if told else len(first.items) // 2
                self._event(
                    "info",
                    f"the vehicle holds {'' if told else 'fewer than '}"
                    f"{capacity if told else len(first.items)} items, the plan needs "
                    f"{len(whole.items)}: driving it in segments",
                )
        else:
            raise MissionError("the vehicle refuses every mission size offered")
        self.segments = segments
        self.seg = self.segments[0]
        self.summary.segments = len(self.segments)
        self.summary.uploads = 1
        n = len(self.segments)
        self._event(
            "info",
            f"uploaded and verified {len(self.seg.items)} items"
            + (f" (segment 1 of {n})" if n > 1 else ""),
        )

    def _maybe_next_segment(self) -> None:
        tr = self._transfer
        if tr is not None and self._transfer_done(tr):
            self._transfer = None
            if tr.error is not None:
                self._next_seg_uploading = False
                raise MissionError(f"{tr.name} failed: {tr.error}")
        if self._next_seg_uploading and self._committed.is_set():
            self._switch_segment()
        seg = self.seg
        if seg is None or seg.last or self._transfer is not None or self._next_seg_uploading:
            return
        if self.target_wp < seg.handover:
            return
        nxt = self.segments[seg.index + 1]
        self._committed.clear()
        self._switched.clear()
        self._next_seg_uploading = True
        self._handover_wp = nxt.first
        self._event(
            "info",
            f"uploading segment {nxt.index + 1}/{len(self.segments)} "
            f"(the rover heads for waypoint {self.target_wp})",
        )

        def job(client: MissionClient) -> None:
            client.upload(list(nxt.items), MissionType.MISSION)
            self._committed.set()  # the loop switches now if it has not seen the ACK
            if not self._switched.wait(10.0):
                raise MissionError("the loop did not take up the uploaded segment")
            # The rover restarted at the seam; if it was already past it, put it back on track.
            # (the loop itself puts the rover back on its leg: see _retarget)
            # ran out of mission before the upload (maybe its last REACHED was lost)
            stopped = self._seg_done or abs(self.estimator.speed) < 0.05
            self._seg_done = False
            if stopped:
                self._worker_command(mavlink.MAV_CMD_MISSION_START, "restart the mission")
            if self.cfg.verify:
                diffs = client.verify(list(nxt.items), MissionType.MISSION)
                if diffs:
                    raise MissionError("verification failed: " + "; ".join(diffs[:3]))

        self._start_transfer(f"upload segment {nxt.index + 1}", job)

    def _worker_command(self, command: int, what: str, tries: int = 5) -> None:
        """COMMAND_LONG from a transfer worker (through the queue link)."""
        for attempt in range(tries):
            self._qlink.send(
                mavlink.MAVLink_command_long_message(
                    self.target.system, self.target.component, command, attempt, 0, 0, 0, 0, 0, 0, 0
                )
            )
            deadline = Deadline(self.clock.now, 1.0, 10.0)
            while not deadline.expired():
                msg = self._qlink.recv(0.05)
                if msg is None:
                    continue
                if msg.get_type() == "COMMAND_ACK" and int(msg.command) == command:
                    if int(msg.result) == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    raise MissionError(
                        f"the vehicle refused to {what} (MAV_RESULT {int(msg.result)})"
                    )
        raise MissionError(f"no answer from the vehicle to '{what}'")

    # ------------------------------------------------------------------ tool

    def _poll_tool(self) -> None:
        if self.tool is None:
            return
        if self._ls.active and self._ls.synced:
            # exactly the frames the tool had delivered by the step handled (lockstep)
            limit = max(self._ls.can_expected - self.tool.frames_read, 0)
            self.tool.poll(max_frames=limit, wait_wall_s=0.5)
        else:
            self.tool.poll()

    def _latency(self) -> float:
        """Vehicle seconds from deciding a trigger to the tool acting on it.

        The clock follows the least-delayed telemetry, so it already runs with the vehicle;
        what remains is the trigger's way to the tool: half the measured ack round trip.
        A slow telemetry link (a radio) adds its delay through ``extra_latency_s``.
        """
        if self._ls.active and self._ls.synced and self._ls.delay_s is not None:
            return self._ls.delay_s + self.cfg.extra_latency_s  # the simulator's fixed delay
        can_one_way = 0.5 * self._can_rtt if self._can_rtt is not None else 0.0
        return can_one_way + self.cfg.extra_latency_s

    def _maybe_trigger(self, now: float) -> None:
        tool = self.tool
        ahead = self.cfg.trigger_ahead_s is not None
        if tool is None or self._tool_fault or (tool.pending and not ahead):
            return
        if not self.estimator.initialised or self._started_t is None:
            return
        reason = None
        if self.estimator.fix_age(now) > self.cfg.stale_after_s:
            reason = f"no GNSS fix for {self.estimator.fix_age(now):.1f} s"
        elif not tool.tool_alive():
            err = self._bus.error
            reason = f"the tool's bus failed ({err})" if err else "no heartbeat from the tool"
        if reason is not None:
            if self._paused_since is None:
                self._paused_since = now
                self.summary.pauses += 1
                self._event("warning", f"triggering paused: {reason}", echo=False)
            return
        if self._paused_since is not None:
            paused = now - self._paused_since
            self.summary.paused_s += paused
            self._event("info", f"triggering resumed after {paused:.1f} s", echo=paused >= 1.0)
            self._paused_since = None
        if now - self._decided_t < 0.004:
            return  # decisions 4 ms apart in vehicle time are as good as continuous (< 4 mm)
        if self._reversing():
            # Backwards the predicted track runs against the heading: every weed a reverse leg
            # passes was passed (and triggered) on the way in, and no trigger is computed from
            # a track extrapolated backwards. The spur's weed is triggered on the forward leg.
            return
        self._decided_t = now
        # Re-send soon after a missing ack (a spurious re-send costs nothing: the tool
        # answers a duplicate by repeating itself), and fire a little before the centred
        # moment so a re-send still lands in the window; the first send matters most, so
        # the lead is at most an eighth of the window.
        if self._can_rtt is not None:
            tool.ack_timeout_s = min(max(1.5 * self._can_rtt + 0.005, 0.015), 0.3)
        speed = max(self.estimator.speed, 0.0)
        if ahead:
            self._trigger_ahead(tool, now, speed)
            return
        lead_s = 0.0
        if speed > 1e-3:
            window_s = max(self.tool_length - speed * self.cfg.extraction_time_s, 0.0) / speed
            lead_s = min(0.5 * tool.ack_timeout_s * tool.max_resends, window_s / 8.0)
        lead_m = speed * lead_s
        fire = self.scheduler.choose(
            self.estimator.predict_pose,
            now + self._latency(),
            lead_m=lead_m,
            step_s=self._step_s,
            gap_s=self._can_rtt or 0.0,
        )
        if fire is None:
            return
        self.scheduler.mark_fired(fire.index)
        lat = min(max(fire.lateral_m, -1.0), 1.0)
        along = min(max(fire.along_m, -5.0), 5.0)
        try:
            tool.trigger(self.weed_ids[fire.index], lateral_offset_m=lat, along_track_m=along)
            self.summary.triggered += 1
        except ValueError as exc:
            self._event("warning", f"trigger for {self.weed_ids[fire.index]} not sent: {exc}")

    def _trigger_ahead(self, tool: ToolClient, now: float, speed: float) -> None:
        """Trigger every weed that will pass under the tool soon (a distance-timed tool)."""
        assert self.cfg.trigger_ahead_s is not None
        budget_s = (tool.max_resends + 1) * tool.ack_timeout_s  # room for every re-send
        ahead_m = max(speed * max(self.cfg.trigger_ahead_s, 2.0 * budget_s), 0.05)
        if tool.tool_state == ToolState.DISARMED:
            return  # it would reject them: wait for its heartbeat to say it is armed again
        t_arrive = now + self._latency()
        self._refresh_triggers(tool, t_arrive, speed)
        fires = self.scheduler.ahead(self.estimator.predict_pose, t_arrive, speed, ahead_m)
        room = self._forward_room(self.estimator.predict_pose(t_arrive)[:2]) if fires else 0.0
        for fire in fires:
            edge = abs(fire.lateral_m) > self.tool_width / 2.0 - self.cfg.edge_m
            if edge and self._planned_wp[fire.index] > self.target_wp + 1:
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
            lat = min(max(fire.lateral_m, -1.0), 1.0)
            along = min(max(along, -5.0), 5.0)
            try:
                tool.trigger(self.weed_ids[fire.index], lateral_offset_m=lat, along_track_m=along)
                self.summary.triggered += 1
                late = self.lag.trigger_late_s(along, speed, self.cfg.extraction_time_s)
                if late > 0:
                    self._event(
                        "warning",
                        f"late trigger: weed {self.weed_ids[fire.index]} {1000 * late:.0f} ms "
                        f"late ({1000 * along:.0f} mm to go)",
                        echo=False,
                    )
                refresh = self.cfg.refresh_m
                if refresh is not None and along == fire.along_m and along > refresh:
                    self._to_refresh.add(fire.index)  # not when clamped to a cusp
            except (ValueError, RuntimeError) as exc:
                self._event("warning", f"trigger for {self.weed_ids[fire.index]} not sent: {exc}")

    def _refresh_triggers(self, tool: ToolClient, t_arrive: float, speed: float) -> None:
        """Re-send, once, each pending trigger whose weed is now ``refresh_m`` ahead, with the
        fresh estimate of its distance to go (see LoopConfig.refresh_m)."""
        if not self._to_refresh or self.cfg.refresh_m is None:
            return
        half = self.tool_length / 2.0
        for index in list(self._to_refresh):
            along, lat = self.scheduler.to_centre(
                self.estimator.predict_pose, t_arrive, speed, index
            )
            if along > self.cfg.refresh_m:
                continue
            self._to_refresh.discard(index)
            if along < -half or abs(lat) > 1.0:
                continue  # gone past (or far off): the tool decides with what it has
            if tool.refresh(self.weed_ids[index], lateral_offset_m=lat, along_track_m=along):
                self.summary.refreshes += 1

    # ------------------------------------------------------------------ the run

    def _sync(self) -> None:
        """Wait for the vehicle's clock (wall time: nothing else to go by) and a GNSS fix
        (vehicle time once the clock runs; the wall bound stays as a safety net)."""
        end = time.monotonic() + self.cfg.sync_timeout_s
        deadline: Deadline | None = None
        while time.monotonic() < end or (deadline is not None and not deadline.expired()):
            self._pump(0.01)
            if self.clock.synced and self.estimator.initialised and self.heartbeat_t is not None:
                return
            if deadline is None and self.clock.synced:
                deadline = Deadline(self.now, self.cfg.sync_timeout_s)
        what = "a GNSS fix (GPS_RAW_INT)" if self.clock.synced else "telemetry"
        raise MissionError(f"no {what} from the vehicle within {self.cfg.sync_timeout_s:g} s")

    def _max_time(self) -> float:
        if self.cfg.max_time_s is not None:
            return self.cfg.max_time_s
        ft = float(self.plan.get("metrics", {}).get("field_time_s", 0.0) or 0.0)
        return 3.0 * ft + 120.0 + 60.0 * max(len(self.segments) - 1, 0)  # uploads take time

    def _certify_segments(self, segments: list[Segment], ardupilot: bool) -> None:
        """Each segment's items as sent are the validated mission's (mission.certify)."""
        from mission.certify import require_segments

        require_segments(
            self.plan, segments, ardupilot=ardupilot, force=self.summary.forced, event=self._event
        )

    def note_forced(self, verdict: str) -> None:
        """The plan failed the plan check and ``--force`` drives it anyway: say so in the
        summary and, first thing, in the log (/events, name ``certify``, docs/mcap-topics.md)."""
        self.summary.forced = True
        self.summary.validation = verdict
        self._opening_events.append(
            ("warning", f"plan fails validation; driven anyway (--force): {verdict}", "certify")
        )

    def preflight(self) -> None:
        """Before anything is opened or written: the vehicle is idle, its clock and GNSS on."""
        self._pump(0.01)
        if self.heartbeat_t is None:
            self._sync_heartbeat()
        if self.armed:
            raise MissionError(
                f"the vehicle is armed ({ROVER_MODES.get(self.mode, self.mode)}): another "
                "mission is running or someone is driving it; disarm it first"
            )
        self._sync()

    def run(self, bus: can.BusABC) -> RunSummary:
        """Drive the mission with the tool on ``bus`` (the caller opened it and shuts it)."""
        wall0 = time.monotonic()
        if not self.estimator.initialised:
            self.preflight()
        self._inner_bus = bus
        self.log = RunLogWriter(
            self.log_path, plan=self.plan, clock=self.log_time, generator="weed-mission mission run"
        )
        self.summary.log = str(self.log_path)
        for level, text, name in self._opening_events:
            self.log.event(level, text, name=name, t=self.log_time())
        try:
            return self._run_logged(wall0)
        finally:
            self.summary.wall_time_s = time.monotonic() - wall0
            self.summary.lag_max_s = self.lag.stats.max_s
            self.summary.late_triggers = self.lag.stats.late_triggers
            with contextlib.suppress(LinkError, OSError):
                self._ls.detach(self.link.send)  # the simulator runs free from here
            tool, self.tool = self.tool, None
            if tool is not None:
                tool.close()
                self._bus.shutdown()
            self._event("info", f"run ended: {self.summary.end}")
            self.log.close()

    def _fix_ok(self) -> bool:
        """A 3D (or better) GNSS fix, fresh: what the autopilot's GPS pre-arm check wants."""
        return self.fix_type >= 3 and self.estimator.fix_age(self.now()) <= self.cfg.stale_after_s

    def _arm(self, tries: int = 3) -> None:
        """Arm once the GNSS fix is good; retry a refusal that came from a fix lost meanwhile.

        An autopilot refuses to arm without a fix (ArduPilot: "PreArm: GPS 1: Bad fix"), and a
        receiver can drop out for a moment at any time; so the loop waits (bounded by
        ``sync_timeout_s`` of wall time) for a fresh fix, and a refusal that names the GNSS is
        retried once the fix is back, at most ``tries`` times. Any other refusal is final.
        """
        for attempt in range(tries):
            deadline = Deadline(self.now, self.cfg.sync_timeout_s)
            if not self._fix_ok():
                self._event("info", "waiting for a GNSS fix before arming")
            while not self._fix_ok():
                if deadline.expired():
                    raise MissionError(
                        f"no GNSS fix to arm with within {self.cfg.sync_timeout_s:g} s "
                        f"(fix type {self.fix_type})"
                    )
                self._pump(0.01)
            try:
                self._command(
                    mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm", done=lambda: self.armed
                )
                return
            except MissionError as exc:
                gnss = any(w in str(exc).lower() for w in ("gps", "gnss", "fix"))
                if attempt + 1 >= tries or not gnss:
                    raise
                self._event("warning", f"{exc}; arming again once the GNSS fix is back")
                self._pump(0.05)  # let the fix that was refused show up here first

    def _sync_heartbeat(self) -> None:
        end = time.monotonic() + self.cfg.sync_timeout_s
        while self.heartbeat_t is None and time.monotonic() < end:
            self._pump(0.01)

    def _run_logged(self, wall0: float) -> RunSummary:
        s = self.summary
        self._event(
            "info",
            f"connected to {self.target.name}; plan with {len(self.weed_ids)} "
            f"weeds, {len(self.plan['waypoints'])} waypoints",
        )
        self._bus = bus = RecordingBus(self._inner_bus, self._on_frame)
        self.tool = ToolClient(
            bus,
            self.weed_ids,
            clock=self.now,
            ack_timeout_s=self.cfg.ack_timeout_s,
            max_resends=self.cfg.max_resends,
            result_timeout_s=self.cfg.result_timeout_s,
            armed=True,
            on_outcome=self._on_outcome,
        )
        try:
            self._first_upload()
            self._wait_tool_alive()
            self._arm()
            self.armed = True  # acknowledged; the next HEARTBEAT will say so too
            self._started_t = self.now()  # triggering is live while the start is confirmed
            self._command(
                mavlink.MAV_CMD_MISSION_START,
                0.0,
                0.0,
                what="start the mission",
                done=lambda: self.armed and self.mode == MODE_AUTO,
            )
            self._event("info", "armed; mission started")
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
        s = self.summary
        limit = self._started_t + self._max_time()
        while True:
            self._pump(0.0005)
            now = self.now()
            if self._last_iter_t is not None:
                self._step_s = 0.9 * self._step_s + 0.1 * min(
                    max(now - self._last_iter_t, 0.001), 0.2
                )
            self._last_iter_t = now
            self._maybe_trigger(now)
            self._manage_speed(now)
            self._check_stopped_at_end(now)
            self._maybe_next_segment()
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
            if self.heartbeat_t is not None and now - self.heartbeat_t > self.cfg.link_lost_s:
                raise MissionError(
                    f"no HEARTBEAT from the vehicle for {now - self.heartbeat_t:.0f} s: link lost"
                )
            if now > limit:
                raise MissionError(f"the mission did not end within {self._max_time():.0f} s")
            if (
                not self.armed
                and self.heartbeat_t is not None
                and self.heartbeat_t > self._started_t + 1.0
            ):
                raise MissionError("the vehicle disarmed during the mission")

    def _check_stopped_at_end(self, now: float) -> None:
        """The end of a mission (or segment) when its MISSION_ITEM_REACHED was lost: the rover
        heads for the last item, stands still and is within a couple of metres of it."""
        seg = self.seg
        if (
            seg is None
            or self._complete
            or self._seg_done
            or self.mission_seq != seg.waypoint_seqs[-1]
            or not self.estimator.initialised
        ):
            self._still_since = None
            return
        w = self.plan["waypoints"][seg.stop - 1]
        x, y, _ = self.estimator.predict_antenna(now)
        if abs(self.estimator.speed) > 0.03 or math.hypot(x - w["x"], y - w["y"]) > 2.0:
            self._still_since = None
            return
        if self._still_since is None:
            self._still_since = now
        elif now - self._still_since >= 3.0:
            if seg.last:
                self._complete = True
                self._event("info", "the rover stopped at the last waypoint: mission complete")
            else:
                self._seg_done = True
                self._event(
                    "warning",
                    f"segment {seg.index + 1} ended before the next one "
                    "was uploaded; the rover waits for it",
                )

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
        s.extracted_reachable = len(self._extracted - self._unreachable)
        if self._started_t is not None:
            s.field_time_s = self.now() - self._started_t
        if self._paused_since is not None:
            s.paused_s += self.now() - self._paused_since
            self._paused_since = None


def _planned_pass(plan: dict[str, Any], weeds_xy: np.ndarray) -> np.ndarray:
    """For each weed, the plan waypoint that ends the leg passing closest to it."""
    import shapely

    wps = plan["waypoints"]
    n = len(weeds_xy)
    if len(wps) < 2 or n == 0:
        return np.zeros(n, dtype=int)
    xy = np.array([[w["x"], w["y"]] for w in wps], dtype=float)
    line = shapely.LineString(xy)
    s = shapely.line_locate_point(line, shapely.points(weeds_xy))
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return np.minimum(np.searchsorted(cum, s, side="right"), len(wps) - 1).astype(int)
