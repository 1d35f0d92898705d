"""JSON input files of the link-side tools (``python -m link.sim``, ``python -m link.can.tool_sim``).

Every way reading one can fail becomes a :class:`~link.errors.LinkInputError` naming the
file, the line (syntax errors) and the field (``weeds[3]``), which the tools report with exit
2, as ``mission`` does with its own files (mission/jsonio.py: link may not import mission, so
this is its small equivalent). As there, deep nesting (RecursionError) is refused and integer
literals longer than :data:`INT_DIGITS` digits are read as floats, so an over-long one
becomes ``inf`` and is refused as not finite instead of overflowing later (the rule of
replay/jsonsafe.py, which link/ may not import; tests/test_link_inputs.py checks they agree).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from link.errors import LinkInputError

INT_DIGITS = 300  # every int of this many digits converts to a float without OverflowError


def _parse_int(text: str) -> int | float:
    return int(text) if len(text) <= INT_DIGITS else float(text)


def read_json(path: str | Path) -> Any:
    """The document in the file ``path``; LinkInputError naming the file (and line) if not."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LinkInputError(f"cannot read it: {exc}", file=source) from None
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise LinkInputError(
            f"not valid JSON: {exc.msg} (column {exc.colno})", file=source, line=exc.lineno
        ) from None
    except RecursionError:
        raise LinkInputError("arrays or objects nested too deeply", file=source) from None
    except ValueError as exc:
        raise LinkInputError(f"not valid JSON: {exc}", file=source) from None


def get_list(doc: Any, key: str, source: str, *, default: list | None = None) -> list:
    """``doc[key]`` when ``doc`` is an object and it is a list (``default`` when absent)."""
    if not isinstance(doc, dict):
        raise LinkInputError(f"expected an object with a '{key}' list", file=source)
    if key not in doc:
        if default is not None:
            return default
        raise LinkInputError("missing (expected a list)", file=source, field=key)
    value = doc[key]
    if not isinstance(value, list):
        raise LinkInputError("expected a list", file=source, field=key)
    return value


def numbers(value: Any, n: int, source: str, field: str) -> tuple[float, ...]:
    """``value`` as ``n`` finite numbers (a JSON array of them); LinkInputError if not."""
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    )
    out = tuple(float(v) for v in value) if ok else ()
    if not ok or not all(math.isfinite(v) for v in out):
        raise LinkInputError(
            f"expected [{n} finite numbers], got {value!r:.60}", file=source, field=field
        )
    return out
