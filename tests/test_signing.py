"""MAVLink 2 signing as the signing rules say: a refused frame (forged, a bit flipped by the
line, a replay) costs that frame and moves no state; a restarted signer is taken again.

Each case runs on both of the codec's paths: the hot frames' fast parser and pymavlink's
(a heartbeat goes through pymavlink even on a fast codec, as does everything on a
`fast=False` one)."""
from __future__ import annotations

import hashlib
import json
import time

import pytest

from bridge.link.signing import SIGNATURE_LEN
from bridge.link.wire import (AUTOPILOT_COMPONENT, PLANT_COMPONENT, SIGNING_EPOCH_S, Codec, load_signing_key,
                              mavlink, read_telemetry)
from tests.gcs_helpers import start_signed_plant
from tests.procs import Procs

KEY = bytes(range(32))
WRONG = bytes(range(1, 33))
FAR_FUTURE = 2**47  # 10 us units: about 44 years ahead
PATHS = pytest.mark.parametrize("kind", ["fast", "pymavlink", "heartbeat"])


def _pair(kind: str) -> tuple[Codec, Codec]:
    tx = Codec(1, AUTOPILOT_COMPONENT)
    tx.sign(KEY)
    rx = Codec(1, PLANT_COMPONENT, fast=kind != "pymavlink", v2_only=True)
    rx.sign(KEY)
    return tx, rx


def _frame(tx: Codec, kind: str, i: int = 0) -> bytes:
    if kind == "heartbeat":
        return tx.heartbeat(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC, custom_mode=i)
    return tx.setpoint(1000 + i, 100.0, 1.0, 1000.0, 100.0, True)


def _resigned(frame: bytes, key: bytes, stamp: int, link_id: int = 0) -> bytes:
    """`frame` with its signature block made afresh: `link_id`, `stamp`, signed with `key`."""
    body = frame[:-SIGNATURE_LEN] + bytes((link_id,)) + stamp.to_bytes(6, "little")
    return body + hashlib.sha256(key + body).digest()[:6]


def _state(rx: Codec):
    s = rx.mav.signing
    return dict(s.stream_timestamps), s.timestamp


def _takes(rx: Codec, frame: bytes) -> bool:
    return len(rx.decode(frame)) == 1


@PATHS
def test_a_far_future_wrong_key_frame_costs_itself_only(kind):
    tx, rx = _pair(kind)
    assert _takes(rx, _frame(tx, kind, 0))
    before = _state(rx)
    forged = _resigned(_frame(tx, kind, 1), WRONG, FAR_FUTURE)
    assert not _takes(rx, forged)
    assert _state(rx) == before  # nothing moved
    assert all(_takes(rx, _frame(tx, kind, i)) for i in range(2, 50))  # the genuine frames go on
    assert rx.rejected == {"bad signature": 1}


@PATHS
@pytest.mark.parametrize("at", range(SIGNATURE_LEN), ids=lambda at: (
    "link-id" if at == 0 else f"timestamp-{at - 1}" if at < 7 else f"signature-{at - 7}"))
def test_a_bit_flip_in_the_signature_block_costs_that_copy_only(kind, at):
    """Line noise the frame's CRC does not cover: the damaged copy is refused and changes
    nothing, so the intact copy (a duplicate, or the same frame over a second path) and
    the frames after it are taken."""
    tx, rx = _pair(kind)
    assert _takes(rx, _frame(tx, kind, 0))
    frame = _frame(tx, kind, 1)
    i = len(frame) - SIGNATURE_LEN + at
    for bit in (1 << b for b in range(8)):  # in a timestamp: earlier or later, up to 44 years ahead
        before = _state(rx)
        damaged = frame[:i] + bytes((frame[i] ^ bit,)) + frame[i + 1:]
        assert not _takes(rx, damaged)
        assert _state(rx) == before
    assert _takes(rx, frame)
    assert _takes(rx, _frame(tx, kind, 2))
    assert rx.rejected == {"bad signature": 8}


@PATHS
def test_replays_are_refused_and_cost_nothing_else(kind):
    tx, rx = _pair(kind)
    frames = [_frame(tx, kind, i) for i in range(3)]
    assert all(_takes(rx, f) for f in frames)
    stamp = int.from_bytes(frames[1][-12:-6], "little")
    before = _state(rx)
    for replay in (frames[1], frames[2],  # as captured
                   frames[1][:-12] + (stamp + 10).to_bytes(6, "little") + frames[1][-6:],  # its timestamp moved on
                   frames[1][:-12] + FAR_FUTURE.to_bytes(6, "little") + frames[1][-6:]):
        assert not _takes(rx, replay)
        assert _state(rx) == before
    assert _takes(rx, _frame(tx, kind, 3))
    assert rx.rejected == {"bad signature": 4}


def test_a_datagram_with_one_bad_frame_keeps_its_good_ones():
    tx, rx = _pair("fast")
    good = [_frame(tx, "fast", i) for i in range(3)]
    bad = _resigned(good[1], WRONG, FAR_FUTURE)
    got = rx.decode(good[0] + bad + good[2])
    assert [m.time_usec for m in got] == [1000, 1002]
    assert _takes(rx, _frame(tx, "fast", 3))


