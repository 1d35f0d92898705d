"""Plots of benchmark metrics against dataset size, one figure per metric (as chapter 9's)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import io  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mission.atomic import atomic_write_bytes  # noqa: E402
from mission.bench import BenchRow  # noqa: E402

METRICS = {
    "route_length_m": "route length [m]",
    "energy": "energy [m-equivalent]",
    "field_time_s": "field time [s]",
    "compute_time_s": "compute time [s]",
    "turns": "turns",
    "curved_length_m": "curved length [m]",
}


def write_bench_plots(rows: Sequence[BenchRow], out_dir: Path) -> list[Path]:
    """One PNG per metric: per planner, the mean over cases against size (log x), with the
    per-case values as faint points."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [r for r in rows if r.kind == "thesis"]  # against dataset size: the 24 thesis sets
    planners = sorted({r.planner for r in rows})
    sizes = sorted({r.points for r in rows})
    written = []
    for key, label in METRICS.items():
        fig, ax = plt.subplots(figsize=(7, 4.5))
        try:
            for p in planners:
                means = []
                for n in sizes:
                    vals = [r.metrics[key] for r in rows if r.planner == p and r.points == n]
                    ax.scatter([n] * len(vals), vals, s=10, alpha=0.35)
                    means.append(np.mean(vals) if vals else np.nan)
                ax.plot(sizes, means, marker="o", label=p)
            ax.set_xscale("log")
            ax.set_xticks(sizes, [str(s) for s in sizes])
            ax.set_xlabel("weeds in dataset")
            ax.set_ylabel(label)
            ax.set_title(f"{label} against dataset size (mean over cases)")
            ax.grid(True, lw=0.3)
            ax.legend()
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        finally:
            plt.close(fig)
        path = out_dir / f"{key}.png"
        atomic_write_bytes(path, buf.getvalue())
        written.append(path)
    return written
