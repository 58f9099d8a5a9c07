"""A seeded fault-injecting UDP proxy between the plant and the autopilot.

    python -m bridge.link.faultproxy --plant-port P --autopilot-port A \\
        --plant-side-port X --autopilot-side-port Y [--loss 0.2 --burst 3 --delay-ms 5 ...]

The plant sends to X (its `--autopilot-port`), the autopilot to Y (its `--plant-port`);
X takes datagrams from the plant's port P alone and Y from the autopilot's A alone
(connected sockets: the kernel drops any other local sender's; `--admit PORT` lets a
fuzzer's port in too, filtered and counted as `foreign` otherwise). The proxy forwards each datagram to the other end after its faults, drawn independently
per direction from a generator seeded with `--seed`:

- loss: a datagram is dropped with probability `loss`; with `burst` > 1 the losses come
  in runs of mean length `burst` (a two-state Gilbert model with the same loss rate);
- delay: each datagram waits `delay_ms` plus a uniform 0..`jitter_ms`;
- duplicate: with probability `duplicate` a second copy follows 0..1 ms later;
- reorder: with probability `reorder` a datagram is held `reorder_ms` longer, so the
  ones after it overtake it;
- ber: line noise, each bit of each copy forwarded flipped with probability `ber`
  (independent bit errors; the frame's CRC catches them in header and payload, the
  signature in a signed frame's signature block).

- baud: with `baud` > 0 each direction is a serial line at that rate after the faults
  above (bridge.link.serialline: 10 bits a byte for 8N1, a FIFO that sends the bytes at the
  line rate), with a buffer of `buffer_bytes` (0: unbounded) that drops when full.

    python -m bridge.link.faultproxy --pty [--baud 115200 ...]

puts the proxy between two pseudo-terminals instead of two UDP ports: it prints
`READY DEVICE_PLANT DEVICE_AUTOPILOT` (for `--link serial:DEVICE:BAUD` on each process) and
relays the bytes, faults and line applying to each chunk read.

It prints `READY X Y` once both sockets are bound, and on SIGTERM writes what it did
(per direction: received, forwarded, lost, duplicated, reordered, and the line's frames,
drops and queueing delay) to `--stats`.
"""
from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import math
import os
import random
import signal
import select
import sys
import time
import tty
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from bridge.link.serialline import Line
from bridge.link.transport import LOOPBACK, bind_udp
from bridge.stopping import die_with_launcher, exit_on_signals, finishing, saved


@dataclass(frozen=True)
class Faults:
    """What the proxy does to each direction of the link."""

    loss: float = dataclasses.field(default=0.0, metadata={"help": "probability a datagram is dropped"})
    burst: float = dataclasses.field(default=1.0, metadata={
        "help": "mean length of a run of losses (1: independent losses)"})
    delay_ms: float = dataclasses.field(default=0.0, metadata={"help": "delay added to every datagram (ms)"})
    jitter_ms: float = dataclasses.field(default=0.0, metadata={"help": "random extra delay, up to this (ms)"})
    duplicate: float = dataclasses.field(default=0.0, metadata={"help": "probability of a second copy"})
    reorder: float = dataclasses.field(default=0.0, metadata={
        "help": "probability a datagram is held back reorder_ms"})
    reorder_ms: float = dataclasses.field(default=20.0, metadata={"help": "hold-back of a reordered datagram (ms)"})
    ber: float = dataclasses.field(default=0.0, metadata={
        "help": "bit-error rate: each bit of each datagram flipped with this probability (line noise)"})
    baud: int = dataclasses.field(default=0, metadata={
        "help": "serial line rate, 8N1: 10 bits a byte (0: no line model)"})
    buffer_bytes: int = dataclasses.field(default=0, metadata={
        "help": "bytes the line's buffer holds before it drops frames (0: unbounded)"})
    seed: int = dataclasses.field(default=0, metadata={"help": "seed of the fault generators"})

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in 0..1 (1 excluded), got {getattr(self, name)!r}")
        if not 0.0 <= self.ber <= 0.01:
            raise ValueError(f"ber must be in 0..0.01, got {self.ber!r}")
        if self.burst < 1.0:
            raise ValueError(f"burst is a mean run length >= 1, got {self.burst!r}")
        for name in ("delay_ms", "jitter_ms", "reorder_ms"):
            if not 0.0 <= getattr(self, name) <= 10_000.0:
                raise ValueError(f"{name} must be in 0..10000 ms, got {getattr(self, name)!r}")
        if self.baud != 0 and not 50 <= self.baud <= 4_000_000:
            raise ValueError(f"baud must be 50..4000000 (0: no line model), got {self.baud!r}")
        if self.buffer_bytes < 0 or (self.buffer_bytes and not self.baud):
            raise ValueError(f"buffer_bytes must be >= 0 and needs a baud rate, got {self.buffer_bytes!r}")

    def args(self) -> list[str]:
        """The proxy's command-line options for these faults."""
        return [a for f in dataclasses.fields(self)
                for a in (f"--{f.name.replace('_', '-')}", repr(getattr(self, f.name)))]


