"""Rendering analyses for people: a terminal summary, a comparison table, a Markdown report
with PNG plots. Everything is returned as text or bytes; the caller (``mission analyze``)
writes the files, atomically.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from replay.analysis import Analysis
from replay.weeds import REASONS

OUTCOME_COLOURS = {
    "extracted": "#2ca02c",
    "never_reached": "#7f7f7f",
    "not_triggered": "#9467bd",
    "no_ack": "#ff7f0e",
    "tool_fault": "#d62728",
    "rejected": "#8c564b",
    "out_of_reach": "#e377c2",
    "tool_missed": "#bcbd22",
    "unplanned": "#c7c7c7",
}


def _fmt(v: Any, unit: str = "", digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


def _pct(v: Any) -> str:
    return (
        "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:.1f} %"
    )


def summary_text(a: Analysis) -> str:
    """The human summary printed on the terminal."""
    s = a.summary
    missed = ", ".join(f"{r} {n}" for r, n in s["missed_by_reason"].items() if n) or "none"
    lines = [
        f"{s['log']}: {s['samples']} positions ({s['trajectory_source']}"
        f"{', RTS-smoothed' if s['smoothed'] else ''}) over {s['duration_s']:.1f} s"
        f"{'' if s['log_complete'] else ' — log was not closed (truncated)'}",
        f"  cross-track  RMS {_fmt(s['cross_track_rmse_m'], ' m')}  mean {_fmt(s['cross_track_mean_m'], ' m')}"
        f"  p95 {_fmt(s['cross_track_p95_m'], ' m')}  max {_fmt(s['cross_track_max_m'], ' m')}",
        f"  ATE          RMSE {_fmt(s['ate_rmse_m'], ' m')}  mean {_fmt(s['ate_mean_m'], ' m')}"
        f"  median {_fmt(s['ate_median_m'], ' m')}  max {_fmt(s['ate_max_m'], ' m')}"
        f"  (plan time 0 at {_fmt(a.time_offset_s - a.track.t[0], ' s', 2)} into the log)",
        f"  RPE          1 m: {_fmt(s['rpe_1m_rmse_m'], ' m')} / {_fmt(s['rpe_1m_rot_rmse_deg'], '°', 2)}"
        f"   10 m: {_fmt(s['rpe_10m_rmse_m'], ' m')} / {_fmt(s['rpe_10m_rot_rmse_deg'], '°', 2)} (RMSE)",
        f"  heading      RMS {_fmt(s['heading_rmse_deg'], '°', 2)}  p95 {_fmt(s['heading_p95_deg'], '°', 2)}"
        f"  max {_fmt(s['heading_max_deg'], '°', 2)}",
        f"  weeds        {s['weeds_extracted']} of {s['weeds_planned']} planned extracted "
        f"(removal rate {_pct(s['removal_rate'])}); triggered {s['weeds_triggered']}, "
        f"acknowledged {s['weeds_acknowledged']}, in reach at trigger {s['weeds_in_reach_at_trigger']}",
        f"               missed {s['weeds_missed']}: {missed}; extracted but not planned "
        f"{s['extracted_not_planned']}",
        f"  coverage     driven {_pct(s['coverage_driven'])} (plan {_pct(s['coverage_planned'])})",
        f"  field time   {_fmt(s['field_time_s'], ' s', 1)} (plan {_fmt(s['field_time_planned_s'], ' s', 1)})"
        f"   distance {_fmt(s['distance_m'], ' m', 1)} (plan {_fmt(s['route_length_planned_m'], ' m', 1)}):"
        f" straight {_fmt(s['straight_m'], ' m', 1)}, curved {_fmt(s['curved_m'], ' m', 1)}"
        f"   energy {_fmt(s['energy'], '', 1)} (plan {_fmt(s['energy_planned'], '', 1)})",
    ]
    cam = s.get("camera")
    if cam is not None:
        lines.append(
            f"  camera: {cam['detected']} of {cam['area_targets']} area targets detected "
            f"({100 * cam['detection_rate']:.1f} %), removal {100 * cam['removal_rate']:.1f} % "
            f"of them, not_detected {len(cam['not_detected_ids'])}"
        )
        ref = cam.get("refinement_error_m")
        if ref is not None and ref["mean"] is not None:
            fix = cam["fix_error_m"]
            lines.append(
                f"  refinement error mean {ref['mean']:.3f} m, p95 {ref['p95']:.3f} m "
                f"(drone fix: mean {fix['mean']:.3f} m, p95 {fix['p95']:.3f} m)"
            )
    lines += [f"  warning: {w}" for w in s["warnings"]]
    return "\n".join(lines)


COMPARE = [
    ("log", "log"),
    ("removal", "removal_rate"),
    ("extracted", "weeds_extracted"),
    ("planned", "weeds_planned"),
    ("x-track RMS m", "cross_track_rmse_m"),
    ("x-track p95 m", "cross_track_p95_m"),
    ("ATE RMSE m", "ate_rmse_m"),
    ("heading RMS °", "heading_rmse_deg"),
    ("field time s", "field_time_s"),
    ("distance m", "distance_m"),
    ("energy", "energy"),
    ("complete", "log_complete"),
]


def comparison_table(summaries: Sequence[dict[str, Any]]) -> str:
    """One Markdown row per run (several logs at once)."""
    head = "| " + " | ".join(h for h, _ in COMPARE) + " |"
    lines = [head, "|" + "---|" * len(COMPARE)]
    for s in summaries:
        cells = []
        for _, key in COMPARE:
            v = s.get(key)
            if key == "log":
                cells.append(Path(str(v)).name)
            elif key == "removal_rate":
                cells.append(_pct(v))
            elif key in ("field_time_s", "distance_m", "energy"):
                cells.append(_fmt(v, "", 1))
            elif key == "heading_rmse_deg":
                cells.append(_fmt(v, "", 2))
            elif key == "log_complete":
                cells.append("yes" if v else "no")
            else:
                cells.append(_fmt(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- plots


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _outcome(a: Analysis) -> np.ndarray:
    w = a.weeds
    out = np.array([r if r else "extracted" for r in w.reason], dtype=object)
    out[~w.planned] = "unplanned"
    return out


def _planner(a: Analysis) -> str:
    return "?" if "planner" in a.plan.omitted else a.plan.planner


def plot_trajectory(a: Analysis) -> bytes:
    """Driven track over the planned path, weeds coloured by outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 9))
    field = a.plan.field.enu
    if field:
        f = np.asarray(field, dtype=float)
        ax.fill(f[:, 0], f[:, 1], facecolor="#f3f8ee", edgecolor="#5a7d3a", lw=1.0, label="field")
    for i, ob in enumerate(a.plan.obstacles):
        r = np.asarray(ob.enu, dtype=float)
        ax.fill(
            r[:, 0],
            r[:, 1],
            facecolor="#9e9e9e",
            edgecolor="#424242",
            label="obstacle" if i == 0 else None,
        )
    p = a.path.poses
    ax.plot(p[:, 0], p[:, 1], color="#555555", lw=1.6, alpha=0.6, label="planned path")
    starts = [t for t, number, kind in a.passes if number > 1]
    if not starts:
        ax.plot(
            a.track.xy[:, 0],
            a.track.xy[:, 1],
            color="#1f77b4",
            lw=0.8,
            label="driven (tool centre)",
        )
    else:  # one colour per pass: the plan's, then each revisit pass
        edges = [-np.inf, *starts, np.inf]
        colours = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2")
        for j in range(len(edges) - 1):
            m = (a.track.t >= edges[j]) & (a.track.t < edges[j + 1])
            if m.any():
                ax.plot(
                    a.track.xy[m, 0],
                    a.track.xy[m, 1],
                    color=colours[j % len(colours)],
                    lw=0.8,
                    label=f"driven, pass {j + 1}",
                )
    outcome = _outcome(a)
    for name, colour in OUTCOME_COLOURS.items():
        m = outcome == name
        if m.any():
            ax.scatter(
                a.weeds.xy[m, 0],
                a.weeds.xy[m, 1],
                s=14,
                color=colour,
                zorder=4,
                marker="x" if name == "unplanned" else "o",
                label=f"{name.replace('_', ' ')} ({int(m.sum())})",
            )
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Driven trajectory over the plan")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig)


