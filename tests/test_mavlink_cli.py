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
        code = main(
            [
                "upload",
                vehicle.address,
                "--plan",
                str(plan_file),
                "--verify",
                "--fence",
                "--no-progress",
                "--force",
            ]
        )  # the synthetic plan is not a valid path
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
        assert main(["upload", vehicle.address, "--no-progress", "--force"]) == 0
        assert vehicle.server.items()[0].command == Cmd.DO_CHANGE_SPEED


def test_download_to_waypoints_and_clear(tmp_path, plan_file, capsys):
    with ServerRunner(ServerConfig(flavour="ardupilot")) as vehicle:
        assert (
            main(["upload", vehicle.address, "--plan", str(plan_file), "--no-progress", "--force"])
            == 0
        )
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
        code = main(
            ["upload", vehicle.address, "--plan", str(plan_file), "--no-progress", "--force"]
        )
    err = capsys.readouterr().err
    assert code == 1
    assert "MAV_MISSION_NO_SPACE" in err and "at most 10 items" in err


def _no_link(monkeypatch):
    """Make opening a link fail the test: proves a command stopped before connecting."""
    import mission.commands.upload as upload

    def refuse(*a, **kw):
        raise AssertionError("a link was opened")

    monkeypatch.setattr(upload, "MavLink", refuse)


def test_bad_plan_fails_before_connecting(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "plan.json"
    plan = make_plan()
    plan["waypoints"][3]["lon"] = None
    write_plan(tmp_path, plan)
    _no_link(monkeypatch)
    assert main(["upload", "udpout:127.0.0.1:9", "--plan", str(bad), "--timeout", "5"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "waypoints[3].lon" in err


def test_invalid_plan_is_refused_before_connecting(plan_file, capsys, monkeypatch):
    _no_link(monkeypatch)
    assert main(["upload", "udpout:127.0.0.1:9", "--plan", str(plan_file)]) == 1
    err = capsys.readouterr().err
    assert "fails validation" in err and "--force" in err


@pytest.fixture(scope="module")
def valid_plan(tmp_path_factory):
    """A real (small) plan from the planner, which validates."""
    import numpy as np

    from mission.geo import EnuFrame, Origin

    tmp = tmp_path_factory.mktemp("valid")
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = 2.0 + 2.5 * np.arange(5)
    lat, lon, _ = frame.to_geodetic(x, 0.15 * np.sin(np.arange(5)))
    survey = tmp / "survey.csv"
    survey.write_text(
        "id,lat,lon,sigma\n" + "".join(f"W{i},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(5))
    )
    assert (
        main(["plan", str(survey), "--planner", "graph", "-o", str(tmp / "plan.json"), "-q"]) == 0
    )
    return tmp / "plan.json"


def test_valid_plan_uploads_without_force(valid_plan):
    with ServerRunner(ServerConfig(flavour="px4")) as vehicle:
        assert main(["upload", vehicle.address, "--plan", str(valid_plan), "--no-progress"]) == 0
        assert len(vehicle.server.items()) > 1


def test_mavlink1_with_fence_is_a_usage_error(plan_file, capsys, monkeypatch):
    _no_link(monkeypatch)
    for argv in (
        ["upload", "udpout:127.0.0.1:9", "--plan", str(plan_file), "--fence"],
        ["clear", "udpout:127.0.0.1:9", "--all"],
        ["download", "udpout:127.0.0.1:9", "--fence"],
    ):
        assert main([*argv, "--mavlink1"]) == 2
        assert "MAVLink 2" in capsys.readouterr().err


def test_fence_download_to_waypoints_is_refused(tmp_path, capsys, monkeypatch):
    _no_link(monkeypatch)
    out = tmp_path / "fence.waypoints"
    assert main(["download", "udpout:127.0.0.1:9", "--fence", "-o", str(out)]) == 2
    assert not out.exists() and "fence" in capsys.readouterr().err


def test_px4_download_gets_a_home_line(tmp_path, plan_file):
    with ServerRunner(ServerConfig(flavour="px4")) as vehicle:
        assert (
            main(["upload", vehicle.address, "--plan", str(plan_file), "--no-progress", "--force"])
            == 0
        )
        out = tmp_path / "px4.waypoints"
        assert main(["download", vehicle.address, "-o", str(out), "--no-progress"]) == 0
        onboard = vehicle.server.items()
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(out)) == len(onboard) + 1  # home + every onboard item
    first_wp = next(it for it in onboard if it.command == Cmd.NAV_WAYPOINT)
    assert loader.wp(0).current == 1 and loader.wp(0).x == pytest.approx(first_wp.lat)
    assert [loader.wp(i + 1).command for i in range(len(onboard))] == [it.command for it in onboard]


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_clear_all_clears_each_list(flavour, plan_file):
    with ServerRunner(ServerConfig(flavour=flavour)) as vehicle:
        assert (
            main(
                [
                    "upload",
                    vehicle.address,
                    "--plan",
                    str(plan_file),
                    "--no-progress",
                    "--force",
                    "--fence",
                ]
            )
            == 0
        )
        assert main(["clear", vehicle.address, "--all"]) == 0
        assert len(vehicle.server.items()) == (1 if flavour == "ardupilot" else 0)
        assert vehicle.server.items(MissionType.FENCE) == []
        assert vehicle.server.stats.received.get("MISSION_CLEAR_ALL", 0) >= 3


def test_fence_is_uploaded_before_the_mission(plan_file):
    with ServerRunner(ServerConfig(flavour="ardupilot")) as vehicle:
        order = []
        handle = vehicle.server.handle

        def watch(msg, now):
            if msg.get_type() == "MISSION_COUNT":
                order.append(int(msg.mission_type))
            return handle(msg, now)

        vehicle.server.handle = watch
        assert (
            main(
                [
                    "upload",
                    vehicle.address,
                    "--plan",
                    str(plan_file),
                    "--no-progress",
                    "--force",
                    "--fence",
                ]
            )
            == 0
        )
    assert order[0] == MissionType.FENCE and order[-1] == MissionType.MISSION


def test_unreachable_endpoint_fails_within_timeout(plan_file, capsys):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    t0 = time.monotonic()
    code = main(
        [
            "upload",
            f"udpout:127.0.0.1:{port}",
            "--plan",
            str(plan_file),
            "--timeout",
            "0.5",
            "--force",
        ]
    )
    assert code == 1 and time.monotonic() - t0 < 5 * 0.5 + 30.0  # no hang (a busy machine may lag)
    assert "no HEARTBEAT" in capsys.readouterr().err


def test_bad_connection_string_is_a_clear_error(plan_file, capsys):
    assert main(["upload", "udp:nonsense", "--plan", str(plan_file)]) == 2
    assert "udp:HOST:PORT" in capsys.readouterr().err


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_failed_upload_tells_when_the_onboard_mission_is_partial(flavour, plan_file, capsys):
    cfg = ServerConfig(flavour=flavour, item_check=lambda it: 5 if it.seq == 4 else 0)
    with ServerRunner(cfg) as vehicle:
        assert (
            main(["upload", vehicle.address, "--plan", str(plan_file), "--no-progress", "--force"])
            == 1
        )
    err = capsys.readouterr().err
    assert "MAV_MISSION_INVALID" in err
    assert ("partial" in err) == (flavour == "ardupilot")
