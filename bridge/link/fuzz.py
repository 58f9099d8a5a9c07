"""Fuzzed datagrams for every UDP port of a run, and a sender paced on the receiver's queue.

`python -m bridge.link.fuzz --plant-port P --autopilot-port A --count N --seed S` sends N
datagrams into each port given (real UDP on 127.0.0.1; also `--gcs-port`, the autopilot's
ground-station socket, and `--bridge-port`, msv-bridge's input), drawn from `CATEGORIES`:
random bytes, empty, truncated, bad CRC, bad flags, unknown message ids, and whole valid
frames the receiver must not use (another system id or target, a message it does not
take, an unknown parameter, NaN, Inf or absurd values, a name no zenoh key can hold).
Every category names what the receiver must do with it: reject it in the parser
(`rejected`, by cause) or refuse the valid frame (`refused`, by cause), the counters of
`metrics.json` (the bridge's: its stats). None of them is a usable set-point, telemetry
sample, command or telemetry for zenoh, and none is answered, so a lockstep run under fuzz
computes the same trajectory as one without.

The sender keeps each receiver's socket queue (read from /proc/net/udp, Linux; with
`--watch ROLE=PORT` also that of the socket behind a proxy) under QUEUE_LIMIT bytes, so the kernel drops nothing and every datagram sent is one received.
At the end it waits for the receivers to read their queues, then prints `DONE {json}`: per
port, datagrams sent by category and the kernel's drop count of the receiving socket (None
if the socket was gone).
"""
from __future__ import annotations

import argparse
import json
import math
import random
import socket
import struct
import sys
import time

from autopilot.parameters import PARAMS
from bridge.link.frames import HEADER
from bridge.link.transport import LOOPBACK, socket_queue
from bridge.link.wire import AUTOPILOT_COMPONENT, PLANT_COMPONENT, VESSEL_SYSTEM_ID, mavlink, odometry_fields, setpoint_fields

# bytes of kernel memory queued at the receiver before the sender waits: under a third of a
# socket's default receive buffer (net.core.rmem_default, 208 KiB; the ground-station socket has it)
QUEUE_LIMIT = 64 * 1024
DRAIN_TIMEOUT_S = 10.0  # at the end, wait this long at most for the receivers to read their queues
_MARKERS = (mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2)
_ABSURD = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38)
# who the frames pretend to come from: the receiver's peer (a ground station is system 255)
SENDERS = {"plant": (VESSEL_SYSTEM_ID, AUTOPILOT_COMPONENT), "autopilot": (VESSEL_SYSTEM_ID, PLANT_COMPONENT),
           "gcs": (255, mavlink.MAV_COMP_ID_MISSIONPLANNER), "bridge": (VESSEL_SYSTEM_ID, PLANT_COMPONENT)}
_BAD_NAMES = (b"*", b"**", b"$*", b"a*b", b"x#y", b"q?", b"a//b", b"/", b"")  # wildcards, reserved, empty chunks


