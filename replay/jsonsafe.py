"""JSON numbers that cannot overflow later: the one guard for the JSON mission/ and replay/ read.

Integer literals of more than :data:`INT_DIGITS` digits are read as floats: one beyond the
float range (about 309 digits) becomes ``±inf``, which the reader of that value refuses as
not finite, exactly like ``Infinity``, instead of overflowing later in ``float()`` or
``math.isfinite()`` (Python's 4300-digit ``int`` limit is then never reached).

It lives in replay/ because both its users may import it here: the run-log reader
(replay/logformat) and mission/jsonio.py, the reader of users' files (replay/ may not import
mission/; planner/ does no JSON and geodesy/ is coordinates only). link/ may import neither
replay/ nor mission/, so link/jsonio.py repeats the rule for the link tools' files;
tests/test_link_inputs.py checks that the two read every integer alike.
"""

from __future__ import annotations

import json
from typing import Any

# Longer integer literals are parsed as floats: every int of this many digits converts to a
# float without OverflowError (the float range ends near 1.8e308, 309 digits).
INT_DIGITS = 300


def parse_int(text: str) -> int | float:
    """An integer literal as ``int``, or as ``float`` (possibly ``±inf``) when over-long."""
    return int(text) if len(text) <= INT_DIGITS else float(text)


def loads(data: str | bytes) -> Any:
    """``json.loads`` with :func:`parse_int`; raises what it raises (ValueError, RecursionError)."""
    return json.loads(data, parse_int=parse_int)
