"""`mission upload | download | clear` end to end against the vehicle-side server."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink import mavwp
from test_mavlink_items import make_plan, write_plan

from link.mavlink.items import Cmd, MissionType
from link.mavlink.mission_server import ServerConfig, ServerRunner
from mission.cli import main
from mission.mission_items import plan_fence_items, plan_mission_items


@pytest.fixture
def plan_file(tmp_path):
    return write_plan(tmp_path, make_plan())


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_upload_verify_fence(flavour, plan_file, capsys):
    with ServerRunner(ServerConfig(flavour=flavour)) as vehicle:
        code = main(["upload", vehicle.address, "--plan", str(plan_file), "--verify", "--fence",
                     "--no-progress"])
        out, err = capsys.readouterr()
        assert code == 0, err
        plan = make_plan()
        expected = plan_mission_items(plan, ardupilot=flavour == "ardupilot")
        got = vehicle.server.items()
        assert len(got) == len(expected)
        start = 1 if flavour == "ardupilot" else 0
        assert [g.command for g in got[start:]] == [e.command for e in expected[start:]]
        assert len(vehicle.server.items(MissionType.FENCE)) == len(plan_fence_items(plan))
        assert "verified" in out and "no differences" in out


def test_upload_reads_plan_json_from_cwd(tmp_path, monkeypatch, plan_file):
    monkeypatch.chdir(tmp_path)
    with ServerRunner(ServerConfig(flavour="px4")) as vehicle:
        assert main(["upload", vehicle.address, "--no-progress"]) == 0
        assert vehicle.server.items()[0].command == Cmd.DO_CHANGE_SPEED


def test_download_to_waypoints_and_clear(tmp_path, plan_file, capsys):
    with ServerRunner(ServerConfig(flavour="ardupilot")) as vehicle:
        assert main(["upload", vehicle.address, "--plan", str(plan_file), "--no-progress"]) == 0
        out = tmp_path / "back.waypoints"
        assert main(["download", vehicle.address, "-o", str(out), "--no-progress"]) == 0
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(out)) == len(vehicle.server.items())
        assert main(["download", vehicle.address, "--no-progress"]) == 0
        assert "NAV_WAYPOINT" in capsys.readouterr().out
        assert main(["clear", vehicle.address]) == 0
        assert len(vehicle.server.items()) == 1  # ArduPilot keeps home


def test_too_large_mission_names_the_capacity(plan_file, capsys):
    with ServerRunner(ServerConfig(flavour="ardupilot", capacity=10)) as vehicle:
        code = main(["upload", vehicle.address, "--plan", str(plan_file), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 1
    assert "MAV_MISSION_NO_SPACE" in err and "at most 10 items" in err


def test_bad_plan_fails_before_connecting(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    plan = make_plan()
    plan["waypoints"][3]["lon"] = None
    write_plan(tmp_path, plan)
    t0 = time.monotonic()
    assert main(["upload", "udpout:127.0.0.1:9", "--plan", str(bad), "--timeout", "5"]) == 2
    assert time.monotonic() - t0 < 2.0
    err = capsys.readouterr().err
    assert str(bad) in err and "waypoints[3].lon" in err


def test_unreachable_endpoint_fails_within_timeout(plan_file, capsys):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    t0 = time.monotonic()
    code = main(["upload", f"udpout:127.0.0.1:{port}", "--plan", str(plan_file), "--timeout", "0.5"])
    assert code == 1 and time.monotonic() - t0 < 2.0
    assert "no HEARTBEAT" in capsys.readouterr().err


def test_bad_connection_string_is_a_clear_error(plan_file, capsys):
    assert main(["upload", "udp:nonsense", "--plan", str(plan_file)]) == 2
    assert "udp:HOST:PORT" in capsys.readouterr().err
