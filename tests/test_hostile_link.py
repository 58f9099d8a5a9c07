"""Only the peer gets in: a hostile local process (tests/hostile.py) and foreign clients
written to docs/interfaces.md against the plant-autopilot link, the tap, msv-bridge and the
autopilot's stream to the bridge. Each test asserts an outcome: a tracking bound, nothing
forged applied, the counters, the exit status and the one line said.
"""
from __future__ import annotations

import json
import re
import socket
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from bridge.link.transport import UdpLink, free_tcp_ports, free_udp_ports
from bridge.link.wire import AUTOPILOT_COMPONENT, Codec, mavlink, phi_scale, read_telemetry, run_key
from bridge.scenario import load
from bridge.telemetry.session import loopback
from tests.hostile import FORGED_CONTROLS
from tests.procs import Procs

PAPER = Path(__file__).resolve().parent.parent / "bridge" / "scenarios" / "paper.toml"
SETTLE_S = 3.0
FLOOD_RUN_S = 10.0


@pytest.fixture(scope="module")
def on_circle(tmp_path_factory) -> str:
    """`paper` started on its circle (on course, at speed), so the tracking error is small from
    the start and a 10 s run measures how well the boat holds it, not the transient."""
    text = PAPER.read_text().replace("initial_state = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
                                     "initial_state = [10.0, 0.0, 1.5708, 0.3, 0.0, 0.06]")
    text = text.replace("settle_time = 60.0", f"settle_time = {SETTLE_S}").replace('name = "paper"', 'name = "on-circle"')
    path = tmp_path_factory.mktemp("scenario") / "on_circle.toml"
    path.write_text(text)
    return str(path)


def start_pair(procs, out: Path, scenario: str, clock: str, duration: float, key: Path | None,
               plant_args=(), ap_args=()):
    """Autopilot and plant on fresh ports (signed with `key`); (autopilot, plant, ap port, plant port)."""
    plant_port, ap_port = free_udp_ports(2)
    common = ("--scenario", scenario, "--duration", repr(duration), "--clock", clock)
    ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(plant_port),
                     "--out", str(out / "ap"), "--no-gcs", *(("--link-key", str(key)) if key else ()), *ap_args)
    ap.wait_for("READY")
    plant = procs.start("plant_sim.process", *common, "--port", str(plant_port), "--autopilot-port", str(ap_port),
                        "--out", str(out / "plant"), *(("--signing-key", str(key)) if key else ()), *plant_args)
    plant.wait_for("READY")
    return ap, plant, ap_port, plant_port


def records(out: Path) -> dict:
    plant = json.loads((out / "plant" / "plant.json").read_text())
    ap = json.loads((out / "ap" / "autopilot.json").read_text())
    states = np.load(out / "plant" / "plant.npz")
    sc = load(PAPER)
    cx, cy = sc.reference["center"]
    t = states["t"]
    err = np.abs(np.hypot(states["x"] - cx, states["y"] - cy) - sc.reference["radius"])  # off the circle, m
    return {"plant": plant, "ap": ap, "rms": float(np.sqrt(np.mean(err[t >= SETTLE_S] ** 2))),
            "applied": np.load(out / "plant" / "plant_setpoints.npz")}


@pytest.fixture(scope="module")
def clean_and_flooded(tmp_path_factory, on_circle):
    """Two pairs run the same 10 s in real time side by side, one of them flooded in both ports
    at full speed with every hostile category from another process: both share the machine
    and the flooder's load on it, so what differs is what the flood's datagrams did."""
    dirs = tmp_path_factory.mktemp("clean"), tmp_path_factory.mktemp("flooded")
    with Procs() as procs, run_key() as key:
        pairs = [start_pair(procs, d, on_circle, "realtime", FLOOD_RUN_S, key) for d in dirs]
        _, _, ap_port, plant_port = pairs[1]
        hostile = procs.start("tests.hostile", "--port", str(plant_port), "--port", str(ap_port),
                              "--seconds", str(FLOOD_RUN_S + 2))
        statuses = []
        for ap, plant, _, _ in pairs:
            plant.wait_for("DONE", timeout=FLOOD_RUN_S + 30)
            statuses.append((plant.p.wait(10), ap.stop()))
        sent = json.loads(hostile.wait_for("DONE", timeout=30).split(" ", 1)[1])
    return ({**records(dirs[0]), "status": statuses[0]},
            {**records(dirs[1]), "status": statuses[1], "sent": sent})


