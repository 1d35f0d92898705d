"""The segments a run drives, each made ready (built and certified) when it is next.

A field-scale plan is a thousand or so 700-item segments (docs/run.md, "Segments"). Cutting
it (:func:`mission.run.segments.cut_plan`) is cheap and done at once, so the run knows every
segment's bounds, and the bounds are checked at once: together the segments run from the
first waypoint to the last, each from the seam of the one before
(:meth:`mission.certify.SegmentCheck.seams`). A segment's items are built and checked
against the plan (:meth:`~mission.certify.SegmentCheck.items`) only when it is next: the
first before the first upload, each later one by the transfer worker while the rover drives
the one before (mission.run.uploads). So the rover starts after one segment's work, not a
thousand's, and what leaves for the vehicle is always the items that were checked: a
segment is handed out only once it passed (or, in a ``--force``d run, with its findings
logged); one that fails stays failed, and the loop refuses it when its turn comes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Protocol

from mission.certify import SegmentCheck, refuse_segments
from mission.errors import MissionError
from mission.run.segments import Cut, Segment, build_segment, has_reverse_legs
from planner.plandoc import PlanDocument
from planner.validate import Violation

EventSink = Callable[..., None]  # (level, text): where a forced run's findings are logged


class Gate(Protocol):
    """What may leave for the vehicle (:class:`SegmentGate`; tests give their own)."""

    def seams(self, cuts: Sequence[Cut], event: EventSink) -> None: ...

    def segment(self, seg: Segment, event: EventSink) -> Segment: ...


class SegmentGate:
    """The certificate of a run's segments, a piece at a time: the cut's seams, then each
    segment's items as built. Refuses (MissionError) what is not the validated mission, or,
    when the run is forced, logs each finding with ``event`` and lets it pass."""

    def __init__(
        self, plan: PlanDocument | Mapping[str, Any], *, ardupilot: bool, force: bool
    ) -> None:
        self._check = SegmentCheck(plan, ardupilot=ardupilot)
        self.force = force
        self._cuts: tuple[Cut, ...] = ()

    def seams(self, cuts: Sequence[Cut], event: EventSink) -> None:
        bad = self._check.seams(cuts)
        self._cuts = tuple(cuts)
        refuse_segments(bad, f"the {len(cuts)} mission segments are", force=self.force, event=event)

    def segment(self, seg: Segment, event: EventSink) -> Segment:
        """``seg`` once its items passed; it must be the cut whose seams were checked."""
        bad: list[Violation] = []
        k = seg.index
        cut = self._cuts[k] if 0 <= k < len(self._cuts) else None
        if cut is None or (seg.first, seg.stop, seg.seam) != (cut.first, cut.stop, cut.seam):
            bad.append(
                Violation(
                    "mission_items",
                    k,
                    f"segment {k + 1} (waypoints {seg.first}..{seg.stop - 1}) is not the "
                    "segment of the cut whose seams were checked",
                )
            )
        bad += self._check.items(seg)
        n = len(self._cuts)
        refuse_segments(bad, f"segment {k + 1} of {n} is", force=self.force, event=event)
        return seg


class Segments:
    """A run's segments: every :class:`Cut` from the start, each :class:`Segment` once it
    is made ready. Shared by the loop's thread (which reads) and one transfer worker at a
    time (which prepares), so the ready and failed segments sit behind a lock."""

    def __init__(self, cuts: Sequence[Cut], make: Callable[[Cut, EventSink], Segment]) -> None:
        if not cuts:
            raise ValueError("no segments")
        self.cuts = tuple(cuts)
        self._make = make
        self._lock = threading.Lock()
        self._ready: dict[int, Segment] = {}
        self._failed: dict[int, MissionError] = {}

    @classmethod
    def of_plan(
        cls, plan: PlanDocument, cuts: Sequence[Cut], gate: Gate, *, ardupilot: bool
    ) -> Segments:
        """The plan's segments as cut; each is built and passed through ``gate`` when
        prepared (the cut's seams are ``gate``'s first)."""
        rev = has_reverse_legs(plan)

        def make(cut: Cut, event: EventSink) -> Segment:
            seg = build_segment(plan, cut, ardupilot=ardupilot, reverse_legs=rev)
            return gate.segment(seg, event)

        return cls(cuts, make)

    @classmethod
    def ready_made(cls, segments: Sequence[Segment]) -> Segments:
        """Segments built (and checked) already, all of them ready."""
        cuts = [Cut(s.index, s.first, s.stop, s.handover, s.seam) for s in segments]

        def never(cut: Cut, _event: EventSink) -> Segment:
            raise AssertionError(f"segment {cut.index + 1} was ready made")

        out = cls(cuts, never)
        out._ready = dict(enumerate(segments))
        return out

    def __len__(self) -> int:
        return len(self.cuts)

    def _index(self, k: int) -> int:
        n = len(self.cuts)
        if not -n <= k < n:
            raise IndexError(f"segment index {k} out of range ({n} segments)")
        return k % n

    def prepare(self, k: int, event: EventSink) -> Segment:
        """The worker: segment ``k`` built and certified (once; MissionError, now and on
        every later call, when it is refused)."""
        k = self._index(k)
        with self._lock:
            if k in self._ready:
                return self._ready[k]
            if k in self._failed:
                raise self._failed[k]
        try:
            seg = self._make(self.cuts[k], event)  # (outside the lock: the loop reads on)
        except MissionError as exc:
            with self._lock:
                self._failed[k] = exc
            raise
        with self._lock:
            self._ready[k] = seg
        return seg

    def get(self, k: int) -> Segment | None:
        """Segment ``k`` if it is ready."""
        with self._lock:
            return self._ready.get(self._index(k))

    def failure(self, k: int) -> MissionError | None:
        """Why segment ``k`` was refused, if it was."""
        with self._lock:
            return self._failed.get(self._index(k))

    @property
    def ready(self) -> int:
        """How many segments are ready."""
        with self._lock:
            return len(self._ready)

    def __getitem__(self, k: int) -> Segment:
        seg = self.get(k)
        if seg is None:
            raise LookupError(f"segment {self._index(k) + 1} of {len(self)} is not ready")
        return seg

    def __iter__(self) -> Iterator[Segment]:
        return (self[k] for k in range(len(self)))
