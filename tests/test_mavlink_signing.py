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


def _signer(secret: bytes, *, sysid: int = 255, compid: int = 190, link_id: int = 0):
    """A MAVLink encoder that signs as ``mission run`` (or a GCS) on ``link_id`` does."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = secret
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = 1_000_000_000
    return mav


def _receiver():
    from link.mavlink.signing import install_signature_check

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = KEY.secret
    mav.signing.sign_outgoing = True
    mav.robust_parsing = True  # a rejected frame is BAD_DATA, as on a connection
    install_signature_check(mav)
    return mav


def _heard(rx, tx) -> bool:
    frame = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(tx)
    msgs = rx.parse_buffer(frame) or []
    return [m.get_type() for m in msgs] == ["HEARTBEAT"]


def test_a_wrong_key_with_a_later_timestamp_does_not_lock_out_the_right_one():
    """Both peers are (link 0, 255, 190): a mis-keyed QGC next to `mission run`. pymavlink
    stored the forged frame's timestamp before checking its signature."""
    rx = _receiver()
    right, wrong = _signer(KEY.secret), _signer(OTHER.secret)
    assert _heard(rx, right)
    wrong.signing.timestamp = right.signing.timestamp + 10**9  # ~3 h ahead
    assert not _heard(rx, wrong)
    assert _heard(rx, right) and _heard(rx, right)
    replay = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(right)
    assert rx.parse_buffer(replay)[0].get_type() == "HEARTBEAT"
    assert rx.parse_buffer(bytes(replay))[0].get_type() == "BAD_DATA"  # replay: same timestamp


def test_signing_streams_are_capped_at_16_as_in_the_c_library():
    rx = _receiver()
    peers = {sysid: _signer(KEY.secret, sysid=sysid) for sysid in range(1, 18)}
    for sysid in range(1, 17):
        assert _heard(rx, peers[sysid])
    assert not _heard(rx, peers[17])
    assert _heard(rx, peers[3])  # a known stream goes on
    for sysid in range(100, 200):  # forged (wrong key) streams never enter the table
        assert not _heard(rx, _signer(OTHER.secret, sysid=sysid))
    assert len(rx.signing.stream_timestamps) == 16


def test_the_developers_signing_key_does_not_reach_the_tests():
    """tests/conftest.py removes it (run with MISSION_SIGNING_KEY exported to see this fail
    without the fixture)."""
    import os

    from link.sim.app import SIGNING_ENV

    assert SIGNING_ENV not in os.environ
