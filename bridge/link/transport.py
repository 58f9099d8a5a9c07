"""Datagram links between the plant and the autopilot, counted at the socket.

`UdpLink` is a real UDP socket on 127.0.0.1; `MemoryLink` is the in-process channel
that carries the same encoded frames between two objects. Both count, per direction
and per kind of message (read from the MAVLink 2 header), frames and bytes (a datagram may
carry several frames: a set-point and its step acknowledgement travel together), and
can copy every frame to a `.tlog`.
"""
from __future__ import annotations

import errno
import os
import random
import socket
import struct
import sys
import time
from collections import Counter, deque
from pathlib import Path

from bridge.link.wire import (MSG_GNSS, MSG_HEARTBEAT, MSG_ODOMETRY, MSG_SENSORS, MSG_SETPOINT, MSG_STEP_ACK,
                               PLANT_COMPONENT, TAP_LINK_ID, Codec)
from bridge.stopping import WHOLE

LOOPBACK = "127.0.0.1"
KINDS = {MSG_ODOMETRY: "telemetry", MSG_SENSORS: "telemetry", MSG_GNSS: "gnss", MSG_SETPOINT: "setpoint",
         MSG_STEP_ACK: "ack", MSG_HEARTBEAT: "heartbeat"}


def frames_of(datagram: bytes):
    """(kind, length) of each MAVLink 2 frame in a datagram, by walking the headers;
    whatever does not parse as a frame counts as one `other` piece."""
    i, n = 0, len(datagram)
    while i < n:
        if datagram[i] != 0xFD or n - i < 12:
            yield "other", n - i
            return
        length = 12 + datagram[i + 1] + (13 if datagram[i + 2] & 1 else 0)
        msgid = datagram[i + 7] | datagram[i + 8] << 8 | datagram[i + 9] << 16
        yield KINDS.get(msgid, "other"), min(length, n - i)
        i += length


def _count(datagram: bytes, frames: Counter, nbytes: Counter) -> list[int]:
    lengths = []
    for kind, length in frames_of(datagram):
        frames[kind] += 1
        nbytes[kind] += length
        lengths.append(length)
    return lengths


class LinkCounters:
    """Frames and bytes per kind of message, sent and received."""

    def __init__(self):
        self.tx: Counter[str] = Counter()
        self.tx_bytes: Counter[str] = Counter()
        self.rx: Counter[str] = Counter()
        self.rx_bytes: Counter[str] = Counter()
        self.tx_datagrams = 0
        self.rx_datagrams = 0

    def sent(self, datagram: bytes) -> list[int]:
        """Count a datagram sent; the lengths of its frames (for the .tlog, which needs them too)."""
        self.tx_datagrams += 1
        return _count(datagram, self.tx, self.tx_bytes)

    def received(self, datagram: bytes) -> list[int]:
        self.rx_datagrams += 1
        return _count(datagram, self.rx, self.rx_bytes)

    def as_dict(self) -> dict:
        return {"tx": dict(self.tx), "tx_bytes": dict(self.tx_bytes), "tx_datagrams": self.tx_datagrams,
                "rx": dict(self.rx), "rx_bytes": dict(self.rx_bytes), "rx_datagrams": self.rx_datagrams}


