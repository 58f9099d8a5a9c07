"""Telemetry people can open (issue 15), tested as an outsider would from docs/telemetry.md:
`msv-hil run` joined through `--zenoh-listen` by a zenoh peer of the test and watched live
through `--view` by a Foxglove WebSocket client (bridge/benchmarks/ws_client.py); a lockstep run
under a user's ZENOH_CONFIG whose MCAP is on simulated time, every JSON message valid
against its channel's schema and every Foxglove channel decoded with the SDK's own schemas;
its replay through `msv-hil view --replay` with a seek; two rigs with different key
prefixes on one network; a slow subscriber that finds what it missed in the manifest.
Every wait is for a line, a sample or a message, never a sleep."""
from __future__ import annotations

import base64
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import pytest
import zenoh
from foxglove.messages import LocationFix, Timestamp
from mcap.reader import make_reader

from autopilot.geodesy import DEFAULT_ORIGIN, to_global
from bridge.benchmarks.ws_client import FoxgloveClient
from bridge.benchmarks.zenoh import send_paced
from bridge.link.transport import Tap, free_tcp_ports
from bridge.link.wire import AUTOPILOT_COMPONENT, PLANT_COMPONENT, Codec, mavlink
from bridge.telemetry.follow import Follower
from bridge.telemetry.logger import read_jsonl
from bridge.telemetry.session import config, loopback
from tests.foxglove_json import decoder
from tests.foxglove_json import validate as validate_foxglove
from tests.procs import Procs
from tests.test_telemetry import start_bridge, summary_of

TIMED = ("attitude", "local_position_ned", "global_position_int", "actuator_control_target", "home_position")


_validators: dict[bytes, jsonschema.Draft202012Validator] = {}


def validate(sample: dict, schema: bytes | str) -> None:
    """Validate against a channel's JSON Schema (compiled once per schema)."""
    v = _validators.get(schema)
    if v is None:
        v = _validators[schema] = jsonschema.Draft202012Validator(json.loads(schema))
    v.validate(sample)