@PATHS
def test_a_restarted_signer_is_taken_again(kind):
    """The autopilot restarts (a new process: a fresh timestamp from its clock) after the
    plant refused a far-future frame on its stream: its frames are taken. A restarted
    signer whose old self ran ahead of the clock (bursts beyond 100 000 frames a second)
    loses its frames only until it has taken one of the peer's, whose timestamp it then
    follows (the rules' max of the two)."""
    tx, rx = _pair(kind)
    assert all(_takes(rx, _frame(tx, kind, i)) for i in range(3))
    assert not _takes(rx, _resigned(_frame(tx, kind, 3), WRONG, FAR_FUTURE))
    restarted, _ = _pair(kind)
    assert all(_takes(rx, _frame(restarted, kind, i)) for i in range(5))

    ahead, _ = _pair(kind)
    ahead.mav.signing.timestamp += 1_000_000  # 10 s ahead of the clock
    assert _takes(rx, _frame(ahead, kind, 0))
    again, _ = _pair(kind)  # restarted once more, from the clock
    assert not _takes(rx, _frame(again, kind, 1))  # behind the last frame of its stream
    assert len(again.decode(rx.odometry(5, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))) == 1  # the plant's telemetry
    # signed with the plant's timestamp, which is that last frame's: the first frame after it
    # carries that same timestamp (refused: not newer), the ones after it are newer
    assert [_takes(rx, _frame(again, kind, i)) for i in range(2, 6)] == [False, True, True, True]


def test_a_new_stream_more_than_a_minute_behind_is_refused():
    tx, rx = _pair("fast")
    old = _resigned(_frame(tx, "fast"), KEY, int((time.time() - SIGNING_EPOCH_S - 61) * 1e5))
    assert not _takes(rx, old)
    assert _state(rx)[0] == {}
    assert _takes(rx, _frame(tx, "fast", 1))


def test_the_plant_process_survives_a_poisoned_frame_and_a_restarted_autopilot(tmp_path):
    """The issue's case over real UDP: a far-future wrong-key set-point on the plant's port
    (from the autopilot's port, as the fault proxy forwards), then signed set-points,
    then a restarted autopilot's: the plant applies every signed one."""
    key_file = tmp_path / "link.key"
    key_file.write_text(KEY.hex())
    key = load_signing_key(key_file)
    with Procs() as procs:
        plant, link = start_signed_plant(procs, tmp_path, key_file)
        autopilot = Codec(1, AUTOPILOT_COMPONENT)
        autopilot.sign(key)

        def sample() -> int:
            while True:
                data = link.recv(5.0)
                assert data is not None, "no telemetry from the plant"
                got = [read_telemetry(m) for m in autopilot.decode(data) if m.get_type() == "ODOMETRY"]
                if got:
                    return got[-1].time_usec

        link.send(_resigned(autopilot.setpoint(sample(), 100.0, 0.0, 1000.0, 100.0, False), WRONG, FAR_FUTURE))
        for _ in range(5):
            link.send(autopilot.setpoint(sample(), 100.0, 0.0, 1000.0, 100.0, False))
        autopilot = Codec(1, AUTOPILOT_COMPONENT)  # restarted
        autopilot.sign(key)
        for _ in range(5):
            link.send(autopilot.setpoint(sample(), 100.0, 0.0, 1000.0, 100.0, False))
        for _ in range(10):  # the plant reads its socket every step: the last set-point is in
            sample()
        plant.stop()
    link.close()
    info = json.loads((tmp_path / "plant" / "plant.json").read_text())["plant"]
    assert info["rejected"] == {"bad signature": 1}
    assert info["setpoints_applied"] == 10


def test_a_signed_copy_verifies_on_its_own_stream():
    """The tap's and the bridge stream's signer: unsigned frames signed (flag set, CRC
    afresh), signed ones kept, or with `again` signed afresh on the signer's link id."""
    from bridge.link.wire import FEED_LINK_ID, TAP_LINK_ID
    link = Codec(1, PLANT_COMPONENT)
    link.sign(KEY)
    tap = Codec(1, PLANT_COMPONENT)
    tap.sign(KEY, link_id=TAP_LINK_ID)
    feed = Codec(0, 0)
    feed.sign(KEY, link_id=FEED_LINK_ID)
    rx = Codec(0, 0)
    rx.sign(KEY)
    unsigned = Codec(1, AUTOPILOT_COMPONENT)
    hb = unsigned.heartbeat(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC)
    tel = link.odometry(5, (1.0, 2.0, 0.5, 0.3, 0.0, 0.1))
    copy = tap.signed_copy(tel + Codec(1, PLANT_COMPONENT).statustext("WATCHDOG", 2))
    assert copy.startswith(tel)  # the link's signed frame as it was
    assert [m.get_type() for m in rx.decode(copy)] == ["ODOMETRY", "STATUSTEXT"]
    again = feed.signed_copy(link.odometry(6, (1.0, 2.0, 0.5, 0.3, 0.0, 0.1)), again=True)
    assert again[-13] == FEED_LINK_ID
    assert [m.get_type() for m in rx.decode(again) + rx.decode(feed.signed_copy(hb))] == ["ODOMETRY", "HEARTBEAT"]
    assert rx.rejected == {}
    assert set(rx.mav.signing.stream_timestamps) == {(0, 1, 197), (TAP_LINK_ID, 1, 197), (FEED_LINK_ID, 1, 197),
                                                     (FEED_LINK_ID, 1, 1)}
    assert tap.signed_copy(b"\x01\x02") == b"\x01\x02"  # not frames: left for the listener to refuse
