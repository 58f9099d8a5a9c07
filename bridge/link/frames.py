"""MAVLink 2 framing of the link's hot messages, packed and parsed in one pass.

pymavlink builds a message object field by field and trims and checksums in Python
loops: about 10 us to pack and 8-20 us to parse an ODOMETRY frame here, more than the
plant step and the controller together. The HIL link sends three kinds of frame
thousands of times a second, so `Frames` packs and parses exactly those kinds, taking
the struct layout, the field order, the CRC extra and the trimming rule from
pymavlink's own message classes, and hands back pymavlink message objects. The bytes
are identical to pymavlink's (tests/test_frames.py checks on random messages), signed
ones too: with the pymavlink object's signing key set, frames are signed here as
pymavlink does and checked by the signing rules (`bridge.link.signing`: the signature
verified, timestamps that do not grow per stream refused, the state moved only by
frames that pass), sharing its signing state, at about 1 us a frame instead of
pymavlink's 6-11 us. Anything else (other message ids, a datagram that is not a run of
whole, valid frames, a bad or missing signature) is left to the codec's pymavlink
parser (whose signature check is `bridge.link.signing.verify` too), which also counts
why a datagram was rejected. The field meanings stay in `bridge.link.wire`.
"""
from __future__ import annotations

import struct
from itertools import accumulate

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20.common import MAVLink_header, mavlink_map

from bridge.link.signing import SIGNATURE_LEN, accept, authentic, fresh, signed, stream_stamp

MAGIC_V2 = 0xFD
HEADER_LEN = 10
CRC_LEN = 2
SIGNED = 0x01  # incompat flag of a signed frame
HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id low 16, id high 8
_CRC = struct.Struct("<H")


class _Kind:
    """One message class: its wire layout, read off the pymavlink class."""

    def __init__(self, cls):
        if "s" in cls.unpacker.format:
            raise ValueError(f"{cls.msgname}: char[] fields are left to pymavlink")
        self.cls = cls
        self.id = cls.id
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        starts = [0, *accumulate(cls.lengths)][:-1]  # wire position -> first struct slot
        # declared field i sits at wire position cls.orders[i]
        self.read = [(starts[w], cls.lengths[w]) for w in cls.orders]
        declared_at = {w: i for i, w in enumerate(cls.orders)}
        self.write = [(declared_at[w], cls.lengths[w]) for w in range(len(cls.orders))]

    def payload(self, fields) -> bytes:
        flat = []
        for i, n in self.write:
            if n == 1:
                flat.append(fields[i])
            else:
                flat.extend(fields[i])
        body = self.unpacker.pack(*flat).rstrip(b"\0")  # MAVLink 2 drops trailing zeros ...
        return body or b"\0"  # ... but keeps one byte

    def fields(self, body: bytes) -> list:
        t = self.unpacker.unpack(body + bytes(self.size - len(body)) if len(body) < self.size else body[:self.size])
        return [t[s] if n == 1 else list(t[s:s + n]) for s, n in self.read]