class Tlog:
    """MAVLink telemetry log: 8-byte big-endian Unix time in microseconds, then the raw frame.

    Logging never costs the link: a write that fails (disk full, file too large) or a file
    removed from disk while it is written (checked every second) ends this log there, says
    so once on stderr, and counts the records it could not keep (`as_dict`); the records
    written before stay readable (a reader stops at a record cut short)."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        self._fh = open(path, "wb")
        self._pack = struct.Struct(">Q").pack
        self.records = 0
        self.lost = 0  # records not written after the log failed
        self.error: str | None = None
        self._next_check = 0

    def write(self, datagram: bytes, lengths: list[int]) -> None:
        """One record per frame, as mavlogdump expects; `lengths` as LinkCounters walked them."""
        if self._fh is None:
            self.lost += len(lengths)
            return
        t_us = int(time.time() * 1e6)
        stamp = self._pack(t_us)
        i = 0
        try:
            for length in lengths:
                self._fh.write(stamp + datagram[i:i + length])
                i += length
            if t_us >= self._next_check:
                self._next_check = t_us + 1_000_000
                if os.fstat(self._fh.fileno()).st_nlink == 0:
                    raise OSError(errno.ENOENT, "removed from disk while it was written")
        except OSError as exc:
            self._fail(exc)
            self.lost += len(lengths)
            return
        self.records += len(lengths)

    def _fail(self, exc: OSError) -> None:
        self.error = exc.strerror or str(exc)
        print(f"{self.path}: {self.error}: this .tlog ends here ({self.records} records), the link goes on",
              file=sys.stderr, flush=True)
        fh, self._fh = self._fh, None
        try:
            fh.close()
        except OSError:
            pass  # what the buffer held is lost; what was written before stays

    def as_dict(self) -> dict:
        return {"path": self.path, "records": self.records, "lost": self.lost, "error": self.error}

    def close(self) -> None:
        if self._fh is None:
            return
        try:
            self._fh.close()
        except OSError as exc:
            self._fh = None
            self.error = exc.strerror or str(exc)
            print(f"{self.path}: {self.error}: the last records of this .tlog are lost", file=sys.stderr, flush=True)
        self._fh = None


def bind_udp(port: int, rcvbuf: int | None = None) -> socket.socket:
    """A UDP socket bound to 127.0.0.1:port (0: a free port), with a receive buffer of
    `rcvbuf` bytes if given; OSError naming the address if the port cannot be had."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    try:
        sock.bind((LOOPBACK, port))
    except OSError as exc:
        sock.close()
        raise OSError(exc.errno, f"cannot bind UDP {LOOPBACK}:{port}: {exc.strerror} (port in use?)") from None
    return sock


def socket_queue(port: int) -> tuple[int, int] | None:
    """(bytes queued, datagrams dropped by the kernel) of the UDP socket bound to
    127.0.0.1:port, read from /proc/net/udp (Linux); None if there is none."""
    local = f"0100007F:{port:04X}"
    try:
        with open("/proc/net/udp") as fh:
            for line in fh:
                parts = line.split()
                if len(parts) > 4 and parts[1] == local:
                    return int(parts[4].split(":")[1], 16), int(parts[-1])
    except OSError:  # not Linux
        pass
    return None


class CountedLink:
    """What every link does around its bytes: count each datagram and copy it to the .tlog."""

    port = 0

    def __init__(self, tlog: Tlog | None):
        self.counters = LinkCounters()
        self.tlog = tlog

    def _note_sent(self, datagram: bytes) -> None:
        lengths = self.counters.sent(datagram)
        if self.tlog:
            self.tlog.write(datagram, lengths)

    def _note_received(self, datagram: bytes) -> None:
        lengths = self.counters.received(datagram)
        if self.tlog:
            self.tlog.write(datagram, lengths)

    def kernel_drops(self) -> int | None:
        return None  # a link that cannot tell

    def as_dict(self) -> dict:
        return {**self.counters.as_dict(), "kernel_drops": self.kernel_drops()}

    def close(self) -> None:
        self._close()
        if self.tlog:
            self.tlog.close()


