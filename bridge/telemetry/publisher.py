"""`msv-bridge`: the vessels' MAVLink telemetry published to zenoh.

It binds a UDP port on 127.0.0.1 and takes whatever MAVLink the vessels send there
(the plant's tap: telemetry, applied set-points, watchdog changes; the autopilot's
ground-station stream: heartbeats, tracking errors, status texts). A receive thread
puts each datagram in a bounded drop-oldest queue (drops counted), so a slow or stalled
zenoh side never holds up the senders; the main thread decodes (`bridge.link.wire.
telemetry_sample`) and publishes each frame as JSON under `<prefix>/<system_id>/<kind>`
(`--key-prefix`, default `msv`), with a per-key sequence number, and optionally the raw
frame under `<prefix>-raw/<system_id>/<MESSAGE>`. A queryable answers gets on
`<prefix>/**` with the latest sample of each key and each vessel's manifest
(`<prefix>/<system_id>/manifest`: per key the count and last seq published). Every
second, and once more at exit, its counters go out under `<prefix>-bridge/<name>/stats`;
at exit each vessel's final manifest too. With `--system-ids` (the launcher gives its run's,
1..N) it publishes only those vessels' frames and counts the rest (`refused`: `not a vessel
of this run`). With `--signing-key FILE` (the launcher gives the run key, which the plant's
tap and the autopilot's stream sign with) it takes only frames signed with that key, by
the MAVLink 2 signing rules (`bridge.link.signing`); any other frame, unsigned or signed
with another key, is counted (`rejected`: `bad signature`) and never published.
docs/telemetry.md is the contract.
"""
from __future__ import annotations

import argparse
import json
import socket
import sys
import threading
import time
from collections import Counter, deque
from pathlib import Path

import zenoh

from bridge.config import ConfigError
from bridge.link.transport import bind_udp
from bridge.stopping import die_with_launcher, event_on_signals, leaving, peak_rss_kib
from bridge.link.wire import Codec, load_signing_key, telemetry_sample, wall_clock
from bridge.telemetry.session import (DEFAULT_PREFIX, add_options, concrete_key, listen_endpoints,
                                       open_session, prefix_keys, session_config)

JSON = zenoh.Encoding.APPLICATION_JSON
RAW = zenoh.Encoding.APPLICATION_OCTET_STREAM
STATS_PERIOD_S = 1.0


_to_json = json.JSONEncoder(allow_nan=False).encode  # made once: json.dumps builds one per call


class DropOldestQueue:
    """Bounded FIFO between a producer thread and a consumer thread: a full queue drops
    its oldest item (counted in `dropped`); `put` never waits."""

    def __init__(self, capacity: int):
        self.items: deque = deque(maxlen=capacity)
        self.dropped = 0
        self.high_water = 0
        self._ready = threading.Event()

    def put(self, item) -> None:
        items = self.items
        if len(items) == items.maxlen:
            self.dropped += 1
        items.append(item)
        self.high_water = max(self.high_water, len(items))
        self._ready.set()

    def take_all(self, timeout: float) -> list:
        """Everything queued, waiting at most `timeout` seconds for the first item."""
        self._ready.wait(timeout)
        self._ready.clear()
        out, pop = [], self.items.popleft
        while True:
            try:
                out.append(pop())
            except IndexError:
                return out


