"""`msv-hil view`: a Foxglove WebSocket server (foxglove-sdk) showing a run live from zenoh, or a recorded one.

Live (`--connect ENDPOINT`, the bridge's; or a ZENOH_CONFIG / --zenoh-config): it subscribes
to `<prefix>/**` and `<prefix>-bridge/**`; each sample goes out on the channel of its key
(JSON, the payload as published, with its kind's JSON Schema) and through
`bridge.telemetry.scene` on the Foxglove channels (LocationFix, PoseInFrame, FrameTransform,
SceneUpdate, Log, force). The zenoh callback only queues; one thread logs to the server.
`--system-ids` advertises the run's channels before its first sample; what a channel logs
before anyone subscribes is held for its first subscribers, and one-shot channels (events,
logs, manifests, `map` -> `ned`, stats) are latched for clients that subscribe later
(`Channels`).

Replay (`--replay FILE`, a telemetry.mcap or telemetry.jsonl): the recorded samples on the
same channels, paced at `--speed` (1: as recorded, 4: four times faster, 0: as fast as it
can), with the SDK's ranged playback (`playback_time_range`, PlaybackControl): Foxglove's
playback bar plays, pauses, changes speed and seeks (stepping is pausing and seeking).

It binds 127.0.0.1 unless `--host` names another address, and prints `VIEW ws://HOST:PORT`
once it serves. docs/telemetry.md, "Live view", is the contract.
"""
from __future__ import annotations

import argparse
import bisect
import json
import os
import queue
import sys
import threading
import time
from pathlib import Path

import foxglove
import foxglove.channels
import zenoh
from foxglove.websocket import Capability, PlaybackCommand, PlaybackState, PlaybackStatus
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader

from autopilot.telemetry import DEFAULT_RATES_HZ
from bridge import scenario as scenarios
from bridge.config import ConfigError
from bridge.stopping import die_with_launcher, event_on_signals
from bridge.link.wire import KIND_FIELDS, TRACKING_VALUES
from bridge.telemetry.logger import FOXGLOVE_EVERY_S, read_jsonl
from bridge.telemetry.scene import FORCE_SCHEMA, SampleClock, Scene
from bridge.telemetry.publisher import system_ids
from bridge.telemetry.schemas import schema_for_key
from bridge.telemetry.session import CONFIG_ENV, add_options, open_session, prefix_keys

TIME_PERIOD_S = 0.1  # how often the server's clock is sent to clients
POSE_PERIOD_S = 0.02  # fix, pose and tf: at most 50 a second per vessel (every sample stays on its own channel)
LIVE_BACKLOG = 8192  # messages queued per client before the server drops its oldest (the SDK's default: 1024)


LATCHED = ("/event", "/manifest", "/log", "/tf_static", "/stats")  # one-shot channels: a late client gets the last
HOLD_S = 2.0  # a channel's first seconds of messages: those logged while nobody subscribes are held ...
HOLD_MAX = 1000  # ... (at most this many) for its first subscribers


