"""MAVLink's command protocol, once: COMMAND_LONG until its COMMAND_ACK, with typed refusals.

mavlink.io (services/command): a command is sent again when its ACK does not come, with
``confirmation`` counting the tries. Timeouts run on the vehicle clock (a busy machine slows
it, so it causes no spurious tries), with a generous wall bound as a safety net
(:class:`link.deadline.Deadline`).

The client owns no socket. Its owner hands it a ``send`` and a ``wait`` (one step of reading:
the companion's loop pumps its link, a transfer worker reads its queue) and passes every
COMMAND_ACK and STATUSTEXT from the vehicle to :meth:`CommandClient.observe`, so the same code
serves the loop's thread and a worker's.

A refusal is :class:`CommandRefused`, with the MAV_RESULT and a :class:`Refusal` reason decided
here, in :func:`refusal_reason`, from the result and the vehicle's STATUSTEXT (ArduPilot
explains a refused arm as ``PreArm: GPS 1: Bad fix``, and so does the simulator, link/sim):
callers branch on the reason, never on message text.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from enum import Enum
from typing import Any

from link.deadline import Deadline
from link.mavlink import mavutil
from link.mavlink.errors import LinkError
from link.mavlink.modes import Role, in_role, set_mode_params

mavlink = mavutil.mavlink

# "PreArm: GPS 1: Bad fix", "PreArm: Need 3D Fix", "GPS: not healthy", PX4's "GPS fix too low"
_GNSS_WORDS = re.compile(r"gps|gnss|\bfix\b", re.IGNORECASE)


class Refusal(Enum):
    """Why the vehicle refused a command, as far as it said."""

    GNSS = "gnss"  # a check on the position fix failed: retry once the fix is back
    UNSUPPORTED = "unsupported"  # the vehicle does not know the command (MAV_RESULT 3)
    OTHER = "other"


def refusal_reason(result: int, texts: Sequence[str]) -> Refusal:
    """The reason of a refused command, from its MAV_RESULT and the vehicle's STATUSTEXT."""
    if int(result) == mavlink.MAV_RESULT_UNSUPPORTED:
        return Refusal.UNSUPPORTED
    if any(_GNSS_WORDS.search(t) for t in texts):
        return Refusal.GNSS
    return Refusal.OTHER


class CommandError(LinkError):
    """A command did not take effect."""


class CommandRefused(CommandError):
    """The vehicle answered the command with a MAV_RESULT other than ACCEPTED."""

    def __init__(self, what: str, command: int, result: int, texts: Sequence[str] = ()) -> None:
        self.what, self.command, self.result = what, int(command), int(result)
        self.texts = tuple(texts)
        self.reason = refusal_reason(result, self.texts)
        joined = "; ".join(self.texts)
        super().__init__(
            f"the vehicle refused to {what} (MAV_RESULT {self.result})"
            f"{': ' + joined if joined else ''}"
        )


class CommandUnanswered(CommandError):
    """No COMMAND_ACK came for any try (and the command did not show its effect)."""

    def __init__(self, what: str, tries: int) -> None:
        self.what, self.tries = what, tries
        super().__init__(f"no answer from the vehicle to '{what}' after {tries} tries")


def _text(msg: Any) -> str:
    text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
    return text.rstrip("\x00")


class CommandClient:
    """COMMAND_LONG exchanges with one vehicle (see the module docstring)."""

    def __init__(
        self,
        send: Callable[[Any], None],
        target: Any,
        clock: Callable[[], float],
        wait: Callable[[], None],
    ) -> None:
        self._send, self.target, self._clock, self._wait = send, target, clock, wait
        self._acks: list[Any] = []
        self.texts: list[str] = []  # every STATUSTEXT observed, oldest first

    def observe(self, msg: Any) -> None:
        """Take note of a message from the vehicle (COMMAND_ACK, STATUSTEXT; others ignored)."""
        mtype = msg.get_type()
        if mtype == "COMMAND_ACK":
            self._acks.append(msg)
        elif mtype == "STATUSTEXT":
            self.texts.append(_text(msg))

    def message(self, command: int, *params: float, confirmation: int = 0) -> Any:
        p = (list(params) + [0.0] * 7)[:7]
        return mavlink.MAVLink_command_long_message(
            self.target.system, self.target.component, command, confirmation, *p
        )

    def send(self, command: int, *params: float) -> None:
        """Fire and forget (the caller watches for the ACK itself, e.g. DO_CHANGE_SPEED)."""
        self._send(self.message(command, *params))

    def command(
        self,
        command: int,
        *params: float,
        what: str,
        done: Callable[[], bool] | None = None,
        tries: int = 10,
        timeout_s: float = 1.5,
        wall_s: float = 10.0,
        reason_wait_s: float = 0.2,
    ) -> None:
        """Send until ACCEPTED; :class:`CommandRefused` or :class:`CommandUnanswered` if not.

        ``done`` tells from the vehicle's state that the command took effect, so a lost ack
        does not make us send twice a command that is not idempotent (MISSION_START
        restarts). Each try waits ``timeout_s`` of vehicle time (``wall_s`` of wall at most).
        """
        for attempt in range(tries):
            if attempt and done is not None and done():
                return
            self._acks = []
            self._send(self.message(command, *params, confirmation=attempt))
            deadline = Deadline(self._clock, timeout_s, wall_s)
            while not deadline.expired():
                self._wait()
                for ack in self._acks:
                    if int(ack.command) != command:
                        continue
                    if int(ack.result) == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    self._await_text(reason_wait_s)  # the reason may follow the ack
                    raise CommandRefused(what, command, int(ack.result), self.texts[-2:])
        if done is not None and done():
            return
        raise CommandUnanswered(what, tries)

    def set_mode(self, role: Role, what: str, mode: Callable[[], int], *, tries: int = 10) -> None:
        """DO_SET_MODE to the autopilot's mode for ``role``; ``mode()`` is the vehicle's
        custom_mode as last heard (the HEARTBEAT shows the change when the ack is lost)."""
        ap = self.target.autopilot
        self.command(
            mavlink.MAV_CMD_DO_SET_MODE,
            *set_mode_params(ap, role),
            what=what,
            done=lambda: in_role(ap, mode(), role),
            tries=tries,
        )

    def _await_text(self, vehicle_s: float) -> None:
        """A refusal's STATUSTEXT may come with or just after its COMMAND_ACK: read on for a
        moment (``vehicle_s`` of vehicle time, 1 s of wall at most) so the reason is known."""
        n = len(self.texts)
        deadline = Deadline(self._clock, vehicle_s, 1.0)
        while len(self.texts) == n and not deadline.expired():
            self._wait()
