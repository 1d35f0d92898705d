"""The ground station's half of the MAVLink mission protocol (mavlink.io services/mission).

:class:`MissionClient` offers the transfers: upload (the state machine is
:mod:`link.mavlink.upload`), download (MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT
per item, final MISSION_ACK), verify, clear and set-current. What they share -- receiving, one
request/answer exchange with resends, the adaptive RTO (:class:`RttEstimator`), the errors --
is :class:`link.mavlink.transfer.Session`, whose docstring gives the timeout rules.
"""

from __future__ import annotations

from collections.abc import Sequence

from link.mavlink import mavutil
from link.mavlink.errors import TransferError
from link.mavlink.items import (
    MissionItem,
    MissionResult,
    MissionType,
    item_differences,
    renumber,
    unstored_fields,
)
from link.mavlink.transfer import RttEstimator, Session, TransferStats, mission_type_of
from link.mavlink.upload import Upload

mavlink = mavutil.mavlink

__all__ = ["MissionClient", "RttEstimator", "TransferStats"]


class MissionClient(Session):
    """Mission, fence and rally transfers with one autopilot over a :class:`MavLink`."""

    # ------------------------------------------------------------------ upload

    def upload(
        self, items: Sequence[MissionItem], mission_type: int = MissionType.MISSION
    ) -> TransferStats:
        """Replace the vehicle's list of ``mission_type`` with ``items`` (seq must be 0..n-1).

        Every request is answered. When the next request does not come within the RTO, an
        item or a request was lost (mavlink.io: a message that needs an answer is resent on
        timeout): the items from the one the vehicle asked for last to the one after the
        highest sent go again (never past the last; usually two). A vehicle drops an item it
        did not expect (MAVSDK, PX4) or answers INVALID_SEQUENCE (ArduPilot), which is
        recoverable; an ERROR is final only if the vehicle then stops asking. Before the first
        request MISSION_COUNT is repeated. When the final ACK does not come, the last item goes
        again (PX4 ACKs it again) and, in turn (never with PX4, which can take it as the end
        of its upload), MISSION_REQUEST_LIST asks whether the vehicle finished: its list is then
        downloaded and compared.

        Fails after ``timeout_s`` without progress (a request for an item not asked for before,
        or the final ACK: re-requests of one item are not progress), or after ``retries``
        consecutive timeouts. Ctrl-C tells the vehicle OPERATION_CANCELLED and re-raises.
        """
        items = list(items)
        _check_numbering(items, mission_type)

        def confirm(count: int | None) -> bool:
            return self._holds(items, mission_type, count)

        try:
            return Upload(self, items, mission_type, confirm).run()
        except KeyboardInterrupt:
            self.cancel(mission_type)
            raise

    def _holds(self, items: list[MissionItem], mission_type: int, count: int | None) -> bool:
        """True when the vehicle holds ``items`` (downloaded and compared): a lost final ACK."""
        if count is not None and count != len(items):
            return False
        try:
            return not self.verify(items, mission_type)
        except TransferError:
            return False

    def upload_slice(
        self,
        items: Sequence[MissionItem],
        start: int,
        stop: int,
        *,
        home: MissionItem | None = None,
        mission_type: int = MissionType.MISSION,
    ) -> TransferStats:
        """Upload ``items[start:stop]`` as the whole mission (renumbered from 0).

        For segment-by-segment driving; pass ``home`` for ArduPilot, which keeps seq 0 for it.
        """
        part = list(items[start:stop])
        if home is not None:
            part = [home, *part]
        return self.upload(renumber(part), mission_type)

    # ------------------------------------------------------------------ download

    def download(self, mission_type: int = MissionType.MISSION) -> list[MissionItem]:
        """The vehicle's list of ``mission_type`` (ArduPilot: seq 0 is its current home)."""
        items, _ = self.download_with_stats(mission_type)
        return items

    def download_with_stats(
        self, mission_type: int = MissionType.MISSION
    ) -> tuple[list[MissionItem], TransferStats]:
        stats = TransferStats()
        t0 = self.clock()
        try:
            count = stats.items = self._request_count(mission_type, stats)
            items = self._request_items(count, mission_type, stats)
            self.ack(mission_type, MissionResult.ACCEPTED)
        except (KeyboardInterrupt, TransferError):
            # The vehicle may be in its sending state: end it rather than leave it busy.
            self.cancel(mission_type)
            raise
        stats.duration_s = self.clock() - t0
        stats.srtt_s = self.rtt.srtt
        return items, stats

    def _request_count(self, mission_type: int, stats: TransferStats) -> int:
        """MISSION_REQUEST_LIST until the vehicle answers with its MISSION_COUNT."""

        def is_count(msg):
            if msg.get_type() == "MISSION_COUNT" and mission_type_of(msg) == mission_type:
                return int(msg.count)
            return None

        sys_, comp = self.target.system, self.target.component
        return self.exchange(
            lambda: self.link.send(
                mavlink.MAVLink_mission_request_list_message(sys_, comp, mission_type)
            ),
            is_count,
            "answering the mission request list",
            stats,
            mission_type,
        )

    def _request_items(
        self, count: int, mission_type: int, stats: TransferStats
    ) -> list[MissionItem]:
        """Items 0..count-1, one MISSION_REQUEST_INT exchange each."""
        items: list[MissionItem] = []
        bar = self.bar(count, "download")
        try:
            for seq in range(count):
                items.append(self._request_item(seq, count, mission_type, stats))
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return items

    def _request_item(
        self, seq: int, count: int, mission_type: int, stats: TransferStats
    ) -> MissionItem:
        def is_item(msg):
            if (
                msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                and int(msg.seq) == seq
                and mission_type_of(msg) == mission_type
            ):
                return MissionItem.from_message(msg)
            return None

        sys_, comp = self.target.system, self.target.component
        return self.exchange(
            lambda: self.link.send(
                mavlink.MAVLink_mission_request_int_message(sys_, comp, seq, mission_type)
            ),
            is_item,
            f"sending item {seq} of {count}",
            stats,
            mission_type,
        )

    # ------------------------------------------------------------------ others

    def clear(self, mission_type: int = MissionType.MISSION) -> None:
        stats = TransferStats()
        sys_, comp = self.target.system, self.target.component

        def is_ack(msg):
            if msg.get_type() == "MISSION_ACK" and mission_type_of(msg) == mission_type:
                return True
            return None

        self.exchange(
            lambda: self.link.send(
                mavlink.MAVLink_mission_clear_all_message(sys_, comp, mission_type)
            ),
            is_ack,
            "clearing the mission",
            stats,
            mission_type,
        )

    def set_current(self, seq: int) -> None:
        """Make ``seq`` the current mission item; waits for MISSION_CURRENT to confirm."""
        stats = TransferStats()
        sys_, comp = self.target.system, self.target.component

        def is_current(msg):
            return True if msg.get_type() == "MISSION_CURRENT" and int(msg.seq) == seq else None

        self.exchange(
            lambda: self.link.send(mavlink.MAVLink_mission_set_current_message(sys_, comp, seq)),
            is_current,
            f"setting the current item to {seq}",
            stats,
        )

    def verify(
        self, items: Sequence[MissionItem], mission_type: int = MissionType.MISSION
    ) -> list[str]:
        """Download and compare with ``items``; the differences, one line each ([] when equal).

        ArduPilot replaces seq 0 of a mission with its current home: that item is compared by
        kind (command) only. Fields the vehicle does not store are not compared
        (:func:`~link.mavlink.items.unstored_fields`: the frame of a DO item, and for ArduPilot
        a fence item's autocontinue, param2..4 and z).
        """
        got = self.download(mission_type)
        diffs: list[str] = []
        if len(got) != len(items):
            diffs.append(f"the vehicle holds {len(got)} items, {len(items)} were uploaded")
        ardupilot = self.target.is_ardupilot
        home_by_kind = ardupilot and mission_type == MissionType.MISSION
        for sent, back in zip(items, got, strict=False):
            d = item_differences(
                sent,
                back,
                by_kind=home_by_kind and sent.seq == 0,
                ignore=unstored_fields(sent, ardupilot=ardupilot),
            )
            if d:
                diffs.append(f"item {sent.seq}: " + ", ".join(d))
        return diffs


def _check_numbering(items: list[MissionItem], mission_type: int) -> None:
    for i, it in enumerate(items):
        if it.seq != i:
            raise ValueError(f"item {i} has seq {it.seq}; renumber the items first")
        if it.mission_type != mission_type:
            raise ValueError(f"item {i} has mission_type {it.mission_type}, not {mission_type}")
