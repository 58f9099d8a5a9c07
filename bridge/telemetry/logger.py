"""`msv-log`: record selected zenoh keys to JSON Lines and MCAP, losing at most the last second.

The subscriber's callback only queues each sample (the zenoh thread never waits on the
disk); the main thread writes it to `DIR/telemetry.jsonl` (one JSON object a line) and
`DIR/telemetry.mcap` (one channel per key, JSON messages, each channel with its kind's
JSON Schema from `bridge.telemetry.schemas`, and beside them the Foxglove channels of
`bridge.telemetry.scene`; chunked (zstd) with message and chunk indexes and a summary, each
flush closing the chunk in progress, so every message is on disk once flushed; a
`msv-hil run` metadata record (`--meta`, the project's version, the logger's command line)
and the scenario file as an attachment; with `--ros2` a ROS 2 bag beside them,
`bridge.telemetry.rosbag`) and flushes both at least every `FLUSH_S`. `--log-time sim`
puts the MCAP's `log_time` on simulated time (lockstep runs), `publish_time` staying the bridge's wall
clock. It keeps each vessel's final manifest (`<p>/<id>/manifest`) and answers gets for
it while it runs, and writes them to `DIR/manifest.json`. Killed
with SIGKILL, both files hold everything but the last flush interval (`read_jsonl` and
`read_mcap` read such files). On SIGTERM or SIGINT it finishes the MCAP file (summary
and footer), prints a summary (samples per key, sequence gaps, and what the bridge says
it published) and writes it to `DIR/telemetry-summary.json`. A write that fails (disk
full, folder removed) ends the files there, once said on stderr; the samples after it are
still tallied and counted as `unwritten`, and the summary says `error`.
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import shlex
import sys
import time
from collections import Counter
from importlib import metadata
from pathlib import Path

import zenoh
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

from bridge import scenario as scenarios
from bridge.config import ConfigError
from bridge.stopping import die_with_launcher, event_on_signals, leaving, peak_rss_kib
from bridge.telemetry.scene import FORCE_SCHEMA, SampleClock, Scene
from bridge.telemetry.schemas import encoded, schema_for_key
from bridge.telemetry.session import add_options, open_session, prefix_keys

FLUSH_S = 0.5
CHUNK_BYTES = 1 << 20  # a chunk is closed at this size or at a flush, whichever comes first
RUN_METADATA = "msv-hil run"  # the MCAP metadata record's name
ROSBAG_DIR = "rosbag2"  # --ros2: the ROS 2 bag's folder in DIR (bridge.telemetry.rosbag)
FOXGLOVE_EVERY_S = 0.05  # pose, fix and tf in the MCAP: one per this many simulated seconds
_ANY_JSON = json.dumps({"type": "object", "description": "JSON without a schema of ours"}).encode()


def default_keys(prefix: str) -> tuple[str, str]:
    keys = prefix_keys(prefix)
    return f"{keys.samples}/**", f"{keys.bridge}/**"



def _line(key: str, t_recv_ns: int, encoding: str, payload: bytes, sample) -> str:
    """One JSON Lines record. A one-line UTF-8 JSON payload goes in as received (it was
    just parsed, so it is valid): encoding it again would cost as much as the parse."""
    head = '{"key": %s, "t_recv": %r, "encoding": %s, ' % (json.dumps(key), t_recv_ns * 1e-9, json.dumps(encoding))
    if sample is not None and b"\n" not in payload:
        try:
            return head + '"sample": ' + payload.decode("utf-8") + "}\n"
        except UnicodeDecodeError:
            pass
    rest = {"sample": sample} if sample is not None else {"payload_hex": payload.hex()}
    return head + json.dumps(rest)[1:] + "\n"

class KeyTally:
    """Samples, sequence gaps and out-of-order numbers of one key."""

    def __init__(self):
        self.samples = 0
        self.first_seq = self.last_seq = None
        self.gaps = 0  # sequence numbers missing between samples received
        self.out_of_order = 0

    def add(self, seq: int | None) -> None:
        self.samples += 1
        if seq is None:
            return
        if self.last_seq is None:
            self.first_seq = seq
        elif seq > self.last_seq + 1:
            self.gaps += seq - self.last_seq - 1
        elif seq <= self.last_seq:
            self.out_of_order += 1
            return
        self.last_seq = seq

    def as_dict(self) -> dict:
        return {"samples": self.samples, "first_seq": self.first_seq, "last_seq": self.last_seq,
                "gaps": self.gaps, "out_of_order": self.out_of_order}


class TelemetryLog:
    """The two files and the tallies; `write` one sample, `flush`, `close`."""

    def __init__(self, out: Path, sim_time: bool = False, scene: Scene | None = None,
                 run: dict[str, str] | None = None, scenario_file: str | None = None, ros2: bool = False):
        out.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.log_time = SampleClock(sim_time)
        self.scene = scene or Scene(every=FOXGLOVE_EVERY_S)
        self.jsonl = open(out / "telemetry.jsonl", "w", encoding="utf-8")
        self.mcap_file = open(out / "telemetry.mcap", "wb")
        self.mcap = Writer(self.mcap_file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self.mcap.start(profile="", library="msv-log")
        self.mcap.add_metadata(RUN_METADATA, run_metadata(run or {}, scenario_file))
        if scenario_file and Path(scenario_file).is_file():
            data = Path(scenario_file).read_bytes()
            now = time.time_ns()
            self.mcap.add_attachment(now, now, Path(scenario_file).name, "application/toml", data)
        self.rosbag = None
        if ros2:  # imported only when asked: rosbags and its ROS 2 type store cost msv-log's start-up
            from bridge.telemetry.rosbag import Ros2Bag
            self.rosbag = Ros2Bag(out / ROSBAG_DIR, self.scene.origin)
        self.schemas: dict[str, int] = {}  # schema name -> id
        self.channels: dict[str, int] = {}
        self.keys: dict[str, KeyTally] = {}
        self.bridges: dict[str, dict] = {}  # bridge stats key -> last stats sample
        self.manifests: dict[str, dict] = {}  # manifest key -> the final manifest
        self.undecodable: Counter[str] = Counter()
        self.undrawn: Counter[str] = Counter()  # JSON samples without their kind's fields: no Foxglove message
        self.error: str | None = None  # the first failed write: the files end there
        self.unwritten = 0

    def _fail(self, exc: OSError) -> None:
        if self.error is None:
            self.error = f"{self.out}: {exc.strerror or exc}"
            print(f"msv-log: {self.error}: the log ends here, the run goes on", file=sys.stderr, flush=True)

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self.schemas.get(name)
        if sid is None:
            sid = self.schemas[name] = self.mcap.register_schema(name, encoding, data)
        return sid

    def _channel(self, topic: str, encoding: str, schema_id: int) -> int:
        channel = self.channels.get(topic)
        if channel is None:
            channel = self.channels[topic] = self.mcap.register_channel(topic, encoding, schema_id)
        return channel

    def _json_channel(self, topic: str, schema: dict | None) -> int:
        sid = self._schema(schema["title"], "jsonschema", encoded(schema)) if schema else \
            self._schema("msv.unknown", "jsonschema", _ANY_JSON)
        return self._channel(topic, "json", sid)

    def write(self, key: str, encoding: str, payload: bytes, t_recv_ns: int) -> dict | None:
        """Record one sample; returns its decoded JSON (None if it is not JSON)."""
        sample = None
        if encoding.startswith("application/json"):
            try:
                sample = json.loads(payload)
            except ValueError:
                self.undecodable[key] += 1
        seq = sample.get("seq") if isinstance(sample, dict) else None
        tally = self.keys.get(key)
        if tally is None:
            tally = self.keys[key] = KeyTally()
        tally.add(seq if isinstance(seq, int) else None)
        if self.error is None:
            try:
                self._record(key, encoding, payload, t_recv_ns, sample, seq)
            except OSError as exc:
                self._fail(exc)
        if self.error is not None:
            self.unwritten += 1
        if isinstance(sample, dict):
            if key.endswith("/stats") and "-bridge/" in key:
                self.bridges[key] = sample
            elif key.endswith("/manifest") and sample.get("final"):
                self.manifests[key] = sample
        return sample

    def _record(self, key: str, encoding: str, payload: bytes, t_recv_ns: int, sample, seq) -> None:
        self.jsonl.write(_line(key, t_recv_ns, encoding, payload, sample))
        if key not in self.channels:
            if sample is None:
                self._channel(key, "mavlink", 0)
            else:
                self._json_channel(key, schema_for_key(key))
        t_pub = sample.get("t_wall") if isinstance(sample, dict) else None
        t_pub = int(t_pub * 1e9) if isinstance(t_pub, (int, float)) else t_recv_ns
        t_log = self.log_time(key, sample, t_recv_ns)
        self.mcap.add_message(self.channels[key], log_time=t_log, publish_time=t_pub,
                              data=payload, sequence=seq if isinstance(seq, int) else 0)
        if isinstance(sample, dict):
            try:
                scene = self.scene.messages(key, sample, t_log)
                if self.rosbag is not None:
                    self.rosbag.sample(key, sample, t_log)
                    for topic, message in scene:
                        if isinstance(message, dict):  # the force record of a set-point
                            self.rosbag.force(topic[1:].removesuffix("/force"), message, t_log)
            except (KeyError, TypeError, ValueError):  # not the fields of its kind: kept as JSON, not drawn
                self.undrawn[key] += 1
                return
            for topic, message in scene:
                self._foxglove(topic, message, t_log, t_pub)

    def _foxglove(self, topic: str, message, t_log: int, t_pub: int) -> None:
        if isinstance(message, dict):
            channel, data = self._json_channel(topic, FORCE_SCHEMA), json.dumps(message).encode()
        else:
            if topic not in self.channels:
                schema = message.get_schema()
                self._channel(topic, "protobuf", self._schema(schema.name, schema.encoding, schema.data))
            channel, data = self.channels[topic], message.encode()
        self.mcap.add_message(channel, log_time=t_log, publish_time=t_pub, data=data)

    def flush(self) -> None:
        if self.error is not None:
            return
        try:
            self.jsonl.flush()
            self.mcap.flush()  # closes the chunk in progress: on disk, indexed
        except OSError as exc:
            self._fail(exc)

    def summary(self) -> dict:
        keys = {k: t.as_dict() for k, t in sorted(self.keys.items())}
        published = Counter()
        for stats in self.bridges.values():
            published.update(stats.get("published", {}))
        for k, t in keys.items():
            if k in published:
                t["bridge_published"] = published[k]
                t["missing"] = published[k] - t["samples"]
        return {"keys": keys, "samples": sum(t.samples for t in self.keys.values()),
                "gaps": sum(t.gaps for t in self.keys.values()),
                "bridges": {k: {"final": s.get("final"), "dropped": s.get("dropped"),
                                "peak_rss_kib": s.get("peak_rss_kib")} for k, s in self.bridges.items()},
                "peak_rss_kib": peak_rss_kib(),
                "undecodable": dict(self.undecodable), "undrawn": dict(self.undrawn), "manifests": sorted(self.manifests),
                **({"error": self.error, "unwritten": self.unwritten} if self.error else {}),
                "files": [str(self.out / "telemetry.jsonl"), str(self.out / "telemetry.mcap")]}

    def close(self) -> dict:
        """Finish the files and write the summary (what can be written of them); the summary."""
        try:
            if self.error is None:
                self.mcap.finish()
                if self.rosbag is not None:
                    self.rosbag.close()
        except OSError as exc:
            self._fail(exc)
        for fh in (self.mcap_file, self.jsonl):
            try:
                fh.close()
            except OSError as exc:
                self._fail(exc)
        s = self.summary()
        try:
            (self.out / "telemetry-summary.json").write_text(json.dumps(s, indent=2))
            (self.out / "manifest.json").write_text(json.dumps(self.manifests, indent=2))
        except OSError as exc:
            self._fail(exc)
            s = self.summary()
        return s

    def answer(self, query: zenoh.Query) -> None:
        """A get on manifests: the final ones seen (the bridge that made them may be gone)."""
        for key, manifest in list(self.manifests.items()):
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, json.dumps(manifest), encoding=zenoh.Encoding.APPLICATION_JSON)
        query.drop()


def project_version() -> str:
    try:
        return metadata.version("msv-hil")
    except metadata.PackageNotFoundError:
        return "unknown"


def run_metadata(run: dict[str, str], scenario_file: str | None) -> dict[str, str]:
    """The MCAP's run record: what the launcher says (`--meta`: scenario, controller, seeds,
    clock, vessels, its command line), the project's version, and this logger's command line."""
    return {"version": project_version(), **({"scenario_file": Path(scenario_file).name} if scenario_file else {}),
            **run, "logger_command": shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])}


def meta_item(text: str) -> tuple[str, str]:
    """argparse type of --meta: KEY=VALUE."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=VALUE")
    return key, value


