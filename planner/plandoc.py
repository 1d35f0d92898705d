"""The plan document (``plan.json``, docs/plan-format.md) as typed, frozen values; no I/O.

``mission plan`` writes it, every later command reads it, and a run log carries a copy that
replay/ analyses: this module is the one shape all of them share (mission/ and replay/ may
both import planner/). :mod:`mission.planfile` does the file I/O and checks every field with
the file's name in the message (``check_plan``); :meth:`PlanDocument.from_dict` checks the
format and version and the structure it needs to build the values, not the ranges.

``to_dict(from_dict(d)) == d``: values are kept as written (an integer stays an integer),
keys are written in the order ``mission plan`` writes them, an optional key the document did
not hold (``omitted``) is left out again, and keys this version does not know (``extra``) are
carried through. So re-writing a plan gives the same text; the one exception is the pose
arrays (``path.poses``, ``route``), read as floats, so a hand-written ``[0, 0, 0]`` comes back
as ``[0.0, 0.0, 0.0]`` (the same JSON value; ``mission plan`` writes floats).

The pose arrays and the free-form mappings (``metrics``, the robot block, unknown keys) are the
document's own read-only copies: what is given to ``from_dict`` or to a constructor is copied,
so neither the caller nor a reader can change a document in place.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from planner.param_values import ParamValueError, params_from_sections
from planner.params import PlanParams

FORMAT = "weed-mission-plan"
VERSION = 2  # 2: the path may be written as its pieces (``path.pieces``, planner.pathcodec)
READS = (1, 2)  # version 1 (``path.poses`` only) still loads


class PlanDocError(ValueError):
    """Not a plan document this version reads; ``field`` names the key (or None)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


def check_version(data: Any) -> None:
    """The ``format`` and ``version`` a reader of this version accepts."""
    if not isinstance(data, Mapping) or data.get("format") != FORMAT:
        raise PlanDocError(f'not a weed-mission plan (expected "format": "{FORMAT}")')
    version = data.get("version")
    if isinstance(version, bool) or version not in READS:
        raise PlanDocError(
            f"unsupported plan version {version!r} (this tool reads "
            + " and ".join(map(str, READS))
            + "; a newer version of weed-mission wrote it)",
            field="version",
        )


_SCALAR_TYPES = frozenset({str, int, float, bool, type(None)})


