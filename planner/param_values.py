"""Parameter sections as plain values (a robot file's tables, a plan's ``robot`` block) ->
:class:`~planner.params.PlanParams`, without I/O.

Both readers of parameter values share it: :mod:`mission.config` (TOML robot files, ``--set``,
which adds file and line to an error) and :mod:`planner.plandoc` (the ``robot`` block of a
plan, read by mission/ and replay/ alike). The accepted sections and keys are read off the
dataclasses, so a parameter added to :mod:`planner.params` is accepted at once.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from planner.params import ParamError, PlanParams, plan_file_ranges


class ParamValueError(ValueError):
    """A section, key or value that is not a parameter; ``column`` names it (``section`` or
    ``section.key``), or is None for the whole block."""

    def __init__(self, message: str, column: str | None = None) -> None:
        super().__init__(message)
        self.column = column


def section_types() -> dict[str, type]:
    """Section name -> its dataclass, in PlanParams order."""
    hints = typing.get_type_hints(PlanParams)
    return {f.name: hints[f.name] for f in dataclasses.fields(PlanParams)}


def lookup_section(section: str, sections: dict[str, type]) -> type:
    if section in sections:
        return sections[section]
    raise ParamValueError(
        f"unknown section [{section}]{_suggest(section, sections)}; sections are "
        + ", ".join(f"[{s}]" for s in sections),
        column=section,
    )


def lookup_key(section: str, key: str, cls: type) -> type:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    if key in names:
        return hints[key]
    raise ParamValueError(
        f"unknown key '{section}.{key}'{_suggest(key, names, section)}",
        column=f"{section}.{key}",
    )


def _suggest(word: str, choices: Sequence[str] | dict, section: str | None = None) -> str:
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    if not match:
        return ""
    full = f"{section}.{match[0]}" if section else match[0]
    return f" (did you mean '{full}'?)"


def coerce(value: Any, ftype: type, name: str) -> Any:
    """A TOML / JSON value -> the field's type; an integer is accepted where a float is."""
    if ftype is bool:
        if isinstance(value, bool):
            return value
        raise ParamValueError(f"{name} must be true or false, got {value!r}", column=name)
    if ftype is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ParamValueError(f"{name} must be an integer, got {value!r}", column=name)
    if ftype is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ParamValueError(f"{name} must be a finite number, got {value!r}", column=name)
            return float(value)
        raise ParamValueError(f"{name} must be a number, got {value!r}", column=name)
    if ftype is str:
        if isinstance(value, str):
            return value
        raise ParamValueError(f"{name} must be a string, got {value!r}", column=name)
    if typing.get_origin(ftype) is tuple:  # tuple[float, ...]: a TOML array
        (item_type, _) = typing.get_args(ftype)
        if isinstance(value, list | tuple):
            return tuple(coerce(v, item_type, f"{name}[{i}]") for i, v in enumerate(value))
        raise ParamValueError(f"{name} must be a list, e.g. [1.0, 2.0], got {value!r}", column=name)
    raise ParamValueError(f"{name} has unsupported type {ftype!r}", column=name)


def build_params(values: Mapping[str, Mapping[str, Any]]) -> PlanParams:
    """The defaults with ``values`` (already coerced) replaced, range-checked by the
    dataclasses themselves; a value out of range raises ParamValueError naming
    ``section.key``."""
    defaults = PlanParams()
    built = {}
    for name, kv in values.items():
        try:
            built[name] = dataclasses.replace(getattr(defaults, name), **kv)
        except ParamError as exc:
            raise ParamValueError(str(exc), column=f"{name}.{exc.key}") from None
    return PlanParams(**built)


def params_from_sections(data: Any) -> PlanParams:
    """A plan's ``robot`` block -> PlanParams: checked like a robot file, but against the
    loosened ranges (:func:`planner.params.plan_file_ranges`: values older plans legally
    hold, e.g. R = 0.2 m, still read); keys the block does not list keep their defaults.
    ParamValueError names what is wrong."""
    sections = section_types()
    values: dict[str, dict[str, Any]] = {name: {} for name in sections}
    if not isinstance(data, Mapping):
        raise ParamValueError("parameters must be an object of sections")
    for section, table in data.items():
        cls = lookup_section(section, sections)
        if not isinstance(table, Mapping):
            raise ParamValueError(f"'{section}' must be an object of keys", column=section)
        for key, value in table.items():
            values[section][key] = coerce(value, lookup_key(section, key, cls), f"{section}.{key}")
    # A plan written before area targets listed its r_i <= 0 weeds unreachable: read so.
    values["robot"].setdefault("area_confidence", 0.0)
    with plan_file_ranges():  # a plan written before the ranges still reads
        return build_params(values)
