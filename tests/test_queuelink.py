"""The loop's wait for its transfer worker (QueueLink.settle): long enough for a worker held
off the CPU, never a wait for a worker that waits on the loop itself."""

from __future__ import annotations

import threading
import time

from mission.run.queuelink import SETTLE_WALL_S, QueueLink


def test_settle_waits_for_a_slow_worker_to_take_up_the_step():
    """A worker that takes 0.3 s of wall to get to the message (a busy machine) is waited
    for: its answer leaves in the same step, however slow (the old bound was 50 ms)."""
    q = QueueLink(None)
    answered = threading.Event()

    def worker():
        assert q.recv(5.0) == "start"  # waiting, then fed: busy for a while
        time.sleep(0.3)
        q.send("answer")
        answered.set()
        q.recv(5.0)  # waiting again: the step is taken up

    t = threading.Thread(target=worker, daemon=True)
    t.start()
    time.sleep(0.05)
    q.feed("start")
    q.settle(SETTLE_WALL_S, done=lambda: not t.is_alive())  # the bound the loop uses
    assert answered.is_set() and q.outbox.get_nowait() == "answer"
    q.feed("stop")
    t.join(5.0)


def test_settle_does_not_wait_for_a_parked_worker():
    q = QueueLink(None)
    release = threading.Event()

    def worker():
        q.recv(5.0)
        with q.parked():  # e.g. waiting for the loop to take up a segment
            release.wait(5.0)

    t = threading.Thread(target=worker, daemon=True)
    t.start()
    time.sleep(0.05)
    q.feed("ack")
    bound = 12 * SETTLE_WALL_S  # far beyond any busy machine's lag for a no-op settle
    t0 = time.monotonic()
    for _ in range(10):
        q.feed("MISSION_CURRENT")  # the loop feeds it what it may need, as it runs
        q.settle(bound, done=lambda: not t.is_alive())
    assert time.monotonic() - t0 < bound  # ten settles, none waiting out its bound
    release.set()
    t.join(5.0)
