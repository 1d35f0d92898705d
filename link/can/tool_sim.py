"""The simulated extraction tool: answers triggers on a CAN bus and decides, from ground truth,
whether each weed was extracted.

Only this simulator decides extraction: a weed is extracted when its *true* position stays
inside the tool footprint (see :mod:`link.can.footprint`) at every pose sampled while the tool
works, from actuation to ``extraction_time_s`` later. The trigger's offsets are the
companion's estimate; they are range-checked by the DBC and recorded, never trusted.

Ground truth comes through two plain inputs, so ``link`` needs no simulator or planner:
``truth_pose(t) -> (x, y, yaw)``, the true GNSS-antenna pose in ENU at clock time ``t`` (the
tool only ever asks for ``t`` = the current clock reading, so a live simulator can answer
from its current state), and ``weed_truth``, weed index -> true (x, y).

Time is the injectable ``clock`` (seconds); the tool does work only inside :meth:`ToolSim.poll`,
which the owner calls often (every few ms of clock time, and at least ~5 times per extraction).

**Distance-triggered actuation.** Given an ``odometer`` (metres the tool has travelled: on
the robot, a wheel encoder; in the simulator, the car's odometer), the tool acts on the
trigger's along-track distance the way a real implement controller does: it acknowledges
the trigger at once, notes where on its own odometer the weed will be under the tool centre
and starts the extraction when the weed arrives there, centred over the extraction time. So
the companion may send the trigger well ahead of the weed, with time for re-sends, and no
latency of the link or of the companion's loop turns into a position error. One actuation
serves every queued weed that lies inside the footprint (with ``margin_m`` to spare) for the
whole extraction; when the next weed needs the tool soon after, the start moves earlier in
its window so that both fit. A weed whose window passed before the tool could start (it was
busy or disarmed meanwhile, or the trigger came too late) is answered REJECTED once it is no
longer under the tool.
Without an odometer the tool actuates on receipt (a bench tool that cannot measure travel).

Run it as a separate process on a bus (it prints ``READY <spec for the companion>``)::

    python -m link.can.tool_sim --can slcan-server:127.0.0.1:0 --tool-width 0.6 \\
        --tool-length 0.3 --scenario scenario.json
"""

from __future__ import annotations

import argparse
import heapq
import json
import random
import signal
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can

from link.can.bus import FrameReader, open_bus, parse_can_spec
from link.can.footprint import Pose2, ToolFootprint
from link.can.protocol import (
    HEARTBEAT_TIMEOUT_CYCLES,
    CompanionHeartbeat,
    FaultCode,
    Protocol,
    ProtocolError,
    ToolHeartbeat,
    ToolMessage,
    ToolState,
    ToolStatus,
    Trigger,
    TriggerResult,
)
from link.can.slcan_server import SlcanServerBus
from link.errors import LinkInputError
from link.jsonio import get_list, numbers, read_json

Clock = Callable[[], float]
PoseSource = Callable[[float], Pose2]


ABANDON_AFTER_S = 5.0  # companion silence (clock s) after which queued triggers are dropped


@dataclass(frozen=True)
class ToolFaults:
    """Faults to inject; all drawn from one seeded generator, so runs repeat exactly."""

    drop_fraction: float = 0.0  # trigger frames ignored, re-sends included; 1.0 = never answers
    answer_delay_s: float = 0.0  # each trigger is handled this late: late ack, late actuation
    fault_after: int | None = None  # the n-th actuation (1-based) ends in FAULT, which latches
    heartbeat: bool = True  # send ToolHeartbeat frames
    seed: int = 0
    # an extraction of a weed that stayed under the tool still fails (MISSED) this often: a
    # tool that misses some weeds at random (the reference thesis's robot got 92.4 %). Drawn
    # per weed and attempt from its own generator (seeded), so the other faults' draws and
    # the runs without misses are unchanged.
    miss_fraction: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop_fraction <= 1.0:
            raise ValueError(f"drop_fraction must be in [0, 1], got {self.drop_fraction}")
        if not 0.0 <= self.miss_fraction <= 1.0:
            raise ValueError(f"miss_fraction must be in [0, 1], got {self.miss_fraction}")
        if self.answer_delay_s < 0:
            raise ValueError("answer_delay_s must be >= 0")
        if self.fault_after is not None and self.fault_after < 1:
            raise ValueError("fault_after counts actuations from 1")


