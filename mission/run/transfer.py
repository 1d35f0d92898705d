"""One mission transfer in a worker thread, so an upload never stops the loop's thread.

The worker talks through a :class:`~mission.run.queuelink.QueueLink` that the loop feeds;
``error`` holds what the job raised, for the loop to decide on.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class Transfer:
    def __init__(self, name: str, fn: Callable[[], Any]) -> None:
        self.name = name
        self.error: BaseException | None = None
        self.result: Any = None
        self._fn = fn
        self.thread = threading.Thread(target=self._run, name=f"transfer {name}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.result = self._fn()
        except BaseException as exc:  # reported to the loop, which decides
            self.error = exc

    @property
    def done(self) -> bool:
        return not self.thread.is_alive()
