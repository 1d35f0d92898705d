"""The simulator as a process: options, wiring (rover + CAN tool), signals, the READY line.

Shared by ``python -m link.sim`` (plain numbers) and ``mission sim`` (which fills the robot
numbers from robot.toml / the plan and the weed truth from a file). Everything here takes
plain values; nothing reads a plan.

The robot's numbers (:class:`SimRobot`) have no defaults here: their one home is
``planner/params.py`` (``RobotParams``, written out in configs/robot.toml), which link/ may not
import. ``mission sim`` passes them (:func:`mission.commands.sim.sim_robot`);
``python -m link.sim`` takes them on its command line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TextIO

from link.mavlink.signing import SigningKey, allow_unsigned, setup_signing
from link.sim.camera import CameraModel, CameraSim, ToolWithCamera
from link.sim.clock import SimClock
from link.sim.fleet import TrackRecorder
from link.sim.follower import FollowerConfig
from link.sim.gnss import GnssConfig
from link.sim.lockstep import LockstepGate
from link.sim.params import BY_NAME
from link.sim.rover import Frame, Rover, RoverConfig, RoverHost
from link.sim.vehicle import CarLimits


@dataclass(frozen=True)
class SimRobot:
    """The robot as the simulator needs it, from the caller (no second copy of the numbers)."""

    turning_radius_m: float  # the car's R (mission sim: the plan's R x (1 - steering_reserve))
    cruise_speed_mps: float  # WP_SPEED until a DO_CHANGE_SPEED
    max_speed_mps: float
    tool_width_m: float
    tool_length_m: float
    antenna_to_tool_m: float  # tool centre ahead (+) of the GNSS antenna


@dataclass(kw_only=True)
class SimOptions:
    robot: SimRobot
    mavlink: list[str] = field(default_factory=lambda: ["udpin:127.0.0.1:14550"])
    mavlink_out: list[str] = field(default_factory=list)
    can: str | None = None
    speedup: float = 1.0
    duration_s: float | None = None
    exit_when_done: bool = False
    telemetry_hz: float = 10.0
    step_s: float = 0.02
    capacity: int = 700
    seed: int = 0
    epoch_unix_s: float | None = None
    signing_key: SigningKey | None = None  # sign everything sent, accept only signed messages
    params: dict[str, float] = field(default_factory=dict)  # --param NAME=VALUE, in order
    # vehicle
    accel_mps2: float = 0.5
    decel_mps2: float = 1.0
    curvature_rate: float = 1.0
    wp_radius_m: float = 0.25
    # gnss
    gnss_sigma_m: float = 0.02
    gnss_tau_s: float = 2.0
    gnss_dropout_rate_hz: float = 0.0
    gnss_dropout_s: float = 0.0
    # tool
    extraction_time_s: float = 0.2
    tool_ignore_fraction: float = 0.0
    tool_miss_fraction: float = 0.0
    tool_answer_delay_s: float = 0.0
    tool_fault_after: int | None = None
    tool_heartbeat: bool = True
    # the weed camera on the tool's bus (link/sim/camera.py); None: no camera
    camera: CameraModel | None = None
    # lockstep (link/sim/lockstep.py): wait for a companion that reports its progress
    lockstep: bool = True
    lockstep_delay_s: float = 0.06
    lockstep_release_wall_s: float = 10.0
    wait_for_companion: bool = False  # lockstep from time 0: nothing runs before it reports
    # a fleet (link/sim/fleet.py): this rover's MAVLink system id, its true track's file
    system_id: int = 1
    track_path: str | None = None


def parse_dropout(text: str) -> tuple[float, float]:
    """``RATE/DURATION`` (dropouts per simulated second / seconds each), e.g. ``0.02/3``."""
    rate, sep, dur = text.partition("/")
    try:
        r, d = float(rate), float(dur) if sep else math.nan
    except ValueError:
        raise ValueError(f"--gnss-dropout {text!r}: expected RATE/DURATION, e.g. 0.02/3") from None
    if not (sep and math.isfinite(r) and math.isfinite(d) and r >= 0 and d >= 0):
        raise ValueError(f"--gnss-dropout {text!r}: expected RATE/DURATION >= 0, e.g. 0.02/3")
    return r, d


SIGNING_ENV = "MISSION_SIGNING_KEY"  # the same variable `mission upload` / `mission run` read


def parse_param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` of a modelled autopilot parameter (link/sim/params.py)."""
    name, sep, value = text.partition("=")
    name = name.strip().upper()
    if not sep or name not in BY_NAME:
        known = ", ".join(BY_NAME)
        raise ValueError(f"--param {text!r}: expected NAME=VALUE with NAME one of {known}")
    try:
        v = float(value)
    except ValueError:
        raise ValueError(f"--param {text!r}: {value!r} is not a number") from None
    return name, v