def plot_cross_track(a: Analysis) -> bytes:
    """Signed cross-track error along the path, with the tool's lateral slack."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = a.plan.robot.robot
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 6), sharex=False)
    order = np.argsort(a.projection.s, kind="stable")
    ax1.plot(a.projection.s[order], a.projection.cross_track[order], lw=0.6, color="#1f77b4")
    slack = robot.tool_half_width_m - robot.tracking_margin_m
    for y in (slack, -slack):
        ax1.axhline(y, color="#d62728", ls="--", lw=0.8)
    ax1.axhline(0, color="#555555", lw=0.6)
    ax1.set_xlabel("distance along the planned path (m)")
    ax1.set_ylabel("cross-track (m, + left)")
    ax1.set_title(
        f"Cross-track error (RMS {_fmt(a.summary['cross_track_rmse_m'], ' m')}); "
        f"dashed: tool half-width − tracking margin"
    )
    ax1.grid(alpha=0.3)
    t0 = a.track.t[0]
    ax2.plot(a.track.t - t0, a.ate_m, lw=0.6, color="#ff7f0e")
    ax2.set_xlabel("run time (s)")
    ax2.set_ylabel("ATE (m)")
    ax2.set_title(
        f"Absolute trajectory error (RMSE {_fmt(a.summary['ate_rmse_m'], ' m')}, "
        f"start offset {_fmt(a.time_offset_s - t0, ' s', 2)})"
    )
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def plot_coverage(a: Analysis) -> bytes:
    """Coverage and removal over time, beside the plan's prediction on its speed profile."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from replay.trajectory import project

    fig, ax = plt.subplots(figsize=(10, 5))
    t0 = a.track.t[0]
    t = a.track.t - t0
    ax.plot(t, 100 * a.covered_frac, color="#1f77b4", label="covered (tool within r_i)")
    ax.plot(t, 100 * a.removed_frac, color="#2ca02c", label="extracted")
    planned = a.weeds.planned
    if planned.any():  # the plan covers a weed when its path passes within r_i
        proj = project(a.weeds.xy[planned], a.path)
        radius = np.array([w.radius for w in a.plan.weeds], dtype=float)[planned]
        hit = np.abs(proj.cross_track) <= radius + 1e-6
        tp = np.sort(np.interp(proj.s[hit], a.path.s, a.path.t)) + (a.time_offset_s - t0)
        ax.step(
            np.concatenate(([0.0], tp)),
            100 * np.arange(len(tp) + 1) / int(planned.sum()),
            where="post",
            color="#555555",
            ls="--",
            lw=1.0,
            label="plan (speed profile)",
        )
    for tp_s, number, kind in a.passes:  # a resumed run's or a revisit pass's start
        if number > 1 or kind != "plan":
            ax.axvline(tp_s - t0, color="#d62728", ls=":", lw=1.2)
            ax.text(tp_s - t0, 3, f" pass {number} ({kind})", color="#d62728", fontsize=8)
    ax.set_xlabel("run time (s)")
    ax.set_ylabel("% of planned weeds")
    ax.set_ylim(0, 102)
    ax.set_title("Coverage over time")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    return _png(fig)


