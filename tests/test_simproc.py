"""The simulator launcher: bounded wait for READY, always stopped, STOPPED summary read."""

from __future__ import annotations

import sys

import pytest

from mission.simproc import running_sim, sim_argv


def test_ready_child_is_parsed_stopped_and_summarised() -> None:
    child = (
        "import signal, sys, time\n"
        'signal.signal(signal.SIGTERM, lambda *a: (print(\'STOPPED {"reason": "stopped"}\'), sys.exit(0)))\n'
        "print('READY mavlink=udpout:127.0.0.1:9 can=slcan:socket://127.0.0.1:9', flush=True)\n"
        "time.sleep(30)\n"
    )
    with running_sim([sys.executable, "-c", child], ready_timeout_s=10) as sim:
        assert sim.addresses == {
            "mavlink": "udpout:127.0.0.1:9",
            "can": "slcan:socket://127.0.0.1:9",
        }
        proc = sim.proc
    assert proc.poll() is not None
    assert sim.stopped == {"reason": "stopped"}


def test_child_that_never_gets_ready_is_an_error_naming_its_last_words() -> None:
    child = "import sys; print('boom: no port', file=sys.stderr); sys.exit(3)"
    with pytest.raises(RuntimeError, match="boom: no port"):
        with running_sim([sys.executable, "-c", child], ready_timeout_s=10):
            pass


def test_sim_argv_listens_on_ephemeral_loopback_ports(tmp_path) -> None:
    argv = sim_argv(tmp_path / "plan.json", 25.0, "--seed", "1")
    assert argv[1:4] == ["-m", "mission", "sim"]
    assert "udpin:127.0.0.1:0" in argv and "slcan-server:127.0.0.1:0" in argv
    assert argv[-2:] == ["--seed", "1"] and "25" in argv
