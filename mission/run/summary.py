"""What a run did, as ``mission run`` prints it (and ``--json``): the loop fills it in."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any


@dataclass
class RunSummary:
    """Counts and the verdict of one run (the log holds the detail)."""

    weeds: int = 0
    reachable: int = 0
    triggered: int = 0
    outcomes: Counter = field(default_factory=Counter)
    resends: int = 0
    refreshes: int = 0
    not_triggered: int = 0
    segments: int = 1
    uploads: int = 0
    paused_s: float = 0.0
    pauses: int = 0
    field_time_s: float = 0.0
    wall_time_s: float = 0.0
    late_triggers: int = 0  # reached the tool after it should have started (mission/run/lag.py)
    lag_max_s: float = 0.0  # the loop's largest lag behind a message's stamp, vehicle s
    lockstep: bool = False  # the simulator waited for the loop (docs/run.md)
    extracted_reachable: int | None = None  # reachable weeds the tool reports extracted
    end: str = ""
    ok: bool = False
    log: str = ""
    validation: str = "valid"  # the plan check's verdict (mission.certify), first line
    forced: bool = False  # driven although the plan failed it (--force)
    passes: list[dict[str, Any]] = field(default_factory=list)  # mission/run/revisit.py
    continues: list[str] = field(default_factory=list)  # logs of the runs this one continues
    # the camera's figures when the plan has area targets (mission/run/detections.py)
    camera: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        """The summary as JSON-ready values (``mission run --json``)."""
        return {
            "end": self.end,
            "ok": self.ok,
            "weeds": self.weeds,
            "reachable": self.reachable,
            "triggered": self.triggered,
            "outcomes": dict(self.outcomes),
            "not_triggered": self.not_triggered,
            "resends": self.resends,
            "refreshes": self.refreshes,
            "segments": self.segments,
            "uploads": self.uploads,
            "pauses": self.pauses,
            "paused_s": round(self.paused_s, 3),
            "field_time_s": round(self.field_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "extracted_reachable": self.extracted_reachable,
            "late_triggers": self.late_triggers,
            "lag_max_s": round(self.lag_max_s, 3),
            "lockstep": self.lockstep,
            "log": self.log,
            "validation": self.validation,
            "forced": self.forced,
            "passes": list(self.passes),
            "continues": list(self.continues),
            **({"camera": self.camera} if self.camera is not None else {}),
        }

    def removal_pct(self) -> float:
        """Reachable weeds the tool reports extracted, % of the plan's reachable weeds (an
        unreachable weed the tool happened to get on the way does not count)."""
        ext = self.extracted_reachable
        if ext is None:
            ext = self.outcomes.get("extracted", 0)
        return 100.0 * min(ext, self.reachable) / self.reachable if self.reachable else 100.0

    def lines(self) -> list[str]:
        o = self.outcomes
        ext = o.get("extracted", 0)
        rate = self.removal_pct() if self.reachable else 0.0
        return [
            f"mission run: {self.end}",
            f"  weeds {self.weeds} ({self.reachable} reachable), triggered {self.triggered}, "
            f"extracted {ext} ({rate:.1f} % of reachable, as the tool reports)",
            f"  missed {o.get('missed', 0)}, fault {o.get('fault', 0)}, no ack "
            f"{o.get('no_ack', 0)}, never triggered {self.not_triggered}, re-sends "
            f"{self.resends}",
            f"  field time {self.field_time_s:.1f} s (vehicle clock), wall {self.wall_time_s:.1f} s, "
            f"segments {self.segments}, uploads {self.uploads}",
            f"  triggering paused {self.pauses} times, {self.paused_s:.1f} s in all",
            f"  late triggers {self.late_triggers}, largest lag {1000 * self.lag_max_s:.0f} ms "
            f"(vehicle clock){', lockstep with the simulator' if self.lockstep else ''}",
            *(
                [
                    "  passes: "
                    + "; ".join(
                        f"{p['pass']} {p['kind']} {p['weeds']} weeds, {p['extracted']} extracted"
                        for p in self.passes
                    )
                ]
                if self.passes
                else []
            ),
            *([f"  continues {', '.join(self.continues)}"] if self.continues else []),
            *([self._camera_line()] if self.camera is not None else []),
            f"  log {self.log}",
            *([f"  FORCED: the plan failed validation ({self.validation})"] if self.forced else []),
        ]

    def _camera_line(self) -> str:
        c = self.camera or {}
        nd = c.get("not_detected", [])
        shown = ", ".join(nd[:5]) + (" ..." if len(nd) > 5 else "")
        return (
            f"  camera: {c.get('detected', 0)} of {c.get('area_targets', 0)} area targets "
            f"detected ({c.get('detections', 0)} detections); not_detected {len(nd)}"
            + (f": {shown}" if nd else "")
        )