class TelemetryBridge:
    """Decodes datagrams and publishes their frames; answers queries with the latest samples."""

    def __init__(self, session: zenoh.Session, name: str = "main", raw: bool = False, prefix: str = DEFAULT_PREFIX,
                 endpoints: list[str] = (), system_ids: frozenset[int] | None = None, key: bytes | None = None):
        self.session = session
        self.system_ids = system_ids  # None: every vessel
        self.raw = raw
        self.name = name
        self.prefix = prefix
        self.keys = prefix_keys(prefix)
        self.endpoints = list(endpoints)
        self.stats_key = f"{self.keys.bridge}/{name}/stats"
        self.codec = Codec(0, 0)  # decoding only
        if key is not None:
            self.codec.sign(key)  # only frames signed with the key get through decode
        self.latest: dict[str, bytes] = {}
        self.seq: Counter[str] = Counter()  # next sequence number per key = samples published
        self.refused: Counter[str] = Counter()  # valid frames not published, by cause
        self.ignored: Counter[str] = Counter()  # frames that are not telemetry, by message
        self.datagrams = 0
        self.stats_seq = 0
        self._publishers: dict[str, zenoh.Publisher] = {}
        self.vessels: dict[int, list[str]] = {}  # system id -> its keys, in order of first sample
        self.queryable = session.declare_queryable(f"{prefix}/**", self._answer)

    def _publisher(self, key: str, encoding: zenoh.Encoding) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            priority = zenoh.Priority.DATA_HIGH if key.endswith("/event") else zenoh.Priority.DATA
            pub = self._publishers[key] = self.session.declare_publisher(
                key, encoding=encoding, congestion_control=zenoh.CongestionControl.DROP, priority=priority)
        return pub

    def publish(self, t_wall: float, datagram: bytes) -> None:
        self.datagrams += 1
        msgs = self.codec.decode(datagram)
        t_plant = None
        for m in msgs:  # the plant's tap ends each copy with its wall clock
            t_plant = wall_clock(m) or t_plant
        for m in msgs:
            try:
                sample = telemetry_sample(m)
            except ValueError as exc:
                self.refused[str(exc)] += 1
                continue
            if sample is None:
                self.ignored[m.get_type()] += 1
                continue
            kind, fields = sample
            sysid = m.get_srcSystem()
            if self.system_ids is not None and sysid not in self.system_ids:
                self.refused["not a vessel of this run"] += 1
                continue
            key = f"{self.prefix}/{sysid}/{kind}"
            if key not in self._publishers:  # a key is checked once, when new
                if not concrete_key(key) or kind == "manifest":
                    self.refused["name not usable in a key"] += 1
                    continue
            seq = self.seq[key]
            try:
                payload = _to_json({"seq": seq, "sysid": sysid, "compid": m.get_srcComponent(),
                                    "msg": m.get_type(), "t_wall": t_wall, "t_sim": None, "t_plant_wall": t_plant,
                                    **fields}).encode()
            except ValueError:
                self.refused["non-finite value"] += 1
                continue
            self.seq[key] = seq + 1
            if seq == 0:
                self.vessels.setdefault(sysid, []).append(key)
            self.latest[key] = payload
            self._publisher(key, JSON).put(payload)
            if self.raw:
                self._publisher(f"{self.keys.raw}/{sysid}/{m.get_type()}", RAW).put(m.get_msgbuf())

    def manifest(self, sysid: int, final: bool = False) -> dict:
        """What this bridge has published for vessel `sysid`: per key the count and last seq."""
        keys = {k: {"published": self.seq[k], "last_seq": self.seq[k] - 1} for k in self.vessels.get(sysid, ())}
        return {"sysid": sysid, "bridge": self.name, "final": final, "t_wall": time.time(),
                "endpoints": self.endpoints, "keys": keys}

    def manifest_key(self, sysid: int) -> str:
        return f"{self.prefix}/{sysid}/manifest"

    def _answer(self, query: zenoh.Query) -> None:
        for key, payload in list(self.latest.items()):
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, payload, encoding=JSON)
        for sysid in list(self.vessels):
            key = self.manifest_key(sysid)
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, _to_json(self.manifest(sysid)), encoding=JSON)
        query.drop()

    def put_manifests(self) -> None:
        """Each vessel's final manifest, sent with BLOCK so that it is not dropped."""
        for sysid in list(self.vessels):
            self.session.put(self.manifest_key(sysid), _to_json(self.manifest(sysid, final=True)), encoding=JSON,
                             priority=zenoh.Priority.DATA_HIGH, congestion_control=zenoh.CongestionControl.BLOCK)

    def stats(self, queue: DropOldestQueue, final: bool = False) -> dict:
        return {"seq": self.stats_seq, "t_wall": time.time(), "final": final, "datagrams": self.datagrams,
                "dropped": queue.dropped, "queue_high_water": queue.high_water, "queue_capacity": queue.items.maxlen,
                "published": dict(self.seq), "rejected": dict(self.codec.rejected), "refused": dict(self.refused),
                "ignored": dict(self.ignored), "peak_rss_kib": peak_rss_kib()}

    def put_stats(self, queue: DropOldestQueue, final: bool = False) -> dict:
        s = self.stats(queue, final)
        self.session.put(self.stats_key, json.dumps(s), encoding=JSON, priority=zenoh.Priority.DATA_HIGH,
                         congestion_control=zenoh.CongestionControl.BLOCK if final else zenoh.CongestionControl.DROP)
        self.stats_seq += 1
        return s


def receive(sock: socket.socket, queue: DropOldestQueue, stopping: threading.Event) -> None:
    """The receive thread: datagrams, stamped with the wall clock, into the queue; once
    stopping, what the socket still holds too."""
    sock.settimeout(0.2)
    while not stopping.is_set():
        try:
            data = sock.recv(65535)
        except (TimeoutError, OSError):
            continue
        queue.put((time.time(), data))
    sock.setblocking(False)
    while True:
        try:
            queue.put((time.time(), sock.recv(65535)))
        except OSError:  # BlockingIOError: drained
            return


def await_loggers(session: zenoh.Session, n: int, timeout: float, tokens: str) -> int:
    """Block until `n` msv-log processes have declared their liveliness tokens (each does
    so after its subscriber, so the bridge then knows their subscriptions)."""
    alive: set[str] = set()
    changed = threading.Condition()

    def seen(sample: zenoh.Sample) -> None:
        with changed:
            (alive.add if sample.kind == zenoh.SampleKind.PUT else alive.discard)(str(sample.key_expr))
            changed.notify_all()

    with session.liveliness().declare_subscriber(tokens, seen, history=True):
        with changed:
            changed.wait_for(lambda: len(alive) >= n, timeout)
            return len(alive)


