"""The MAVLink HIL link on real UDP sockets: plant and autopilot as separate processes."""
from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

from bridge import inprocess, launch
from bridge.link.transport import free_udp_ports
from bridge.record import load as load_record
from bridge.results import metrics
from bridge.scenario import load
from tests.procs import Procs


@pytest.fixture(scope="module")
def short():
    return load("paper").with_duration(4.0)


@pytest.fixture(scope="module")
def lockstep_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("lockstep")


@pytest.fixture(scope="module")
def lockstep_run(short, lockstep_dir):
    return launch.run(short, "paper", "lockstep", lockstep_dir, gcs=())


def test_lockstep_equals_inprocess(short, lockstep_run):
    ref = inprocess.run(short, "paper")
    for key in ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"):
        assert np.max(np.abs(lockstep_run.states[key] - ref.states[key])) <= 1e-9, key
    for ch in ("fired_u", "fired_r"):
        t_mav = lockstep_run.log["t"][lockstep_run.log[ch] > 0.5]
        t_mem = ref.log["t"][ref.log[ch] > 0.5]
        assert len(t_mav) > 3
        np.testing.assert_array_equal(t_mav, t_mem)


def test_lockstep_runs_are_deterministic(short, lockstep_run, tmp_path):
    again = launch.run(short, "paper", "lockstep", tmp_path, gcs=())
    for key in lockstep_run.states:
        np.testing.assert_array_equal(again.states[key], lockstep_run.states[key])
    np.testing.assert_array_equal(again.setpoints["time_usec"], lockstep_run.setpoints["time_usec"])


def test_setpoints_on_the_wire_are_the_trigger_events(short, lockstep_run):
    r = lockstep_run
    c = r.counts
    fired = (r.log["fired_u"] > 0.5) | (r.log["fired_r"] > 0.5)
    transmissions = int(fired.sum())
    assert 0 < transmissions < short.samples  # event-triggered, not periodic
    assert c["autopilot"]["setpoints_sent"] == transmissions
    assert c["link_plant_end"]["rx"]["setpoint"] == transmissions
    assert c["link_autopilot_end"]["tx"]["setpoint"] == transmissions
    assert c["plant"]["setpoints_applied"] == transmissions
    # none between events: every applied set-point answers a sample at which a channel fired
    fired_usec = set(np.round(r.log["t"][fired] * 1e6).astype(np.int64))
    assert set(r.setpoints["time_usec"].astype(np.int64)) == fired_usec
    # telemetry count equals steps; one acknowledgement per step, counted apart
    assert c["link_plant_end"]["tx"]["telemetry"] == short.samples
    assert c["link_autopilot_end"]["rx"]["telemetry"] == short.samples
    assert c["link_plant_end"]["rx"]["ack"] == short.samples
    assert metrics(r)["setpoint_messages"] == transmissions


def test_lockstep_latency_is_measured_and_plausible(lockstep_run):
    lat = lockstep_run.latency_us
    assert len(lat) == lockstep_run.counts["plant"]["setpoints_applied"]
    assert np.all(lat > 0)
    assert np.percentile(lat, 50) < 100_000  # generous: 100 ms on loopback