def test_a_flood_into_both_ports_changes_nothing(clean_and_flooded):
    clean, flooded = clean_and_flooded
    sent = flooded["sent"]
    assert min(sent.values()) > 1000, sent  # every category, at full speed
    assert flooded["status"] == (0, 0)
    assert flooded["rms"] <= 1.5 * clean["rms"], (flooded["rms"], clean["rms"])
    links = flooded["plant"]["link"], flooded["ap"]["link"]
    # the kernel delivered not one hostile datagram: each end received no more than its peer
    # sent, and its parser rejected nothing (every hostile category would be rejected)
    assert links[0]["rx_datagrams"] <= links[1]["tx_datagrams"] and links[1]["rx_datagrams"] <= links[0]["tx_datagrams"]
    assert flooded["plant"]["plant"]["rejected"] == {} and flooded["ap"]["autopilot"]["rejected"] == {}
    late = {"acknowledgement of no recent sample", "set-point older than 0.25 s"}  # the peer's own, after a stall
    assert {k for k, v in flooded["plant"]["plant"]["refused"].items() if v} <= late
    assert not any(flooded["ap"]["autopilot"]["refused"].values())
    assert [link["kernel_drops"] for link in links] == [0, 0]
    scale = phi_scale(load(PAPER).bounds_u)
    assert not np.any(np.isclose(flooded["applied"]["phi_u"], FORGED_CONTROLS[0] * scale))
    # the autopilot took every sample. (Watchdog trips and failsafes are not asserted: on a
    # loaded machine a stall of a second trips them in the clean pair too; the RMS bound holds them.)
    assert flooded["ap"]["autopilot"]["telemetry_received"] == int(FLOOD_RUN_S * 100)


@pytest.mark.parametrize("victim", ["autopilot", "plant"])
def test_posing_as_a_dead_peer_from_its_own_port_is_refused(tmp_path, on_circle, victim):
    """Kill one end, bind its port from another process and flood the survivor with forged
    frames from the right address: the run's signing key refuses them all, so the plant's
    watchdog trips (autopilot killed; a 3 s timeout, so that the flood is under way by then)
    or the autopilot's failsafe stays on (plant killed)."""
    with Procs() as procs, run_key() as key:
        ap, plant, ap_port, plant_port = start_pair(procs, tmp_path, on_circle, "realtime", 30.0, key,
                                                    plant_args=("--watchdog-timeout", "3"))
        plant.wait_for("PROGRESS 120 ")  # 1.2 s in (it says every 30 samples)
        dead, dead_port, survivor, survivor_port = ((ap, ap_port, plant, plant_port) if victim == "autopilot"
                                                    else (plant, plant_port, ap, ap_port))
        dead.kill9()
        hostile = procs.start("tests.hostile", "--bind", str(dead_port), "--port", str(survivor_port),
                              "--seconds", "4")
        hostile.wait_for("READY")
        if victim == "autopilot":
            line = plant.wait_for("WATCHDOG", timeout=10)
            silence = float(re.search(r"for ([\d.]+) s", line).group(1))  # the plant's own count
            assert 3.0 <= silence < 4.0  # the forged frames fed nothing; it tripped (3 s watchdog)
            assert "frames arrived: " in line and "bad signature" in line, line  # it says what came
        else:
            line = ap.wait_for("FAILSAFE", timeout=10)
            assert 0.5 <= float(re.search(r"for ([\d.]+) s", line).group(1)) < 1.0
        hostile.wait_for("DONE", timeout=30)
        survivor.stop()
        said = survivor.output("err")
    assert not [s for s in said if "failsafe cleared" in s or "set-points resumed" in s], said
    if victim == "autopilot":
        info = json.loads((tmp_path / "plant" / "plant.json").read_text())
        rejected = info["plant"]["rejected"]
        applied = np.load(tmp_path / "plant" / "plant_setpoints.npz")["phi_u"]
        scale = phi_scale(load(PAPER).bounds_u)
        assert not np.any(np.isclose(applied, FORGED_CONTROLS[0] * scale))
        assert info["watchdog_trips"] == 1
    else:
        info = json.loads((tmp_path / "ap" / "autopilot.json").read_text())
        rejected = info["autopilot"]["rejected"]
        assert info["failsafe"] and info["failsafe_entries"] == 1
    assert rejected["bad signature"] > 1000 and rejected["MAVLink 1"] > 100, rejected


