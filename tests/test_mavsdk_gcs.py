"""MAVSDK (the native binding, v4) as a ground station against `mission sim`.

A real, independent MAVLink implementation finds the simulated rover, downloads the mission
`mission upload` put there and compares it with the plan, reads and sets parameters (the set
is echoed and read back; that a set changes what the simulator does is test_sim_gcs.py's),
arms, starts the mission, sees it progress in MISSION mode, and holds the rover: HOLD mode,
ground speed zero, no further progress. What
makes MAVSDK accept the simulator is what makes QGroundControl accept it: HEARTBEAT,
AUTOPILOT_VERSION with MISSION_INT, the parameter protocol, COMMAND_ACKs.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

mavsdk = pytest.importorskip("mavsdk")

from link.mavlink.items import MissionItem, item_differences, unstored_fields  # noqa: E402
from mission.cli import main as mission  # noqa: E402
from mission.geo import EnuFrame, Origin  # noqa: E402
from mission.mission_items import plan_mission_items  # noqa: E402
from mission.planfile import load_plan  # noqa: E402
from mission.simproc import running_sim, sim_argv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MAVSDK_GCS_SYSID = 245  # MAVSDK's system id as a ground station


def _plan(tmp: Path) -> Path:
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = 2.0 + 2.5 * np.arange(4)
    y = 0.15 * np.sin(np.arange(4))
    lat, lon, _ = frame.to_geodetic(x, y)
    survey = tmp / "survey.csv"
    survey.write_text(
        "id,lat,lon,sigma\n" + "".join(f"W{i},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(4))
    )
    plan = tmp / "plan.json"
    assert mission(["plan", str(survey), "--planner", "graph", "-o", str(plan)]) == 0
    return plan


def _as_item(raw) -> MissionItem:
    return MissionItem(
        seq=raw.seq,
        command=raw.command,
        frame=raw.frame,
        param1=raw.param1,
        param2=raw.param2,
        param3=raw.param3,
        param4=raw.param4,
        x=raw.x,
        y=raw.y,
        z=raw.z,
        autocontinue=raw.autocontinue,
        mission_type=raw.mission_type,
    )


def _until(predicate, timeout_s: float, what: str, logs: list[str]):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what} within {timeout_s:g} s; MAVSDK said: {logs[-20:]}")


@pytest.mark.slow
def test_mavsdk_downloads_arms_and_starts_the_mission(tmp_path: Path) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe, log_unsubscribe
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    plan_file = _plan(tmp_path)
    expected = plan_mission_items(load_plan(plan_file), ardupilot=True)
    logs: list[str] = []

    def on_log(level, message, _file, _line) -> bool:
        logs.append(f"{level.name}: {message}")
        return True  # keep MAVSDK's own printing out of the test output

    # MAVSDK is "my GCS" (ArduPilot's SYSID_MYGCS): the failsafe watches its heartbeat.
    argv = sim_argv(
        plan_file, 5.0, "--duration", "600", "--param", f"SYSID_MYGCS={MAVSDK_GCS_SYSID}"
    )
    log_subscribe(on_log)
    try:
        with running_sim(argv, cwd=ROOT) as sim:
            address = sim.addresses["mavlink"]
            upload = subprocess.run(
                [sys.executable, "-m", "mission", "upload", address, "--plan", str(plan_file)],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert upload.returncode == 0, upload.stderr
            port = address.rsplit(":", 1)[1]
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            try:
                assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}").name == "SUCCESS"
                vehicle = sdk.first_autopilot(10.0)
                assert vehicle is not None, logs[-20:]
                assert vehicle.get_system_id() == 1
                mission_raw, action, param = MissionRaw(vehicle), Action(vehicle), Param(vehicle)
                telemetry = Telemetry(vehicle)

                def ground_speed() -> float:
                    v = telemetry.velocity_ned()
                    return float(np.hypot(v.north_m_s, v.east_m_s))

                got = [_as_item(r) for r in mission_raw.download_mission()]
                assert len(got) == len(expected)
                for sent, back in zip(expected, got, strict=True):
                    diffs = item_differences(
                        sent,
                        back,
                        by_kind=sent.seq == 0,  # ArduPilot returns its home at seq 0
                        ignore=unstored_fields(sent, ardupilot=True),
                    )
                    assert diffs == [], (sent.seq, diffs)

                assert param.get_param_float("WP_RADIUS") == pytest.approx(0.25)
                assert param.get_param_int("FS_GCS_ENABLE") == 1
                assert param.get_param_int("SYSID_MYGCS") == MAVSDK_GCS_SYSID
                param.set_param_float("WP_SPEED", 0.5)  # a set MAVSDK checks is echoed
                assert param.get_param_float("WP_SPEED") == pytest.approx(0.5)

                action.arm()
                mission_raw.start_mission()
                progress = _until(
                    lambda: (p := mission_raw.mission_progress()) and p.current >= 3 and p,
                    60.0,
                    "no mission progress",
                    logs,
                )
                assert progress.total == len(expected)
                # AUTO, as MAVSDK names it (its telemetry follows the HEARTBEATs it gets)
                _until(lambda: telemetry.flight_mode() == FlightMode.MISSION, 30.0, "no AUTO", logs)
                assert _until(lambda: ground_speed() > 0.2, 30.0, "not driving", logs)
                action.hold()
                _until(lambda: telemetry.flight_mode() == FlightMode.HOLD, 30.0, "no HOLD", logs)
                _until(lambda: ground_speed() < 0.02, 30.0, "HOLD did not stop the rover", logs)
                held = mission_raw.mission_progress().current
                time.sleep(1.0)  # 5 simulated seconds: the rover stays where it held
                assert mission_raw.mission_progress().current == held
                assert telemetry.flight_mode() == FlightMode.HOLD and ground_speed() < 0.02
                action.disarm()
            finally:
                sdk.destroy()
    finally:
        log_unsubscribe()
    assert sim.stopped["reason"] == "stopped"
    assert 1 <= sim.stopped["reached"] < sum(1 for it in expected[1:] if it.command == 16)
