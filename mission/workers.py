"""Worker processes for the planner's independent jobs (the planner itself starts none).

:func:`fork_map` is the map :func:`planner.optimized.set_parallel_map` expects: ``job(i)``
for i in range(n) in forked processes, as many as the cores this process may use, results in
order. Fork, because the job reads the planner's state inherited from the parent; where fork
is not available, or there is one core, or this process runs other threads (a fork copies
only the calling thread, and a lock another thread holds would stay held in the child), the
jobs run here one after the other.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

T = TypeVar("T")


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def fork_map(job: Callable[[int], T], n: int) -> list[T]:
    """[job(0), ..., job(n - 1)], computed in forked worker processes where it helps."""
    workers = min(n, cores())
    if workers < 2 or threading.active_count() > 1 or "fork" not in mp.get_all_start_methods():
        return [job(i) for i in range(n)]
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
        return list(pool.map(job, range(n)))
