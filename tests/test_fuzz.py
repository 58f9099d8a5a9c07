"""Fuzzed datagrams into every port of a lockstep run: nothing crashes, nothing used, all counted.

Plant and autopilot admit only each other (connected sockets: tests/test_hostile_link.py
floods them from outside), and so does a fault proxy unless told otherwise, so the fuzz
reaches them through a fault proxy without faults standing for the link that admits the
plant/autopilot fuzzer's port too (`--admit`). Separate processes
(`bridge.link.fuzz`) send 50,000 datagrams into the plant's side of the link and 50,000
into the autopilot's, 10,000 into the autopilot's ground-station port and 50,000 into
msv-bridge's input, as fast as their queues drain, while plant and autopilot run lockstep on
real UDP, the plant tapping to the bridge and the ground-station stream going there too. None
of the fuzz is a usable set-point, telemetry sample or command, so the trajectory must be the
in-process one bit for bit; every fuzz datagram must be counted under the cause its category
names (metrics.json; the bridge's stats), and the bridge must publish nothing but the run.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from bridge import inprocess, launch
from bridge.link.fuzz import CATEGORIES, Forger, make
from bridge.link.transport import free_tcp_ports, free_udp_ports, socket_queue
from bridge.results import write_metrics
from bridge.scenario import load
from bridge.telemetry.session import loopback
from plant_sim.node import PlantNode
from tests.procs import Procs

PER_PORT = 50_000
GCS_COUNT = 10_000  # the ground-station socket is read 64 datagrams every 20 ms: 3,200 a second at most
COUNTS = {"plant": PER_PORT, "autopilot": PER_PORT, "gcs": GCS_COUNT, "bridge": PER_PORT}
FUZZERS = (("plant", "autopilot"), ("gcs",), ("bridge",))  # one process each, so that each goes at its ports' pace
# refusals the link's own traffic causes in lockstep (answers to resent telemetry)
LEGIT_CAUSES = {"plant": {"stale or duplicate set-point"}, "autopilot": {"repeated telemetry"}, "gcs": set(),
                "bridge": set()}


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    """A lockstep run with its bridge, fuzzed on every port, stopped once the fuzz is done."""
    tmp = tmp_path_factory.mktemp("fuzz")
    sc = load("paper")
    plant_port, ap_port, plant_side, ap_side, fuzz_port = free_udp_ports(5)
    rec = tmp / "records"
    common = ("--scenario", sc.file, "--duration", "3600", "--clock", "lockstep", "--out", str(rec))
    with Procs() as procs:
        # a queue that holds the whole fuzz: the bridge's own drops are tested in tests/test_telemetry.py
        bridge = procs.start("bridge.telemetry.publisher", "--listen", loopback(free_tcp_ports(1)[0]),
                             "--queue", str(4 * PER_PORT), "--stats", str(tmp / "bridge.json"))
        tap_port = int(bridge.wait_for("READY").split()[1])
        # liveness timeouts well above any stall a shared CPU gives, so that only the fuzz could trip them
        # named values off: their TRK_ERR is NaN until the first sample, which the bridge refuses as the fuzz's
        proxy = procs.start("bridge.link.faultproxy", "--plant-port", str(plant_port), "--autopilot-port",
                            str(ap_port), "--plant-side-port", str(plant_side), "--autopilot-side-port", str(ap_side),
                            "--admit", str(fuzz_port))
        proxy.wait_for("READY")
        ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(ap_side),
                         "--telemetry-timeout", "5", "--gcs", f"127.0.0.1:{tap_port}",
                         "--gcs-rate", "NAMED_VALUE_FLOAT=0")
        gcs_port = int(ap.wait_for("READY").split()[3])
        plant = procs.start("plant_sim.process", *common, "--port", str(plant_port),
                            "--autopilot-port", str(plant_side), "--watchdog-timeout", "5", "--tap", str(tap_port))
        plant.wait_for("READY")
        # into the proxy's sockets: what arrives at its autopilot side goes on to the plant, and back
        ports = {"plant": ap_side, "autopilot": plant_side, "gcs": gcs_port, "bridge": tap_port}
        behind = {"plant": plant_port, "autopilot": ap_port}  # the ends behind the proxy: their queues too
        fuzzers = [procs.start("bridge.link.fuzz", *(a for role in roles for a in (f"--{role}-port", str(ports[role]))),
                               *(a for role in roles if role in behind for a in ("--watch", f"{role}={behind[role]}")),
                               "--count", str(COUNTS[roles[0]]), "--seed", "8",
                               *(("--bind", str(fuzz_port)) if "plant" in roles else ())) for roles in FUZZERS]
        report = {}
        for fuzz in fuzzers:
            report.update(json.loads(fuzz.wait_for("DONE", timeout=180).split(" ", 1)[1]))
        for port in (plant_port, ap_port):  # what the proxy forwarded last has been read too
            deadline = time.monotonic() + 10
            while socket_queue(port)[0] and time.monotonic() < deadline:
                time.sleep(0.01)
        ends = (plant, ap, bridge)
        alive = all(p.p.poll() is None for p in ends)  # the run outlasted the fuzz
        statuses = tuple(p.stop() for p in ends)  # the bridge last: it sees all the others sent
        errors = [line for p in ends for line in p.output("err")]
    n = len(np.load(rec / "plant.npz")["t"])
    result = launch.collect(sc.with_duration(n * sc.sensor_period), "paper", "lockstep", rec, math.nan)
    write_metrics(result, tmp / "metrics.json")
    return {"report": report, "alive": alive, "statuses": statuses, "errors": errors,
            "metrics": json.loads((tmp / "metrics.json").read_text()), "result": result, "scenario": sc,
            "bridge": json.loads((tmp / "bridge.json").read_text())}


def test_both_ends_survive_the_fuzz(fuzzed):
    r = fuzzed["report"]
    assert {role: sum(r[role]["sent"].values()) for role in COUNTS} == COUNTS
    assert fuzzed["alive"], "plant, autopilot or bridge ended before the fuzz did"
    assert fuzzed["statuses"] == (143, 0, 0)  # stopped on SIGTERM, cleanly (the plant's run incomplete: 128 + 15)
    assert not [e for e in fuzzed["errors"] if "Traceback" in e or "Error" in e], fuzzed["errors"]
    assert {role: r[role]["drops"] for role in COUNTS} == dict.fromkeys(COUNTS, 0)  # every datagram was received
    assert fuzzed["bridge"]["dropped"] == 0
    c = fuzzed["metrics"]["counts"]
    assert (c["link_plant_end"]["kernel_drops"], c["link_autopilot_end"]["kernel_drops"]) == (0, 0)  # behind the proxy
    assert (c["watchdog_trips"], c["failsafe_entries"], c["autopilot"]["restarts"]) == (0, 0, 0)
    g = c["gcs"]  # no command, mode, parameter or mission from the fuzz was taken
    assert (g["armed"], g["mode"], g["parameter_writes"], g["commands"], g["missions"]) == (True, "AUTO", 0, {}, {})


def test_trajectory_is_unchanged_by_the_fuzz(fuzzed):
    got = fuzzed["result"]
    n = len(got.states["t"])
    assert n > 100
    ref = inprocess.run(fuzzed["scenario"].with_duration(n * fuzzed["scenario"].sensor_period), "paper")
    m = min(n, len(ref.states["t"]))
    for key in ("t", "x", "y", "psi", "u", "v", "r", "phi_u", "phi_r", "tau_u", "tau_r"):
        np.testing.assert_array_equal(got.states[key][:m], ref.states[key][:m], err_msg=key)
    applied = got.setpoints["time_usec"]
    assert len(applied) > 3 and np.all(np.diff(applied) > 0)  # each set-point once, in order
    ref_applied = ref.setpoints["time_usec"]
    np.testing.assert_array_equal(applied[:len(ref_applied)], ref_applied[:len(applied)])


def test_fuzz_into_the_bridge_publishes_nothing_but_the_run(fuzzed):
    published = fuzzed["bridge"]["published"]
    n = len(fuzzed["result"].states["t"])
    assert n - 1 <= published["msv/1/state"] <= n  # (the plant's stop may fall between record and tap)
    applied = fuzzed["metrics"]["counts"]["plant"]["setpoints_applied"]
    assert applied - 1 <= published["msv/1/setpoint"] <= applied
    # (named values are off in this run: a tracking key could only be the fuzz's)
    assert all(key.startswith("msv/1/") and "/tracking/" not in key for key in published), published


@pytest.mark.parametrize("role", list(COUNTS))
def test_every_fuzz_datagram_is_counted_by_cause(fuzzed, role):
    sent = fuzzed["report"][role]["sent"]
    counts = fuzzed["bridge"] if role == "bridge" else fuzzed["metrics"]["counts"][role]  # the bridge: its stats
    rejected, refused = counts["rejected"], counts["refused"]
    expect_rejected = sum(n for c, n in sent.items() if CATEGORIES[role][c][0] == "rejected")
    assert sum(rejected.values()) == expect_rejected  # the link's own traffic is never rejected
    any_cause = sent["random bytes"]
    for category, (counter, cause) in CATEGORIES[role].items():
        if cause is None:
            continue
        n = sent[category]
        assert n > 0, category
        got = (rejected if counter == "rejected" else refused).get(cause, 0)
        if counter == "rejected":
            assert n <= got <= n + any_cause, (category, got, n)  # random bytes fall under any cause
        else:
            assert got == n, (category, got, n)
    fuzz_refused = {k: v for k, v in refused.items() if k not in LEGIT_CAUSES[role]}
    assert sum(fuzz_refused.values()) == sum(n for c, n in sent.items() if CATEGORIES[role][c][0] == "refused")


def test_nan_and_out_of_range_setpoints_are_refused_never_applied():
    sc = load("paper")
    node = PlantNode(sc)
    forger = Forger("plant", 3)
    for category in ("bad set-point", "future set-point"):
        for _ in range(200):
            assert node.handle(make(forger, category)) == 0
    assert node.setpoints_applied == 0 and node.plant.phi == (0.0, 0.0)
    assert node.refused["non-finite or out-of-range set-point"] == 200
    assert node.refused["set-point from the future"] == 200
    # a good one after all that is applied
    good = node.codec.setpoint(0, 10.0, 1.0, node.scale_u, node.scale_r, False)
    assert node.handle(good) == 1 and node.setpoints_applied == 1
