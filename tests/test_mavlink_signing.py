"""MAVLink 2 signing: accepted when keys match, unsigned and wrong-key traffic dropped."""

from __future__ import annotations

import hashlib
import socket
import time

import pytest

from link.mavlink import mavutil
from link.mavlink.connection import MavLink
from link.mavlink.errors import LinkError, TransferError
from link.mavlink.items import Cmd, MissionItem
from link.mavlink.mission_client import MissionClient, RttEstimator
from link.mavlink.mission_server import ServerConfig, ServerRunner
from link.mavlink.signing import SigningKey

mavlink = mavutil.mavlink
KEY = SigningKey.parse("correct horse battery staple")
OTHER = SigningKey.parse("00" * 32)


def items(n):
    return [MissionItem(i, Cmd.NAV_WAYPOINT, x=450000000 + i, y=70000000) for i in range(n)]


def client_for(link, **kw):
    target = link.wait_heartbeat(kw.pop("timeout", 5.0))
    return MissionClient(
        link,
        target,
        progress=False,
        timeout_s=2.0,
        retries=4,
        rtt=RttEstimator(initial_s=0.1, min_s=0.02, max_s=0.3),
    )


def test_key_forms():
    assert SigningKey.parse("ab" * 32).secret == bytes.fromhex("ab" * 32)
    assert KEY.secret == hashlib.sha256(b"correct horse battery staple").digest()
    assert "correct" not in repr(KEY) and KEY.secret.hex() not in repr(KEY)
    with pytest.raises(ValueError):
        SigningKey.parse("  ")


def test_signed_upload_is_accepted():
    with ServerRunner(ServerConfig(), signing_key=KEY.secret) as runner:
        with MavLink(runner.address, signing_key=KEY) as link:
            client = client_for(link)
            client.upload(items(8))
            assert client.verify(items(8)) == []
            assert link.rejected == 0


def test_unsigned_injection_is_ignored_by_the_vehicle():
    with ServerRunner(ServerConfig(), signing_key=KEY.secret) as runner:
        with MavLink(runner.address, signing_key=KEY) as link:
            client_for(link).upload(items(4))
            with MavLink(runner.address) as intruder:  # unsigned; sees the signed heartbeat
                target = intruder.wait_heartbeat(5.0)
                bad = MissionClient(
                    intruder,
                    target,
                    progress=False,
                    timeout_s=1.0,
                    retries=2,
                    rtt=RttEstimator(initial_s=0.05, min_s=0.02, max_s=0.2),
                )
                with pytest.raises(TransferError, match="no answer"):
                    bad.clear()
            assert len(runner.server.items()) == 4
            assert runner.server.stats.received.get("MISSION_CLEAR_ALL", 0) == 0


def test_wrong_key_is_rejected_both_ways():
    with ServerRunner(ServerConfig(), signing_key=KEY.secret) as runner:
        with MavLink(runner.address, signing_key=OTHER) as link:
            with pytest.raises(LinkError, match="signature"):
                link.wait_heartbeat(0.6)
        assert runner.server.stats.received.get("HEARTBEAT", 0) == 0


def test_signed_client_ignores_an_unsigned_vehicle_but_not_radio_status():
    with ServerRunner(ServerConfig()) as runner:
        with MavLink(runner.address, signing_key=KEY) as link:
            with pytest.raises(LinkError, match="no HEARTBEAT"):
                link.wait_heartbeat(0.5)
            # A SiK radio injects RADIO_STATUS unsigned: it must get through.
            port = link.local_port
            radio = mavlink.MAVLink(None, srcSystem=51, srcComponent=68)
            frame = mavlink.MAVLink_radio_status_message(200, 190, 10, 20, 15, 0, 0).pack(radio)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(frame, ("127.0.0.1", port))
            deadline = time.monotonic() + 2
            got = None
            while time.monotonic() < deadline and got is None:
                m = link.recv(0.1)
                if m is not None and m.get_type() == "RADIO_STATUS":
                    got = m
            assert got is not None and got.rssi == 200


def test_key_never_printed_by_the_cli(tmp_path, capsys):
    from test_mavlink_items import make_plan, write_plan

    from mission.cli import main

    passphrase = "s3cret-field-key"
    plan = write_plan(tmp_path, make_plan())
    with ServerRunner(ServerConfig(flavour="px4"), signing_key=OTHER.secret) as runner:
        code = main(
            [
                "upload",
                runner.address,
                "--plan",
                str(plan),
                "--signing-key",
                passphrase,
                "--timeout",
                "0.5",
                "--no-progress",
                "--force",
            ]
        )
    out, err = capsys.readouterr()
    assert code == 1 and "signature" in err
    secret = SigningKey.parse(passphrase).secret.hex()
    assert passphrase not in out + err and secret not in out + err