class ForeignAutopilot:
    """An autopilot written from docs/interfaces.md alone: answers each ODOMETRY with a
    HIL_ACTUATOR_CONTROLS (time_usec = the sample's) and a TIMESYNC (tc1 = the sample,
    ts1 = the newest set-point sent), in one datagram, unsigned."""

    def __init__(self, port: int, plant_port: int):
        self.link = UdpLink(port, plant_port)
        self.codec = Codec(1, AUTOPILOT_COMPONENT)
        self.scale = phi_scale(load(PAPER).bounds_u), phi_scale(load(PAPER).bounds_r)

    def samples(self):
        seen = -1
        while (data := self.link.recv(1.0)) is not None:
            for m in self.codec.decode(data):
                if m.get_type() == "ODOMETRY" and m.time_usec != seen:
                    seen = m.time_usec
                    yield read_telemetry(m)

    def controls(self, t_us: int, c_u: float, c_r: float) -> bytes:
        m = mavlink.MAVLink_hil_actuator_controls_message(t_us, [c_u, c_r] + [0.0] * 14, 0, 1)
        return self.codec.pack(m)


def test_lockstep_advances_when_the_named_setpoint_was_refused_and_the_tap_forwards_only_its_own(tmp_path):
    """Every odd sample the foreign autopilot sends a set-point out of range (1.5) and names it
    in ts1, in a datagram that also carries heartbeats of 20 other systems and a MAVLink 1
    frame. The plant refuses those set-points and goes on; the tap carries the plant's
    telemetry and the set-points it applied, nothing else."""
    n = 50
    ap_port, plant_port = free_udp_ports(2)
    tap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tap.bind(("127.0.0.1", 0))
    tap.settimeout(5.0)
    others = Codec(2, AUTOPILOT_COMPONENT)
    v1 = bytes.fromhex("fe09000101000000000000000b00000403")[:-2]  # a MAVLink 1 HEARTBEAT, CRC cut below
    with Procs() as procs:
        client = ForeignAutopilot(ap_port, plant_port)
        plant = procs.start("plant_sim.process", "--scenario", str(PAPER), "--duration", repr(n * 0.01),
                            "--port", str(plant_port), "--autopilot-port", str(ap_port), "--out", str(tmp_path),
                            "--tap", str(tap.getsockname()[1]))
        plant.wait_for("READY")
        for k, sample in enumerate(client.samples()):
            c_u = 1.5 if k % 2 else 0.01 * k
            noise = b"".join(others.heartbeat(11, 0) for _ in range(20))
            others.mav.srcSystem = 2 + k % 200
            client.link.send(client.controls(sample.time_usec, c_u, 0.0) + noise + v1 + b"\0\0"
                             + client.codec.step_ack(sample.time_usec, sample.time_usec))
            if k == n - 1:
                break
        plant.wait_for("DONE", timeout=10)
        assert plant.p.wait(10) == 0
        said = plant.output("err")
    client.link.close()
    info = json.loads((tmp_path / "plant.json").read_text())
    assert info["plant"]["setpoints_applied"] == n // 2
    assert info["plant"]["refused"]["non-finite or out-of-range set-point"] == n // 2
    assert info["named_refused"] == n // 2 and info["plant"]["rejected"] == {"MAVLink 1": n}
    assert len([s for s in said if "names a set-point the plant refused" in s]) == 1, said  # said once
    frames = []
    tap.settimeout(0.5)
    codec = Codec(0, 0)
    try:
        while True:
            frames += codec.decode(tap.recv(65535))
    except TimeoutError:
        tap.close()
    kinds = [(m.get_srcSystem(), m.get_srcComponent(), m.get_type()) for m in frames]
    # the plant's own frames (ODOMETRY, and the SYSTEM_TIME stamp of its wall clock that ends
    # each copy) and the set-points it applied: nothing else the datagrams carried
    assert set(kinds) == {(1, 197, "ODOMETRY"), (1, 197, "SYSTEM_TIME"),
                          (1, AUTOPILOT_COMPONENT, "HIL_ACTUATOR_CONTROLS")}, set(kinds)
    assert kinds.count((1, AUTOPILOT_COMPONENT, "HIL_ACTUATOR_CONTROLS")) == n // 2