class Forger:
    """Builds fuzz datagrams for one receiver (`role`, a key of CATEGORIES), seeded."""

    def __init__(self, role: str, seed: int):
        self.role = role
        self.rng = random.Random(f"{seed}/{role}")
        self.system_id, self.peer = SENDERS[role]
        self.mav = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=self.peer)

    # -- valid frames ---------------------------------------------------------------
    def _pack(self, msg, system_id: int | None = None) -> bytes:
        self.mav.srcSystem = self.system_id if system_id is None else system_id
        self.mav.seq = self.rng.randrange(256)
        return msg.pack(self.mav)

    def _odometry(self, t_us: int, x=1.0, y=2.0, q=(1.0, 0.0, 0.0, 0.0), u=0.1, v=0.0, r=0.0):
        return mavlink.MAVLink_odometry_message(*odometry_fields(t_us, x, y, list(q), u, v, r))

    def _setpoint(self, t_us: int, c_u: float, c_r: float):
        return mavlink.MAVLink_hil_actuator_controls_message(*setpoint_fields(t_us, c_u, c_r, lockstep=False))

    def _link_message(self):
        """Any of the link's own messages, with plausible values."""
        rng = self.rng
        t = rng.randrange(10**7)
        return rng.choice((
            lambda: self._odometry(t),
            lambda: self._setpoint(t, rng.uniform(-1, 1), rng.uniform(-1, 1)),
            lambda: self.mav.timesync_encode(t, t),
            lambda: self.mav.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC,
                                              0, 0, mavlink.MAV_STATE_ACTIVE)))()

    # -- categories -----------------------------------------------------------------
    def random_bytes(self) -> bytes:
        return self.rng.randbytes(self.rng.randrange(1, 281))

    def garbage(self) -> bytes:
        """Random bytes with no MAVLink start marker in them."""
        data = bytearray(self.random_bytes())
        for i, b in enumerate(data):
            if b in _MARKERS:
                data[i] = b ^ 0x01
        return bytes(data)

    def empty(self) -> bytes:
        return b""

    def truncated(self) -> bytes:
        frame = self._pack(self._link_message())
        return frame[:self.rng.randrange(1, len(frame))]

    def bad_crc(self) -> bytes:
        frame = bytearray(self._pack(self._link_message()))
        crc = struct.unpack_from("<H", frame, len(frame) - 2)[0] ^ self.rng.randrange(1, 1 << 16)
        struct.pack_into("<H", frame, len(frame) - 2, crc)
        return bytes(frame)

    def bad_flags(self) -> bytes:
        frame = bytearray(self._pack(self._link_message()))
        frame[2] = self.rng.randrange(1, 128) << 1  # any flag but 'signed'
        return bytes(frame)

    def unknown_message_id(self) -> bytes:
        rng = self.rng
        while (msgid := rng.randrange(1 << 24)) in mavlink.mavlink_map:
            pass
        body = rng.randbytes(rng.randrange(1, 256))
        head = HEADER.pack(mavlink.PROTOCOL_MARKER_V2, len(body), 0, 0, rng.randrange(256), self.system_id,
                            self.peer, msgid & 0xFFFF, msgid >> 16)
        return head + body + rng.randbytes(2)

    def wrong_system_id(self) -> bytes:
        return self._pack(self._link_message(), self.rng.randrange(2, 256))

    def unexpected_message(self) -> bytes:
        """A valid frame of the link's that this receiver does not take (the ground station: telemetry)."""
        t = self.rng.randrange(10**7)
        if self.role in ("plant", "gcs"):
            return self._pack(self._odometry(t))
        return self._pack(self.rng.choice((self._setpoint(t, 0.0, 0.0), self.mav.timesync_encode(t, t))))

    def bad_set_point(self) -> bytes:
        """A set-point with a channel NaN, infinite or outside -1..1."""
        rng = self.rng
        bad = rng.choice(_ABSURD + (1.0 + rng.random(),))
        c = [bad, rng.uniform(-1, 1)]
        rng.shuffle(c)
        return self._pack(self._setpoint(rng.randrange(10**7), *c))

    def future_set_point(self) -> bytes:
        """A valid set-point answering a sample the plant has not sent (time far ahead)."""
        rng = self.rng
        return self._pack(self._setpoint(rng.randrange(10**13, 1 << 63), rng.uniform(-1, 1), rng.uniform(-1, 1)))

    def bad_telemetry(self) -> bytes:
        """An ODOMETRY with a field NaN, infinite or absurd, a non-unit quaternion, or a time far ahead."""
        rng = self.rng
        t = rng.randrange(10**7)
        which = rng.randrange(6)
        if which == 0:
            return self._pack(self._odometry(t, q=(0.0, 0.0, 0.0, 0.0)))
        if which == 1:
            return self._pack(self._odometry(rng.randrange(10**13, 1 << 63)))
        bad = rng.choice(_ABSURD)
        key = ("x", "y", "u", "v", "r")[rng.randrange(5)] if which < 5 else None
        if key is None:
            return self._pack(self._odometry(t, q=(bad, 0.0, 0.0, 0.0)))
        return self._pack(self._odometry(t, **{key: bad}))

    def other_target(self) -> bytes:
        """What would change the run (disarm, a mode, a gain, a mission, a go-to), addressed to
        another system, or to our system's other components."""
        rng, mav = self.rng, self.mav
        system, component = rng.choice(((rng.randrange(2, 256), rng.choice((0, AUTOPILOT_COMPONENT))),
                                         (VESSEL_SYSTEM_ID, rng.randrange(2, 256))))
        return self._pack(rng.choice((
            lambda: mav.command_long_encode(system, component, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            0, 0, 0, 0, 0, 0, 0),
            lambda: mav.command_long_encode(system, component, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0),
            lambda: mav.command_int_encode(system, component, mavlink.MAV_FRAME_GLOBAL_INT,
                                           mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, 0, 634520000, 103840000, 0),
            lambda: mav.param_set_encode(system, component, b"BS_K11", 50.0, mavlink.MAV_PARAM_TYPE_REAL32),
            lambda: mav.mission_clear_all_encode(system, component),
            lambda: mav.mission_count_encode(system, component, 3),
            lambda: mav.set_mode_encode(rng.randrange(2, 256), mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)))())

    def unknown_parameter(self) -> bytes:
        """A parameter read for us by an id not in the table, or by an index beyond it."""
        rng = self.rng
        if rng.random() < 0.5:
            param_id, index = f"XX_{rng.randrange(10**6)}".encode(), -1
        else:
            param_id, index = b"", rng.randrange(len(PARAMS), 1 << 15)
        return self._pack(self.mav.param_request_read_encode(VESSEL_SYSTEM_ID, AUTOPILOT_COMPONENT, param_id, index))

    def non_finite_value(self) -> bytes:
        """A frame the bridge publishes field by field (a set-point, a named value, an attitude)
        with a NaN or infinite field: JSON has no such numbers."""
        rng = self.rng
        bad = rng.choice((math.nan, math.inf, -math.inf))
        t = rng.randrange(10**7)
        return self._pack(rng.choice((
            lambda: self._setpoint(t, bad, 0.0),
            lambda: self.mav.named_value_float_encode(t // 1000, b"TRK_ERR", bad),
            lambda: self.mav.attitude_encode(t // 1000, 0.0, 0.0, bad, 0.0, 0.0, 0.0)))())

    def bad_key_name(self) -> bytes:
        """A named value whose name no concrete zenoh key can hold (a wildcard, '#', '?', an empty chunk)."""
        rng = self.rng
        name, t = rng.choice(_BAD_NAMES), rng.randrange(10**7) // 1000
        if rng.random() < 0.5:
            return self._pack(self.mav.named_value_float_encode(t, name, rng.uniform(-1, 1)))
        return self._pack(self.mav.named_value_int_encode(t, name, rng.randrange(100)))


# category -> (counter, cause) the receiver must count it under; cause None: any cause
MALFORMED = {
    "random bytes": ("rejected", None),
    "garbage": ("rejected", "bad prefix"),
    "empty": ("rejected", "empty datagram"),
    "truncated": ("rejected", "truncated"),
    "bad crc": ("rejected", "bad crc"),
    "bad flags": ("rejected", "bad flags"),
    "unknown message id": ("rejected", "unknown message id"),
}
COMMON = {**MALFORMED, "wrong system id": ("refused", "wrong system id"),
          "unexpected message": ("refused", "unexpected message")}
CATEGORIES = {
    "plant": {**COMMON, "bad set-point": ("refused", "non-finite or out-of-range set-point"),
              "future set-point": ("refused", "set-point from the future")},
    "autopilot": {**COMMON, "bad telemetry": ("refused", "non-finite or out-of-range telemetry")},
    "gcs": {**MALFORMED, "other target": ("refused", "for another system or component"),
            "unknown parameter": ("refused", "unknown parameter"),
            "unexpected message": ("refused", "unhandled ODOMETRY")},
    "bridge": {**MALFORMED, "bad telemetry": ("refused", "invalid telemetry"),
               "non-finite value": ("refused", "non-finite value"),
               "bad key name": ("refused", "name not usable in a key")},
}


def make(forger: Forger, category: str) -> bytes:
    return getattr(forger, category.replace(" ", "_").replace("-", "_"))()


def _queued(ports: list[int]) -> int | None:
    """Bytes queued at the fullest of `ports`; None if the first (the target) has no socket."""
    queues = [socket_queue(p) for p in ports]
    if queues[0] is None:
        return None
    return max(q[0] for q in queues if q is not None)


def fuzz(targets: dict[str, int], count: int, seed: int, watch: dict[str, int] | None = None,
         bind: int = 0) -> dict:
    """Send `count` datagrams into each of `targets` (role -> port), interleaved, from
    127.0.0.1:`bind` (0: any port); return what was sent. `watch` (role -> port): a socket
    further on (the receiver behind a proxy) whose queue is kept under QUEUE_LIMIT too and reported."""
    watch = watch or {}
    queues = {role: [port] + ([watch[role]] if role in watch else []) for role, port in targets.items()}
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, bind))
    forgers = {role: Forger(role, seed) for role in targets}
    names = {role: list(CATEGORIES[role]) for role in targets}
    sent = {role: {c: 0 for c in CATEGORIES[role]} for role in targets}
    gone = set()
    for i in range(count):
        for role, port in targets.items():
            if role in gone:
                continue
            if i % 32 == 0:
                while (q := _queued(queues[role])) is not None and q > QUEUE_LIMIT:
                    time.sleep(0.0005)  # the receiver is busy: let it drain its queue
                if q is None:
                    gone.add(role)
                    continue
            category = forgers[role].rng.choice(names[role])
            sock.sendto(make(forgers[role], category), (LOOPBACK, port))
            sent[role][category] += 1
    sock.close()
    report = {}
    for role, port in targets.items():
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        while (q := _queued(queues[role])) is not None and q > 0 and time.monotonic() < deadline:
            time.sleep(0.001)  # until the receiver has read everything sent
        drops = [socket_queue(p) for p in queues[role]]
        report[role] = {"port": port, "sent": sent[role],
                        "drops": None if drops[0] is None else sum(d[1] for d in drops if d is not None)}
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bridge.link.fuzz", description=__doc__.split("\n")[0])
    p.add_argument("--plant-port", type=int, help="the plant's UDP port on 127.0.0.1")
    p.add_argument("--autopilot-port", type=int, help="the autopilot's UDP port on 127.0.0.1")
    p.add_argument("--gcs-port", type=int, help="the autopilot's ground-station UDP port on 127.0.0.1")
    p.add_argument("--bridge-port", type=int, help="msv-bridge's UDP port on 127.0.0.1")
    p.add_argument("--count", type=int, default=50_000, help="datagrams into each port")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--watch", action="append", default=[], metavar="ROLE=PORT",
                   help="also keep this socket's queue short (the receiver behind a proxy); repeatable")
    p.add_argument("--bind", type=int, default=0, metavar="PORT",
                   help="send from this port on 127.0.0.1 (a fault proxy's --admit PORT lets it through)")
    args = p.parse_args(argv)
    watch = {role: int(port) for role, _, port in (w.partition("=") for w in args.watch)}
    targets = {role: port for role, port in (("plant", args.plant_port), ("autopilot", args.autopilot_port),
                                             ("gcs", args.gcs_port), ("bridge", args.bridge_port)) if port is not None}
    t0 = time.monotonic()
    report = fuzz(targets, args.count, args.seed, watch, args.bind)
    report["seconds"] = time.monotonic() - t0
    print("DONE " + json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
