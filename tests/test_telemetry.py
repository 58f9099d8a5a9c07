"""Zenoh telemetry: msv-bridge and msv-log as real processes with real zenoh sessions on
loopback, fed by a real plant/autopilot pair (or by frames sent over UDP). Every wait
is for a line a process prints or a sample that arrives, never a sleep."""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
import zenoh

from bridge.config import ConfigError
from bridge.link.transport import Tap, free_tcp_ports, free_udp_ports
from bridge.record import load as load_record
from bridge.scenario import load
from bridge.telemetry.publisher import DropOldestQueue
from bridge.telemetry.logger import read_jsonl, read_mcap
from bridge.link.wire import AUTOPILOT_COMPONENT, PLANT_COMPONENT, Codec, mavlink
from bridge.telemetry.session import config, loopback
from tests.procs import Procs

ROOT = Path(__file__).resolve().parent.parent
REALTIME_S = 4.0  # the default suite's real-time run (400 samples: the checks are per sample); the soak test runs the 60 s


# -- helpers: start the processes, each waited for on a line it prints --------------------
def start_bridge(procs: Procs, endpoint: str, loggers: int = 0, *extra: str):
    b = procs.start("bridge.telemetry.publisher", "--listen", endpoint,
                    *(("--await-loggers", str(loggers)) if loggers else ()), *extra)
    return b, int(b.wait_for("READY").split()[1])


def start_logger(procs: Procs, endpoint: str, out: Path, name: str):
    log = procs.start("bridge.telemetry.logger", "--connect", endpoint, "--out", str(out), "--name", name)
    log.wait_for("READY")
    return log


def start_vessel(procs: Procs, out: Path, tap_port: int, clock: str, duration: float, system_id: int = 1,
                 gcs: bool = False):
    """Autopilot and plant, the plant tapping to the bridge; `gcs`: the autopilot's ground-station
    stream goes to the bridge too (and nowhere else), as in `msv-hil run`."""
    plant_port, ap_port = free_udp_ports(2)
    common = ["--scenario", "paper", "--duration", repr(duration), "--clock", clock, "--out", str(out),
              "--system-id", str(system_id)]
    ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(plant_port),
                     *(("--gcs", f"127.0.0.1:{tap_port}") if gcs else ("--no-gcs",)))
    ap.wait_for("READY")
    plant = procs.start("plant_sim.process", *common, "--port", str(plant_port), "--autopilot-port", str(ap_port),
                        "--tap", str(tap_port))
    return ap, plant


def summary_of(proc) -> dict:
    return json.loads(proc.wait_for("SUMMARY").split(" ", 1)[1])


def sockets_of(pids: list[int]) -> list:
    return [c for pid in pids for c in psutil.Process(pid).net_connections(kind="inet")]


class Listener:
    """A zenoh session of the test process: subscribes, and declares a logger's liveliness
    token so that `msv-bridge --await-loggers` knows it is there."""

    def __init__(self, endpoint: str, key: str = "**"):
        self.session = zenoh.open(config(connect=[endpoint]))
        self.samples: list[tuple[str, str, bytes]] = []
        self.arrived = threading.Condition()
        self.sub = self.session.declare_subscriber(key, self._add)
        self.token = self.session.liveliness().declare_token("msv-log/test")

    def _add(self, s: zenoh.Sample) -> None:
        with self.arrived:
            self.samples.append((str(s.key_expr), str(s.encoding), s.payload.to_bytes()))
            self.arrived.notify_all()

    def wait(self, predicate, timeout: float = 20.0) -> bool:
        with self.arrived:
            return self.arrived.wait_for(lambda: predicate(self.samples), timeout)

    def json(self, key: str) -> list[dict]:
        return [json.loads(p) for k, _, p in self.samples if k == key]

    def close(self) -> None:
        self.token.undeclare()
        self.sub.undeclare()
        self.session.close()


def final_stats_seen(samples) -> bool:
    return any(k.startswith("msv-bridge/") and json.loads(p)["final"] for k, _, p in samples)