class Frames:
    """Pack and parse frames of `classes` for the pymavlink `mav` whose seq and ids it uses."""

    def __init__(self, mav, classes):
        self.mav = mav
        self.kinds = {cls.id: _Kind(cls) for cls in classes}

    def pack(self, cls, *fields) -> bytes:
        """One frame of message `cls` with `fields` in declared order (as `<msg>_encode` takes them)."""
        mav = self.mav
        seq = mav.seq
        kind = self.kinds.get(cls.id)
        if kind is None:
            frame = cls(*fields).pack(mav)  # not ours: pymavlink packs (and signs) with seq
        else:
            frame = self._frame(kind, seq, kind.payload(fields))
        mav.seq = (seq + 1) % 256
        return frame

    def _frame(self, kind: _Kind, seq: int, body: bytes) -> bytes:
        mav = self.mav
        signing = mav.signing
        head = HEADER.pack(MAGIC_V2, len(body), SIGNED if signing.sign_outgoing else 0, 0, seq, mav.srcSystem, mav.srcComponent,
                            kind.id & 0xFFFF, kind.id >> 16)
        frame = head + body
        frame += _CRC.pack(mcrf4xx(frame[1:] + kind.crc_extra))
        return signed(signing, frame) if signing.sign_outgoing else frame

    def parse(self, datagram: bytes) -> list | None:
        """The messages of a datagram made only of whole, valid frames of our kinds, each
        signed with the key if the pymavlink object has one (and unsigned if not), with
        timestamps that grow per stream; None for anything else (the caller hands it to
        pymavlink, which says why)."""
        if not self.kinds:
            return None
        signing = self.mav.signing
        key = signing.secret_key
        flags, tail = (SIGNED, SIGNATURE_LEN) if key is not None else (0, 0)
        stamps = signing.stream_timestamps
        seen: dict = {}  # stream -> newest timestamp in this datagram, kept only if it all passes
        out, pos, end = [], 0, len(datagram)
        while pos < end:
            if end - pos < HEADER_LEN + CRC_LEN:
                return None
            magic, mlen, incompat, compat, seq, sysid, compid, id_low, id_high = HEADER.unpack_from(datagram, pos)
            kind = self.kinds.get(id_low | (id_high << 16))
            stop = pos + HEADER_LEN + mlen
            if magic != MAGIC_V2 or incompat != flags or kind is None or stop + CRC_LEN + tail > end:
                return None
            frame = datagram[pos:stop + CRC_LEN + tail]
            crc = _CRC.unpack_from(datagram, stop)[0]
            if crc != mcrf4xx(datagram[pos + 1:stop] + kind.crc_extra):
                return None
            if key is not None:
                stream, stamp = stream_stamp(frame, sysid, compid)
                if not (fresh(signing, stamp, seen.get(stream, stamps.get(stream))) and authentic(key, frame)):
                    return None  # replayed, stale or forged: the codec's parser refuses it alone, and counts it
                seen[stream] = stamp
            m = kind.cls(*kind.fields(datagram[pos + HEADER_LEN:stop]))
            m._msgbuf = bytearray(frame)
            m._payload = frame[6:stop - pos]  # as pymavlink sets it
            m._crc = crc
            m._header = MAVLink_header(kind.id, incompat, compat, mlen, seq, sysid, compid)
            if key is not None:
                m._signed = True
                m._link_id = frame[-13]
            out.append(m)
            pos = stop + CRC_LEN + tail
        for stream, stamp in seen.items():  # every frame passed: now they move the state
            accept(signing, stream, stamp)
        if seen:
            signing.goodsig_count += len(out)
        return out


def split(datagram: bytes) -> list[bytes] | None:
    """The MAVLink 2 frames a datagram is made of, cut at their headers' lengths; None if it
    is not a run of whole MAVLink 2 frames (nothing is checked but magic and lengths)."""
    out, pos, end = [], 0, len(datagram)
    while pos < end:
        if datagram[pos] != MAGIC_V2 or end - pos < HEADER_LEN + CRC_LEN:
            return None
        stop = pos + HEADER_LEN + datagram[pos + 1] + CRC_LEN + (SIGNATURE_LEN if datagram[pos + 2] & SIGNED else 0)
        if stop > end:
            return None
        out.append(datagram[pos:stop])
        pos = stop
    return out


def sign_frame(state, frame: bytes, again: bool = False) -> bytes:
    """A whole MAVLink 2 frame signed with `state` (pymavlink's MAVLinkSigning: key, link
    id, timestamp): if unsigned, its signed flag set, its CRC made afresh over it (with the
    message's CRC extra, from pymavlink's map) and the signature block appended; if signed
    already, as it is, or with `again` its signature block replaced by this signer's.
    KeyError for a message id pymavlink does not know."""
    if frame[2] & SIGNED:
        return signed(state, frame[:-SIGNATURE_LEN]) if again else frame
    stop = len(frame) - CRC_LEN
    head = frame[:2] + bytes((frame[2] | SIGNED,)) + frame[3:stop]
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    return signed(state, head + _CRC.pack(mcrf4xx(head[1:] + bytes((mavlink_map[msgid].crc_extra,)))))
