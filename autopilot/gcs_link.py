"""The ground-station socket: one UDP socket on 127.0.0.1 that sends every frame to each
configured endpoint (default 127.0.0.1:14550, where QGroundControl and MAVProxy listen)
and to every peer that has written to it, or a reply to the one address that asked, and
never waits.

A send that fails (no listener, full buffer) is counted by cause, never raised: the
control loop must not feel the ground station. Every frame sent or received is copied to
the `.tlog` if one is given.

`listen=False` makes a send-only stream (to msv-bridge): the socket is connected to its one
endpoint, so the kernel drops whatever anyone else sends; what does arrive is read, counted
(`ignored_datagrams`) and never handed on, and no peer is learned. With `sign` (a function
of a datagram: the run's signer, `bridge.link.wire.Codec.signed_copy`), every frame goes
out signed by it, so that msv-bridge can take the run's frames only.
"""
from __future__ import annotations

from collections import Counter

from bridge.link.transport import LOOPBACK, LinkCounters, Tlog, bind_udp

DEFAULT_ENDPOINT = (LOOPBACK, 14550)
MAX_PEERS = 8  # learned peers (clients that wrote to us from elsewhere) kept
MAX_BATCH = 64  # datagrams read per service, so a flood cannot hold up the control loop


def parse_endpoint(text: str) -> tuple[str, int]:
    """'HOST:PORT' or 'PORT' -> (127.0.0.1, port); ValueError with the reason. HOST must be
    127.0.0.1 or localhost (taken as 127.0.0.1): we bind and send on 127.0.0.1 only."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"ground-station endpoint {text!r}: expected HOST:PORT or PORT") from None
    if not 0 < number < 65536:
        raise ValueError(f"ground-station endpoint {text!r}: port must be 1..65535")
    if host not in ("", LOOPBACK, "localhost"):
        raise ValueError(f"ground-station endpoint {text!r}: host must be on loopback (127.0.0.1, localhost): "
                         f"the ground-station socket is bound to {LOOPBACK}")
    return LOOPBACK, number


class GcsLink:
    def __init__(self, endpoints: list[tuple[str, int]], port: int = 0, tlog: Tlog | None = None,
                 listen: bool = True, sign=None):
        self.sign = sign
        self.sock = bind_udp(port)
        self.sock.setblocking(False)
        self.listen = listen
        self.ignored_datagrams = 0
        if not listen:
            (endpoint,) = endpoints
            self.sock.connect(endpoint)
        self.port = self.sock.getsockname()[1]
        self.endpoints = list(endpoints)
        self.peers: list[tuple[str, int]] = []  # clients that wrote to us from elsewhere
        self.destinations = list(self.endpoints)  # endpoints, then peers: where each frame goes
        self.counters = LinkCounters()
        self.send_errors: Counter[str] = Counter()
        self.tlog = tlog

    def send(self, frame: bytes, to: tuple[str, int] | None = None) -> None:
        """``frame`` to every destination, or only to ``to`` (a reply)."""
        if self.sign is not None:
            frame = self.sign(frame)
        for dest in self.destinations if to is None else (to,):
            try:
                self.sock.sendto(frame, dest)
            except OSError as exc:  # nobody listening (ECONNREFUSED), full buffer (EAGAIN), ...
                self.send_errors[type(exc).__name__] += 1
        lengths = self.counters.sent(frame)
        if self.tlog:
            self.tlog.write(frame, lengths)

    def receive(self) -> list[tuple[bytes, tuple[str, int]]]:
        """The (datagram, sender) waiting now (at most MAX_BATCH), without waiting."""
        out = []
        while len(out) < MAX_BATCH:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError, InterruptedError):
                break
            if not self.listen:
                self.ignored_datagrams += 1
                continue
            if addr not in self.destinations and len(self.peers) < MAX_PEERS:
                self.peers.append(addr)
                self.destinations.append(addr)
            lengths = self.counters.received(data)
            if self.tlog:
                self.tlog.write(data, lengths)
            out.append((data, addr))
        return out

    def as_dict(self) -> dict:
        return {"port": self.port, "endpoints": [f"{h}:{p}" for h, p in self.endpoints],
                "peers": [f"{h}:{p}" for h, p in self.peers], "send_errors": dict(self.send_errors),
                "listen": self.listen, "ignored_datagrams": self.ignored_datagrams,
                **self.counters.as_dict()}

    def close(self) -> None:
        self.sock.close()
        if self.tlog:
            self.tlog.close()