def read_jsonl(path: str | Path) -> list[dict]:
    """The records of a JSON Lines log, without a last line cut off by a kill."""
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            break
    return out


def read_mcap(path: str | Path) -> list[tuple[str, int, bytes]]:
    """(topic, sequence, data) of every message of an MCAP log, finished or cut off by a kill
    (the `mcap` reader, streaming, up to the last whole record)."""
    out = []
    with open(path, "rb") as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                out.append((channel.topic, message.sequence, message.data))
        except (McapError, EOFError):
            pass
    return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msv-log", description="record zenoh telemetry to JSON Lines and MCAP")
    p.add_argument("--key", action="append", metavar="KEYEXPR",
                   help=f"key expression to record (repeatable; default {' and '.join(default_keys('<prefix>'))})")
    p.add_argument("--log-time", choices=("wall", "sim"), default="wall",
                   help="MCAP log_time: receive time (wall) or the samples' simulated time (sim, for lockstep runs)")
    p.add_argument("--scenario", help="the run's scenario: adds the reference path and the force channels")
    p.add_argument("--out", required=True, help="directory for telemetry.jsonl, telemetry.mcap, telemetry-summary.json")
    p.add_argument("--ros2", action="store_true",
                   help=f"also write a ROS 2 bag (rosbag2, MCAP, CDR, standard messages) to DIR/{ROSBAG_DIR}")
    p.add_argument("--meta", action="append", type=meta_item, default=[], metavar="KEY=VALUE",
                   help="a field of the MCAP's 'msv-hil run' metadata record (repeatable; msv-hil run gives "
                        "scenario, controller, seeds, clock, vessels and its command line)")
    p.add_argument("--name", default=str(os.getpid()), help="this logger's name in its liveliness token <prefix>-log/<name>")
    add_options(p)
    return p


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()
    args = parser().parse_args(argv)
    try:
        keys = [zenoh.KeyExpr(k) for k in (args.key or default_keys(args.key_prefix))]
        scene = Scene(scenarios.load(args.scenario) if args.scenario else None, every=FOXGLOVE_EVERY_S)
        session = open_session(args)
    except (zenoh.ZError, ConfigError) as exc:
        print(f"msv-log: {exc}", file=sys.stderr)
        return 2
    stopping = event_on_signals()
    inbox: queue.SimpleQueue = queue.SimpleQueue()

    def arrived(s: zenoh.Sample) -> None:  # zenoh's thread: queue and return
        inbox.put((str(s.key_expr), str(s.encoding), s.payload.to_bytes(), time.time_ns()))

    try:
        log = TelemetryLog(Path(args.out), args.log_time == "sim", scene, dict(args.meta),
                           scene.scenario.file if scene.scenario else None, args.ros2)
        subs = [session.declare_subscriber(k, arrived) for k in keys]
        manifests = session.declare_queryable(f"{args.key_prefix}/*/manifest", log.answer)
        token = session.liveliness().declare_token(f"{prefix_keys(args.key_prefix).log}/{args.name}")
        print("READY", flush=True)
        next_flush = time.monotonic() + FLUSH_S
        while True:
            try:
                item = inbox.get(timeout=FLUSH_S)
            except queue.Empty:
                item = None
            if item is not None:
                sample = log.write(*item)
                if item[0].endswith("/stats") and isinstance(sample, dict) and sample.get("final"):
                    print(f"BRIDGE FINAL {item[0]}", flush=True)
            now = time.monotonic()
            if now >= next_flush:
                log.flush()
                next_flush = now + FLUSH_S
            if stopping.is_set():
                break
        token.undeclare()
        manifests.undeclare()
        for s in subs:
            s.undeclare()
        while not inbox.empty():
            log.write(*inbox.get())
        summary = log.close()
        print("SUMMARY " + json.dumps(summary), flush=True)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(leaving(main()))