def add_arguments(p: argparse.ArgumentParser, *, robot_numbers: bool = True) -> None:
    """The options every front end shares (robot numbers only if it has no robot file)."""
    g = p.add_argument_group("links")
    g.add_argument(
        "--mavlink",
        action="append",
        metavar="CONN",
        help="where to listen (pymavlink string; repeatable): udpin:127.0.0.1:14550 "
        "(default), tcpin:127.0.0.1:5760; port 0 picks a free port",
    )
    g.add_argument(
        "--mavlink-out",
        action="append",
        default=[],
        metavar="CONN",
        help="also send to (and hear from) udpout:HOST:PORT",
    )
    g.add_argument(
        "--signing-key",
        default=None,
        metavar="KEY",
        help="MAVLink 2 signing: 64 hex digits, or a passphrase hashed with SHA-256 as "
        f"QGroundControl does (default: ${SIGNING_ENV} if set; prefer it, an argument shows "
        "in ps); unsigned and wrongly signed messages are then ignored",
    )
    g.add_argument(
        "--can",
        metavar="SPEC",
        help="host the extraction-tool simulator on this "
        "bus, e.g. slcan-server:127.0.0.1:0, virtual:tool, socketcan:vcan0",
    )
    g.add_argument(
        "--system-id",
        type=int,
        default=1,
        metavar="N",
        help="the rover's MAVLink system id, 1-255 (default 1; `mission sim --robots K` gives "
        "robot k the id k)",
    )
    g.add_argument(
        "--track",
        metavar="FILE",
        help="write the rover's true antenna track (JSON, every 0.1 simulated s) here on exit",
    )
    g = p.add_argument_group("time")
    g.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    g.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    g.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit when the mission is complete and nothing was received for 5 simulated "
        "seconds and at least 3 wall seconds (the companion has gone; while it drives a "
        "plan in segments it keeps talking); 5 simulated seconds once a companion in "
        "lockstep said it leaves",
    )
    g.add_argument(
        "--no-lockstep",
        action="store_true",
        help="never wait for the companion: simulated time runs at --speedup whatever the "
        "companion keeps up with (default: lockstep with a companion that reports its "
        "progress, docs/sim.md)",
    )
    g.add_argument(
        "--lockstep-delay",
        type=float,
        default=0.06,
        metavar="S",
        help="simulated delay before the companion's input takes effect, and how far the "
        "clock may run ahead of it (0.06 s: three physics steps)",
    )
    g.add_argument(
        "--lockstep-release",
        type=float,
        default=10.0,
        metavar="WALL_S",
        help="wall seconds without a report from the companion before the simulator runs "
        "free again (a companion killed or hung; 10)",
    )
    g.add_argument(
        "--wait-for-companion",
        action="store_true",
        help="simulated time starts only when a companion reports (lockstep from time 0: a "
        "seeded run repeats exactly, however busy the machine); without one within "
        "--lockstep-release wall seconds it runs free",
    )
    g.add_argument("--telemetry-hz", type=float, default=10.0, help="per simulated second")
    g.add_argument(
        "--epoch",
        type=float,
        help="SYSTEM_TIME.time_unix_usec at start, unix seconds (default: the wall clock at start)",
    )
    g = p.add_argument_group("vehicle")
    g.add_argument(
        "--wp-radius",
        type=float,
        default=0.25,
        help="waypoint radius WP_RADIUS, m (default 0.25, < the plan's arc spacing)",
    )
    g.add_argument(
        "--capacity",
        type=int,
        default=700,
        help="mission items accepted, home "
        "included (small values exercise segment-by-segment missions)",
    )
    g.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an autopilot parameter at start (repeatable): WP_RADIUS, WP_SPEED, "
        "CRUISE_SPEED, ATC_ACCEL_MAX, ATC_DECEL_MAX, FS_GCS_ENABLE, FS_GCS_TIMEOUT, "
        "FS_TIMEOUT, FS_ACTION, SYSID_MYGCS (docs/sim.md); a GCS may change them (PARAM_SET)",
    )
    g.add_argument("--accel", type=float, default=0.5, help="m/s^2")
    g.add_argument("--decel", type=float, default=1.0, help="m/s^2")
    g.add_argument("--steer-rate", type=float, default=1.0, help="curvature rate limit, 1/(m s)")
    g.add_argument("--seed", type=int, default=0)
    g = p.add_argument_group("gnss")
    g.add_argument("--gnss-sigma", type=float, default=0.02, help="1-sigma per axis, m")
    g.add_argument("--gnss-tau", type=float, default=2.0, help="noise correlation time, s")
    g.add_argument(
        "--gnss-dropout",
        metavar="RATE/DURATION",
        help="dropouts per simulated second / seconds each, e.g. 0.02/3",
    )
    g = p.add_argument_group("tool")
    g.add_argument("--extraction-time", type=float, default=0.2, help="s")
    g.add_argument(
        "--tool-ignore-fraction",
        type=float,
        default=0.0,
        help="fraction of trigger frames the tool ignores (re-sends included)",
    )
    g.add_argument(
        "--tool-miss-fraction",
        type=float,
        default=0.0,
        help="fraction of extractions that miss although the weed stayed under the tool "
        "(random, from --seed)",
    )
    g.add_argument("--tool-answer-delay", type=float, default=0.0, help="s")
    g.add_argument(
        "--tool-fault-after",
        type=int,
        metavar="N",
        help="the N-th actuation ends in FAULT (latched)",
    )
    g.add_argument("--tool-no-heartbeat", action="store_true")
    if robot_numbers:
        g = p.add_argument_group(
            "robot (plain numbers)",
            "No defaults here: take your robot's [robot] values from robot.toml "
            "(configs/robot.toml lists the defaults), or run `mission sim`, which reads them "
            "from robot.toml or the plan.",
        )
        g.add_argument("--turning-radius", type=float, required=True, help="m, the car's R")
        g.add_argument("--speed", type=float, required=True, help="default speed WP_SPEED, m/s")
        g.add_argument("--max-speed", type=float, help="m/s (default 1.5 x --speed)")
        g.add_argument("--tool-width", type=float, required=True, help="m, across track")
        g.add_argument("--tool-length", type=float, required=True, help="m, along track")
        g.add_argument(
            "--antenna-to-tool",
            type=float,
            default=0.0,
            help="m, tool centre ahead (+) of the antenna (default 0: above it)",
        )


