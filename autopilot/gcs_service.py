"""The ground-station side of `msv-autopilot`: its options, and serving it from the loop.

`GcsService.service(now)` reads what the ground stations sent, answers each to its sender
and sends the streams that are due to all; ``next_service`` is when it is next needed (the
earliest stream due, and at most SERVICE_PERIOD_S away so that requests are answered
promptly). The process calls it then, and never waits in it, so the control loop does not
feel it; a stream's rate is kept on its due times, so 50 Hz asked is 50 Hz given.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from autopilot.gcs_link import DEFAULT_ENDPOINT, GcsLink, parse_endpoint
from autopilot.ground_station import GroundStation
from autopilot.telemetry import DEFAULT_RATES_HZ, parse_rate
from autopilot.geodesy import DEFAULT_ORIGIN
from autopilot.vehicle import AUTO, MODE_NAMES
from bridge.link.transport import Tlog
from bridge.link.wire import FEED_LINK_ID, Codec

SERVICE_PERIOD_S = 0.02  # incoming requests are read at least this often
_MODES = {name: number for number, name in MODE_NAMES.items()}


class GcsService:
    """`link`: the ground stations' socket (None with --no-gcs); `feed`: the send-only
    stream to msv-bridge (None without --bridge), which gets every frame sent and takes
    nothing in."""

    def __init__(self, ground: GroundStation, link: GcsLink | None, feed: GcsLink | None = None):
        self.ground = ground
        self.link = link
        self.feed = feed
        self.links = [x for x in (link, feed) if x is not None]
        self.tlog = next((x.tlog for x in self.links if x.tlog), None)  # the one given: the link's, else the feed's
        self.next_service = 0.0
        self.calls = 0
        self.busy_s = 0.0  # wall time spent in service() while the control loop ran: its cost to the loop

    def service(self, now: float, loop_running: bool) -> None:
        t0 = time.perf_counter()
        ground, links = self.ground, self.links
        if self.feed:
            self.feed.receive()  # read and counted, never handled
        for datagram, sender in self.link.receive() if self.link else ():
            for frame in ground.handle(datagram):
                self.link.send(frame, to=sender)  # one frame per datagram, as every ground station reads them
        for frame in ground.periodic(now):
            for link in links:
                link.send(frame)
        self.next_service = min(now + SERVICE_PERIOD_S, ground.streams.next_time())
        if loop_running:
            self.calls += 1
            self.busy_s += time.perf_counter() - t0

    def as_dict(self) -> dict:
        return {**self.ground.counts(), "link": self.link.as_dict() if self.link else None,
                "feed": self.feed.as_dict() if self.feed else None,
                "service": {"calls": self.calls, "seconds": self.busy_s}}

    def close(self) -> None:
        for link in self.links:
            link.close()


def add_arguments(p: argparse.ArgumentParser) -> argparse._ArgumentGroup:
    """The ground-station options, in a group of their own (returned: the process adds to it)."""
    g = p.add_argument_group("ground station (docs/ground-station.md)")
    g.add_argument("--gcs", action="append", metavar="HOST:PORT", type=_endpoint,
                   help="send the ground-station link here (repeatable; default 127.0.0.1:14550)")
    g.add_argument("--no-gcs", action="store_true", help="no ground-station link (a --bridge stream still goes out)")
    g.add_argument("--bridge", metavar="HOST:PORT", type=_endpoint,
                   help="also send the ground-station streams to msv-bridge here, on a send-only socket "
                        "that takes no command")
    g.add_argument("--gcs-port", type=int, default=0, help="UDP port of the ground-station socket on 127.0.0.1 (0: any)")
    g.add_argument("--gcs-rate", action="append", metavar="MESSAGE=HZ", type=_rate, default=[],
                   help=f"stream rate (repeatable; 0 = off); streams: {', '.join(DEFAULT_RATES_HZ)}")
    g.add_argument("--gcs-tlog", help="write the ground-station link to this .tlog")
    g.add_argument("--origin", type=_origin, default=DEFAULT_ORIGIN, metavar="LAT,LON",
                   help="latitude, longitude (deg) of the local origin and home position "
                        f"(default {DEFAULT_ORIGIN[0]},{DEFAULT_ORIGIN[1]})")
    g.add_argument("--params", type=Path, metavar="FILE",
                   help="parameters: loaded from FILE at start if it exists (MAVProxy `param save` format), "
                        "saved to it on MAV_CMD_PREFLIGHT_STORAGE")
    g.add_argument("--disarmed", action="store_true", help="start disarmed (default: armed)")
    g.add_argument("--mode", choices=list(_MODES), default=MODE_NAMES[AUTO],
                   help="mode at start (default AUTO: the scenario's reference)")
    return g


def build(args, node, key: bytes | None, feed_key: bytes | None = None) -> GcsService | None:
    """The service the options ask for (None with --no-gcs and no --bridge), the --params file
    loaded into the node's parameters first; `feed_key` signs the stream to msv-bridge (on
    FEED_LINK_ID). OSError if a port cannot be bound, ValueError for a bad file."""
    if args.params is not None and args.params.exists():
        node.parameters.load(args.params)
        node.apply_parameters(rebuild_networks=True)
    if args.no_gcs and not args.bridge:
        return None
    rates = dict(DEFAULT_RATES_HZ, **dict(args.gcs_rate))
    tlog = Tlog(args.gcs_tlog) if args.gcs_tlog else None
    link = None if args.no_gcs else GcsLink(args.gcs or [DEFAULT_ENDPOINT], args.gcs_port, tlog)
    feed = GcsLink([args.bridge], 0, tlog if link is None else None, listen=False,
                   sign=_signer(feed_key)) if args.bridge else None
    return GcsService(GroundStation(node, args.origin, rates, key, args.params), link, feed)


def _signer(key: bytes | None):
    if key is None:
        return None
    codec = Codec(0, 0)  # each frame keeps its own ids; this end only signs
    codec.sign(key, link_id=FEED_LINK_ID)
    # signed afresh even if the ground-station link signed it (--signing-key): that signer's
    # timestamps are not this stream's, and its stream (link id 0) is the plant link's
    return lambda frame: codec.signed_copy(frame, again=True)


def start_state(args) -> dict:
    """The vehicle's armed state and mode at start, as AutopilotNode takes them."""
    return {"armed": not args.disarmed, "mode": _MODES[args.mode]}


def _endpoint(text: str):
    try:
        return parse_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _rate(text: str):
    try:
        return parse_rate(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _origin(text: str) -> tuple[float, float]:
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--origin {text!r}: expected LAT,LON in degrees") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise argparse.ArgumentTypeError(f"--origin {text!r}: latitude must be -90..90, longitude -180..180")
    return lat, lon