@dataclass(frozen=True)
class Actuation:
    """One finished extraction attempt, with the ground truth that decided it."""

    trigger: Trigger
    t_start: float
    t_end: float
    result: TriggerResult
    tool_pose_start: Pose2  # true tool centre (x, y, yaw) at actuation
    weed_offset_start: tuple[float, float] | None  # true (along, lateral) of the weed then
    samples: int  # poses sampled during the attempt
    weed_offset_end: tuple[float, float] | None = None  # ... and at the end of the attempt
    t_received: float = 0.0  # when the trigger frame arrived
    expected_start_mm: float | None = None  # odometer: the weed's distance ahead at the start
    speed_mps: float = 0.0  # the tool's odometer speed at the start

    def as_dict(self) -> dict:
        """JSON-ready, for the simulator's summary of what went wrong (a debugging aid)."""

        def mm(o: tuple[float, float] | None) -> list[int] | None:
            return None if o is None else [round(1000 * o[0]), round(1000 * o[1])]

        return {
            "weed": self.trigger.weed_index,
            "seq": self.trigger.seq,
            "result": self.result.name.lower(),
            "t_received": round(self.t_received, 3),
            "t_start": round(self.t_start, 3),
            "sent_mm": [
                round(1000 * self.trigger.along_track_m),
                round(1000 * self.trigger.lateral_offset_m),
            ],
            "true_start_mm": mm(self.weed_offset_start),
            "true_end_mm": mm(self.weed_offset_end),
            "expected_start_mm": None
            if self.expected_start_mm is None
            else round(self.expected_start_mm),
            "speed_mps": round(self.speed_mps, 3),
        }


@dataclass
class _Job:
    trigger: Trigger
    t_received: float
    last_status: ToolStatus | None = None
    odo_received: float = 0.0  # odometer reading when the frame arrived
    mark_m: float = 0.0  # odometer reading at which the weed is under the tool centre
    odo_start: float | None = None  # odometer reading at the start
    speed_start: float = 0.0
    t_start: float = 0.0
    t_end: float = 0.0
    pose_start: Pose2 = (0.0, 0.0, 0.0)
    inside: list[bool] = field(default_factory=list)


