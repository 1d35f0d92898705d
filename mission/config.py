"""Load :class:`~planner.params.PlanParams` from a TOML robot file plus ``--set`` overrides.

The accepted sections and keys are read off the dataclasses themselves, so a parameter added
to :mod:`planner.params` is configurable at once and a typo in a robot file is an error, never
a silently ignored setting.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mission.errors import InputError
from planner.params import ParamError, PlanParams, plan_file_ranges

_SET = "--set"


def default_robot_toml() -> Path:
    """``configs/robot.toml`` of this repository: every parameter with its default."""
    return Path(__file__).resolve().parents[1] / "configs" / "robot.toml"


def load_params(
    robot_file: str | Path | None = None, overrides: Sequence[str] | None = ()
) -> PlanParams:
    """Defaults, then the robot file's values, then each ``section.key=value`` override."""
    sections = _section_types()
    values: dict[str, dict[str, Any]] = {name: {} for name in sections}

    if robot_file is not None:
        source = str(robot_file)
        text, doc = _read_toml(robot_file)
        for section, table in doc.items():
            cls = _lookup_section(section, sections, source, _key_line(text, None, section))
            if not isinstance(table, dict):
                raise InputError(
                    f"'{section}' must be a [{section}] table of keys",
                    file=source,
                    line=_key_line(text, None, section),
                )
            for key, value in table.items():
                line = _key_line(text, section, key)
                ftype = _lookup_key(section, key, cls, source, line)
                values[section][key] = _coerce(value, ftype, f"{section}.{key}", source, line)

    for item in overrides or ():  # argparse "append" leaves None when no --set is given
        section, key, raw = _split_override(item)
        cls = _lookup_section(section, sections, _SET, None)
        ftype = _lookup_key(section, key, cls, _SET, None)
        values[section][key] = _coerce(
            _parse_scalar(raw, ftype, item), ftype, f"{section}.{key}", _SET, None
        )

    source = str(robot_file) if robot_file is not None else None
    if overrides:
        source = f"{source} with --set" if source else _SET
    return _build(values, source, lambda key: param_origin(key, robot_file, overrides))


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


def params_from_dict(data: dict, source: str = "plan.json") -> PlanParams:
    """Inverse of :func:`params_to_dict`, e.g. for the ``robot`` block of a plan file.

    Checked like a robot file, but against the loosened ranges
    (:func:`planner.params.plan_file_ranges`: values older plans legally hold, e.g.
    R = 0.2 m or step_back_retries = 50, still read); keys a plan does not list keep their
    defaults.
    """
    sections = _section_types()
    values: dict[str, dict[str, Any]] = {name: {} for name in sections}
    if not isinstance(data, dict):
        raise InputError("parameters must be an object of sections", file=source)
    for section, table in data.items():
        cls = _lookup_section(section, sections, source, None)
        if not isinstance(table, dict):
            raise InputError(f"'{section}' must be an object of keys", file=source, column=section)
        for key, value in table.items():
            ftype = _lookup_key(section, key, cls, source, None)
            values[section][key] = _coerce(value, ftype, f"{section}.{key}", source, None)
    with plan_file_ranges():  # a plan written before the ranges still reads
        return _build(values, source)


# --- helpers --------------------------------------------------------------------------------


def _build(
    values: dict[str, dict[str, Any]],
    source: str | None = None,
    origin: Callable[[str], tuple[str, int | None] | None] | None = None,
) -> PlanParams:
    """The parameters, range-checked by the dataclasses themselves (planner.params); an
    error names the file (and line) or ``--set`` the offending key came from."""
    defaults = PlanParams()
    built = {}
    for name, kv in values.items():
        try:
            built[name] = dataclasses.replace(getattr(defaults, name), **kv)
        except ParamError as exc:
            key = f"{name}.{exc.key}"
            where = origin(key) if origin is not None else None
            file, line = where if where is not None else (source, None)
            raise InputError(str(exc), file=file, line=line, column=key) from None
    return PlanParams(**built)


def _section_types() -> dict[str, type]:
    hints = typing.get_type_hints(PlanParams)
    return {f.name: hints[f.name] for f in dataclasses.fields(PlanParams)}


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


def _lookup_section(section: str, sections: dict[str, type], source: str, line: int | None) -> type:
    if section in sections:
        return sections[section]
    raise InputError(
        f"unknown section [{section}]{_suggest(section, sections)}; sections are "
        + ", ".join(f"[{s}]" for s in sections),
        file=source,
        line=line,
        column=section,
    )


def _lookup_key(section: str, key: str, cls: type, source: str, line: int | None) -> type:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    if key in names:
        return hints[key]
    raise InputError(
        f"unknown key '{section}.{key}'{_suggest(key, names, section)}",
        file=source,
        line=line,
        column=f"{section}.{key}",
    )


def _suggest(word: str, choices: Sequence[str] | dict, section: str | None = None) -> str:
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    if not match:
        return ""
    full = f"{section}.{match[0]}" if section else match[0]
    return f" (did you mean '{full}'?)"


def _coerce(value: Any, ftype: type, name: str, source: str, line: int | None) -> Any:
    """TOML value -> the field's type; an integer is accepted where a float is expected."""
    column = name
    if ftype is bool:
        if isinstance(value, bool):
            return value
        raise InputError(
            f"{name} must be true or false, got {value!r}", file=source, line=line, column=column
        )
    if ftype is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise InputError(
            f"{name} must be an integer, got {value!r}", file=source, line=line, column=column
        )
    if ftype is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise InputError(
                    f"{name} must be a finite number, got {value!r}",
                    file=source,
                    line=line,
                    column=column,
                )
            return float(value)
        raise InputError(
            f"{name} must be a number, got {value!r}", file=source, line=line, column=column
        )
    if ftype is str:
        if isinstance(value, str):
            return value
        raise InputError(
            f"{name} must be a string, got {value!r}", file=source, line=line, column=column
        )
    if typing.get_origin(ftype) is tuple:  # tuple[float, ...]: a TOML array
        (item_type, _) = typing.get_args(ftype)
        if isinstance(value, list | tuple):
            return tuple(
                _coerce(v, item_type, f"{name}[{i}]", source, line) for i, v in enumerate(value)
            )
        raise InputError(
            f"{name} must be a list, e.g. [1.0, 2.0], got {value!r}",
            file=source,
            line=line,
            column=column,
        )
    raise InputError(
        f"{name} has unsupported type {ftype!r}", file=source, line=line, column=column
    )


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