def test_tlog_is_readable_by_pymavlink(lockstep_run, lockstep_dir):
    from pymavlink import mavutil
    path = next(lockstep_dir.glob("**/hil.tlog"))
    mlog = mavutil.mavlink_connection(str(path))
    kinds = {}
    while (m := mlog.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    assert kinds.get("ODOMETRY", 0) >= 1
    assert kinds.get("HIL_ACTUATOR_CONTROLS", 0) >= 1
    assert kinds.get("TIMESYNC", 0) >= 1


def test_realtime_run_holds_the_wall_clock(tmp_path):
    sc = load("paper").with_duration(2.0)
    t0 = time.monotonic()
    r = launch.run(sc, "paper", "realtime", tmp_path, gcs=())
    assert time.monotonic() - t0 >= 2.0  # it cannot run faster than the wall clock
    c = r.counts
    assert c["link_plant_end"]["tx"]["telemetry"] == sc.samples
    # real time: one acknowledgement every 50 ms of telemetry time (the watchdog's food), not one per sample
    assert 0.8 * sc.duration / 0.05 <= c["link_plant_end"]["rx"]["ack"] <= sc.duration / 0.05 + 1
    assert 0 < c["plant"]["setpoints_applied"] <= c["autopilot"]["setpoints_sent"]
    assert np.all(r.latency_us > 0) and np.percentile(r.latency_us, 50) < 100_000


def _pair(procs, tmp_path, clock="realtime", duration="60"):
    plant_port, ap_port = free_udp_ports(2)
    sc = load("paper").file
    ap_args = ("--scenario", sc, "--duration", duration, "--clock", clock, "--port", str(ap_port),
               "--plant-port", str(plant_port), "--out", str(tmp_path / "ap"), "--no-gcs")
    plant_args = ("--scenario", sc, "--duration", duration, "--clock", clock, "--port", str(plant_port),
                  "--autopilot-port", str(ap_port), "--out", str(tmp_path / "plant"))
    ap = procs.start("autopilot.process", *ap_args)
    ap.wait_for("READY")
    plant = procs.start("plant_sim.process", *plant_args)
    plant.wait_for("READY")
    return ap, plant, ap_args, plant_args


def _number(after: str, line: str) -> float:
    return float(re.search(after + r"([\d.]+)", line).group(1))


def test_plant_watchdog_zeroes_actuators_when_autopilot_dies_and_recovers(tmp_path):
    with Procs() as procs:
        ap, plant, ap_args, _ = _pair(procs, tmp_path)
        plant.wait_for("PROGRESS 120 ")  # 1.2 s of closed loop with set-points flowing
        ap.kill9()
        line = plant.wait_for("WATCHDOG", timeout=10)
        assert "actuators zeroed" in line
        # on its own clock: soon after watchdog_timeout (the test's clock, which load stalls, is not asked)
        assert 1.0 <= _number("for ", line) <= 1.0 + 0.3
        t_zeroed = _number("at t=", line)
        ap2 = procs.start("autopilot.process", *ap_args)
        ap2.wait_for("READY")
        t_resumed = _number("at t=", plant.wait_for("set-points resumed", timeout=10))
        assert plant.stop() == 143  # stopped by SIGTERM before its last sample: 128 + 15, records saved
    s = load_record(tmp_path / "plant" / "plant.npz")
    zeroed = (s["t"] >= t_zeroed - 1e-9) & (s["t"] < t_resumed - 1e-9)
    assert zeroed.sum() >= 5  # the samples between the trip and the new autopilot's first set-point
    for key in ("phi_u", "phi_r", "tau_u", "tau_r"):
        assert np.all(s[key][zeroed] == 0.0), key
        assert np.any(s[key][s["t"] < t_zeroed - 1.0] != 0.0), key  # it was steering before


def test_autopilot_failsafe_when_plant_dies_and_recovers(tmp_path):
    with Procs() as procs:
        ap, plant, _, plant_args = _pair(procs, tmp_path)
        plant.wait_for("PROGRESS 120 ")  # mid-run
        plant.kill9()
        line = ap.wait_for("FAILSAFE", timeout=10)
        assert 0.5 <= _number("for ", line) <= 0.5 + 0.3  # its own count of silence: telemetry_timeout 0.5 s
        plant2 = procs.start("plant_sim.process", *plant_args)
        plant2.wait_for("READY")
        cleared = ap.wait_for("failsafe cleared", timeout=10)
        assert _number("at t=", cleared) < 0.05  # by the restarted plant's first samples (its clock, not ours)
        assert ap.stop() == 0
    info = json.loads((tmp_path / "ap" / "autopilot.json").read_text())
    assert info["failsafe_entries"] == 1 and info["autopilot"]["restarts"] == 1  # a fresh controller