def robot_from_args(args: argparse.Namespace) -> SimRobot:
    """The robot numbers of :func:`add_arguments` ``(robot_numbers=True)``."""
    return SimRobot(
        turning_radius_m=args.turning_radius,
        cruise_speed_mps=args.speed,
        max_speed_mps=args.max_speed if args.max_speed else 1.5 * args.speed,
        tool_width_m=args.tool_width,
        tool_length_m=args.tool_length,
        antenna_to_tool_m=args.antenna_to_tool,
    )


def options_from_args(args: argparse.Namespace, robot: SimRobot) -> SimOptions:
    """SimOptions from parsed arguments and the robot's numbers."""
    rate, dur = parse_dropout(args.gnss_dropout) if args.gnss_dropout else (0.0, 0.0)
    key_text = args.signing_key if args.signing_key is not None else os.environ.get(SIGNING_ENV)
    try:
        key = SigningKey.parse(key_text) if key_text is not None else None
    except ValueError as exc:
        raise ValueError(f"--signing-key: {exc}") from None
    return SimOptions(
        robot=robot,
        mavlink=args.mavlink or ["udpin:127.0.0.1:14550"],
        mavlink_out=list(args.mavlink_out),
        can=args.can,
        speedup=args.speedup,
        duration_s=args.duration,
        exit_when_done=args.exit_when_done,
        telemetry_hz=args.telemetry_hz,
        capacity=args.capacity,
        seed=args.seed,
        epoch_unix_s=args.epoch,
        signing_key=key,
        params=dict(parse_param(t) for t in args.param),
        accel_mps2=args.accel,
        decel_mps2=args.decel,
        curvature_rate=args.steer_rate,
        wp_radius_m=args.wp_radius,
        gnss_sigma_m=args.gnss_sigma,
        gnss_tau_s=args.gnss_tau,
        gnss_dropout_rate_hz=rate,
        gnss_dropout_s=dur,
        extraction_time_s=args.extraction_time,
        tool_ignore_fraction=args.tool_ignore_fraction,
        tool_miss_fraction=args.tool_miss_fraction,
        tool_answer_delay_s=args.tool_answer_delay,
        tool_fault_after=args.tool_fault_after,
        tool_heartbeat=not args.tool_no_heartbeat,
        lockstep=not args.no_lockstep,
        lockstep_delay_s=args.lockstep_delay,
        lockstep_release_wall_s=args.lockstep_release,
        wait_for_companion=args.wait_for_companion,
        system_id=args.system_id,
        track_path=args.track,
    )


