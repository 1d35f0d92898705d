"""Load :class:`~planner.params.PlanParams` from a TOML robot file plus ``--set`` overrides.

The accepted sections and keys are read off the dataclasses themselves, so a parameter added
to :mod:`planner.params` is configurable at once and a typo in a robot file is an error, never
a silently ignored setting.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from mission.errors import InputError
from planner.param_values import (
    ParamValueError,
    build_params,
    coerce,
    lookup_key,
    lookup_section,
    params_from_sections,
    section_types,
)
from planner.params import PlanParams

_SET = "--set"


def default_robot_toml() -> Path:
    """``configs/robot.toml`` of this repository: every parameter with its default."""
    return Path(__file__).resolve().parents[1] / "configs" / "robot.toml"


def load_params(
    robot_file: str | Path | None = None, overrides: Sequence[str] | None = ()
) -> PlanParams:
    """Defaults, then the robot file's values, then each ``section.key=value`` override."""
    sections = section_types()
    values: dict[str, dict[str, Any]] = {name: {} for name in sections}

    if robot_file is not None:
        source = str(robot_file)
        text, doc = _read_toml(robot_file)
        for section, table in doc.items():
            header = _key_line(text, None, section)
            with _named(source, header):
                cls = lookup_section(section, sections)
            if not isinstance(table, dict):
                raise InputError(
                    f"'{section}' must be a [{section}] table of keys", file=source, line=header
                )
            for key, value in table.items():
                line = _key_line(text, section, key)
                with _named(source, line):
                    ftype = lookup_key(section, key, cls)
                    values[section][key] = coerce(value, ftype, f"{section}.{key}")

    for item in overrides or ():  # argparse "append" leaves None when no --set is given
        section, key, raw = _split_override(item)
        with _named(_SET, None):
            cls = lookup_section(section, sections)
            ftype = lookup_key(section, key, cls)
        value = _parse_scalar(raw, ftype, item)
        with _named(_SET, None):
            values[section][key] = coerce(value, ftype, f"{section}.{key}")

    source = str(robot_file) if robot_file is not None else None
    if overrides:
        source = f"{source} with --set" if source else _SET
    try:
        return build_params(values)
    except ParamValueError as exc:
        where = param_origin(exc.column or "", robot_file, overrides)
        file, line = where if where is not None else (source, None)
        raise InputError(str(exc), file=file, line=line, column=exc.column) from None


@contextlib.contextmanager
def _named(source: str | None, line: int | None) -> Iterator[None]:
    """A ParamValueError inside becomes an InputError naming ``source`` (and ``line``)."""
    try:
        yield
    except ParamValueError as exc:
        raise InputError(str(exc), file=source, line=line, column=exc.column) from None


def param_origin(
    key: str, robot_file: str | Path | None = None, overrides: Sequence[str] | None = ()
) -> tuple[str, int | None] | None:
    """Where ``section.key`` was set: ``("--set", None)`` when an override sets it (the last
    one wins), ``(robot file, line)`` when the file does, None when it kept its default."""
    for item in reversed(list(overrides or ())):
        if item.partition("=")[0].strip() == key:
            return _SET, None
    if robot_file is not None:
        section, _, name = key.partition(".")
        try:
            text, doc = _read_toml(robot_file)
        except InputError:
            return None
        table = doc.get(section)
        if isinstance(table, dict) and name in table:
            return str(robot_file), _key_line(text, section, name)
    return None


def params_to_dict(params: PlanParams) -> dict:
    """``{"robot": {...}, "behavioral": {...}, ...}``, the layout of the robot file."""
    return {
        name: {k: list(v) if isinstance(v, tuple) else v for k, v in section.items()}
        for name, section in dataclasses.asdict(params).items()
    }


def params_from_dict(data: Any, source: str = "plan.json") -> PlanParams:
    """Inverse of :func:`params_to_dict`, e.g. for the ``robot`` block of a plan file
    (:func:`planner.param_values.params_from_sections`: checked like a robot file, against
    the loosened ranges of plan files); an error is an InputError naming ``source``."""
    with _named(source, None):
        return params_from_sections(data)


# --- helpers --------------------------------------------------------------------------------


def _read_toml(path: str | Path) -> tuple[str, dict[str, Any]]:
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"cannot read robot file: {exc.strerror or exc}", file=source) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not valid UTF-8 text (byte {exc.start})", file=source) from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        line = int(match.group(1)) if match else None
        raise InputError(f"invalid TOML: {exc}", file=source, line=line) from None


def _split_override(item: str) -> tuple[str, str, str]:
    name, sep, raw = item.partition("=")
    parts = name.strip().split(".")
    if not sep or len(parts) != 2 or not all(parts):
        raise InputError(
            f"override {item!r} must look like section.key=value (e.g. robot.turning_radius_m=2.5)",
            file=_SET,
        )
    return parts[0], parts[1], raw.strip()


def _parse_scalar(raw: str, ftype: type, item: str) -> Any:
    """A TOML value (``2.5``, ``true``, ``"ccw"``, ``[0.9, 1.2]``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if ftype is str and raw and "\n" not in raw:
            return raw
        raise InputError(
            f"override {item!r}: {raw!r} is not a TOML value",
            file=_SET,
            column=item.partition("=")[0].strip(),
        ) from None


def _key_line(text: str, section: str | None, key: str) -> int | None:
    """Best-effort line of ``key`` (or of the ``[key]`` header) in ``text``, for messages."""
    current: str | None = None
    header = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]")
    assignment = re.compile(r"^\s*[\"']?([A-Za-z0-9_.-]+?)[\"']?\s*=")
    for n, line in enumerate(text.splitlines(), start=1):
        m = header.match(line)
        if m:
            current = m.group(1).strip("\"'")
            if current == (key if section is None else f"{section}.{key}"):
                return n  # a [section] header, or a [section.key] sub-table
            continue
        m = assignment.match(line)
        if m and current == section and m.group(1) == key:
            return n
        if m and section is None and current is None and m.group(1).split(".")[0] == key:
            return n
    return None