def test_lockstep_stalled_by_a_setpoint_that_never_comes_ends_with_a_clear_error(tmp_path):
    """The foreign autopilot names a set-point it never sends: the plant stops after 10
    watchdog timeouts (here 0.2 s each) with exit status 3 and one line that says so."""
    ap_port, plant_port = free_udp_ports(2)
    with Procs() as procs:
        client = ForeignAutopilot(ap_port, plant_port)
        plant = procs.start("plant_sim.process", "--scenario", str(PAPER), "--duration", "1", "--port",
                            str(plant_port), "--autopilot-port", str(ap_port), "--out", str(tmp_path),
                            "--watchdog-timeout", "0.2")
        plant.wait_for("READY")
        for sample in client.samples():
            client.link.send(client.codec.step_ack(sample.time_usec, sample.time_usec))  # names a set-point not sent
            if plant.p.poll() is not None:
                break
        assert plant.p.wait(10) == 3  # ended by itself (the bound of 10 watchdog timeouts is in its line)
        said = [s for s in plant.output("err") if s.startswith("msv-plant:")]
    client.link.close()
    stall = [s for s in said if "lockstep stalled at t=0.000 s" in s]
    assert len(stall) == 1 and "never arrived" in stall[0] and "after 2 s" in stall[0], said


def test_watchdog_says_what_arrived_when_nothing_usable_did(tmp_path):
    """Real time, a foreign autopilot sending only out-of-range set-points: the watchdog trips
    and says which frames came and why they were refused."""
    ap_port, plant_port = free_udp_ports(2)
    with Procs() as procs:
        client = ForeignAutopilot(ap_port, plant_port)
        plant = procs.start("plant_sim.process", "--scenario", str(PAPER), "--duration", "5", "--clock", "realtime",
                            "--port", str(plant_port), "--autopilot-port", str(ap_port), "--out", str(tmp_path),
                            "--watchdog-timeout", "0.3")
        plant.wait_for("READY")
        until = time.monotonic() + 1.0  # three watchdog timeouts of set-points out of range
        for sample in client.samples():
            client.link.send(client.controls(sample.time_usec, 2.0, 0.0))
            if time.monotonic() > until:
                break
        line = plant.wait_for("WATCHDOG", timeout=5)
        plant.stop()
    client.link.close()
    assert "frames arrived: setpoint" in line and "non-finite or out-of-range set-point" in line, line
    assert "nothing arrived" not in line


