"""`mission run` refuses bad input before it touches a vehicle; the CAN recorder sees all."""

from __future__ import annotations

import can
import pytest
from test_run_loop import _make_plan

from mission.cli import main as mission
from mission.run.canlog import RecordingBus


def test_bad_can_spec_and_existing_log_are_input_errors(tmp_path, capsys):
    plan = _make_plan(tmp_path, n=3)
    log = tmp_path / "run.mcap"
    assert mission(["run", "--plan", str(plan), "--can", "bogus:x", "--log", str(log)]) == 2
    assert "unknown interface" in capsys.readouterr().err
    log.write_bytes(b"earlier run")
    assert mission(["run", "--plan", str(plan), "--can", "virtual:t", "--log", str(log)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert log.read_bytes() == b"earlier run"
    assert (
        mission(
            [
                "run",
                "--plan",
                str(tmp_path / "none.json"),
                "--can",
                "virtual:t",
                "--log",
                str(tmp_path / "b.mcap"),
            ]
        )
        == 2
    )


def test_recording_bus_reports_both_directions():
    seen: list[tuple[str, int]] = []
    with (
        can.Bus(interface="virtual", channel="rec-test") as a,
        can.Bus(interface="virtual", channel="rec-test") as b,
    ):
        rec = RecordingBus(a, lambda d, f: seen.append((d, f.arbitration_id)))
        rec.send(can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False))
        b.send(can.Message(arbitration_id=0x101, data=b"\x02", is_extended_id=False))
        assert b.recv(1.0).arbitration_id == 0x100
        got = rec.recv(1.0)
        rec.shutdown()
    assert got is not None and got.arbitration_id == 0x101
    assert seen == [("tx", 0x100), ("rx", 0x101)]
    assert (rec.tx_count, rec.rx_count) == (1, 1)  # what the lockstep reports count


def test_min_removal_is_a_percentage_and_a_shortfall_exits_1(tmp_path, capsys):
    from collections import Counter

    from mission.commands.run import _check_removal
    from mission.run.loop import RunSummary

    plan = _make_plan(tmp_path, n=3)
    argv = ["run", "--plan", str(plan), "--can", "virtual:t", "--log", str(tmp_path / "r.mcap")]
    assert mission([*argv, "--min-removal", "150"]) == 2
    assert "--min-removal" in capsys.readouterr().err
    s = RunSummary(weeds=148, reachable=147, outcomes=Counter(extracted=146))
    assert _check_removal(s, None) == 0  # no target: a field run reports, it does not judge
    assert _check_removal(s, 99.0) == 0
    assert _check_removal(s, 99.5) == 1  # 146 / 147 = 99.3 %
    err = capsys.readouterr().err
    assert "99.3 %" in err and "below the target 99.5 %" in err
    s.outcomes = Counter(extracted=147)
    assert _check_removal(s, 99.5) == 0
    s.extracted_reachable = 146  # one of the 147 was the unreachable weed, got on the way
    assert s.removal_pct() == pytest.approx(100 * 146 / 147)
    assert _check_removal(s, 99.5) == 1