class Channels:
    """The server's channels: made up front for the keys a run will have (`prepare`) or on first
    use; JSON ones with a schema, Foxglove ones by type. The last message of a one-shot channel
    (LATCHED) goes to each client that subscribes to it later; what a channel logs in the first
    HOLD_S after its first message while it has no subscriber is sent to its first subscribers
    (a client connected before a channel existed still gets its seq 0)."""

    def __init__(self, context: foxglove.Context):
        self.context = context
        self.by_topic: dict[str, object] = {}
        self.lock = threading.Lock()  # the logging thread against the server's on_subscribe
        self.latched: dict[str, tuple[object, int]] = {}  # topic -> (last message, its log time)
        self.held: dict[str, list[tuple[object, int]]] = {}
        self.first: dict[str, float] = {}  # when each channel logged its first message (monotonic s)

    def channel(self, topic: str, message):
        channel = self.by_topic.get(topic)
        if channel is None:
            with self.lock:
                channel = self.by_topic[topic] = self._make(topic, message)
                self.held[topic] = []
        return channel

    def prepare(self, topics) -> None:
        """Advertise (topic, message or type) pairs now, before any sample: a client that connects
        before the run subscribes to them before their first message."""
        for topic, message in topics:
            self.channel(topic, message)

    def log(self, topic: str, message, t_ns: int) -> None:
        channel = self.channel(topic, message)
        data = json.dumps(message).encode() if isinstance(message, dict) else message  # bytes or an SDK message
        with self.lock:
            channel.log(data, log_time=t_ns)
            if topic.endswith(LATCHED):
                self.latched[topic] = (data, t_ns)
            held = self.held.get(topic)
            if held is not None:
                first = self.first.setdefault(topic, time.monotonic())
                if time.monotonic() - first > HOLD_S or len(held) >= HOLD_MAX:
                    del self.held[topic]
                elif not channel.has_sinks():
                    held.append((data, t_ns))

    def on_subscribe(self, client, view) -> None:
        """The server's listener: the held messages of a young channel, then the latched one."""
        with self.lock:
            channel = self.by_topic.get(view.topic)
            if channel is None:
                return
            sent = self.held.get(view.topic, [])
            for data, t in sent:
                channel.log(data, log_time=t, sink_id=client.id)
            latched = self.latched.get(view.topic)
            if latched is not None and not (sent and sent[-1][0] is latched[0]):
                channel.log(latched[0], log_time=latched[1], sink_id=client.id)

    def _make(self, topic: str, message):
        kind = message if isinstance(message, type) else type(message)
        if kind in (bytes, dict):
            schema = FORCE_SCHEMA if kind is dict else schema_for_key(topic)
            return foxglove.Channel(topic, schema=schema or {"type": "object"}, context=self.context)
        return getattr(foxglove.channels, kind.__name__ + "Channel")(topic, context=self.context)


class Listener:
    """The SDK's ServerListener: every callback it makes (a missing one is logged as an error per
    call), subscribing through `Channels.on_subscribe`."""

    def __init__(self, channels: Channels):
        self.channels = channels

    def on_subscribe(self, client, channel) -> None:
        self.channels.on_subscribe(client, channel)

    def on_unsubscribe(self, client, channel) -> None:
        pass


# the MAVLink kinds a vessel sends besides ours: the autopilot's ground-station stream, the plant's sensors
STREAMED = tuple(n.lower() for n in DEFAULT_RATES_HZ if n not in ("HEARTBEAT", "NAMED_VALUE_FLOAT"))
SENSED = ("hil_gps", "hil_sensor")


def vessel_topics(prefix: str, sysid: int, scene: Scene, bridge: str = "main") -> list[tuple[str, type]]:
    """The channels a vessel of a run has: its keys of our kinds and of the MAVLink kinds it
    streams (a run without the stream leaves those empty), its manifest, the bridge's stats and
    its Foxglove channels. Made before any client connects, none of them meets foxglove-sdk
    0.30's race in which a subscribe right after an advertisement is answered "Unknown channel
    ID" (measured: 1 to 5 of 200 channels made 5-50 ms apart with a client connected; 95 of 300
    made back to back); a key of another kind gets its channel at its first sample."""
    base = f"{prefix}/{sysid}"
    sensed = SENSED if scene.scenario is not None and scene.scenario.sensing else ()
    kinds = [*(k for k in KIND_FIELDS if k != "tracking"), *(f"tracking/{n}" for n in TRACKING_VALUES), "manifest",
             *STREAMED, *sensed]
    return [*((f"{base}/{k}", bytes) for k in kinds), (f"{prefix_keys(prefix).bridge}/{bridge}/stats", bytes),
            *scene.topics("/" + base)]


class View:
    """One sample in: its own channel and its scene's channels out."""

    def __init__(self, channels: Channels, scene: Scene, clock: SampleClock):
        self.channels = channels
        self.scene = scene
        self.clock = clock
        self.now_ns = 0

    def show(self, key: str, payload: bytes, t_recv_ns: int, t_ns: int | None = None) -> None:
        try:
            sample = json.loads(payload)
        except ValueError:
            return
        t = self.clock(key, sample, t_recv_ns) if t_ns is None else t_ns
        self.now_ns = max(self.now_ns, t)
        self.channels.log(key, payload, t)
        for topic, message in self.scene.messages(key, sample, t):
            self.channels.log(topic, message, t)