# -- a real-time run seen by two loggers and a late joiner -----------------------------------
def two_logger_run(tmp: Path, duration: float) -> dict:
    endpoint = loopback(free_tcp_ports(1)[0])
    samples = load("paper").with_duration(duration).samples
    with Procs() as procs:
        bridge, tap_port = start_bridge(procs, endpoint, 2)
        logs = [start_logger(procs, endpoint, tmp / f"log{i}", f"log{i}") for i in range(2)]
        bridge.wait_for("LOGGERS 2")
        ap, plant = start_vessel(procs, tmp / "rec", tap_port, "realtime", duration)
        plant.wait_for(f"PROGRESS {samples // 2} ", timeout=duration + 30)
        sockets = sockets_of([p.pid for p in (bridge, *logs, ap, plant)])
        plant.wait_for("DONE", timeout=duration + 30)
        assert plant.p.wait(30) == 0
        late = Listener(endpoint, "msv-bridge/**")  # a late joiner, once the run is over
        try:  # the bridge's counters say it has published every sample: then ask for the latest
            assert late.wait(lambda s: s and json.loads(s[-1][2])["published"].get("msv/1/state") == samples, 10.0)
            replies = {str(r.ok.key_expr): json.loads(r.ok.payload.to_bytes())
                       for r in late.session.get("msv/1/**", timeout=5.0) if r.ok is not None}
            exact = [r for r in late.session.get("msv/1/state", timeout=5.0) if r.ok is not None]
        finally:
            late.close()
        ap.stop()
        bridge.stop()
        bridge_summary = summary_of(bridge)
        log_summaries = []
        for log in logs:
            log.wait_for("BRIDGE FINAL")
            log.stop()
            log_summaries.append(summary_of(log))
    return {"tmp": tmp, "samples": samples, "bridge": bridge_summary, "logs": log_summaries, "sockets": sockets,
            "replies": replies, "exact": exact, "plant": json.loads((tmp / "rec" / "plant.json").read_text())}


def check_every_sample_reached_both_loggers(run: dict) -> None:
    bridge, samples = run["bridge"], run["samples"]
    published = bridge["published"]
    assert published["msv/1/state"] == samples
    assert published["msv/1/setpoint"] == run["plant"]["plant"]["setpoints_applied"] > 0
    assert bridge["dropped"] == 0 and bridge["rejected"] == {} and bridge["refused"] == {}
    assert run["plant"]["tap"]["errors"] == {} and run["plant"]["tap"]["sent"] == sum(published.values())
    for i, log in enumerate(run["logs"]):
        for key, n in published.items():
            k = log["keys"][key]
            assert (k["samples"], k["first_seq"], k["last_seq"], k["gaps"], k["out_of_order"], k["missing"]) \
                == (n, 0, n - 1, 0, 0, 0), (i, key, k)
        records = read_jsonl(run["tmp"] / f"log{i}" / "telemetry.jsonl")
        assert [r["sample"]["seq"] for r in records if r["key"] == "msv/1/state"] == list(range(samples))
        mcap = read_mcap(run["tmp"] / f"log{i}" / "telemetry.mcap")
        assert [seq for topic, seq, _ in mcap if topic == "msv/1/state"] == list(range(samples))
    assert run["logs"][0]["keys"] == run["logs"][1]["keys"]


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory):
    return two_logger_run(tmp_path_factory.mktemp("rt"), REALTIME_S)


def test_every_sample_of_a_realtime_run_reaches_two_loggers(realtime_run):
    check_every_sample_reached_both_loggers(realtime_run)


@pytest.mark.soak
def test_every_sample_of_a_60_s_realtime_run_reaches_two_loggers(tmp_path):
    check_every_sample_reached_both_loggers(two_logger_run(tmp_path, 60.0))


def test_late_joiner_gets_the_latest_sample_of_each_key(realtime_run):
    replies, n = realtime_run["replies"], realtime_run["samples"]
    assert set(replies) == {"msv/1/state", "msv/1/setpoint", "msv/1/manifest"}
    assert replies["msv/1/manifest"]["keys"]["msv/1/state"] == {"published": n, "last_seq": n - 1}
    state = replies["msv/1/state"]
    assert state["seq"] == n - 1 and state["t_sim"] == pytest.approx((n - 1) * 0.01, abs=1e-9)
    last = load_record(realtime_run["tmp"] / "rec" / "plant.npz")
    assert state["x"] == pytest.approx(float(last["x"][-1]), abs=1e-4)
    assert state["psi"] == pytest.approx(float(last["psi"][-1]), abs=1e-4)
    assert replies["msv/1/setpoint"]["seq"] == realtime_run["bridge"]["published"]["msv/1/setpoint"] - 1
    assert len(realtime_run["exact"]) == 1


