"""mission.workers.fork_map: results in order, in forked workers only where that is safe."""

from __future__ import annotations

import os
import threading

import mission.workers as workers


def _job(i: int) -> tuple[int, int]:
    return i * i, os.getpid()


def _spy_pool(monkeypatch) -> list:
    made: list = []
    real = workers.ProcessPoolExecutor

    def pool(*args, **kwargs):
        made.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(workers, "ProcessPoolExecutor", pool)
    return made


def _alone(monkeypatch) -> None:
    """Earlier tests in this pytest process may have left idle daemon threads; the rule
    "no fork beside another thread" is tested on its own below."""
    monkeypatch.setattr(workers.threading, "active_count", lambda: 1)


def test_results_come_back_in_order_from_worker_processes(monkeypatch) -> None:
    monkeypatch.setattr(workers, "cores", lambda: 2)
    _alone(monkeypatch)
    made = _spy_pool(monkeypatch)
    out = workers.fork_map(_job, 5)
    assert [sq for sq, _ in out] == [0, 1, 4, 9, 16]
    assert made and all(pid != os.getpid() for _, pid in out)


def test_one_core_or_another_thread_runs_the_jobs_here(monkeypatch) -> None:
    made = _spy_pool(monkeypatch)
    monkeypatch.setattr(workers, "cores", lambda: 1)
    assert [pid for _, pid in workers.fork_map(_job, 3)] == [os.getpid()] * 3
    monkeypatch.setattr(workers, "cores", lambda: 2)
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, args=(30.0,), daemon=True)
    other.start()
    try:
        assert [pid for _, pid in workers.fork_map(_job, 3)] == [os.getpid()] * 3
    finally:
        stop.set()
        other.join(timeout=30.0)
    assert made == []
