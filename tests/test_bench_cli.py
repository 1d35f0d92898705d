"""`mission bench` end to end on a tiny configuration: table, ratios, plots."""

from __future__ import annotations

from pathlib import Path

from mission.cli import main as mission


def test_bench_runs_and_writes_table_and_plots(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench.md"
    plots = tmp_path / "plots"
    code = mission(
        [
            "bench",
            "--planners",
            "behavioral,graph,lawnmower",
            "--sizes",
            "250",
            "--cases",
            "2",
            "--obstacle-sets",
            "1",
            "--no-progress",
            "-o",
            str(out),
            "--plots",
            str(plots),
        ]
    )
    assert code == 0
    text = out.read_text()
    assert text == capsys.readouterr().out.rstrip("\n") + "\n"
    assert "Measured on:" in text and "Command: `mission bench" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and "planner" not in line]
    assert [r.split("|")[1].strip() for r in rows] == ["behavioral", "graph", "lawnmower"] * 2
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        assert cells[1] in ("250 / case 2", "obstacle set 1")
        assert cells[10] == "100.00 %" and cells[11] == "yes"
        assert float(cells[12]) > 0  # ratio to the thesis's row
    graph = [c.strip() for c in rows[1].strip("|").split("|")]
    assert graph[14] == "1.00"  # graph against itself, same run
    assert sorted(p.name for p in plots.iterdir()) == sorted(
        f"{m}.png"
        for m in (
            "route_length_m",
            "energy",
            "field_time_s",
            "compute_time_s",
            "turns",
            "curved_length_m",
        )
    )


def test_bench_rejects_unknown_sizes_and_planners(capsys) -> None:
    assert mission(["bench", "--sizes", "300"]) == 2
    assert "300" in capsys.readouterr().err
    assert mission(["bench", "--planners", "magic"]) == 2
    assert "magic" in capsys.readouterr().err