def system_ids(text: str) -> frozenset[int]:
    """argparse type of --system-ids: ids and ranges, comma-separated, each 1..254."""
    ids = set()
    try:
        for part in text.split(","):
            low, _, high = part.partition("-")
            ids.update(range(int(low), int(high or low) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ids or ranges like 1-3,7") from None
    if not ids or min(ids) < 1 or max(ids) > 254:
        raise argparse.ArgumentTypeError(f"{text!r}: system ids must be 1..254")
    return frozenset(ids)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msv-bridge", description="publish the vessels' MAVLink telemetry to zenoh")
    p.add_argument("--port", type=int, default=0, help="UDP port to bind on 127.0.0.1 for the vessels' frames (0: any)")
    p.add_argument("--name", default="main", help="this bridge's name in <prefix>-bridge/<name>/stats")
    p.add_argument("--queue", type=int, default=4096, help="datagrams held between receive and publish (drop-oldest)")
    p.add_argument("--raw", action="store_true", help="also publish each raw frame under <prefix>-raw/<sysid>/<MESSAGE>")
    p.add_argument("--await-loggers", type=int, default=0, metavar="N",
                   help="after READY, wait for N msv-log processes to subscribe, then print LOGGERS N")
    p.add_argument("--stats", help="write the final counters to this JSON file")
    p.add_argument("--system-ids", type=system_ids, metavar="IDS",
                   help="publish only these vessels (e.g. 1-3 or 1,4,7; 1..254); default: every vessel")
    p.add_argument("--signing-key", metavar="FILE",
                   help="publish only frames signed with this MAVLink 2 key file (the run's: msv-hil run gives it); "
                        "default: every frame")
    add_options(p)
    return p


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()
    args = parser().parse_args(argv)
    if args.queue < 1 or args.await_loggers < 0:
        print("msv-bridge: --queue must be at least 1 and --await-loggers at least 0", file=sys.stderr)
        return 2
    for option, value in (("--name", args.name), ("--key-prefix", args.key_prefix)):
        if "/" in value or not concrete_key(value):
            print(f"msv-bridge: {option} {value!r} cannot be part of a zenoh key", file=sys.stderr)
            return 2
    try:
        key = load_signing_key(args.signing_key) if args.signing_key else None
        sock = bind_udp(args.port, rcvbuf=1 << 21)
    except (OSError, ValueError) as exc:
        print(f"msv-bridge: {exc}", file=sys.stderr)
        return 2
    try:
        cfg = session_config(args)
        endpoints = listen_endpoints(cfg)
        session = open_session(args, cfg)
    except (OSError, ConfigError) as exc:
        print(f"msv-bridge: {exc}", file=sys.stderr)
        sock.close()
        return 2
    stopping = event_on_signals()
    queue = DropOldestQueue(args.queue)
    receiver = threading.Thread(target=receive, args=(sock, queue, stopping), daemon=True)
    try:
        bridge = TelemetryBridge(session, args.name, args.raw, args.key_prefix, endpoints, args.system_ids, key)
        receiver.start()
        print(f"ZENOH {json.dumps(endpoints)}", flush=True)
        print(f"READY {sock.getsockname()[1]}", flush=True)
        if args.await_loggers:
            n = await_loggers(session, args.await_loggers, 20.0, f"{bridge.keys.log}/**")
            if n < args.await_loggers:
                print(f"msv-bridge: only {n} of {args.await_loggers} loggers subscribed within 20 s", file=sys.stderr)
                return 1
            print(f"LOGGERS {n}", flush=True)
        next_stats = time.monotonic() + STATS_PERIOD_S
        while not stopping.is_set():
            for t_wall, datagram in queue.take_all(max(0.0, next_stats - time.monotonic())):
                bridge.publish(t_wall, datagram)
            if time.monotonic() >= next_stats:
                bridge.put_stats(queue)
                next_stats += STATS_PERIOD_S
        receiver.join()
        for t_wall, datagram in queue.take_all(0.0):
            bridge.publish(t_wall, datagram)
        bridge.put_manifests()
        final = bridge.put_stats(queue, final=True)
        if args.stats:
            try:
                Path(args.stats).write_text(json.dumps(final, indent=2))
            except OSError as exc:
                print(f"msv-bridge: cannot write {args.stats}: {exc.strerror or exc}", file=sys.stderr)
        print("SUMMARY " + json.dumps(final), flush=True)
        if queue.dropped:
            print(f"msv-bridge: {queue.dropped} datagrams dropped (queue of {args.queue} full)", file=sys.stderr)
    finally:
        stopping.set()
        session.close()
        sock.close()
    return 0


if __name__ == "__main__":
    sys.exit(leaving(main()))
