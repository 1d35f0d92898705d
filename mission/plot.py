"""A picture of a plan: field, obstacles, weeds, targets, the path coloured straight/curved,
reverse pieces (reverse spurs) dashed."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path as FsPath
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from mission.atomic import atomic_write_bytes  # noqa: E402
from planner.plandoc import PlanDocument, as_plan  # noqa: E402

STRAIGHT = "#1f77b4"
CURVED = "#ff7f0e"
REVERSE = "#c2185b"


def _curved_mask(poses: np.ndarray, turning_radius: float) -> np.ndarray:
    """Pieces with curvature above 0.05/R, as the metrics define "curved"."""
    from planner.geometry import discrete_curvature

    if len(poses) < 2:
        return np.zeros(0, dtype=bool)
    k = np.abs(discrete_curvature(poses))
    return k > 0.05 / turning_radius


def render_plan(
    plan: PlanDocument | Mapping[str, Any], *, title: str | None = None, dpi: int = 130
) -> bytes:
    """PNG bytes of the plan (ENU metres, equal axes)."""
    plan = as_plan(plan)
    poses = plan.path.poses
    radius = float(plan.robot.robot.turning_radius_m)
    fig, ax = plt.subplots(figsize=(9, 9))
    try:
        field = np.asarray(plan.field.enu, dtype=float)
        ax.fill(
            field[:, 0],
            field[:, 1],
            facecolor="#f3f8ee",
            edgecolor="#5a7d3a",
            lw=1.2,
            label="field",
        )
        margin = float(plan.robot.obstacles.safe_margin_m)
        for i, obs in enumerate(plan.obstacles):
            ring = np.asarray(obs.enu, dtype=float)
            ax.fill(
                ring[:, 0],
                ring[:, 1],
                facecolor="#9e9e9e",
                edgecolor="#424242",
                lw=1.0,
                label="obstacle" if i == 0 else None,
            )
            if margin > 0:
                from shapely.geometry import Polygon

                from planner.obstacles.cspace import grow

                grown = grow(Polygon(ring), margin)
                gx, gy = grown.exterior.xy
                ax.plot(
                    gx,
                    gy,
                    ls="--",
                    lw=0.8,
                    color="#616161",
                    label=f"obstacle + {margin:g} m margin" if i == 0 else None,
                )

        if len(poses) >= 2:
            from planner.motion import flags_from_runs

            seg = np.stack([poses[:-1, :2], poses[1:, :2]], axis=1)
            curved = _curved_mask(poses, radius)
            flags = flags_from_runs([list(r) for r in plan.path.reverse_runs], len(poses))
            rev = np.zeros(len(seg), dtype=bool) if flags is None else flags[: len(seg)]
            colors = np.where(curved, CURVED, STRAIGHT)
            fwd = ~rev
            ax.add_collection(
                LineCollection(seg[fwd], colors=colors[fwd], linewidths=1.1, zorder=3)
            )
            ax.plot([], [], color=STRAIGHT, label="path (straight)")
            ax.plot([], [], color=CURVED, label="path (curved)")
            if rev.any():
                # drawn over the outbound pieces it drives back along
                ax.add_collection(
                    LineCollection(
                        seg[rev], colors=REVERSE, linewidths=1.4, linestyles="--", zorder=4
                    )
                )
                ax.plot([], [], color=REVERSE, ls="--", label="path (reverse)")

        weeds = plan.weeds
        unreachable = plan.unreachable_ids()
        if weeds:
            wx = np.array([w.x for w in weeds])
            wy = np.array([w.y for w in weeds])
            bad = np.array([w.id in unreachable for w in weeds])
            ax.scatter(wx[~bad], wy[~bad], s=6, c="#2e7d32", zorder=4, label="weed")
            if bad.any():
                ax.scatter(
                    wx[bad],
                    wy[bad],
                    s=30,
                    marker="x",
                    c="#c62828",
                    zorder=5,
                    label=f"unreachable ({int(bad.sum())})",
                )
        targets = plan.targets
        if targets and len(targets) < len(weeds):
            tx = np.array([t.x for t in targets])
            ty = np.array([t.y for t in targets])
            ax.scatter(
                tx,
                ty,
                s=14,
                facecolors="none",
                edgecolors="#6a1b9a",
                lw=0.6,
                zorder=4,
                label="target (merged weeds)",
            )

        s = plan.start
        arrow = 3.0 * radius
        ax.annotate(
            "",
            xy=(s.x + arrow * math.cos(s.yaw), s.y + arrow * math.sin(s.yaw)),
            xytext=(s.x, s.y),
            arrowprops={"arrowstyle": "-|>", "color": "#d32f2f", "lw": 2},
            zorder=6,
        )
        ax.plot([s.x], [s.y], "o", color="#d32f2f", ms=6, zorder=6, label="start")

        m = plan.metrics
        planner = "?" if "planner" in plan.omitted else plan.planner
        ax.set_title(
            title
            or (
                f"{planner} — {m.get('weeds', len(weeds))} weeds, "
                f"route {m.get('route_length_m', 0):.0f} m, {m.get('turns', 0)} turns, "
                f"field time {m.get('field_time_s', 0) / 60:.1f} min, coverage {100 * m.get('coverage', 0):.1f} %"
            ),
            fontsize=10,
        )
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
        return buf.getvalue()
    finally:
        plt.close(fig)


def write_plan_plot(
    path: str | FsPath, plan: PlanDocument | Mapping[str, Any], **kwargs: Any
) -> None:
    atomic_write_bytes(path, render_plan(plan, **kwargs))