def test_no_socket_beyond_loopback_by_default(realtime_run):
    socks = realtime_run["sockets"]
    assert any(c.status == psutil.CONN_LISTEN for c in socks)  # the bridge's zenoh endpoint
    assert any(c.type == 2 for c in socks)  # the UDP link, tap and bridge port
    for c in socks:
        assert c.laddr.ip in ("127.0.0.1", "::1"), c
        assert not c.raddr or c.raddr.ip in ("127.0.0.1", "::1"), c


# -- a logger killed with SIGKILL ---------------------------------------------------------------
def test_logger_killed_with_sigkill_keeps_all_but_the_last_second(tmp_path):
    endpoint = loopback(free_tcp_ports(1)[0])
    duration = 4.0
    with Procs() as procs:
        bridge, tap_port = start_bridge(procs, endpoint, 2)
        killed = start_logger(procs, endpoint, tmp_path / "killed", "killed")
        kept = start_logger(procs, endpoint, tmp_path / "kept", "kept")
        bridge.wait_for("LOGGERS 2")
        ap, plant = start_vessel(procs, tmp_path / "rec", tap_port, "realtime", duration)
        plant.wait_for("PROGRESS 240 ", timeout=30)
        t_kill = time.time()
        killed.kill9()
        plant.wait_for("DONE", timeout=30)
        ap.stop()
        bridge.stop()
        kept.wait_for("BRIDGE FINAL")
        kept.stop()
    reference = read_jsonl(tmp_path / "kept" / "telemetry.jsonl")
    due = {(r["key"], r["sample"]["seq"]) for r in reference if r["t_recv"] < t_kill - 1.0}
    lines = {(r["key"], r["sample"]["seq"]) for r in read_jsonl(tmp_path / "killed" / "telemetry.jsonl")}
    mcap = {(topic, seq) for topic, seq, _ in read_mcap(tmp_path / "killed" / "telemetry.mcap")}
    assert len(due) > 100
    assert due <= lines and due <= mcap
    assert len(lines) < len(reference)  # it was killed in the middle of the run
    states = sorted(seq for key, seq in lines if key == "msv/1/state")
    assert states == list(range(len(states)))  # what it holds has no holes


# -- a stalled subscriber --------------------------------------------------------------------
def test_stalled_subscriber_does_not_slow_the_lockstep_loop():
    from bridge.benchmarks.zenoh import lockstep_with_stalled_subscriber
    # 15 s runs, two of each (the benchmark's 40 s x 3 took 87 s of the suite under load; the
    # stalled subscriber's take is its queue, some 20-70 samples, whatever the length)
    r = lockstep_with_stalled_subscriber(duration=15.0, repeats=2)
    assert r["ratio_stalled_to_without"] > 0.5, r["steps_per_s"]  # medians, on a machine shared with other work
    for run in r["runs"]["with_stalled"]:
        assert run["tap"]["errors"] == {} and run["bridge_dropped"] == 0, run
        assert run["logger_gaps"] == 0 and run["logger_missing"] == 0, run  # the healthy logger lost nothing
        assert run["stalled_subscriber_got"] < run["logger_samples"] // 10, run  # the stalled one really stalled