# -- live ----------------------------------------------------------------------------------
def live(args, server, view: View, stopping: threading.Event) -> int:
    inbox: queue.SimpleQueue = queue.SimpleQueue()

    def arrived(s: zenoh.Sample) -> None:  # zenoh's thread: queue and return
        inbox.put((str(s.key_expr), s.payload.to_bytes(), time.time_ns()))

    keys = prefix_keys(args.key_prefix)
    session = open_session(args)
    try:
        subs = [session.declare_subscriber(f"{k}/**", arrived) for k in (keys.samples, keys.bridge)]
        token = session.liveliness().declare_token(f"{keys.samples}-view/{server.port}")
        # and as a subscriber that must see seq 0: msv-bridge --await-loggers counts it (after its subscribers)
        subscriber = session.liveliness().declare_token(f"{keys.log}/view-{server.port}")
        announce(server, args.host)
        next_time = time.monotonic()
        while not stopping.is_set():
            try:
                view.show(*inbox.get(timeout=TIME_PERIOD_S))
            except queue.Empty:
                pass
            if time.monotonic() >= next_time:
                server.broadcast_time(view.now_ns)
                next_time = time.monotonic() + TIME_PERIOD_S
        subscriber.undeclare()
        token.undeclare()
        for s in subs:
            s.undeclare()
    finally:
        session.close()
    return 0


# -- replay --------------------------------------------------------------------------------
def recorded(path: Path, clock: SampleClock) -> list[tuple[int, str, bytes]]:
    """(timeline ns, key, JSON payload) of a recorded run's samples, in timeline order: an MCAP's
    JSON channels of zenoh keys on their log_time, or a JSON Lines log on `clock`."""
    out = []
    if path.suffix == ".jsonl":
        for r in read_jsonl(path):
            if "sample" in r:
                out.append((clock(r["key"], r["sample"], int(r["t_recv"] * 1e9)), r["key"],
                            json.dumps(r["sample"]).encode()))
    else:
        with open(path, "rb") as f:  # streaming: a file cut off by a kill reads up to its last whole record
            try:
                for _, channel, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                    if channel.message_encoding == "json" and not channel.topic.startswith("/"):
                        out.append((m.log_time, channel.topic, m.data))
            except (McapError, EOFError):
                pass
    out.sort(key=lambda r: r[0])
    return out


class Player(Listener):
    """Plays `records` through `view` at `speed` x the timeline; Foxglove's playback bar drives it
    through `on_playback_control_request` (the SDK's ServerListener)."""

    def __init__(self, records: list, view: View, speed: float, paused: bool):
        super().__init__(view.channels)
        self.records = records
        self.times = [r[0] for r in records]
        self.view = view
        self.speed = speed
        self.playing = not paused
        self.index = 0
        self.server = None
        self.changed = threading.Condition()
        self.anchor = (time.monotonic(), self.times[0] if records else 0)  # (wall, timeline) at the last change

    @property
    def current(self) -> int:
        if self.index < len(self.times):
            return self.times[self.index]
        return self.times[-1] if self.times else 0

    def on_playback_control_request(self, request) -> PlaybackState:
        with self.changed:
            did_seek = request.seek_time is not None
            if did_seek:
                self.index = bisect.bisect_left(self.times, request.seek_time)
                self.view.scene.reset()
            self.playing = request.playback_command == PlaybackCommand.Play
            if request.playback_speed > 0:
                self.speed = request.playback_speed
            self.anchor = (time.monotonic(), request.seek_time if did_seek else self.current)
            self.changed.notify_all()
            return self.state(did_seek, request.request_id)

    def state(self, did_seek: bool = False, request_id: str | None = None) -> PlaybackState:
        status = PlaybackStatus.Ended if self.index >= len(self.records) else \
            PlaybackStatus.Playing if self.playing else PlaybackStatus.Paused
        return PlaybackState(status=status, current_time=self.current, playback_speed=self.speed,
                             did_seek=did_seek, request_id=request_id)

    def run(self, stopping: threading.Event) -> None:
        while not stopping.is_set():
            with self.changed:
                if not self.playing or self.index >= len(self.records):
                    self.changed.wait(TIME_PERIOD_S)
                    continue
                t, key, payload = self.records[self.index]
                wall0, t0 = self.anchor
                due = wall0 + (t - t0) * 1e-9 / self.speed if self.speed > 0 else 0.0
                wait = due - time.monotonic()
                if wait > 0:
                    self.changed.wait(min(wait, TIME_PERIOD_S))
                    continue
                self.view.show(key, payload, t, t)
                self.index += 1
                ended = self.index >= len(self.records)
            if ended or self.index % 50 == 0:
                self.server.broadcast_time(t)
            if ended:
                self.server.broadcast_playback_state(self.state())
                print("ENDED", flush=True)