class ToolSim:
    """The tool's firmware, simulated. Owns nothing but its bus reader; close() to stop it."""

    def __init__(
        self,
        bus: can.BusABC,
        *,
        truth_pose: PoseSource,
        weed_truth: Mapping[int, tuple[float, float]],
        tool_width_m: float,
        tool_length_m: float,
        antenna_to_tool_m: float = 0.0,
        extraction_time_s: float = 0.2,
        clock: Clock = time.monotonic,
        faults: ToolFaults = ToolFaults(),
        require_armed: bool = True,
        dedupe_window_s: float = 10.0,
        protocol: Protocol | None = None,
        odometer: Callable[[], float] | None = None,
        margin_m: float = 0.03,
    ) -> None:
        if extraction_time_s < 0:
            raise ValueError("extraction_time_s must be >= 0")
        self.footprint = ToolFootprint(tool_width_m, tool_length_m, antenna_to_tool_m)
        self.extraction_time_s = extraction_time_s
        self.faults = faults
        self.require_armed = require_armed
        # A trigger equal to an answered one seen this recently is a re-send; older ones are
        # forgotten, so a new session may reuse (weed index, seq) pairs.
        self.dedupe_window_s = dedupe_window_s
        self._bus = bus
        self._reader = FrameReader(bus)
        self._truth_pose = truth_pose
        self._weed_truth = weed_truth
        self._clock = clock
        self._proto = protocol or Protocol()
        self._rng = random.Random(faults.seed)
        self._miss_rng = random.Random(f"miss-{faults.seed}")
        self._hb_period = self._proto.cycle_time_s(ToolHeartbeat)
        self._companion_timeout = HEARTBEAT_TIMEOUT_CYCLES * self._proto.cycle_time_s(
            CompanionHeartbeat
        )
        self._jobs: dict[tuple[int, int], _Job] = {}
        self._events: list[tuple[float, int, str, tuple[int, int]]] = []
        self._event_count = 0
        self._active: list[_Job] = []  # the weeds of the extraction under way
        self._queue: list[_Job] = []  # accepted, waiting for their weed to arrive
        self._odometer = odometer
        self.margin_m = margin_m
        self._odo_t: float | None = None
        self._odo_s = 0.0
        self._speed = 0.0  # m/s, from the odometer
        self._poll_dt = 0.0
        self._companion_seen: float | None = None
        self._companion_armed = False
        self._fault = FaultCode.NONE
        self._hb_counter = 0
        self._next_hb = clock()
        self._rx_held: list[can.Message] = []  # read from the bus, not handled yet
        self.frames_received = 0  # frames handled by poll()
        self.frames_sent = 0
        self.actuations: list[Actuation] = []
        self.extractions = 0  # finished attempts, as the heartbeat reports them
        self.counts = {
            "triggers": 0,
            "dropped": 0,
            "duplicates": 0,
            "refreshed": 0,  # re-marked by a later AlongTrack before the extraction started
            "rejected": 0,
            "late": 0,  # rejected because the weed had passed before the tool could start
            "malformed": 0,
            "send_errors": 0,
            "random_misses": 0,  # inside the footprint, missed anyway (miss_fraction)
            "abandoned": 0,  # queued when their companion went silent for ABANDON_AFTER_S
        }

    # -- state ---------------------------------------------------------------------------

    @property
    def state(self) -> ToolState:
        if self._fault != FaultCode.NONE:
            return ToolState.FAULT
        if self._active:
            return ToolState.BUSY
        return ToolState.READY if self._armed(self._clock()) else ToolState.DISARMED

    def _armed(self, now: float) -> bool:
        if not self.require_armed:
            return True
        return (
            self._companion_armed
            and self._companion_seen is not None
            and now - self._companion_seen <= self._companion_timeout
        )

    # -- the loop ------------------------------------------------------------------------

    def fetch(self) -> int:
        """Read what the bus has (without handling it); frames received so far, handled or not.

        With :meth:`poll`'s ``rx_limit`` a host decides at which clock time each frame is
        handled (the simulator's lockstep, link/sim/lockstep.py)."""
        self._rx_held += self._reader.drain()
        return self.frames_received + len(self._rx_held)

    @property
    def frames_delivered(self) -> int:
        """Frames sent that the bus passed on (an SLCAN adapter with no client drops them)."""
        return self.frames_sent - int(getattr(self._bus, "dropped", 0) or 0)

    def poll(self, rx_limit: int | None = None) -> None:
        """Handle received frames (at most ``rx_limit``), due work and the heartbeat, at the
        current clock time."""
        now = self._clock()
        self._measure_speed(now)
        self.fetch()
        n = len(self._rx_held) if rx_limit is None else max(min(rx_limit, len(self._rx_held)), 0)
        frames, self._rx_held = self._rx_held[:n], self._rx_held[n:]
        self.frames_received += n
        for frame in frames:
            try:
                msg = self._proto.decode(frame)
            except ProtocolError:
                self.counts["malformed"] += 1
                continue
            if isinstance(msg, CompanionHeartbeat):
                self._companion_seen, self._companion_armed = now, msg.armed
            elif isinstance(msg, Trigger):
                self._on_trigger(msg, now)
        # (due within a microsecond: a 0.2 s extraction polled every 0.02 s ends at the
        # tenth poll, not at the eleventh because ten float steps summed to 0.19999...)
        while self._events and self._events[0][0] <= now + 1e-6:
            _, _, kind, key = heapq.heappop(self._events)
            job = self._jobs[key]
            if kind == "handle":
                self._handle(job, now)
            else:
                self._finish(now)
        for job in self._active:
            if now > job.t_start:
                self._sample(job, now)
        if self._queue and self._companion_gone(now):
            self._abandon_queue()
        if self._queue and not self._active:
            self._serve_queue(now)
        self._forget(now)
        if self.faults.heartbeat and now >= self._next_hb:
            self._send(
                ToolHeartbeat(self._hb_counter, self.state, self._fault, self.extractions % 65536)
            )
            self._hb_counter = (self._hb_counter + 1) % 256
            self._next_hb = max(self._next_hb + self._hb_period, now)

    def close(self) -> None:
        self._reader.stop()

    # -- trigger handling ----------------------------------------------------------------

    def _on_trigger(self, trig: Trigger, now: float) -> None:
        self.counts["triggers"] += 1
        if self._rng.random() < self.faults.drop_fraction:
            self.counts["dropped"] += 1
            return
        key = (trig.weed_index, trig.seq)
        job = self._jobs.get(key)
        if job is not None:  # a re-send: never actuate twice, repeat the latest answer
            if self._remark(job, trig):
                self.counts["refreshed"] += 1
            else:
                self.counts["duplicates"] += 1
            if job.last_status is not None:
                self._send(job.last_status)
            return
        # the frame's along-track distance counts from where the tool was when it arrived
        self._jobs[key] = _Job(trig, now, odo_received=self._odo_s)
        self._schedule(now + self.faults.answer_delay_s, "handle", key)

    def _remark(self, job: _Job, trig: Trigger) -> bool:
        """A refresh: the companion's later estimate of the distance to go (a frame for a known
        trigger with another AlongTrack) moves the mark of a weed whose extraction has not
        started; a byte-identical re-send never does (it left the companion earlier)."""
        if self._odometer is None or trig.along_track_m == job.trigger.along_track_m:
            return False
        started = job.odo_start is not None or job in self._active
        if started or (job.last_status is not None and job not in self._queue):
            return False  # extracting, answered or given up: too late to move
        job.trigger, job.odo_received = trig, self._odo_s
        if job in self._queue:
            job.mark_m = job.odo_received + trig.along_track_m
            self._queue.sort(key=lambda j: j.mark_m)
        return True

    def _handle(self, job: _Job, now: float) -> None:
        if self._fault != FaultCode.NONE:
            self._answer(job, TriggerResult.FAULT)
        elif not self._armed(now) or (self._odometer is None and self._active):
            self.counts["rejected"] += 1
            self._answer(job, TriggerResult.REJECTED)
        elif self._odometer is None:
            self._start([job], now)
        else:
            job.mark_m = job.odo_received + job.trigger.along_track_m
            self._queue.append(job)
            self._queue.sort(key=lambda j: j.mark_m)
            self._answer(job, TriggerResult.ACCEPTED)
            if not self._active:
                self._serve_queue(now)

    # -- distance-triggered actuation ----------------------------------------------------

    def _measure_speed(self, now: float) -> None:
        if self._odometer is None:
            return
        s = float(self._odometer())
        if self._odo_t is not None and now > self._odo_t:
            dt = now - self._odo_t
            v = (s - self._odo_s) / dt
            a = min(dt / 0.1, 1.0)  # 0.1 s smoothing: an encoder's speed, not its noise
            self._speed += a * (v - self._speed)
            self._poll_dt = dt
        self._odo_t, self._odo_s = now, s

    def _companion_gone(self, now: float) -> bool:
        """Silent for longer than a short gap: the companion that sent the queue has ended."""
        seen = self._companion_seen
        return self.require_armed and seen is not None and now - seen > ABANDON_AFTER_S

    def _abandon_queue(self) -> None:
        """Drop the triggers of a companion that has gone (REJECTED to each): a short gap
        keeps them (the tool only disarms), but a companion started later plans from what the
        log of the earlier one says, and must not find its weeds extracted by stale orders."""
        for job in self._queue:
            self.counts["rejected"] += 1
            self.counts["abandoned"] += 1
            self._answer(job, TriggerResult.REJECTED)
        self._queue = []

    def _serve_queue(self, now: float) -> None:
        """Start the next extraction when its weed has arrived (see the module docstring)."""
        s, v, T = self._odo_s, max(self._speed, 0.0), self.extraction_time_s
        vt = v * T
        hl = max(self.footprint.length_m / 2.0 - self.margin_m, 0.0)
        # weeds whose window has gone: too late to be inside for a whole extraction
        while self._queue and s > self._queue[0].mark_m + hl - vt:
            job = self._queue[0]
            if job.mark_m - s >= -self.footprint.length_m / 2.0:
                break  # still under the tool: try now, the ground truth will tell
            self._queue.pop(0)
            self.counts["rejected"] += 1
            self.counts["late"] += 1
            self._answer(job, TriggerResult.REJECTED)
        if not self._queue or not self._armed(now):
            return  # disarmed (no companion heartbeat): nothing moves; the queue waits
        first = self._queue[0]
        start = max(first.mark_m - 0.5 * vt, first.mark_m - hl)  # centred over the extraction
        gap = v * self._poll_dt  # the tool is free again one poll after the end
        for nxt in self._queue[1:]:
            if nxt.mark_m - start <= hl:
                continue  # served by the same extraction
            latest_next = nxt.mark_m + hl - vt
            start = max(min(start, latest_next - vt - gap), first.mark_m - hl)
            break
        if v < 0.02 and abs(first.mark_m - s) <= hl:
            start = s  # standing with the weed under the tool (the end of a route): act now
        if s + 0.5 * v * self._poll_dt < start:
            return  # not yet: the nearest poll to the start is a later one
        batch = [j for j in self._queue if j.mark_m - s <= hl and j.mark_m - s - vt >= -hl]
        if first not in batch:
            batch.insert(0, first)  # late, but still under the tool
        self._queue = [j for j in self._queue if j not in batch]
        self._start(batch, now, acked=True)

    def _start(self, jobs: list[_Job], now: float, *, acked: bool = False) -> None:
        """One actuation for ``jobs``; the truth decides each weed on its own."""
        self._active = jobs
        for job in jobs:
            job.t_start, job.t_end = now, now + self.extraction_time_s
            job.pose_start = self._truth_pose(now)
            job.odo_start, job.speed_start = self._odo_s, self._speed
            self._sample(job, now)
            if not acked:
                self._answer(job, TriggerResult.ACCEPTED)
        key = (jobs[0].trigger.weed_index, jobs[0].trigger.seq)
        self._schedule(now + self.extraction_time_s, "finish", key)

    def _finish(self, now: float) -> None:
        jobs, self._active = self._active, []
        self.extractions += 1
        fault = self.faults.fault_after is not None and self.extractions == self.faults.fault_after
        if fault:
            self._fault = FaultCode.ACTUATOR_STALL
        for job in jobs:
            self._finish_job(job, now, fault)
        if self._fault != FaultCode.NONE:
            for job in self._queue:
                self._answer(job, TriggerResult.FAULT)
            self._queue = []

    def _finish_job(self, job: _Job, now: float, fault: bool) -> None:
        self._sample(job, now)
        if fault:
            result = TriggerResult.FAULT
        elif job.inside and all(job.inside):
            result = TriggerResult.EXTRACTED
            if (
                self.faults.miss_fraction > 0
                and self._miss_rng.random() < self.faults.miss_fraction
            ):
                result = TriggerResult.MISSED
                self.counts["random_misses"] += 1
        else:
            result = TriggerResult.MISSED
        weed = self._weed_truth.get(job.trigger.weed_index)
        self.actuations.append(
            Actuation(
                trigger=job.trigger,
                t_start=job.t_start,
                t_end=now,
                result=result,
                tool_pose_start=self.footprint.tool_centre(job.pose_start),
                weed_offset_start=None
                if weed is None
                else self.footprint.offset_of(job.pose_start, weed),
                samples=len(job.inside),
                weed_offset_end=None
                if weed is None
                else self.footprint.offset_of(self._truth_pose(now), weed),
                t_received=job.t_received,
                expected_start_mm=None
                if self._odometer is None or job.odo_start is None
                else 1000.0 * (job.mark_m - job.odo_start),
                speed_mps=job.speed_start,
            )
        )
        self._answer(job, result)

    def _sample(self, job: _Job, now: float) -> None:
        """Is the true weed under the tool right now? An unknown weed never is."""
        weed = self._weed_truth.get(job.trigger.weed_index)
        pose = self._truth_pose(now)
        job.inside.append(weed is not None and self.footprint.contains(pose, weed))

    def _answer(self, job: _Job, result: TriggerResult) -> None:
        status = ToolStatus(
            job.trigger.weed_index, job.trigger.seq, self.state, result, self._fault
        )
        job.last_status = status
        self._send(status)

    def _forget(self, now: float) -> None:
        stale = [
            key
            for key, job in self._jobs.items()
            if job.last_status is not None
            and job.last_status.result != TriggerResult.ACCEPTED
            and now - job.t_received > self.dedupe_window_s
        ]
        for key in stale:
            del self._jobs[key]

    def _schedule(self, t: float, kind: str, key: tuple[int, int]) -> None:
        self._event_count += 1
        heapq.heappush(self._events, (t, self._event_count, kind, key))

    def send(self, msg: ToolMessage) -> None:
        """Send another node's message through the tool's adapter: the simulated camera
        (link/sim/camera.py) shares the bus, and its frames count in
        :attr:`frames_delivered`, so the simulator's lockstep waits for them too."""
        self._send(msg)

    def _send(self, msg: ToolMessage) -> None:
        try:
            self._bus.send(self._proto.encode(msg))
            self.frames_sent += 1
        except can.CanError:
            self.counts["send_errors"] += 1


