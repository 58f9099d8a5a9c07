"""MAVLink 2 signature checks as the signing rules say (mavlink.io, "Message Signing").

A signed frame ends with a 13-byte block: link id (1), timestamp (6, 10 us units since
2015-01-01), signature (6: the first 48 bits of SHA-256 over key + frame + link id +
timestamp). A frame is accepted when its signature verifies and its timestamp is newer
than the last one accepted on its stream, (link id, system id, component id), or, on a
stream not seen yet, at most one minute behind this end's own timestamp. Only an
accepted frame moves the state: its stream's last timestamp, and this end's timestamp
(the max of the two). A refused frame (forged, a bit flipped by the line, a replay)
costs that frame and changes nothing else.

pymavlink's `MAVLink.check_signature` (pymavlink 2.4.x, `pymavlink/dialects/v20/*.py`)
records the frame's timestamp for its stream *before* it compares the signature, so one
unauthenticated frame with a far-future timestamp locks that stream out for good; the
codec (`bridge.link.wire`) overrides it with `verify` below, and the fast path
(`bridge.link.frames`) calls the same checks.

`state` is a pymavlink `MAVLinkSigning` (secret_key, timestamp, stream_timestamps):
one end's signing state, shared by pymavlink's packing and ours.
"""
from __future__ import annotations

import hashlib
import struct

SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
NEW_STREAM_WINDOW = 6_000_000  # a new stream may start up to one minute (10 us units) behind our timestamp
_STAMP = struct.Struct("<BQ")  # link id and timestamp; the timestamp's top two bytes are cut off


def signed(state, frame: bytes) -> bytes:
    """`frame` (its header's signed flag set, its CRC over that) with the signature block of
    `state`'s key, link id and timestamp, which then advances (as pymavlink's sign_packet)."""
    frame += _STAMP.pack(state.link_id, state.timestamp)[:7]
    state.timestamp += 1
    return frame + hashlib.sha256(state.secret_key + frame).digest()[:6]


def stream_stamp(frame, sysid: int, compid: int) -> tuple[tuple[int, int, int], int]:
    """The stream, (link id, system id, component id), and the timestamp of a signed frame."""
    return (frame[-13], sysid, compid), int.from_bytes(frame[-12:-6], "little")


def authentic(key: bytes, frame) -> bool:
    """The frame's 48-bit signature is the one `key` gives."""
    return hashlib.sha256(key + frame[:-6]).digest()[:6] == frame[-6:]


def fresh(state, stamp: int, last: int | None) -> bool:
    """`stamp` may follow `last`, the stream's last accepted timestamp (None: a new stream)."""
    return stamp > last if last is not None else stamp + NEW_STREAM_WINDOW >= state.timestamp


def accept(state, stream: tuple[int, int, int], stamp: int) -> None:
    """What an accepted frame changes: its stream's last timestamp, and this end's timestamp."""
    state.stream_timestamps[stream] = stamp
    if stamp > state.timestamp:
        state.timestamp = stamp


def verify(state, frame, sysid: int, compid: int) -> bool:
    """Check one signed frame with `state`'s key and accept it (True), or refuse it and
    change nothing (False)."""
    stream, stamp = stream_stamp(frame, sysid, compid)
    if not (fresh(state, stamp, state.stream_timestamps.get(stream)) and authentic(state.secret_key, frame)):
        return False
    accept(state, stream, stamp)
    return True
