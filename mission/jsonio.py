"""JSON input from users' files: every way ``json.loads`` can fail becomes an InputError.

Besides syntax errors (:class:`json.JSONDecodeError`), the standard parser raises
:class:`RecursionError` on deeply nested arrays or objects (about 1000 levels). Integer
literals of more than :data:`INT_DIGITS` digits are read as floats: one beyond the float
range (about 309 digits) becomes ``±inf`` and is refused as not finite by the field that holds
it, exactly like ``Infinity``, instead of overflowing later in ``float()`` or
``math.isfinite()`` (Python's 4300-digit ``int`` limit is then never reached). Every reader of
a user's JSON (survey, field, obstacles, plan) parses through here.
"""

from __future__ import annotations

import json
from typing import Any

from mission.errors import InputError

# Longer integer literals are parsed as floats: every int of this many digits converts to a
# float without OverflowError (the float range ends near 1.8e308, 309 digits).
INT_DIGITS = 300


def parse_int(text: str) -> int | float:
    """An integer literal as ``int``, or as ``float`` (possibly ``±inf``) when over-long."""
    return int(text) if len(text) <= INT_DIGITS else float(text)


def parse_json(text: str | bytes, source: str) -> Any:
    """The document in ``text``; InputError (exit 2) naming ``source`` and the line if not."""
    try:
        return json.loads(text, parse_int=parse_int)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON: {exc.msg} (column {exc.colno})", file=source, line=exc.lineno
        ) from None
    except RecursionError:
        raise InputError(
            "not valid JSON for this tool: arrays or objects nested too deeply", file=source
        ) from None
    except ValueError as exc:  # e.g. undecodable bytes
        raise InputError(f"not valid JSON for this tool: {exc}", file=source) from None