def advertise(records: list, view: View) -> None:
    """Make every channel the replay will use before it starts, so that a client paused at the
    start sees them all (a throwaway scene finds the Foxglove ones)."""
    scene = Scene(view.scene.scenario, view.scene.origin)
    for t, key, payload in records:
        view.channels.channel(key, payload)
        for topic, message in scene.messages(key, json.loads(payload), t):
            view.channels.channel(topic, message)


def replay(args, view: View, stopping: threading.Event) -> int:
    records = recorded(Path(args.replay), view.clock)
    if not records:
        raise ConfigError(args.replay, "--replay", "no telemetry samples in it")
    advertise(records, view)
    player = Player(records, view, args.speed, args.paused)
    # at --speed 0 each client's backlog holds the whole replay: a slow client falls behind, it loses nothing
    backlog = len(records) * 4 if args.speed == 0 else None
    server = start(args, view.channels.context, listener=player, time_range=(records[0][0], records[-1][0]),
                   backlog=backlog)
    player.server = server
    try:
        announce(server, args.host)
        print(f"REPLAY {len(records)} samples, {(records[-1][0] - records[0][0]) * 1e-9:.3f} s of timeline",
              flush=True)
        player.run(stopping)
    finally:
        server.stop()
    return 0


# -- the server ----------------------------------------------------------------------------
def start(args, context: foxglove.Context, listener, time_range=None, backlog: int | None = None):
    return foxglove.start_server(name="msv-hil", host=args.host, port=args.port, context=context,
                                 capabilities=[Capability.Time], server_listener=listener,
                                 playback_time_range=time_range, message_backlog_size=backlog or LIVE_BACKLOG)


def announce(server, host: str) -> None:
    print(f"VIEW ws://{host}:{server.port}", flush=True)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msv-hil view", description="Foxglove WebSocket view of a run, live or recorded")
    p.add_argument("--replay", metavar="FILE", help="serve a recorded telemetry.mcap or telemetry.jsonl instead")
    p.add_argument("--speed", type=float, default=1.0, help="replay: timeline seconds per second (0: at once)")
    p.add_argument("--paused", action="store_true", help="replay: start paused (play, step and seek from Foxglove)")
    p.add_argument("--time", choices=("sim", "wall"), default="sim",
                   help="live and JSON Lines: timeline on simulated time (default) or receive time")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default loopback only)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (0: a free one; default 8765)")
    p.add_argument("--scenario", default="paper", help="the run's scenario: reference path and actuator bounds")
    p.add_argument("--system-ids", type=system_ids, metavar="IDS",
                   help="live: the run's vessels (e.g. 1-3): their channels are advertised before the first sample")
    add_options(p)
    return p


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()  # as msv-hil run --view's child
    return serve(parser().parse_args(argv))


def serve(args: argparse.Namespace) -> int:
    """Serve live or `--replay` until SIGTERM or SIGINT; 2 on bad input (option, file, port)."""
    try:
        if args.speed < 0 or not 0 <= args.port <= 65535:
            raise ConfigError("command line", "--speed/--port", "speed must be >= 0, port 0..65535")
        if not (args.replay or args.connect or args.listen or args.zenoh_config or os.environ.get(CONFIG_ENV)):
            raise ConfigError("command line", "--connect", "give the bridge's endpoint (msv-hil run prints it; "
                              "DIR/telemetry/join.json), or --replay FILE")
        scenario = scenarios.load(args.scenario)
        # a replay thins on the timeline as msv-log does (the file's rates); live, on this process's clock
        scene = Scene(scenario, every=FOXGLOVE_EVERY_S) if args.replay else Scene(scenario, every_wall=POSE_PERIOD_S)
        view = View(Channels(foxglove.Context()), scene, SampleClock(args.time == "sim"))
        stopping = event_on_signals()
        if args.replay:
            return replay(args, view, stopping)
        for sysid in sorted(args.system_ids or ()):
            view.channels.prepare(vessel_topics(args.key_prefix, sysid, scene))
        server = start(args, view.channels.context, Listener(view.channels))
        try:
            return live(args, server, view, stopping)
        finally:
            server.stop()
    except (ConfigError, OSError, RuntimeError) as exc:
        print(f"msv-hil view: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
