"""JSON input from users' files: every way ``json.loads`` can fail becomes an InputError.

Besides syntax errors (:class:`json.JSONDecodeError`), the standard parser raises
:class:`RecursionError` on deeply nested arrays or objects (about 1000 levels). Integer
literals of more than :data:`INT_DIGITS` digits are read as floats (:mod:`replay.jsonsafe`,
shared with the run-log reader): one beyond the float range becomes ``±inf`` and is refused
as not finite by the field that holds it, exactly like ``Infinity``. Every reader of a user's
JSON (survey, field, obstacles, plan) parses through here.
"""

from __future__ import annotations

import json
from typing import Any

from mission.errors import InputError
from replay.jsonsafe import INT_DIGITS, loads

__all__ = ["INT_DIGITS", "parse_json"]


def parse_json(text: str | bytes, source: str) -> Any:
    """The document in ``text``; InputError (exit 2) naming ``source`` and the line if not."""
    try:
        return loads(text)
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