# -- three vessels ----------------------------------------------------------------------------
def test_three_vessels_run_at_once_and_the_logger_separates_them_by_key(msv_hil_runs):
    # the run of docs/telemetry.md's fleet command as tests/test_docs.py shortens it: one run for both
    r, out = msv_hil_runs.run(["run", "paper", "--no-gcs", "--vessels", "3", "--duration", "3", "--settle-time", "1",
                               "--compare", "none"], timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert str(out / "telemetry") in r.stdout
    summary = json.loads((out / "telemetry" / "telemetry-summary.json").read_text())
    for sysid in (1, 2, 3):
        k = summary["keys"][f"msv/{sysid}/state"]
        assert (k["samples"], k["gaps"], k["missing"]) == (300, 0, 0)
        assert (out / ("" if sysid == 1 else f"vessel-{sysid}") / "records" / "plant.json").exists()
    records = read_jsonl(out / "telemetry" / "telemetry.jsonl")
    vessels = [r for r in records if r["key"].startswith("msv/")]
    assert {r["key"].split("/")[1] for r in vessels} == {"1", "2", "3"}
    assert all(r["key"].split("/")[1] == str(r["sample"]["sysid"]) for r in vessels)


# -- every kind of frame, bad input, raw frames, the plant's watchdog ---------------------------
def test_bridge_publishes_ground_station_kinds_raw_frames_and_counts_bad_input():
    endpoint = loopback(free_tcp_ports(1)[0])
    gcs = Codec(7, AUTOPILOT_COMPONENT)
    frames = {
        "tracking": gcs.mav.named_value_float_encode(1500, b"x_e", 0.25).pack(gcs.mav),
        "heartbeat": gcs.heartbeat(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC),
        "event": gcs.statustext("failsafe cleared", mavlink.MAV_SEVERITY_NOTICE),
        "sys_status": gcs.mav.sys_status_encode(1, 1, 1, 250, 12000, -1, -1, 0, 0, 0, 0, 0, 0).pack(gcs.mav),
        "ack": gcs.step_ack(10, 5),
        "bad name": gcs.mav.named_value_float_encode(0, b"a*b", 1.0).pack(gcs.mav),
        "nan state": Codec(7, PLANT_COMPONENT).odometry(10, (float("nan"), 0, 0, 0, 0, 0)),
    }
    garbage = [b"\x00not mavlink", frames["tracking"][:-3], bytes([0xFD]) + b"\xff" * 40]
    with Procs() as procs:
        bridge, port = start_bridge(procs, endpoint, 1, "--raw")
        listener = Listener(endpoint)
        try:
            bridge.wait_for("LOGGERS 1")
            tap = Tap(port)
            for datagram in garbage + list(frames.values()):
                tap.send(datagram)
            tap.close()
            assert listener.wait(lambda s: any(k == "msv/7/sys_status" for k, _, _ in s))
            bridge.stop()
            assert listener.wait(final_stats_seen)
        finally:
            listener.close()
    stats = summary_of(bridge)
    (tracking,) = listener.json("msv/7/tracking/x_e")
    assert (tracking["value"], tracking["t_sim"], tracking["compid"], tracking["seq"]) == (0.25, 1.5, 1, 0)
    assert listener.json("msv/7/heartbeat")[0]["system_status"] == "MAV_STATE_ACTIVE"
    assert listener.json("msv/7/event")[0] == {**listener.json("msv/7/event")[0], "text": "failsafe cleared",
                                               "severity": "MAV_SEVERITY_NOTICE"}
    assert listener.json("msv/7/sys_status")[0]["load"] == 250
    raw = [p for k, _, p in listener.samples if k == "msv-raw/7/NAMED_VALUE_FLOAT"]
    assert raw[0] == frames["tracking"]
    assert all(enc.startswith("application/json") for k, enc, _ in listener.samples if k.startswith("msv/"))
    assert sum(stats["rejected"].values()) == len(garbage)
    assert stats["refused"] == {"invalid telemetry": 1, "name not usable in a key": 1}
    assert stats["ignored"] == {"TIMESYNC": 1}
    assert stats["datagrams"] == len(garbage) + len(frames)


def test_plant_tap_reports_watchdog_changes_as_events(tmp_path):
    endpoint = loopback(free_tcp_ports(1)[0])
    (nobody,) = free_udp_ports(1)
    with Procs() as procs:
        bridge, port = start_bridge(procs, endpoint, 1)
        listener = Listener(endpoint, "msv/**")
        try:
            bridge.wait_for("LOGGERS 1")
            plant = procs.start("plant_sim.process", "--scenario", "paper", "--duration", "2", "--clock", "realtime",
                                "--autopilot-port", str(nobody), "--out", str(tmp_path), "--tap", str(port),
                                "--watchdog-timeout", "0.2", "--system-id", "42")
            assert listener.wait(lambda s: any(k == "msv/42/event" for k, _, _ in s))
            plant.stop()
        finally:
            listener.close()
    (event,) = listener.json("msv/42/event")
    assert event["text"].startswith("WATCHDOG") and event["severity"] == "MAV_SEVERITY_CRITICAL"
    assert event["compid"] == PLANT_COMPONENT
    assert listener.json("msv/42/state")[0]["seq"] == 0


# -- pieces ---------------------------------------------------------------------------------------
def test_drop_oldest_queue_keeps_the_newest_and_counts_drops():
    q = DropOldestQueue(3)
    for i in range(5):
        q.put(i)
    assert (q.take_all(0.0), q.dropped, q.high_water) == ([2, 3, 4], 2, 3)
    assert q.take_all(0.0) == []


def test_zenoh_default_is_loopback_peer_without_multicast_and_a_file_overrides_it(tmp_path, monkeypatch):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    cfg = config(listen=["tcp/127.0.0.1:7999"])
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]
    assert json.loads(cfg.get_json("connect/endpoints")) == []
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.5:7447"] } }')
    monkeypatch.setenv("ZENOH_CONFIG", str(f))
    cfg = config(connect=["tcp/127.0.0.1:7998"])
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/10.0.0.5:7447", "tcp/127.0.0.1:7998"]
    f.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="z.json5"):
        config()