class Direction:
    """The faults of one direction, with their own seeded generator and counters."""

    def __init__(self, faults: Faults, name: str):
        self.f = faults
        self.rng = random.Random(f"{faults.seed}/{name}")
        self.losing = False
        # Gilbert model: leave a loss run with 1/burst, enter one so the loss rate is `loss`
        self.p_stay = 1.0 - 1.0 / faults.burst
        self.p_enter = faults.loss / (faults.burst * (1.0 - faults.loss)) if faults.loss > 0 else 0.0
        self.counts: Counter[str] = Counter()

    def lost(self) -> bool:
        self.losing = self.rng.random() < (self.p_stay if self.losing else self.p_enter)
        return self.losing

    def releases(self, now: float) -> list[float]:
        """When the copies of a datagram received `now` go out (none: lost)."""
        f, rng = self.f, self.rng
        self.counts["received"] += 1
        if self.lost():
            self.counts["lost"] += 1
            return []
        t = now + (f.delay_ms + rng.uniform(0.0, f.jitter_ms)) * 1e-3
        if f.reorder and rng.random() < f.reorder:
            self.counts["reordered"] += 1
            t += f.reorder_ms * 1e-3
        out = [t]
        if f.duplicate and rng.random() < f.duplicate:
            self.counts["duplicated"] += 1
            out.append(t + rng.uniform(0.0, 1e-3))
        return out

    def noise(self, data: bytes) -> bytes:
        """`data` with each bit flipped with probability `ber` (independently: the gaps
        between flipped bits are geometric), counted in `corrupted` and `bits flipped`."""
        if not self.f.ber:
            return data
        n, log_keep = 8 * len(data), math.log1p(-self.f.ber)
        bit = int(math.log(1.0 - self.rng.random()) / log_keep)
        if bit >= n:
            return data
        out = bytearray(data)
        while bit < n:
            out[bit >> 3] ^= 1 << (bit & 7)
            self.counts["bits flipped"] += 1
            bit += 1 + int(math.log(1.0 - self.rng.random()) / log_keep)
        self.counts["corrupted"] += 1
        return bytes(out)


class UdpEnd:
    """A UDP socket on 127.0.0.1 that one process sends to; what the proxy writes goes back
    to that process. It takes datagrams from that process alone: the socket is connected to
    it, so the kernel drops every other sender's (as `transport.UdpLink` does). With
    `admit` (ports on 127.0.0.1), datagrams from those are taken too, and every other
    sender's is read and dropped here, counted in `foreign`."""

    def __init__(self, port: int, dest_port: int, admit: tuple[int, ...] = ()):
        self.sock = bind_udp(port, rcvbuf=1 << 21)
        self.dest = (LOOPBACK, dest_port)
        self.admitted = {self.dest, *((LOOPBACK, p) for p in admit)} if admit else None
        self.foreign = 0
        if self.admitted is None:
            self.sock.connect(self.dest)

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self) -> bytes | None:
        """The next datagram; None if it came from a sender this end does not take."""
        if self.admitted is None:
            return self.sock.recv(65535)
        data, source = self.sock.recvfrom(65535)
        if source not in self.admitted:
            self.foreign += 1
            return None
        return data

    def write(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)