def run_cli(*args: str, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bridge.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


# -- a real-time run, joined by a zenoh peer and watched by a Foxglove client ---------------------
@pytest.fixture(scope="module")
def watched_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("watched")
    (extra,) = free_tcp_ports(1)
    outside = loopback(extra)  # a second endpoint, named by the user
    got: list[dict] = []
    arrived = threading.Condition()

    def state(s: zenoh.Sample) -> None:
        with arrived:
            got.append({**json.loads(s.payload.to_bytes()), "t_here": time.time()})
            arrived.notify_all()

    with Procs() as procs:
        run = procs.start("bridge.cli", "run", "paper", "--duration", "10", "--settle-time", "1", "--clock", "realtime",
                          "--no-gcs", "--compare", "none", "--key-prefix", "rig", "--zenoh-listen", outside, "--view",
                          "--out", str(out))
        line = run.wait_for("live view ws://", timeout=90)
        client = FoxgloveClient(line.rsplit(" ", 1)[1])
        with zenoh.open(config(connect=[outside])) as peer:
            sub = peer.declare_subscriber("rig/1/state", state)
            try:
                assert client.wait(lambda c: len(c.of("/rig/1/fix")) >= 20 and len(c.of("rig/1/state")) >= 100, 60), \
                    (client.error, len(c_fix := client.of("/rig/1/fix")), len(client.of("rig/1/state")),
                     len(client.messages), sorted(client.subscribed.values()), len(c_fix))
                with arrived:
                    assert arrived.wait_for(lambda: len(got) >= 100, 60)
            finally:
                sub.undeclare()
                client.close()
        assert run.p.wait(120) == 0, run.output()[-20:]
    return {"out": out, "outside": outside, "peer": list(got), "client": client, "join_line": line}


def test_outside_peer_joins_through_zenoh_listen_and_measures_latency_from_the_plant(watched_run):
    join = json.loads((watched_run["out"] / "telemetry" / "join.json").read_text())
    assert watched_run["outside"] in join["endpoints"] and join["key_prefix"] == "rig"
    assert watched_run["outside"] in watched_run["join_line"]
    samples = watched_run["peer"]
    seqs = [s["seq"] for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # in order, none missing while joined
    for s in samples:
        assert s["t_plant_wall"] <= s["t_wall"] <= s["t_here"]  # sensor -> bridge -> subscriber
        assert s["t_sim"] == pytest.approx(s["seq"] * 0.01, abs=1e-9)


def test_live_view_serves_every_channel_with_its_schema(watched_run):
    client = watched_run["client"]
    assert client.subprotocol == "foxglove.sdk.v1" and "time" in client.server_info["capabilities"]
    channels = {ch["topic"]: ch for ch in client.channels.values()}
    for topic in ("rig/1/state", "rig/1/setpoint", "/rig/1/fix", "/rig/1/pose", "/rig/1/tf", "/rig/1/tf_static",
                  "/rig/1/track", "/rig/1/reference", "/rig/1/force"):
        assert topic in channels, sorted(channels)
    for topic, t, payload, _ in client.messages:
        ch = channels[topic]
        if ch["encoding"] == "json":
            validate(json.loads(payload), ch["schema"])
    state = {round(json.loads(p)["t_sim"] * 1e9): json.loads(p) for _, p in client.of("rig/1/state")}
    fix = decoder("foxglove.LocationFix", base64.b64decode(channels["/rig/1/fix"]["schema"]))
    for t, payload in client.of("/rig/1/fix"):
        m = fix.FromString(payload)
        assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == t  # on simulated time
        if t in state:
            assert (m.latitude, m.longitude) == pytest.approx(to_global(state[t]["x"], state[t]["y"], DEFAULT_ORIGIN))
        again = LocationFix(timestamp=Timestamp(sec=m.timestamp.seconds, nsec=m.timestamp.nanos), frame_id=m.frame_id,
                            latitude=m.latitude, longitude=m.longitude, heading=m.heading,
                            position_covariance=list(m.position_covariance))
        assert again.encode() == payload  # the SDK's own type, built from what was decoded, is the same bytes
    # connected once msv-hil run said where (its channels advertised up front): from seq 0 on, none missing
    assert [json.loads(p)["seq"] for _, p in client.of("rig/1/state")] == list(range(len(client.of("rig/1/state"))))
    force = [json.loads(p) for _, p in client.of("/rig/1/force")]
    assert force and all(f["tau_u_min"] < f["tau_u"] < f["tau_u_max"] for f in force)


# -- a lockstep run under a user's ZENOH_CONFIG; its MCAP; its replay -----------------------------
@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("lockstep")
    (port,) = free_tcp_ports(1)
    cfg = out / "zenoh.json5"
    cfg.write_text('{ mode: "peer", listen: { endpoints: ["%s"] }, scouting: { multicast: { enabled: false } } }'
                   % loopback(port))
    r = run_cli("run", "paper", "--duration", "5", "--settle-time", "1", "--compare", "none", "--ros2",
                "--out", str(out), env=dict(os.environ, ZENOH_CONFIG=str(cfg)))
    assert r.returncode == 0, r.stderr[-3000:]
    return {"out": out, "endpoint": loopback(port), "stderr": r.stderr}


def mcap_messages(path: Path):
    with open(path, "rb") as f:
        return [(schema, channel, message) for schema, channel, message in make_reader(f).iter_messages()]


def test_user_zenoh_config_reaches_the_bridge_and_not_the_logger(lockstep_run):
    join = json.loads((lockstep_run["out"] / "telemetry" / "join.json").read_text())
    assert lockstep_run["endpoint"] in join["endpoints"] and join["zenoh_config"].endswith("zenoh.json5")
    summary = json.loads((lockstep_run["out"] / "telemetry" / "telemetry-summary.json").read_text())
    assert summary["keys"]["msv/1/state"]["samples"] == 500 and summary["gaps"] == 0


def test_mcap_is_on_simulated_time_and_every_message_fits_its_schema(lockstep_run):
    messages = mcap_messages(lockstep_run["out"] / "telemetry" / "telemetry.mcap")
    decoders, seen = {}, set()
    for schema, channel, m in messages:
        seen.add(channel.topic)
        if channel.message_encoding == "json":
            sample = json.loads(m.data)
            validate(sample, schema.data)
            if isinstance(sample.get("t_sim"), float):
                assert m.log_time == round(sample["t_sim"] * 1e9), channel.topic
            if "t_wall" in sample:
                assert m.publish_time == int(sample["t_wall"] * 1e9)
            if channel.topic.split("/")[-1] in TIMED:
                assert sample["t_sim"] is not None, channel.topic
        else:
            assert channel.message_encoding == "protobuf"
            cls = decoders.setdefault(schema.name, decoder(schema.name, schema.data))
            decoded = cls.FromString(m.data)
            validate_foxglove(schema.name, schema.data, m.data)  # what Foxglove's JSON schemas require
            stamp = decoded.entities[0].timestamp if schema.name == "foxglove.SceneUpdate" else decoded.timestamp
            assert stamp.seconds * 10**9 + stamp.nanos == m.log_time, channel.topic
    assert {f"msv/1/{k}" for k in TIMED} <= seen
    assert {"/msv/1/fix", "/msv/1/pose", "/msv/1/tf", "/msv/1/tf_static", "/msv/1/track", "/msv/1/reference",
            "/msv/1/force"} <= seen
    assert {"foxglove.LocationFix", "foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.SceneUpdate"} \
        <= set(decoders)
    states = [m for _, c, m in messages if c.topic == "msv/1/state"]
    assert (states[0].log_time, states[-1].log_time) == (0, 4_990_000_000)  # 5 s of simulated time


def test_mcap_of_a_run_is_indexed_and_holds_its_run_record_and_scenario(lockstep_run):
    with open(lockstep_run["out"] / "telemetry" / "telemetry.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        (attachment,) = list(reader.iter_attachments())
    assert summary.chunk_indexes and summary.statistics.message_count > 500
    run = records["msv-hil run"]
    assert (run["scenario"], run["controller"], run["clock"], run["vessels"]) == ("paper", "paper", "lockstep", "1")
    assert "run paper --duration 5" in run["command"] and run["version"] and "--meta" in run["logger_command"]
    assert attachment.name == "paper.toml" and b"[scenario]" in attachment.data


def test_manifest_outlives_the_bridge_in_the_logger_store(lockstep_run):
    manifest = json.loads((lockstep_run["out"] / "telemetry" / "manifest.json").read_text())["msv/1/manifest"]
    summary = json.loads((lockstep_run["out"] / "telemetry" / "telemetry-summary.json").read_text())
    assert manifest["final"] is True
    for key, k in manifest["keys"].items():
        assert (k["published"], k["last_seq"]) == (summary["keys"][key]["samples"], summary["keys"][key]["last_seq"])


def test_replay_serves_the_recorded_run_and_seeks(lockstep_run):
    with Procs() as procs:
        view = procs.start("bridge.telemetry.view", "--replay",
                           str(lockstep_run["out"] / "telemetry" / "telemetry.mcap"), "--port", "0", "--paused")
        client = FoxgloveClient(view.wait_for("VIEW", 60).split()[1])
        try:
            assert client.wait(lambda c: {"msv/1/state", "/msv/1/pose"} <= {ch["topic"] for ch in c.channels.values()}
                               and len(c.subscribed) == len(c.channels), 30)
            assert client.server_info["dataEndTime"] == {"sec": 4, "nsec": 990_000_000}
            assert "playbackControl" in client.server_info["capabilities"]
            client.playback(True, speed=10.0, seek_ns=3_000_000_000)
            assert client.wait(lambda c: len(c.of("msv/1/state")) == 200, 60)  # 3.00 ... 4.99 s
            assert client.other_binary  # the server's playback state, answering the request
        finally:
            client.close()
    states = client.of("msv/1/state")
    assert [t for t, _ in states] == [3_000_000_000 + 10_000_000 * k for k in range(200)]
    assert [json.loads(p)["seq"] for _, p in states] == list(range(300, 500))


def test_ros2_bag_reads_back_with_rosbags_as_the_manifest_and_the_json_log_say(lockstep_run):
    check_ros2_bag(lockstep_run["out"] / "telemetry")


@pytest.mark.soak
def test_ros2_bag_of_a_200_s_lockstep_run_reads_back_with_rosbags(tmp_path):
    r = run_cli("run", "paper", "--duration", "200", "--compare", "none", "--ros2", "--out", str(tmp_path),
                timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    check_ros2_bag(tmp_path / "telemetry")


def check_ros2_bag(tel: Path) -> None:
    """msv-hil run --ros2: a rosbag2 folder (metadata.yaml, MCAP of profile ros2, ros2msg schemas,
    CDR) that `rosbags` reads: every topic with its standard type and the count the manifest
    gives, the values those of the JSON samples, stamped on simulated time."""
    from rosbags.highlevel import AnyReader
    bag = tel / "rosbag2"
    published = {k: v["published"] for k, v in
                 json.loads((tel / "manifest.json").read_text())["msv/1/manifest"]["keys"].items()}
    records = [r for r in read_jsonl(tel / "telemetry.jsonl") if r["key"].startswith("msv/1/")]
    after_attitude = [r["key"] for r in records][[r["key"] for r in records].index("msv/1/attitude"):]
    states = [r["sample"] for r in records if r["key"] == "msv/1/state"]
    forces = [json.loads(m.data) for _, c, m in mcap_messages(tel / "telemetry.mcap") if c.topic == "/msv/1/force"]
    with AnyReader([bag]) as reader:
        found = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        truth = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                 reader.messages(connections=[c for c in reader.connections if c.topic == "/msv/1/odom/truth"])]
        applied = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                   reader.messages(connections=[c for c in reader.connections if c.topic == "/msv/1/applied"])]
    n = published["msv/1/state"]
    assert found == {
        "/msv/1/odom/truth": ("nav_msgs/msg/Odometry", n), "/msv/1/pose": ("geometry_msgs/msg/PoseStamped", n),
        "/msv/1/fix": ("sensor_msgs/msg/NavSatFix", n), "/tf": ("tf2_msgs/msg/TFMessage", n),
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
        "/msv/1/imu": ("sensor_msgs/msg/Imu", published["msv/1/attitude"]),
        "/msv/1/odom/estimate": ("nav_msgs/msg/Odometry", after_attitude.count("msv/1/local_position_ned")),
        "/msv/1/command": ("geometry_msgs/msg/WrenchStamped", published["msv/1/setpoint"]),
        "/msv/1/applied": ("geometry_msgs/msg/WrenchStamped", published["msv/1/setpoint"]),
        "/msv/1/setpoint_event": ("diagnostic_msgs/msg/DiagnosticStatus", published["msv/1/setpoint"]),
        "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray",
                         published["msv/1/heartbeat"] + published.get("msv/1/event", 0)),
    }
    for s, m in zip(states, truth, strict=True):
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == round(s["t_sim"] * 1e9)
        p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        assert (p.x, p.y, math.remainder(2 * math.atan2(q.z, q.w) - s["psi"], math.tau)) \
            == pytest.approx((s["x"], s["y"], 0.0), abs=1e-12)
        assert (tw.linear.x, tw.linear.y, tw.angular.z) == (s["u"], s["v"], s["r"])
    assert [(m.wrench.force.x, m.wrench.torque.z) for m in applied] == [(f["tau_u"], f["tau_r"]) for f in forces]
    with open(bag / "rosbag2.mcap", "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        assert r.get_header().profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    info = (bag / "metadata.yaml").read_text()
    assert "rosbag2_bagfile_information" in info and "durability: transient_local" in info  # /tf_static


def test_bad_zenoh_configuration_exits_2(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    r = run_cli("run", "paper", "--duration", "1", "--settle-time", "0.5", "--compare", "none", "--out", str(tmp_path / "a"),
                env=dict(os.environ, ZENOH_CONFIG=str(bad)), timeout=120)
    assert r.returncode == 2 and "bad.json5" in r.stderr, r.stderr[-2000:]
    r = run_cli("run", "paper", "--duration", "1", "--settle-time", "0.5", "--out", str(tmp_path / "b"), "--key-prefix", "a*b")
    assert r.returncode == 2 and "--key-prefix" in r.stderr
    with socket.create_server(("127.0.0.1", 0)) as busy:
        r = run_cli("view", "--connect", "tcp/127.0.0.1:9", "--port", str(busy.getsockname()[1]), timeout=60)
    assert r.returncode == 2 and "Address already in use" in r.stderr, r.stderr[-2000:]


# -- two rigs on one network; a slow subscriber ---------------------------------------------------
def send_states(port: int, sysid: int, n: int) -> None:
    codec, tap = Codec(sysid, PLANT_COMPONENT), Tap(port, sysid)
    for k in range(n):
        tap.send(codec.odometry(k * 10_000, (0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0)))
    tap.close()


def test_two_rigs_with_different_prefixes_on_one_network_stay_apart():
    a, b = (loopback(p) for p in free_tcp_ports(2))
    with Procs() as procs:
        bridge_a, port_a = start_bridge(procs, a, 1, "--key-prefix", "rigA")
        bridge_b, port_b = start_bridge(procs, b, 1, "--key-prefix", "rigB", "--connect", a)  # one zenoh network
        seen: dict[str, list[str]] = {"**": [], "rigA/**": []}
        done = threading.Condition()

        def on(expr):
            def add(s: zenoh.Sample) -> None:
                with done:
                    seen[expr].append(str(s.key_expr))
                    done.notify_all()
            return add

        with zenoh.open(config(connect=[a])) as s:
            subs = [s.declare_subscriber(e, on(e)) for e in seen]
            tokens = [s.liveliness().declare_token(t) for t in ("rigA-log/test", "rigB-log/test")]
            bridge_a.wait_for("LOGGERS 1")
            bridge_b.wait_for("LOGGERS 1")
            send_states(port_a, 1, 50)
            send_states(port_b, 1, 30)
            with done:
                assert done.wait_for(lambda: seen["**"].count("rigA/1/state") == 50
                                     and seen["**"].count("rigB/1/state") == 30, 30)
            manifests = {str(r.ok.key_expr): json.loads(r.ok.payload.to_bytes()) for r in s.get("*/1/manifest")}
            for x in subs + tokens:
                x.undeclare()
    assert set(seen["rigA/**"]) == {"rigA/1/state"} and len(seen["rigA/**"]) == 50
    assert manifests["rigA/1/manifest"]["keys"] == {"rigA/1/state": {"published": 50, "last_seq": 49}}
    assert manifests["rigB/1/manifest"]["keys"] == {"rigB/1/state": {"published": 30, "last_seq": 29}}
    for b_ in (bridge_a, bridge_b):
        assert summary_of(b_)["published"].keys() <= {"rigA/1/state", "rigB/1/state"}


def test_slow_subscriber_finds_what_it_missed_in_the_final_manifest(tmp_path):
    """A subscriber taking 5 ms a sample behind a bridge that publishes 20000 at once and exits:
    it gets a part; the manifest the logger keeps after the bridge is gone says exactly which."""
    bridge_ep, logger_ep = (loopback(p) for p in free_tcp_ports(2))
    n = 20000
    received: list[int] = []
    lock = threading.Lock()

    def slow(s: zenoh.Sample) -> None:
        time.sleep(0.005)
        with lock:
            received.append(json.loads(s.payload.to_bytes())["seq"])

    with Procs() as procs:
        bridge, port = start_bridge(procs, bridge_ep, 2, "--queue", str(n))  # the bridge itself drops nothing
        logger = procs.start("bridge.telemetry.logger", "--connect", bridge_ep, "--listen", logger_ep,
                             "--out", str(tmp_path), "--name", "keeper")
        logger.wait_for("READY")
        with zenoh.open(config(connect=[bridge_ep, logger_ep])) as s:
            sub = s.declare_subscriber("msv/1/state", slow)
            token = s.liveliness().declare_token("msv-log/slow")
            bridge.wait_for("LOGGERS 2")
            send_states(port, 1, n)
            bridge.stop()
            published = summary_of(bridge)["published"]["msv/1/state"]  # UDP may drop some of a burst
            assert published > n // 2
            logger.wait_for("BRIDGE FINAL")
            (reply,) = [r.ok for r in s.get("msv/*/manifest", timeout=10.0) if r.ok is not None]
            manifest = json.loads(reply.payload.to_bytes())
            token.undeclare()
            sub.undeclare()  # no more samples: what it has is what it got
            with lock:
                got = list(received)
    k = manifest["keys"]["msv/1/state"]
    assert manifest["final"] and (k["published"], k["last_seq"]) == (published, published - 1)
    missed = sorted(set(range(k["published"])) - set(got))
    assert missed and len(got) + len(missed) == published  # it knows what it missed, exactly


def test_slow_follower_takes_what_it_can_and_is_told_exactly_the_rest():
    """The issue's subscriber, 50 ms of work a sample at 200 Hz, through `Follower`: zenoh's thread
    never waits, so a get of the manifest answers in the middle of the run, and at the end what it
    took plus what it was told it missed (head, gaps, tail, from the final manifest it received
    itself) is what the bridge published."""
    (port,) = free_tcp_ports(1)
    endpoint = loopback(port)
    with Procs() as procs:
        bridge, udp = start_bridge(procs, endpoint, 1)
        with zenoh.open(config(connect=[endpoint])) as s:
            follower = Follower(s, "msv/1/**", capacity=64)
            token = s.liveliness().declare_token("msv-log/slow")
            bridge.wait_for("LOGGERS 1")
            sender = threading.Thread(target=send_paced, args=(Tap(udp, 1), Codec(1, PLANT_COMPONENT), 400, 200.0))
            sender.start()
            mid_run = None
            while True:
                batch = follower.take(0.1)
                for key, sample in batch:
                    time.sleep(0.05)  # the slow work
                    if mid_run is None:
                        mid_run = [r.ok for r in s.get("msv/1/manifest", timeout=5.0) if r.ok is not None]
                if not sender.is_alive() and bridge.p.poll() is None:
                    bridge.stop()  # its final manifest
                if not batch and follower.missed():
                    break  # the final manifest is in and nothing is left to take (a loaded host's first
                    # batch could outlast the run: the final manifest came before a second take)
            sender.join()
            m = follower.missed()["msv/1/state"]
            token.undeclare()
            follower.close()
    published = summary_of(bridge)["published"]["msv/1/state"]
    assert mid_run and json.loads(mid_run[0].payload.to_bytes())["final"] is False
    assert m["complete"] and m["published"] == published
    assert m["taken"] + m["head"] + m["gaps"] + m["tail"] == published, m
    assert 0 < m["taken"] < published and m["gaps"] > 0, m  # it was slow, and the gaps show it


def test_layout_file_names_only_channels_a_run_has(lockstep_run):
    """docs/foxglove-layout.json: every topic its panels name is a channel of the run's MCAP
    (and so of the live view and its replay, which serve the same channels)."""
    layout = json.loads((Path(__file__).resolve().parent.parent / "docs" / "foxglove-layout.json").read_text())
    topics = {c.topic for _, c, _ in mcap_messages(lockstep_run["out"] / "telemetry" / "telemetry.mcap")}
    named = set()
    for panel in layout["configById"].values():
        paths = [p["value"] for p in panel.get("paths", [])] + [panel.get("topicPath", "")]
        for path in filter(None, paths):
            named.add(path.split('"')[1] if path.startswith('"') else path.split(".")[0])
        named |= set(panel.get("topics", {})) | {panel[k] for k in ("followTopic", "topicToRender") if k in panel}
    assert named and named <= topics, sorted(named - topics)


def test_replay_of_the_json_lines_log_is_on_simulated_time(lockstep_run):
    with Procs() as procs:
        view = procs.start("bridge.telemetry.view", "--replay",
                           str(lockstep_run["out"] / "telemetry" / "telemetry.jsonl"), "--port", "0", "--paused")
        client = FoxgloveClient(view.wait_for("VIEW", 60).split()[1], topics={"msv/1/state", "/msv/1/log"})
        try:
            assert client.wait(lambda c: len(c.subscribed) == 2, 30)
            client.playback(True, speed=50.0)
            assert client.wait(lambda c: len(c.of("msv/1/state")) == 500, 60)
        finally:
            client.close()
    assert [t for t, _ in client.of("msv/1/state")] == [10_000_000 * k for k in range(500)]


# -- the live view from a client's first moment; latched one-shot channels; slow replay clients ----
def vessel_frames(port: int, n: int) -> None:
    """n states and set-points, one event, heartbeat and tracking error of vessel 1, over UDP."""
    plant, gcs, tap = Codec(1, PLANT_COMPONENT), Codec(1, AUTOPILOT_COMPONENT), Tap(port, 1)
    tap.send(gcs.statustext("WATCHDOG tripped", mavlink.MAV_SEVERITY_CRITICAL))
    tap.send(gcs.heartbeat(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC))
    tap.send(gcs.mav.named_value_float_encode(0, b"TRK_ERR", 0.5).pack(gcs.mav))
    for k in range(n):
        tap.send(plant.odometry(k * 10_000, (0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0)))
        tap.send(plant.setpoint(k * 10_000, 0.1, -0.1, 1.0, 1.0, False))
    tap.close()


FIRST_OF = ("msv/1/state", "msv/1/setpoint", "msv/1/event", "msv/1/heartbeat", "msv/1/tracking/TRK_ERR",
            "/msv/1/fix", "/msv/1/pose", "/msv/1/tf", "/msv/1/tf_static", "/msv/1/track", "/msv/1/log")
LATE_GETS = ("msv/1/event", "msv/1/manifest", "/msv/1/log", "/msv/1/tf_static")


def live_session(n: int = 50) -> tuple[FoxgloveClient, FoxgloveClient, list[str]]:
    """A bridge fed over UDP and `msv-hil view` on it (--system-ids 1, as msv-hil run starts it): a
    client connected before the first sample, and one connected after the bridge has exited."""
    (port,) = free_tcp_ports(1)
    with Procs() as procs:
        bridge, udp = start_bridge(procs, loopback(port), 1)  # the view's subscriber token, as msv-hil run waits
        view = procs.start("bridge.telemetry.view", "--connect", loopback(port), "--port", "0", "--system-ids", "1")
        url = view.wait_for("VIEW", 60).split()[1]
        early = FoxgloveClient(url)
        try:
            bridge.wait_for("LOGGERS 1")
            assert early.wait(lambda c: len(c.channels) >= 16 and len(c.subscribed) == len(c.channels), 30)
            vessel_frames(udp, n)
            bridge.stop()  # its final manifest, then its final stats
            # the manifest and stats go at a higher priority than the samples (docs/telemetry.md): at
            # the bridge's exit they may overtake its last samples, so wait for those too
            assert early.wait(lambda c: c.of("msv/1/manifest") and c.of("msv-bridge/main/stats")
                              and json.loads(c.of("msv-bridge/main/stats")[-1][1])["final"]
                              and len(c.of("msv/1/state")) >= n, 30), \
                (sorted({m[0] for m in early.messages}), len(early.of("msv/1/state")))
        finally:
            early.close()
        late = FoxgloveClient(url)
        try:
            assert late.wait(lambda c: all(c.of(t) for t in LATE_GETS), 30), sorted({m[0] for m in late.messages})
        finally:
            late.close()
        view.stop()
        return early, late, view.output("err")


SESSIONS = [1, pytest.param(20, marks=pytest.mark.soak)]


@pytest.mark.parametrize("sessions", SESSIONS, ids=lambda n: f"{n} sessions")
def test_live_client_gets_seq_0_of_every_channel_the_manifest_and_late_the_latched(sessions):
    for _ in range(sessions):
        early, late, err = live_session()
        for topic in FIRST_OF:
            got = early.of(topic)
            assert got, topic
            if not topic.startswith("/"):
                assert json.loads(got[0][1])["seq"] == 0, topic
        assert [json.loads(p)["seq"] for _, p in early.of("msv/1/state")] == list(range(50))
        assert json.loads(early.of("msv/1/manifest")[-1][1])["final"] is True
        assert len(early.of("msv/1/event")) == 1  # latched, not repeated
        assert json.loads(late.of("msv/1/manifest")[0][1])["keys"]["msv/1/state"]["published"] == 50
        assert json.loads(late.of("msv/1/event")[0][1])["text"] == "WATCHDOG tripped"
        assert not [line for line in err if "Callback failed" in line or "unknown channel" in line.lower()], err[-5:]


def rate_hz(times: list[int]) -> float:
    return (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)


def test_realtime_recording_and_its_replay_keep_foxglove_channels_at_20_hz(watched_run):
    """The 10 s real-time run's MCAP (log_time: receipt time): fix, pose and tf every fifth state,
    20 Hz within 5 %; replayed at --speed 0 to a slow client (1 ms a message, every channel), every
    recorded message arrives, the Foxglove ones made afresh at the same rates, no callback error."""
    path = watched_run["out"] / "telemetry" / "telemetry.mcap"
    messages = mcap_messages(path)
    count: dict[str, int] = {}
    for _, c, _ in messages:
        count[c.topic] = count.get(c.topic, 0) + 1
    states = count["rig/1/state"]
    for topic in ("/rig/1/fix", "/rig/1/pose", "/rig/1/tf"):
        times = [m.log_time for _, c, m in messages if c.topic == topic]
        assert len(times) == (states + 4) // 5, topic
        assert rate_hz(times) == pytest.approx(20.0, rel=0.05), topic
    with Procs() as procs:
        view = procs.start("bridge.telemetry.view", "--replay", str(path), "--port", "0", "--paused", "--speed", "0",
                           "--scenario", "paper")
        client = FoxgloveClient(view.wait_for("VIEW", 60).split()[1], delay_s=0.001)
        try:
            assert client.wait(lambda c: len(c.channels) == len(count) and len(c.subscribed) == len(c.channels), 30)
            client.playback(True, speed=0.0)
            view.wait_for("ENDED", 60)
            total = sum(count.values())
            assert client.wait(lambda c: len(c.messages) >= total, 60), (len(client.messages), total)
        finally:
            client.close()
        view.stop()
        err = view.output("err")
    replayed: dict[str, int] = {}
    for topic, _, _, _ in client.messages:
        replayed[topic] = replayed.get(topic, 0) + 1
    assert replayed == count
    assert rate_hz([t for t, _ in client.of("/rig/1/fix")]) == pytest.approx(20.0, rel=0.05)
    assert not [line for line in err if "Callback failed" in line], err[-5:]