@pytest.mark.parametrize("args", [["bridge.telemetry.publisher", "--listen", "tcp/127.0.0.1:notaport"],
                                  ["bridge.telemetry.logger", "--key", "msv/**/**x", "--out", "unused"]],
                         ids=["bridge endpoint", "logger key"])
def test_bad_zenoh_option_is_reported(args, tmp_path):
    r = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=60, cwd=tmp_path,
                       env=dict(os.environ, ZENOH_CONFIG=""))
    assert r.returncode == 2 and args[2] in r.stderr


def test_project_imports_have_no_cycles():
    """The module graph of plant_sim, autopilot and bridge, read with ast, is acyclic."""
    modules = {}
    for pkg in ("plant_sim", "autopilot", "bridge"):
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            deps = set()
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    deps.add(node.module)
                    deps.update(f"{node.module}.{a.name}" for a in node.names)
                elif isinstance(node, ast.Import):
                    deps.update(a.name for a in node.names)
            modules[name] = deps
    graph = {m: {d for d in deps if d in modules and d != m} for m, deps in modules.items()}
    state: dict[str, int] = {}

    def visit(m, trail):
        if state.get(m) == 1:
            raise AssertionError("import cycle: " + " -> ".join(trail + [m]))
        if state.get(m) == 2:
            return
        state[m] = 1
        for d in graph[m]:
            visit(d, trail + [m])
        state[m] = 2

    for m in graph:
        visit(m, [])
    assert "bridge.telemetry.publisher" in graph and "bridge.link.wire" in graph["bridge.telemetry.publisher"]


@pytest.mark.parametrize("args, said", [
    (["plant_sim.process", "--scenario", "paper", "--autopilot-port", "9", "--out", "o", "--tap", "70000"], "--tap"),
    (["plant_sim.process", "--scenario", "paper", "--autopilot-port", "9", "--out", "o", "--system-id", "0"],
     "--system-id"),
    (["autopilot.process", "--scenario", "paper", "--plant-port", "9", "--out", "o", "--system-id", "255"],
     "--system-id"),
    (["bridge.cli", "run", "paper", "--out", "o", "--vessels", "2", "--transport", "inprocess"], "--vessels"),
    (["bridge.telemetry.publisher", "--name", "a*b"], "--name"),
    (["plant_sim.process", "--scenario", "paper", "--autopilot-port", "9", "--out", "o", "--watchdog-timeout", "0"],
     "--watchdog-timeout: 0: must be > 0"),
    (["autopilot.process", "--scenario", "paper", "--plant-port", "9", "--out", "o", "--telemetry-timeout", "-1"],
     "--telemetry-timeout: -1: must be > 0"),
], ids=["plant tap port", "plant system id", "autopilot system id", "fleet in process", "bridge name",
        "plant watchdog timeout", "autopilot telemetry timeout"])
def test_bad_process_option_is_reported(args, said, tmp_path):
    r = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and said in r.stderr