def build_rover(
    o: SimOptions, frame: Frame, start_xy: tuple[float, float], start_yaw: float
) -> Rover:
    """The vehicle for these options (ValueError on out-of-range numbers)."""
    if not o.speedup > 0:
        raise ValueError(f"--speedup must be positive, got {o.speedup}")
    if not o.step_s > 0:
        raise ValueError("the physics step must be positive")
    if o.lockstep and not (o.lockstep_delay_s >= o.step_s and o.lockstep_release_wall_s > 0):
        raise ValueError(
            f"--lockstep-delay must be at least one physics step ({o.step_s:g} s) and "
            "--lockstep-release positive"
        )
    if o.wait_for_companion and not o.lockstep:
        raise ValueError("--wait-for-companion needs lockstep (drop --no-lockstep)")
    if not 1 <= o.system_id <= 255:
        raise ValueError(f"--system-id must be 1-255, got {o.system_id}")
    if o.duration_s is not None and not o.duration_s > 0:
        raise ValueError(f"--duration must be positive, got {o.duration_s}")
    cfg = RoverConfig(
        start_xy=start_xy,
        start_yaw=start_yaw,
        limits=CarLimits(
            o.robot.turning_radius_m,
            o.robot.max_speed_mps,
            o.accel_mps2,
            o.decel_mps2,
            o.curvature_rate,
        ),
        follower=FollowerConfig(
            wp_radius_m=o.wp_radius_m,
            default_speed_mps=o.robot.cruise_speed_mps,
            stop_decel_mps2=min(o.decel_mps2, 0.5),
        ),
        gnss=GnssConfig(
            o.gnss_sigma_m, o.gnss_tau_s, o.gnss_dropout_rate_hz, o.gnss_dropout_s, o.seed
        ),
        telemetry_hz=o.telemetry_hz,
        capacity=o.capacity,
        system_id=o.system_id,
        link_timeout_scale=o.speedup,
        # The companion's HEARTBEAT comes every wall second, i.e. every `speedup` simulated
        # seconds: ArduPilot's 5 s default would fire between two of them at a speed-up.
        fs_gcs_timeout_s=5.0 * max(1.0, o.speedup),
    )
    rover = Rover(cfg, frame, SimClock(o.speedup, epoch_unix_s=o.epoch_unix_s))
    for name, value in o.params.items():
        why = rover.set_param(name, value)
        if why:
            raise ValueError(f"--param {why}")
    return rover