# -- command line: the tool as its own process -----------------------------------------------


def _load_scenario(path: Path | None) -> tuple[Pose2, dict[int, tuple[float, float]]]:
    """A static truth: ``{"pose": [x, y, yaw], "weeds": [[x, y], ...]}`` (index = position;
    either key may be left out: the origin heading east, no weeds). LinkInputError (exit 2)
    names the file and the field when it is not."""
    if path is None:
        return (0.0, 0.0, 0.0), {}
    source = str(path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise LinkInputError("expected an object with 'pose' and 'weeds'", file=source)
    x, y, yaw = numbers(data.get("pose", [0.0, 0.0, 0.0]), 3, source, "pose")
    weeds = {}
    for i, w in enumerate(get_list(data, "weeds", source, default=[])):
        wx, wy = numbers(w, 2, source, f"weeds[{i}]")
        weeds[i] = (wx, wy)
    return (x, y, yaw), weeds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m link.can.tool_sim",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--can", required=True, help="bus, e.g. slcan-server:127.0.0.1:0 or socketcan:vcan0"
    )
    ap.add_argument("--tool-width", type=float, required=True, help="m, across track")
    ap.add_argument("--tool-length", type=float, required=True, help="m, along track")
    ap.add_argument("--antenna-to-tool", type=float, default=0.0, help="m, tool ahead (+)")
    ap.add_argument("--extraction-time", type=float, default=0.2, help="s")
    ap.add_argument("--scenario", type=Path, help="JSON: static true pose and weed positions")
    ap.add_argument("--drop-fraction", type=float, default=0.0)
    ap.add_argument("--answer-delay", type=float, default=0.0, help="s")
    ap.add_argument("--fault-after", type=int)
    ap.add_argument("--miss-fraction", type=float, default=0.0, help="random misses, 0..1")
    ap.add_argument("--no-heartbeat", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-runtime",
        type=float,
        default=600.0,
        help="s; the process ends by itself after this (no orphans)",
    )
    args = ap.parse_args(argv)
    try:
        spec = parse_can_spec(args.can)
        pose, weeds = _load_scenario(args.scenario)
        faults = ToolFaults(
            args.drop_fraction,
            args.answer_delay,
            args.fault_after,
            not args.no_heartbeat,
            args.seed,
            args.miss_fraction,
        )
    except (ValueError, OSError) as exc:
        print(f"tool_sim: {exc}", file=sys.stderr)
        return 2
    stop = False

    def _stop(_signum: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        bus = open_bus(spec)
    except OSError as exc:
        print(f"tool_sim: {exc}", file=sys.stderr)
        return 1
    try:
        try:
            tool = ToolSim(
                bus,
                truth_pose=lambda _t: pose,
                weed_truth=weeds,
                tool_width_m=args.tool_width,
                tool_length_m=args.tool_length,
                antenna_to_tool_m=args.antenna_to_tool,
                extraction_time_s=args.extraction_time,
                faults=faults,
            )
        except ValueError as exc:
            print(f"tool_sim: {exc}", file=sys.stderr)
            return 2
        ready = bus.client_spec if isinstance(bus, SlcanServerBus) else str(spec)
        print(f"READY {ready}", flush=True)
        deadline = time.monotonic() + args.max_runtime
        while not stop and time.monotonic() < deadline:
            tool.poll()
            time.sleep(0.001)
        tool.close()
        print(f"STOPPED {json.dumps(tool.counts)} extractions={tool.extractions}", flush=True)
    finally:
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