def _plain(value: Any) -> Any:
    """A value of the document as JSON-ready Python (lists, dicts, scalars), copied."""
    if type(value) in _SCALAR_TYPES:  # most values (10^6 at field scale): no isinstance chain
        return value
    if isinstance(value, _Part):
        return value.to_dict()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _frozen(value: Any) -> Any:
    """A JSON value with its lists as tuples and objects read-only (deeply)."""
    if isinstance(value, Mapping):
        return MappingProxyType({k: _frozen(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(_frozen(v) for v in value)
    return value


def _pairs(value: Any) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(p) for p in value)


def _rings(value: Any) -> tuple[tuple[tuple[float, ...], ...], ...]:
    return tuple(_pairs(r) for r in value)


def _poses(value: Any) -> np.ndarray:
    """(M, 3) float poses, read-only and the document's own: never a view of the caller's
    array (a new owner array, read-only, so the view's flag cannot be turned back on)."""
    return _rows(value, 3)


def _pieces(value: Any) -> np.ndarray:
    """(P, 6) path pieces ``[x, y, yaw, kappa, ds, n]`` (planner.pathcodec), read like poses."""
    return _rows(value, 6)


def _rows(value: Any, width: int) -> np.ndarray:
    if _owned(value, width):
        return value  # already converted (from_dict, then __post_init__): no second copy
    owner = np.array(value if value is not None else [], dtype=float)  # always a new array
    owner.flags.writeable = False
    return owner.reshape(-1, width)  # a view of the read-only owner


def _owned(value: Any, width: int = 3) -> bool:
    """An array :func:`_rows` made: a read-only (M, width) view of a read-only owning array."""
    if not isinstance(value, np.ndarray) or value.flags.writeable or value.ndim != 2:
        return False
    owner = value.base
    return (
        isinstance(owner, np.ndarray)
        and owner.base is None
        and not owner.flags.writeable
        and value.shape[1] == width
        and value.dtype == np.float64
    )


def _runs(value: Any) -> tuple[tuple[int, int], ...]:
    return tuple((r[0], r[1]) for r in value)


def _freeze(part: Any, name: str) -> None:
    """Field ``name`` of a (frozen) part as a read-only copy, unless it already is one (as
    from_dict builds it): a mapping given to a constructor is not shared with the caller."""
    value = getattr(part, name)
    if not isinstance(value, MappingProxyType):
        object.__setattr__(part, name, _frozen(value))


def _converted(convert: Callable[[Any], Any] | None, value: Any, where: str) -> Any:
    """``convert(value)``; a value it cannot take is a PlanDocError naming ``where``."""
    if convert is None:
        return value
    try:
        return convert(value)
    except PlanDocError:
        raise
    except (TypeError, ValueError, KeyError, IndexError, AttributeError) as exc:
        raise PlanDocError(f"malformed: {exc}", field=where) from None


_NO_EXTRA: Mapping[str, Any] = MappingProxyType({})
_NONE_OMITTED: frozenset[str] = frozenset()
_LAYOUTS: dict[type, tuple[tuple[tuple[str, str, Any, bool], ...], frozenset[str]]] = {}


def _layout(cls: type) -> tuple[tuple[tuple[str, str, Any, bool], ...], frozenset[str]]:
    """(key, JSON name, converter, optional) per field of a part class, and the JSON names
    it knows: worked out once per class, not once per record."""
    got = _LAYOUTS.get(cls)
    if got is None:
        fields = tuple(
            (k, cls.JSON_NAMES.get(k, k), cls.CONVERT.get(k), k in cls.OPTIONAL) for k in cls.KEYS
        )
        got = _LAYOUTS[cls] = (fields, frozenset(name for _, name, _, _ in fields))
    return got


@dataclass(frozen=True, kw_only=True)
class _Part:
    """A JSON object of the document: its keys (in written order) are the fields named in
    ``KEYS``; ``OPTIONAL`` ones may be absent (then ``omitted`` and left out on writing)."""

    KEYS: ClassVar[tuple[str, ...]] = ()
    OPTIONAL: ClassVar[frozenset[str]] = frozenset()
    CONVERT: ClassVar[Mapping[str, Callable[[Any], Any]]] = {}
    JSON_NAMES: ClassVar[Mapping[str, str]] = {}  # field -> JSON key, where they differ

    omitted: frozenset[str] = field(default=frozenset(), repr=False, compare=False)
    extra: Mapping[str, Any] = field(
        default_factory=lambda: MappingProxyType({}), repr=False, compare=False
    )

    def __post_init__(self) -> None:
        _freeze(self, "extra")

    @classmethod
    def from_dict(cls, data: Any, where: str = ""):
        """The part ``data`` holds; PlanDocError names ``where`` when it is not an object or
        lacks a required key."""
        return cls(**cls._values(data, where))

    @classmethod
    def _values(cls, data: Any, where: str) -> dict[str, Any]:
        """The constructor's keyword arguments for ``data``."""
        if not isinstance(data, Mapping):
            raise PlanDocError("must be an object", field=where or None)
        fields, known = _layout(cls)
        values: dict[str, Any] = {}
        omitted = set()
        for key, name, convert, optional in fields:
            if name in data:
                value = data[name]
                values[key] = (
                    value
                    if convert is None
                    else _converted(convert, value, f"{where}.{name}" if where else name)
                )
            elif optional:
                omitted.add(key)
            else:
                raise PlanDocError("missing", field=f"{where}.{name}" if where else name)
        if len(data) == len(values) or all(k in known for k in data):
            extra = _NO_EXTRA  # the common case: a record of known keys only (10^5 of them)
        else:
            extra = MappingProxyType({k: _frozen(v) for k, v in data.items() if k not in known})
        values["omitted"] = frozenset(omitted) if omitted else _NONE_OMITTED
        values["extra"] = extra
        return values

    def given(self, key: str) -> Any:
        """The field ``key``, or None when the document did not hold it (for outputs that
        show absence as null, e.g. GeoJSON properties)."""
        return None if key in self.omitted else getattr(self, key)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object, keys in written order."""
        out = {
            self.JSON_NAMES.get(k, k): _plain(getattr(self, k))
            for k in self.KEYS
            if k not in self.omitted
        }
        out.update(_plain(self.extra))
        return out


@dataclass(frozen=True, kw_only=True)
class PlanOrigin(_Part):
    """WGS84 origin of the plan frame (degrees, metres ellipsoidal)."""

    KEYS = ("lat", "lon", "alt", "far_origin")
    OPTIONAL = frozenset({"alt", "far_origin"})

    lat: float
    lon: float
    alt: float = 0.0
    # the weeds lie beyond the frame radius and the plan was made with --far-origin
    far_origin: bool = False


@dataclass(frozen=True, kw_only=True)
class StartPose(_Part):
    KEYS = ("x", "y", "yaw")

    x: float
    y: float
    yaw: float  # rad CCW from east


@dataclass(frozen=True, kw_only=True)
class PlanSurvey(_Part):
    KEYS = ("source", "weeds")
    OPTIONAL = frozenset(KEYS)

    source: str = ""
    weeds: int = 0


@dataclass(frozen=True, kw_only=True)
class AutopilotSettings(_Part):
    KEYS = ("acceptance_radius_m",)
    OPTIONAL = frozenset(KEYS)

    acceptance_radius_m: float | None = None  # the WP_RADIUS / NAV_ACC_RAD certified for


@dataclass(frozen=True, kw_only=True)
class PlanPolygon(_Part):
    """The field or an obstacle: ENU rings (exterior CCW, holes CW) and their WGS84 copies
    (``[lon, lat]``, GeoJSON order)."""

    KEYS = ("name", "enu", "wgs84", "holes_enu", "holes_wgs84")
    OPTIONAL = frozenset({"name", "wgs84", "holes_enu", "holes_wgs84"})
    CONVERT = MappingProxyType(
        # the WGS84 copies as written: the plan check (mission.certify) judges them
        {"enu": _pairs, "wgs84": _frozen, "holes_enu": _rings, "holes_wgs84": _frozen}
    )

    enu: tuple[tuple[float, float], ...]
    name: str = ""
    wgs84: tuple[tuple[float, float], ...] = ()
    holes_enu: tuple[tuple[tuple[float, float], ...], ...] = ()
    holes_wgs84: tuple[tuple[tuple[float, float], ...], ...] = ()


@dataclass(frozen=True, kw_only=True)
class PlanWeed(_Part):
    """A surveyed weed: ``radius`` is r_i, how close the path must pass (docs/plan-format.md)."""

    KEYS = ("id", "lat", "lon", "x", "y", "sigma", "radius")
    OPTIONAL = frozenset({"sigma", "radius"})

    id: str
    lat: float
    lon: float
    x: float
    y: float
    sigma: float = 0.0
    radius: float = 0.0


@dataclass(frozen=True, kw_only=True)
class UnreachableWeed(_Part):
    """A weed the plan does not cover, with the reason the validator checks."""

    KEYS = ("id", "reason", "detail")
    OPTIONAL = frozenset({"detail"})

    id: str
    reason: str
    detail: str = ""


@dataclass(frozen=True, kw_only=True)
class PlanTarget(_Part):
    KEYS = ("x", "y", "radius", "weeds")
    CONVERT = MappingProxyType({"weeds": tuple})

    x: float
    y: float
    radius: float
    weeds: tuple[str, ...]


@dataclass(frozen=True, kw_only=True, eq=False)
class PlanPath(_Part):
    """The drivable path: (M, 3) poses [x, y, yaw] and the reverse pieces [first, end).

    Written either as the samples (``poses``, version 1) or as its constant-curvature runs
    (``pieces``, :mod:`planner.pathcodec`): then ``poses`` holds their samples, decoded
    once here, and only the pieces are written back."""

    KEYS = ("poses", "pieces", "reverse_runs")
    OPTIONAL = frozenset({"poses", "pieces", "reverse_runs"})
    CONVERT = MappingProxyType({"poses": _poses, "pieces": _pieces, "reverse_runs": _runs})

    poses: np.ndarray | None = None
    pieces: np.ndarray | None = None
    reverse_runs: tuple[tuple[int, int], ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        omitted = set(self.omitted)
        if self.pieces is None:
            omitted.add("pieces")
        else:
            pieces = _pieces(self.pieces)
            object.__setattr__(self, "pieces", pieces)
            if self.poses is None or "poses" in omitted:
                _check_pieces(pieces)
                from planner.pathcodec import decode

                owner = decode(pieces)  # the document's own: no second copy of a long path
                owner.flags.writeable = False
                object.__setattr__(self, "poses", owner.reshape(-1, 3))
                omitted.add("poses")
        if self.poses is None:
            raise PlanDocError("needs 'poses' or 'pieces'", field="path")
        object.__setattr__(self, "poses", _poses(self.poses))  # the document's own copy
        object.__setattr__(self, "omitted", frozenset(omitted))

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        if "pieces" in out:  # the sample count as the integer it is
            out["pieces"] = [[*row[:5], int(row[5])] for row in out["pieces"]]
        return out


MAX_PIECE_SAMPLES = 10**8  # a path of 5000 km at 0.05 m: more is not a plan but an error


def _check_pieces(pieces: np.ndarray) -> None:
    """Pieces that can be decoded: finite, ``n`` a positive whole number, a bounded total."""
    if not np.isfinite(pieces).all():
        raise PlanDocError("must be finite numbers", field="path.pieces")
    n = pieces[:, 5]
    bad = np.flatnonzero((n < 1) | (n != np.floor(n)))
    if len(bad):
        raise PlanDocError(
            f"sample count {n[bad[0]]!r} is not a positive whole number",
            field=f"path.pieces[{int(bad[0])}][5]",
        )
    if n.sum() > MAX_PIECE_SAMPLES:
        raise PlanDocError(
            f"{n.sum():.0f} samples, more than {MAX_PIECE_SAMPLES}", field="path.pieces"
        )


@dataclass(frozen=True, kw_only=True)
class Waypoint(_Part):
    """An autopilot waypoint; ``speed_mps`` and ``reverse`` hold for the leg from it on."""

    KEYS = ("seq", "lat", "lon", "x", "y", "speed_mps", "curved", "reverse")
    OPTIONAL = frozenset({"seq", "curved", "reverse"})

    lat: float
    lon: float
    x: float
    y: float
    speed_mps: float
    seq: int = 0
    curved: bool = False
    reverse: bool = False


@dataclass(frozen=True, kw_only=True)
class PlanVerdict(_Part):
    """The path validator's verdict when the plan was written."""

    KEYS = ("ok", "violations", "min_clearance_m", "summary")
    OPTIONAL = frozenset(KEYS)

    ok: bool = False
    violations: int = 0
    min_clearance_m: float | None = None
    summary: str = ""


def _parts(cls: type[_Part], where: str) -> Callable[[Any], tuple]:
    def read(value: Any) -> tuple:
        if not isinstance(value, list | tuple):
            raise PlanDocError("must be a list", field=where)
        return tuple(cls.from_dict(v, f"{where}[{i}]") for i, v in enumerate(value))

    return read


def _part(cls: type[_Part], where: str) -> Callable[[Any], _Part]:
    return lambda value: cls.from_dict(value, where)


@dataclass(frozen=True, kw_only=True, eq=False)
class PlanDocument(_Part):
    """A whole plan. ``robot`` is the typed parameter set (the one way to read it);
    ``robot_sections`` the block as written, kept so that writing it back is exact."""

    KEYS = (
        "format",
        "version",
        "generator",
        "created",
        "frame",
        "origin",
        "planner",
        "survey",
        "robot_sections",
        "start",
        "autopilot",
        "field",
        "obstacles",
        "weeds",
        "unreachable",
        "targets",
        "route",
        "path",
        "waypoints",
        "metrics",
        "validation",
        "warnings",
    )
    REQUIRED: ClassVar[frozenset[str]] = frozenset(
        {"format", "version", "origin", "robot_sections", "weeds", "path", "waypoints"}
        | {"field", "start"}
    )
    OPTIONAL = frozenset(KEYS) - REQUIRED
    CONVERT = MappingProxyType(
        {
            "origin": _part(PlanOrigin, "origin"),
            "survey": _part(PlanSurvey, "survey"),
            "robot_sections": _frozen,
            "start": _part(StartPose, "start"),
            "autopilot": _part(AutopilotSettings, "autopilot"),
            "field": _part(PlanPolygon, "field"),
            "obstacles": _parts(PlanPolygon, "obstacles"),
            "weeds": _parts(PlanWeed, "weeds"),
            "unreachable": _parts(UnreachableWeed, "unreachable"),
            "targets": _parts(PlanTarget, "targets"),
            "route": _poses,
            "path": _part(PlanPath, "path"),
            "waypoints": _parts(Waypoint, "waypoints"),
            "metrics": _frozen,
            "validation": _part(PlanVerdict, "validation"),
            "warnings": _frozen,
        }
    )
    JSON_NAMES = MappingProxyType({"robot_sections": "robot"})

    origin: PlanOrigin
    robot: PlanParams
    robot_sections: Mapping[str, Mapping[str, Any]]
    start: StartPose
    field: PlanPolygon
    path: PlanPath
    waypoints: tuple[Waypoint, ...]
    weeds: tuple[PlanWeed, ...]
    format: str = FORMAT
    version: int = VERSION
    generator: str = ""
    created: str = ""
    frame: str = ""
    planner: str = ""
    survey: PlanSurvey | None = None
    autopilot: AutopilotSettings | None = None
    obstacles: tuple[PlanPolygon, ...] = ()
    unreachable: tuple[UnreachableWeed, ...] = ()
    targets: tuple[PlanTarget, ...] = ()
    route: np.ndarray = field(default_factory=lambda: _poses([]))
    metrics: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    validation: PlanVerdict | None = None
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "route", _poses(self.route))  # the document's own copy
        _freeze(self, "robot_sections")
        _freeze(self, "metrics")

    @classmethod
    def from_dict(cls, data: Any, where: str = "") -> PlanDocument:
        """The document ``data`` (parsed JSON) holds. PlanDocError when the format, version,
        a required key or the robot block is wrong, or a part is not the shape it must be;
        the ranges and types of values are :func:`mission.planfile.check_plan`'s to judge."""
        check_version(data)
        try:
            values = cls._values(data, where)
        except PlanDocError:
            raise
        except (TypeError, ValueError, KeyError, IndexError, AttributeError) as exc:
            raise PlanDocError(f"malformed plan: {exc}") from None
        try:
            robot = params_from_sections(values["robot_sections"])
        except ParamValueError as exc:
            raise PlanDocError(str(exc), field=exc.column or "robot") from None
        return cls(robot=robot, **values)

    # ------------------------------------------------------------------ reading helpers

    @property
    def acceptance_radius_m(self) -> float | None:
        """The acceptance radius the plan was certified for; None in older plans."""
        return None if self.autopilot is None else self.autopilot.acceptance_radius_m

    def unreachable_ids(self) -> set:
        """Ids of the weeds the plan lists unreachable."""
        return {u.id for u in self.unreachable}

    def waypoint_xy(self) -> np.ndarray:
        """(n, 2) waypoint positions, ENU metres."""
        return np.array([[w.x, w.y] for w in self.waypoints], dtype=float).reshape(-1, 2)

    def waypoint_reverse(self) -> np.ndarray:
        """(n,) True where the leg from that waypoint on is driven backwards."""
        return np.array([bool(w.reverse) for w in self.waypoints], dtype=bool)


def as_plan(plan: PlanDocument | Mapping[str, Any]) -> PlanDocument:
    """``plan`` as a document: for callers that still hold the parsed dict (the run loop and
    the log format, until they take the document themselves)."""
    return plan if isinstance(plan, PlanDocument) else PlanDocument.from_dict(plan)


__all__ = [
    "FORMAT",
    "READS",
    "VERSION",
    "AutopilotSettings",
    "PlanDocError",
    "PlanDocument",
    "PlanOrigin",
    "PlanPath",
    "PlanPolygon",
    "PlanSurvey",
    "PlanTarget",
    "PlanVerdict",
    "PlanWeed",
    "StartPose",
    "UnreachableWeed",
    "Waypoint",
    "as_plan",
    "check_version",
]