def test_bridge_publishes_only_the_vessels_of_its_run(tmp_path):
    stats = tmp_path / "bridge.json"
    with Procs() as procs:
        bridge = procs.start("bridge.telemetry.publisher", "--listen", loopback(free_tcp_ports(1)[0]),
                             "--system-ids", "1-2", "--stats", str(stats))
        port = int(bridge.wait_for("READY").split()[1])
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for sysid in range(1, 256):
            codec = Codec(sysid, AUTOPILOT_COMPONENT)
            sock.sendto(b"".join(codec.heartbeat(11, 0) for _ in range(3)), ("127.0.0.1", port))
        sock.close()
        assert bridge.stop() == 0
    s = json.loads(stats.read_text())
    assert s["published"] == {"msv/1/heartbeat": 3, "msv/2/heartbeat": 3}
    assert s["refused"] == {"not a vessel of this run": 253 * 3}


def test_the_stream_to_the_bridge_takes_no_command(tmp_path):
    """`--no-gcs --bridge`: an unsigned DISARM, sent from the bridge's own address (the only one
    the kernel lets through) and from elsewhere, changes nothing."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(5.0)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs = Codec(255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    disarm = gcs.pack(gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    reader = Codec(0, 0)
    with Procs() as procs:
        ap = procs.start("autopilot.process", "--scenario", str(PAPER), "--port", "0", "--plant-port",
                         str(free_udp_ports(1)[0]), "--out", str(tmp_path), "--no-gcs",
                         "--bridge", f"127.0.0.1:{listener.getsockname()[1]}")
        ap.wait_for("READY")

        def heartbeat():
            while True:
                data, addr = listener.recvfrom(65535)
                for m in reader.decode(data):
                    if m.get_type() == "HEARTBEAT":
                        return m, addr

        _, feed = heartbeat()
        listener.sendto(disarm, feed)
        stranger.sendto(disarm, feed)
        for _ in range(3):  # heartbeats go at 1 Hz: three of them after the DISARM
            hb, _ = heartbeat()
            assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert ap.stop() == 0
    listener.close()
    stranger.close()
    g = json.loads((tmp_path / "autopilot.json").read_text())["gcs"]
    assert g["link"] is None and g["armed"] and g["commands"] == {}
    assert g["feed"]["ignored_datagrams"] == 1  # the bridge's own; the stranger's never reached the socket


@pytest.mark.soak
def test_soak_ten_minutes_under_flood_and_loss(tmp_path, on_circle):
    """10 minutes of real time through 5 % loss both ways, flooded from another process the
    whole time: no watchdog trip, no failsafe, every step, and no process left behind."""
    duration = 600.0
    with Procs() as procs, run_key() as key:
        plant_port, ap_port, plant_side, ap_side = free_udp_ports(4)
        proxy = procs.start("bridge.link.faultproxy", "--plant-port", str(plant_port), "--autopilot-port",
                            str(ap_port), "--plant-side-port", str(plant_side), "--autopilot-side-port", str(ap_side),
                            "--loss", "0.05", "--seed", "3")
        proxy.wait_for("READY")
        common = ("--scenario", on_circle, "--duration", repr(duration), "--clock", "realtime")
        ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(ap_side),
                         "--out", str(tmp_path / "ap"), "--no-gcs", "--link-key", str(key))
        ap.wait_for("READY")
        plant = procs.start("plant_sim.process", *common, "--port", str(plant_port), "--autopilot-port",
                            str(plant_side), "--out", str(tmp_path / "plant"), "--signing-key", str(key))
        plant.wait_for("READY")
        hostile = procs.start("tests.hostile", "--port", str(plant_port), "--port", str(ap_port),
                              "--seconds", repr(duration))
        plant.wait_for("DONE", timeout=duration + 120)
        hostile.wait_for("DONE", timeout=60)
        pids = [p.pid for p in procs.all]
    assert not [pid for pid in pids if psutil.pid_exists(pid) and psutil.Process(pid).status() != "zombie"]
    r = records(tmp_path)
    assert (r["plant"]["watchdog_trips"], r["ap"]["failsafe_entries"]) == (0, 0)
    assert len(np.load(tmp_path / "plant" / "plant.npz")["t"]) == int(duration * 100)
    assert r["rms"] < 0.05
