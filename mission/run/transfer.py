"""One mission transfer in a worker thread, so an upload never stops the loop's thread.

The worker talks through a :class:`~mission.run.queuelink.QueueLink` that the loop feeds;
``error`` holds what the job raised, for the loop to decide on. A job first computes (cuts
and certifies a segment), then, maybe, transfers: it says when with :meth:`Transfer.offer`,
so the loop bounds the transfer from there, on the vehicle clock, and never counts its own
computing against the vehicle (mission.run.uploads). What the job has to log goes to
:meth:`Transfer.say`; the loop logs it once the worker has ended (only the loop's thread
writes the log).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class Transfer:
    def __init__(self, name: str, fn: Callable[[Transfer], Any], *, uses_link: bool = True) -> None:
        self.name = name
        self.uses_link = uses_link  # False: the job only computes (the loop feeds it nothing)
        self.error: BaseException | None = None
        self.result: Any = None
        self.events: list[tuple[tuple, dict]] = []  # (args, kwargs) of the loop's event log
        self.offered_items = 0
        self._offered = threading.Event()
        self._computed = threading.Event()  # offered, or ended without offering
        self._fn = fn
        self.thread = threading.Thread(target=self._run, name=f"transfer {name}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.result = self._fn(self)
        except BaseException as exc:  # reported to the loop, which decides
            self.error = exc
        finally:
            self._computed.set()

    def offer(self, items: int) -> None:
        """The worker: the computing is over, a mission of ``items`` is offered now."""
        self.offered_items = items
        self._offered.set()
        self._computed.set()

    def wait_computed(self, wall_s: float) -> bool:
        """The loop: wait (at most ``wall_s``) until the job offered a mission or ended."""
        return self._computed.wait(wall_s)

    @property
    def offered(self) -> bool:
        return self._offered.is_set()

    def say(self, *args: Any, **kwargs: Any) -> None:
        """The worker: an event for the loop to log (``level, text``)."""
        self.events.append((args, kwargs))

    @property
    def done(self) -> bool:
        return not self.thread.is_alive()
