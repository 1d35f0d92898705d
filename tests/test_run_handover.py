"""Segment handover (mission/run/handover.py): when the next segment is due, the switch to it,
the retarget after it, and the thread-safe hand-off with the uploading worker."""

from __future__ import annotations

import threading

from _plans import plan_document

from link.mavlink import mavutil
from mission.run.handover import Handoff, SegmentHandover
from mission.run.segments import plan_segments

mavlink = mavutil.mavlink


def _plan():
    """Rows of 8 m legs, back and forth: 80 waypoints, more than one segment of 25 items."""
    wps = []
    for row in range(4):
        xs = range(0, 160, 8) if row % 2 == 0 else range(152, -8, -8)
        wps += [{"x": float(x), "y": 4.0 * row, "speed_mps": 0.8, "curved": False} for x in xs]
    for i, w in enumerate(wps):
        w.update(seq=i, lat=45.0 + w["y"] * 1e-5, lon=15.0 + w["x"] * 1e-5)
    return plan_document({"origin": {"lat": 45.0, "lon": 15.0, "alt": 0.0}, "waypoints": wps})


class Target:
    system, component = 1, 1


def _handover():
    sent, events, switched = [], [], []
    t = [0.0]
    h = SegmentHandover(
        sent.append,
        Target(),
        lambda: t[0],
        lambda level, text, **_: events.append((level, text)),
        on_switched=lambda: switched.append(1),
    )
    segs = plan_segments(_plan(), 25, ardupilot=True)
    assert len(segs) > 2
    h.begin(segs)
    return h, sent, events, switched, t


def _current(seq: int, total: int):
    return mavlink.MAVLink_mission_current_message(seq, total)


def test_the_next_segment_is_due_at_the_handover_and_taken_up_at_its_ack():
    h, sent, events, switched, _ = _handover()
    first, nxt = h.segments[0], h.segments[1]
    h.target_wp = first.handover - 1
    assert h.next_due(transfer_busy=False) is None
    h.target_wp = first.handover
    assert h.next_due(transfer_busy=True) is None  # a transfer still runs
    assert h.next_due(transfer_busy=False) is nxt and h.uploading
    assert h.next_due(transfer_busy=False) is None  # under way
    assert "uploading segment 2/" in events[-1][1]
    h.target_wp = past = nxt.first + 2  # the rover drove on past the seam meanwhile
    h.on_ack(None, accepted_mission=True)
    assert h.seg is nxt and not h.uploading and switched == [1]
    assert h.handoff.wait_switched(0.0)
    # the rover was past the seam: it is sent on to the waypoint it headed for
    (msg,) = sent
    assert msg.get_type() == "MISSION_SET_CURRENT" and msg.seq == nxt.seq_of(past)
    assert h.retarget_seq == msg.seq
    h.on_current(_current(msg.seq - 1, len(nxt.items)), msg.seq - 1, started=True)
    assert len(sent) == 1  # again only 20 ms (vehicle) on
    h.follow(msg.seq)
    h.on_current(_current(msg.seq, len(nxt.items)), msg.seq, started=True)
    assert h.retarget_seq is None and h.target_wp == past


def test_mission_current_of_the_new_mission_switches_when_the_ack_is_lost():
    h, sent, _, _, _ = _handover()
    first, nxt = h.segments[0], h.segments[1]
    h.target_wp = first.handover
    seq_before = first.seq_of(first.handover)
    assert h.next_due(transfer_busy=False) is nxt
    h.target_wp = nxt.first + 2  # past the seam
    seam = nxt.waypoint_seqs[0]
    h.on_current(_current(seam, len(nxt.items)), seq_before, started=False)
    assert h.seg is first  # not driving yet: no switch
    h.on_current(_current(seam, len(nxt.items)), seq_before, started=True)
    assert h.seg is nxt and sent  # switched, and retargeted at once


def test_a_committed_upload_switches_at_the_next_decision():
    h, _, _, _, _ = _handover()
    h.target_wp = h.segments[0].handover
    nxt = h.next_due(transfer_busy=False)
    h.handoff.commit()
    assert h.next_due(transfer_busy=True) is None and h.seg is nxt


def test_a_segment_that_ran_out_hands_over_after_its_end_and_the_worker_takes_it():
    h, _, events, _, _ = _handover()
    first = h.segments[0]
    h.target_wp = first.handover
    h.next_due(transfer_busy=False)
    assert not h.on_reached(first.waypoint_seqs[-1], started=True)  # not the last segment
    assert h.handoff.ran_out and events[-1][0] == "warning"
    h.switch()
    assert h.handover_wp == first.stop
    assert h.handoff.take_ran_out() and not h.handoff.take_ran_out()


def test_the_last_segments_end_completes_the_mission():
    h, _, _, _, _ = _handover()
    h.seg = h.segments[-1]
    assert not h.on_reached(h.seg.waypoint_seqs[-1], started=False)
    assert h.on_reached(h.seg.waypoint_seqs[-1], started=True)


def test_the_handoff_between_a_worker_and_the_loop():
    """The worker's side of a segment upload, in its own thread, as the loop runs it."""
    handoff = Handoff()
    seen: list[object] = []

    def worker() -> None:
        handoff.commit()
        seen.append(handoff.wait_switched(10.0))
        seen.append(handoff.take_ran_out())

    handoff.begin()
    assert not handoff.committed and not handoff.wait_switched(0.0)
    th = threading.Thread(target=worker, daemon=True)
    th.start()
    for _ in range(1000):  # bounded: the worker commits at once
        if handoff.committed:
            break
        threading.Event().wait(0.01)
    assert handoff.committed
    handoff.mark_ran_out()  # the loop saw the end before it switched
    handoff.switched()
    th.join(10.0)
    assert not th.is_alive() and seen == [True, True] and not handoff.ran_out


def test_ran_out_marks_are_never_lost_between_threads():
    """Each mark by the loop is taken by the worker exactly once (read and clear are one)."""
    handoff = Handoff()
    n = 2000
    taken = 0
    marked = threading.Semaphore(0)
    done = threading.Event()

    def loop() -> None:
        for _ in range(n):
            handoff.mark_ran_out()
            marked.release()
            while handoff.ran_out and not done.is_set():  # the worker takes it
                pass
        done.set()

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    for _ in range(n):
        assert marked.acquire(timeout=10.0)
        while not handoff.take_ran_out():  # the mark is there by now
            assert th.is_alive()
        taken += 1
    th.join(10.0)
    assert taken == n and not handoff.ran_out
