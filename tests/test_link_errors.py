"""One error root for link/ (like python-can's CanError), and mission's one mapping of it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from link.can.bus import BusUnavailableError
from link.can.protocol import ProtocolError
from link.errors import LinkError, LinkInputError
from link.mavlink.errors import LinkError as MavlinkLinkError
from link.mavlink.errors import TransferError
from mission.errors import EXIT_FAILURE, EXIT_USAGE, InputError, MissionError, link_errors

ROOT = Path(__file__).resolve().parent.parent


def test_every_exception_class_in_link_derives_from_the_root() -> None:
    """A public exception class defined anywhere in link/ is a LinkError (private ones are
    internal control flow that never leaves its module)."""
    import importlib

    found = []
    for path in sorted((ROOT / "link").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for node in tree.body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                cls = getattr(importlib.import_module(module), node.name)
                if isinstance(cls, type) and issubclass(cls, BaseException):
                    found.append(cls)
    assert found and all(issubclass(c, LinkError) for c in found), found


def test_the_builtin_bases_stay() -> None:
    assert MavlinkLinkError is LinkError
    assert issubclass(TransferError, LinkError)
    assert issubclass(ProtocolError, ValueError) and issubclass(ProtocolError, LinkError)
    assert issubclass(BusUnavailableError, OSError) and issubclass(BusUnavailableError, LinkError)
    with pytest.raises(OSError, match="no bus"):
        raise BusUnavailableError("no bus")
    err = LinkInputError("must be a number", file="s.json", line=3, field="weeds[1]")
    assert isinstance(err, ValueError)
    assert str(err) == "s.json, line 3, field 'weeds[1]': must be a number"


@pytest.mark.parametrize(
    ("exc", "kind", "code"),
    [
        (LinkError("no HEARTBEAT"), MissionError, EXIT_FAILURE),
        (TransferError("refused", 4), MissionError, EXIT_FAILURE),
        (BusUnavailableError("cannot open the bus"), MissionError, EXIT_FAILURE),
        (ProtocolError("Trigger.LateralOffset out of range"), InputError, EXIT_USAGE),
        (LinkInputError("bad", file="w.json", line=2, field="weeds"), InputError, EXIT_USAGE),
    ],
)
def test_mission_turns_each_link_error_into_its_exit_code(exc, kind, code) -> None:
    with pytest.raises(MissionError) as err, link_errors():
        raise exc
    assert type(err.value) is kind and err.value.exit_code == code
    assert str(exc).split(": ")[-1] in str(err.value)
    if isinstance(exc, LinkInputError):
        assert str(err.value) == "w.json, line 2, column 'weeds': bad"