class PtyEnd:
    """A pseudo-terminal, raw; a process opens `device`, the proxy reads and writes the other side.
    The proxy keeps the device open too, so the terminal lives while its process restarts."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)  # a process that stops reading loses bytes, as on a UART
        self.device = os.ttyname(self.slave)

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        return os.read(self.master, 65536)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.master, view):]


class Proxy:
    def __init__(self, faults: Faults, plant_end, autopilot_end):
        line = (lambda: Line(faults.baud, faults.buffer_bytes)) if faults.baud else (lambda: None)
        # end a chunk arrives on -> (its direction, its line, end it leaves by)
        self.routes = {plant_end: (Direction(faults, "plant->autopilot"), line(), autopilot_end),
                       autopilot_end: (Direction(faults, "autopilot->plant"), line(), plant_end)}
        self.queue: list[tuple[float, int, bool, object, bytes, Direction, Line | None]] = []  # faults, then line
        self.n = 0

    def serve(self) -> None:
        ends = list(self.routes)
        while True:
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                t, _, on_line, end, data, direction, line = heapq.heappop(self.queue)
                if line is not None and not on_line:  # out of the faults, into the line's FIFO
                    arrival = line.admit(t, len(data))
                    if arrival is not None:
                        self._push(arrival, True, end, data, direction, line)
                    continue
                try:
                    end.write(data)
                    direction.counts["forwarded"] += 1
                except OSError:  # the peer is gone: as lost as on a real link
                    direction.counts["send errors"] += 1
            timeout = max(0.0, self.queue[0][0] - now) if self.queue else 0.5
            ready, _, _ = select.select(ends, [], [], timeout)
            now = time.monotonic()
            for end in ready:
                try:
                    data = end.read()
                except OSError:  # ECONNREFUSED: the peer is not up (yet, or again)
                    continue
                if data is None:
                    continue
                direction, line, out = self.routes[end]
                for t in direction.releases(now):  # each copy its own noise
                    self._push(t, False, out, direction.noise(data), direction, line)

    def _push(self, t: float, on_line: bool, end, data: bytes, direction: Direction, line: Line | None) -> None:
        self.n += 1
        heapq.heappush(self.queue, (t, self.n, on_line, end, data, direction, line))

    def stats(self) -> dict:
        (to_autopilot, line_a, _), (to_plant, line_p, _) = self.routes.values()
        out = {"plant_to_autopilot": dict(to_autopilot.counts), "autopilot_to_plant": dict(to_plant.counts)}
        for name, end in zip(("plant_to_autopilot", "autopilot_to_plant"), self.routes):
            if getattr(end, "admitted", None) is not None:
                out[name]["foreign"] = end.foreign
        if line_a is not None:
            out["line"] = {"plant_to_autopilot": line_a.as_dict(), "autopilot_to_plant": line_p.as_dict()}
        return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m bridge.link.faultproxy", description=__doc__.split("\n")[0])
    p.add_argument("--plant-port", type=int, help="the plant's UDP port on 127.0.0.1")
    p.add_argument("--autopilot-port", type=int, help="the autopilot's UDP port on 127.0.0.1")
    p.add_argument("--plant-side-port", type=int, help="port the plant sends to")
    p.add_argument("--autopilot-side-port", type=int, help="port the autopilot sends to")
    p.add_argument("--pty", action="store_true", help="relay between two pseudo-terminals instead of UDP ports")
    p.add_argument("--stats", help="write the counters here (JSON) on exit")
    p.add_argument("--admit", type=int, action="append", default=[], metavar="PORT",
                   help="also take datagrams sent from 127.0.0.1:PORT on both sides (a fuzzer standing for the "
                        "link, tests/test_fuzz.py); repeatable. Without it each side takes its own process's only")
    add_fault_options(p, defaults=True)
    return p


def add_fault_options(p: argparse.ArgumentParser, defaults: bool, prefix: str = "", seed_flag: str = "seed") -> None:
    """One option per Faults field (each direction of the link). defaults=False leaves
    unset options None, so that a caller can tell whether any fault was asked for."""
    for f in dataclasses.fields(Faults):
        flag = seed_flag if f.name == "seed" else f.name.replace("_", "-")
        p.add_argument(f"--{flag}", dest=f.name, type=type(f.default), default=f.default if defaults else None,
                       help=f"{prefix}{f.metadata['help']} (default {f.default:g})")


def ends(args: argparse.Namespace) -> tuple:
    """The plant's end and the autopilot's end the options name; ValueError if they name neither or both."""
    ports = (args.plant_port, args.autopilot_port, args.plant_side_port, args.autopilot_side_port)
    if args.pty:
        if any(p is not None for p in ports) or args.admit:
            raise ValueError("--pty relays between pseudo-terminals: no UDP ports (nor --admit) with it")
        return PtyEnd(), PtyEnd()
    if any(p is None for p in ports):
        raise ValueError("give --plant-port, --autopilot-port, --plant-side-port and --autopilot-side-port, or --pty")
    admit = tuple(args.admit)
    plant_end = UdpEnd(args.plant_side_port, args.plant_port, admit)  # the plant sends here; forwards to it go out of it
    return plant_end, UdpEnd(args.autopilot_side_port, args.autopilot_port, admit)


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()
    args = parser().parse_args(argv)
    try:
        faults = Faults(**{f.name: getattr(args, f.name) for f in dataclasses.fields(Faults)})
        plant_end, autopilot_end = ends(args)
        proxy = Proxy(faults, plant_end, autopilot_end)
    except (ValueError, OSError) as exc:
        print(f"faultproxy: {exc}", file=sys.stderr)
        return 2
    try:
        exit_on_signals(normal_end=(signal.SIGTERM,))  # the launcher's SIGTERM is its normal end
        if args.pty:
            print(f"READY {plant_end.device} {autopilot_end.device}", flush=True)
        else:
            print(f"READY {args.plant_side_port} {args.autopilot_side_port}", flush=True)
        proxy.serve()
    except SystemExit as stop:
        status = stop.code
    finishing()
    if not args.stats:
        return status

    def write() -> None:
        Path(args.stats).parent.mkdir(parents=True, exist_ok=True)
        Path(args.stats).write_text(json.dumps({"faults": dataclasses.asdict(faults), **proxy.stats()}, indent=2))
    return saved("faultproxy", args.stats, write, status)


if __name__ == "__main__":
    sys.exit(main())