def serve(
    o: SimOptions,
    frame: Frame,
    start_xy: tuple[float, float],
    start_yaw: float,
    weed_truth: Mapping[int, tuple[float, float]],
    *,
    out: TextIO = sys.stdout,
) -> int:
    """Run the simulator until SIGTERM/SIGINT, --duration or --exit-when-done. Returns 0.

    Raises ValueError for bad options and OSError when a link cannot be opened.
    """
    rover = build_rover(o, frame, start_xy, start_yaw)
    bus = tool = None
    can_addr = None
    if o.can:
        from link.can.bus import open_bus, parse_can_spec
        from link.can.tool_sim import ToolFaults, ToolSim

        spec = parse_can_spec(o.can)
        faults = ToolFaults(
            o.tool_ignore_fraction,
            o.tool_answer_delay_s,
            o.tool_fault_after,
            o.tool_heartbeat,
            o.seed,
            o.tool_miss_fraction,
        )
        bus = open_bus(spec)
        try:
            tool = ToolSim(
                bus,
                truth_pose=rover.true_pose,
                weed_truth=dict(weed_truth),
                tool_width_m=o.robot.tool_width_m,
                tool_length_m=o.robot.tool_length_m,
                antenna_to_tool_m=o.robot.antenna_to_tool_m,
                extraction_time_s=o.extraction_time_s,
                clock=rover.clock,
                faults=faults,
                odometer=rover.odometer,
            )
        except Exception:
            bus.shutdown()
            raise
        if o.camera is not None:
            camera = CameraSim(
                o.camera,
                tool.send,
                rover.true_pose,
                weed_truth,
                rover.clock,
                o.robot.antenna_to_tool_m,
            )
            tool = ToolWithCamera(tool, camera)
        if spec.interface == "slcan-server":
            can_addr = f"slcan:socket://{bus.host}:{bus.port}"
        else:
            can_addr = str(spec)
    track = TrackRecorder() if o.track_path else None
    gate = None
    if o.lockstep:
        gate = LockstepGate(o.lockstep_delay_s, release_wall_s=o.lockstep_release_wall_s)
    try:
        host = RoverHost(
            rover,
            o.mavlink,
            o.mavlink_out,
            tool=tool,
            step_s=o.step_s,
            duration_s=o.duration_s,
            exit_when_done=o.exit_when_done,
            lockstep=gate,
            wait_for_companion=o.wait_for_companion,
            on_step=track,
        )
    except Exception as exc:
        if tool is not None:
            tool.close()
        if bus is not None:
            bus.shutdown()
        raise OSError(f"cannot open the MAVLink link: {exc}") from exc
    if o.signing_key is not None:  # every link signs; unsigned input becomes BAD_DATA
        for conn in host.conns:
            setup_signing(conn, o.signing_key.secret, allow_unsigned_callback=allow_unsigned)

    def _stop(_signum, _frame) -> None:
        host.stop()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        parts = ["READY"] + [f"mavlink={a}" for a in host.addresses]
        parts += [f"mavlink-out={a}" for a in o.mavlink_out]
        if can_addr:
            parts.append(f"can={can_addr}")
        parts.append(f"speedup={o.speedup:g}")
        print(" ".join(parts), file=out, flush=True)
        reason = host.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        # signed frames whose signature failed (wrong key, replayed, too old); close() forgets
        bad_signatures = sum(int(c.mav.signing.badsig_count) for c in host.conns)
        host.close()
        if track is not None:
            track.write(o.track_path)
        if tool is not None:
            tool.close()
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()
    summary = {
        "reason": reason,
        "sim_time_s": round(rover.clock.now(), 3),
        "slipped_s": round(rover.clock.slipped_s, 3),
        "reached": len(rover.reached),
        "odometer_m": round(rover.car.state.odometer_m, 3),
        "sent": host.sent,
        "received": host.received,
        "bad_frames": host.bad_frames,
        "bad_signatures": bad_signatures,  # of the bad_frames
        "dropped_bytes": host.dropped_bytes,
    }
    if gate is not None:
        summary["lockstep"] = gate.summary()
    if tool is not None:
        summary["tool"] = dict(
            tool.counts,
            extractions=tool.extractions,
            extracted=sum(a.result.name == "EXTRACTED" for a in tool.actuations),
            extracted_weeds=sorted(
                {a.trigger.weed_index for a in tool.actuations if a.result.name == "EXTRACTED"}
            ),
            misses=[a.as_dict() for a in tool.actuations if a.result.name != "EXTRACTED"],
            actuations=[a.as_dict() for a in tool.actuations],
        )
        if isinstance(tool, ToolWithCamera):
            summary["camera"] = tool.camera.summary()
    print("STOPPED " + json.dumps(summary), file=out, flush=True)
    return 0