class UdpLink(CountedLink):
    """A UDP socket connected to its one peer: the kernel delivers it only the peer's
    datagrams (another sender's are not queued, cost the loop nothing and are not counted
    here) and sends only to the peer. By default bound to 127.0.0.1:port with the peer on
    loopback; with `host` (`--link udp:HOST:PORT`), bound to `port` on the local address
    that routes to HOST."""

    def __init__(self, port: int = 0, peer_port: int | None = None, tlog: Tlog | None = None,
                 host: str | None = None):
        super().__init__(tlog)
        self.peer = None
        self._drops_at_close: int | None = None
        if host is None:
            self.sock = bind_udp(port, rcvbuf=1 << 21)
            if peer_port:
                self.peer = (LOOPBACK, peer_port)
                self.sock.connect(self.peer)
        else:
            self.sock, self.peer = _routed_udp(host, peer_port, port)
        self.sock.setblocking(False)
        self._timeout = 0.0
        self.port = self.sock.getsockname()[1]
        self.loopback = host is None

    def send(self, datagram: bytes) -> None:
        if self.peer is None:
            return
        with WHOLE:  # a stop signal waits until the datagram sent is counted (the peer counts it too)
            try:
                self.sock.send(datagram)
            except OSError:  # peer gone (ICMP port unreachable): the watchdogs notice, the link goes on
                return
            self._note_sent(datagram)

    def recv(self, timeout: float) -> bytes | None:
        """One datagram, waiting at most `timeout` seconds (0: poll)."""
        if timeout != self._timeout:
            self.sock.settimeout(timeout if timeout > 0 else 0.0)
            self._timeout = timeout
        try:
            data = self.sock.recv(65535)
        except (BlockingIOError, TimeoutError, ConnectionRefusedError, InterruptedError):
            return None
        self._note_received(data)
        return data

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped for a full receive queue (None where /proc/net/udp
        cannot be read, or the socket is not on loopback); read at close, kept after it."""
        if self._drops_at_close is not None or self.sock.fileno() < 0 or not self.loopback:
            return self._drops_at_close
        q = socket_queue(self.port)
        return None if q is None else q[1]

    def _close(self) -> None:
        self._drops_at_close = self.kernel_drops()
        self.sock.close()


def _routed_udp(host: str, peer_port: int, port: int) -> tuple[socket.socket, tuple]:
    """A UDP socket bound to `port` on the local address that routes to HOST, connected to
    HOST:peer_port; OSError naming the endpoint if it cannot be had."""
    peer = socket.getaddrinfo(host, peer_port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.connect(peer)  # UDP connect sends nothing: it picks the route ...
        local = sock.getsockname()[0]
        sock.close()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        sock.bind((local, port))  # ... and this end binds the address on it
        sock.connect(peer)
    except OSError as exc:
        sock.close()
        raise OSError(exc.errno, f"cannot open udp:{host}:{peer_port} from port {port}: {exc.strerror}") from None
    return sock, peer


class Tap:
    """Copies of datagrams sent, never waiting, to a listener on 127.0.0.1:port (the
    telemetry bridge); a copy that cannot be sent is counted in `errors`, never raised.
    With `system_id`, each copy ends with a SYSTEM_TIME frame of that system (its own
    sequence numbers, not the link's) holding the wall clock at sending, so a subscriber
    can measure the latency from the plant. With `key` (the run's), every copy goes out
    signed: frames the link signed as they are, the others (an unsigned link's, the stamp)
    signed by the tap on its own link id (TAP_LINK_ID), so msv-bridge can take the run's
    frames only."""

    def __init__(self, port: int, system_id: int | None = None, key: bytes | None = None):
        self.sock = bind_udp(0)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)  # bursts wait here, not in the loop
        self.sock.setblocking(False)
        self.dest = (LOOPBACK, port)
        codec = Codec(system_id or 0, PLANT_COMPONENT)
        if key is not None:
            codec.sign(key, link_id=TAP_LINK_ID)
        self.stamp = codec.wall_clock if system_id is not None else None
        self.signed_copy = codec.signed_copy if key is not None else None
        self.sent = 0
        self.errors: Counter[str] = Counter()

    def send(self, datagram: bytes) -> None:
        if self.signed_copy is not None:
            datagram = self.signed_copy(datagram)
        if self.stamp is not None:
            datagram += self.stamp(time.time())
        with WHOLE:  # a stop signal waits until the copy sent is counted (msv-bridge counts it too)
            try:
                self.sock.sendto(datagram, self.dest)
                self.sent += 1
            except OSError as exc:  # full buffer (EAGAIN), no listener (ECONNREFUSED), ...
                self.errors[type(exc).__name__] += 1

    def as_dict(self) -> dict:
        return {"port": self.dest[1], "sent": self.sent, "errors": dict(self.errors)}

    def close(self) -> None:
        self.sock.close()


class MemoryLink:
    """One end of an in-process channel; `MemoryLink.pair()` makes two connected ends."""

    def __init__(self):
        self.inbox: deque[bytes] = deque()
        self.other: MemoryLink | None = None
        self.counters = LinkCounters()

    @staticmethod
    def pair() -> tuple[MemoryLink, MemoryLink]:
        a, b = MemoryLink(), MemoryLink()
        a.other, b.other = b, a
        return a, b

    def send(self, datagram: bytes) -> None:
        self.counters.sent(datagram)
        self.other.inbox.append(datagram)

    def recv(self, timeout: float = 0.0) -> bytes | None:
        if not self.inbox:
            return None
        data = self.inbox.popleft()
        self.counters.received(data)
        return data


def free_udp_ports(n: int) -> list[int]:
    """n distinct free UDP ports on 127.0.0.1 (``_free_ports``)."""
    return _free_ports(n, socket.SOCK_DGRAM)


def free_tcp_ports(n: int) -> list[int]:
    """n distinct free TCP ports on 127.0.0.1 (for zenoh endpoints; ``_free_ports``)."""
    return _free_ports(n, socket.SOCK_STREAM)


PICK_FLOOR = 20000  # the lowest port picked: above MAVLink's customary ones (14540-14560, 18570)
PORTS_ENV = "MSV_HIL_PORTS"  # "LOW-HIGH": pick there instead (a firewall's opening; one test worker's share)
_EPHEMERAL = "/proc/sys/net/ipv4/ip_local_port_range"
_handed: set[tuple[int, int]] = set()  # (socket kind, port) handed out by this process


def _ephemeral_low() -> int | None:
    """The first port of the kernel's ephemeral range, where the system says (Linux)."""
    try:
        with open(_EPHEMERAL) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def pick_range() -> tuple[int, int] | None:
    """The ports picked from, the first and one past the last: MSV_HIL_PORTS where it is set,
    else from PICK_FLOOR to the kernel's ephemeral range where the kernel says it; None where
    neither is known (the kernel picks). A malformed MSV_HIL_PORTS is an OSError naming it."""
    spec = os.environ.get(PORTS_ENV, "").strip()
    if spec:
        try:
            low, high = (int(part) for part in spec.split("-"))
        except ValueError:
            low = high = 0
        if not 1024 <= low < high <= 65535:
            raise OSError(errno.EINVAL, f"{PORTS_ENV}={spec!r}: expected LOW-HIGH, two ports with "
                                        "1024 <= LOW < HIGH <= 65535 (the free ports are picked there)")
        return low, high + 1
    low = _ephemeral_low()
    return None if low is None or low - PICK_FLOOR < 1000 else (PICK_FLOOR, low)


def _free_ports(n: int, kind: int) -> list[int]:
    """n distinct ports free now, bound and released together, each for a process to bind
    soon after. Picked at random from ``pick_range``, below the kernel's ephemeral range unless
    MSV_HIL_PORTS says otherwise: a port the kernel gives some socket of any process (a send
    socket's or a connect's) between our pick and that bind could otherwise be one of ours
    (seen once in a suite run: `cannot bind UDP 127.0.0.1:40218: Address already in use`). A
    port this process handed out before is not handed out again. Where no range is known the
    kernel picks (bind to port 0)."""
    span = pick_range()
    socks = []
    try:
        if span is None:
            for _ in range(n):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind((LOOPBACK, 0))
        else:
            rng = random.Random()  # seeded from the system: two processes pick apart
            for _ in range(100 * n + 1000):
                if len(socks) == n:
                    break
                port = rng.randrange(*span)
                if (kind, port) in _handed:
                    continue
                s = socket.socket(socket.AF_INET, kind)
                try:
                    s.bind((LOOPBACK, port))
                except OSError:
                    s.close()
                    continue
                socks.append(s)
            if len(socks) < n:
                raise OSError(errno.EADDRINUSE, f"no {n} free ports on {LOOPBACK} in {span[0]}-{span[1] - 1}")
        ports = [s.getsockname()[1] for s in socks]
        _handed.update((kind, p) for p in ports)
        return ports
    finally:
        for s in socks:
            s.close()