# ----------------------------------------------------------------------------- report


def mission_text(m: dict[str, Any]) -> str:
    """The result over a chain of logs (replay.chain), for the terminal and the report."""
    rate = _pct(m["removal_rate"])
    lines = [
        f"mission over {len(m['logs'])} log(s): removal {rate} ({m['weeds_extracted']} of "
        f"{m['weeds_planned']} weeds), extracted twice {m['weeds_extracted_twice']}, "
        f"triggers after extracted {m['triggers_after_extracted']}",
    ]
    for p in m["passes"]:
        lines.append(
            f"  {Path(str(p['log'])).name} pass {p['pass']} ({p['kind']}): {p['weeds']} weeds, "
            f"triggered {p['triggered']}, extracted {p['extracted']}, removal after "
            f"{_pct(p['removal_after'])}"
        )
    return "\n".join(lines)


def plot_passes(m: dict[str, Any]) -> bytes:
    """The mission's removal after each pass of each log (a chain's progress)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ps = m["passes"]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(ps) + 2), 4))
    labels = [f"{Path(str(p['log'])).stem}\n{p['pass']} {p['kind']}" for p in ps]
    vals = [100 * (p["removal_after"] or 0.0) for p in ps]
    colours = {"plan": "#1f77b4", "resume": "#2ca02c", "revisit": "#ff7f0e"}
    ax.bar(range(len(ps)), vals, color=[colours.get(p["kind"], "#777777") for p in ps])
    for j, v in enumerate(vals):
        ax.text(j, v + 1, f"{v:.1f} %", ha="center", fontsize=8)
    ax.set_xticks(range(len(ps)), labels, fontsize=8)
    ax.set_ylim(0, 110)
    ax.set_ylabel("% of the mission's weeds extracted")
    ax.set_title("Removal after each pass")
    ax.grid(alpha=0.3, axis="y")
    return _png(fig)


def render_report(
    analyses: Sequence[Analysis], *, max_missed: int = 50, mission: dict[str, Any] | None = None
) -> dict[str, bytes]:
    """File name -> content: ``report.md`` plus three PNGs per log (prefixed by its stem);
    with ``mission`` (replay.chain's result over logs that form a chain), its section and
    ``mission-passes.png``."""
    files: dict[str, bytes] = {}
    md = ["# Run analysis", ""]
    if mission is not None:
        files["mission-passes.png"] = plot_passes(mission)
        md += ["## Mission", "", "```", mission_text(mission), "```", ""]
        md += ["![passes](mission-passes.png)", ""]
    if len(analyses) > 1:
        md += ["## Comparison", "", comparison_table([a.summary for a in analyses]), ""]
    stems: set[str] = set()
    for a in analyses:
        s = a.summary
        stem = Path(str(s["log"])).stem or "run"
        while stem in stems:
            stem += "_"
        stems.add(stem)
        names = {k: f"{stem}-{k}.png" for k in ("trajectory", "cross_track", "coverage")}
        files[names["trajectory"]] = plot_trajectory(a)
        files[names["cross_track"]] = plot_cross_track(a)
        files[names["coverage"]] = plot_coverage(a)
        md += [f"## {Path(str(s['log'])).name}", ""]
        md += [
            f"- {s['samples']} positions from `{s['trajectory_source']}`"
            f"{', RTS-smoothed' if s['smoothed'] else ''}, {s['duration_s']:.1f} s;"
            f" log {'complete' if s['log_complete'] else '**truncated** (not closed)'}",
            f"- plan: {_planner(a)} planner, {len(a.plan.weeds)} weeds,"
            f" {len(a.path.poses)} path samples; start offset {s['time_offset_s']:.3f} s",
        ]
        md += [f"- warning: {w}" for w in s["warnings"]]
        md += [
            "",
            "| measure | driven | plan |",
            "|---|---|---|",
        ]  # plan errors are 0 by definition
        rows = [
            (
                "cross-track RMS / mean / p95 / max (m)",
                " / ".join(
                    _fmt(s[k])
                    for k in (
                        "cross_track_rmse_m",
                        "cross_track_mean_m",
                        "cross_track_p95_m",
                        "cross_track_max_m",
                    )
                ),
                "0",
            ),
            (
                "ATE RMSE / mean / median / max (m)",
                " / ".join(
                    _fmt(s[k]) for k in ("ate_rmse_m", "ate_mean_m", "ate_median_m", "ate_max_m")
                ),
                "0",
            ),
            (
                "RPE 1 m / 10 m RMSE (m)",
                f"{_fmt(s['rpe_1m_rmse_m'])} / {_fmt(s['rpe_10m_rmse_m'])}",
                "0",
            ),
            (
                "heading RMS / p95 / max (°)",
                " / ".join(
                    _fmt(s[k], "", 2)
                    for k in ("heading_rmse_deg", "heading_p95_deg", "heading_max_deg")
                ),
                "0",
            ),
            (
                "removal rate (plan: weeds its path covers)",
                _pct(s["removal_rate"]),
                _pct(s["coverage_planned"]),
            ),
            ("coverage", _pct(s["coverage_driven"]), _pct(s["coverage_planned"])),
            (
                "field time (s)",
                _fmt(s["field_time_s"], "", 1),
                _fmt(s["field_time_planned_s"], "", 1),
            ),
            (
                "distance (m)",
                _fmt(s["distance_m"], "", 1),
                _fmt(s["route_length_planned_m"], "", 1),
            ),
            (
                "straight / curved (m)",
                f"{_fmt(s['straight_m'], '', 1)} / {_fmt(s['curved_m'], '', 1)}",
                f"{_fmt(s['straight_planned_m'], '', 1)} / {_fmt(s['curved_planned_m'], '', 1)}",
            ),
            (
                "energy (straight-m equivalents)",
                _fmt(s["energy"], "", 1),
                _fmt(s["energy_planned"], "", 1),
            ),
        ]
        md += [f"| {a_} | {b} | {c} |" for a_, b, c in rows]
        md += ["", "| weeds | count |", "|---|---|"]
        for key in (
            "weeds_planned",
            "weeds_triggered",
            "weeds_acknowledged",
            "weeds_extracted",
            "weeds_in_reach_at_trigger",
            "weeds_missed",
            "extracted_not_planned",
        ):
            md.append(f"| {key.removeprefix('weeds_').replace('_', ' ')} | {s[key]} |")
        for r in REASONS:
            if s["missed_by_reason"][r]:
                md.append(f"| missed: {r.replace('_', ' ')} | {s['missed_by_reason'][r]} |")
        if s["missed"]:
            md += [
                "",
                "Missed weeds: "
                + ", ".join(f"`{m['id']}` ({m['reason']})" for m in s["missed"][:max_missed])
                + (
                    f", … and {len(s['missed']) - max_missed} more"
                    if len(s["missed"]) > max_missed
                    else ""
                ),
            ]
        md += [
            "",
            f"![trajectory]({names['trajectory']})",
            "",
            f"![cross-track error]({names['cross_track']})",
            "",
            f"![coverage over time]({names['coverage']})",
            "",
        ]
    files["report.md"] = ("\n".join(md).rstrip() + "\n").encode()
    return files
