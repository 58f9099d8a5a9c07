"""Fuzzed datagrams into both ends of a lockstep run: nothing crashes, nothing used, all counted.

A separate process (`bridge.fuzz`) sends 50,000 datagrams into the plant's port and
50,000 into the autopilot's, as fast as their queues drain, while plant and autopilot run
lockstep on real UDP. None of the fuzz is a usable set-point or telemetry sample, so the
trajectory must be the in-process one bit for bit, and every fuzz datagram must be counted
in metrics.json under the cause its category names.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bridge import inprocess, launch
from bridge.fuzz import CATEGORIES, Forger, make
from bridge.link import free_udp_ports
from bridge.results import write_metrics
from bridge.scenario import load
from plant_sim.node import PlantNode
from tests.procs import Procs

PER_PORT = 50_000
# refusals the link's own traffic causes in lockstep (answers to resent telemetry)
LEGIT_CAUSES = {"plant": {"stale or duplicate set-point"}, "autopilot": {"repeated telemetry"}}


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    """A lockstep run fuzzed on both ports, stopped once the fuzz is done: (report, metrics, result)."""
    tmp = tmp_path_factory.mktemp("fuzz")
    sc = load("paper")
    plant_port, ap_port = free_udp_ports(2)
    rec = tmp / "records"
    common = ("--scenario", sc.file, "--duration", "3600", "--clock", "lockstep", "--out", str(rec))
    # liveness timeouts well above any stall a shared CPU gives, so that only the fuzz could trip them
    with Procs() as procs:
        ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(plant_port),
                         "--telemetry-timeout", "5")
        ap.wait_for("READY")
        plant = procs.start("plant_sim.process", *common, "--port", str(plant_port),
                            "--autopilot-port", str(ap_port), "--watchdog-timeout", "5")
        plant.wait_for("READY")
        fuzz = procs.start("bridge.fuzz", "--plant-port", str(plant_port), "--autopilot-port", str(ap_port),
                           "--count", str(PER_PORT), "--seed", "8")
        report = json.loads(fuzz.wait_for("DONE", timeout=180).split(" ", 1)[1])
        alive = plant.p.poll() is None and ap.p.poll() is None  # the run outlasted the fuzz
        statuses = plant.stop(), ap.stop()
        errors = plant.output("err") + ap.output("err")
    n = len(np.load(rec / "plant.npz")["t"])
    result = launch.collect(sc.with_duration(n * sc.sensor_period), "paper", "lockstep", rec, math.nan)
    write_metrics(result, tmp / "metrics.json")
    return {"report": report, "alive": alive, "statuses": statuses, "errors": errors,
            "metrics": json.loads((tmp / "metrics.json").read_text()), "result": result, "scenario": sc}


def test_both_ends_survive_the_fuzz(fuzzed):
    r = fuzzed["report"]
    assert sum(r["plant"]["sent"].values()) == PER_PORT and sum(r["autopilot"]["sent"].values()) == PER_PORT
    assert fuzzed["alive"], "plant or autopilot ended before the fuzz did"
    assert fuzzed["statuses"] == (0, 0)  # both stopped on SIGTERM, cleanly
    assert not [e for e in fuzzed["errors"] if "Traceback" in e or "Error" in e], fuzzed["errors"]
    assert r["plant"]["drops"] == 0 and r["autopilot"]["drops"] == 0  # every datagram sent was received
    c = fuzzed["metrics"]["counts"]
    assert (c["watchdog_trips"], c["failsafe_entries"], c["autopilot"]["restarts"]) == (0, 0, 0)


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


@pytest.mark.parametrize("role", ["plant", "autopilot"])
def test_every_fuzz_datagram_is_counted_by_cause_in_metrics(fuzzed, role):
    sent = fuzzed["report"][role]["sent"]
    counts = fuzzed["metrics"]["counts"][role]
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
