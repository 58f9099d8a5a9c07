"""The fault proxy between plant and autopilot: loss, delay, duplication, reordering, bursts.

Real processes on real UDP sockets; the proxy (bridge.link.faultproxy) is a process too.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from bridge import cli, degradation, inprocess, launch
from bridge.link.faultproxy import Direction, Faults
from bridge.scenario import load


def _strictly_increasing(result) -> bool:
    t = result.setpoints["time_usec"]
    return len(t) > 3 and bool(np.all(np.diff(t) > 0))


def test_loss_model_is_seeded_and_has_its_rate_and_bursts():
    def losses(faults, n=20_000):
        d = Direction(faults, "plant->autopilot")
        return [not d.releases(0.0) for _ in range(n)]

    f = Faults(loss=0.2, burst=5.0, seed=3)
    a, b = losses(f), losses(f)
    assert a == b  # seeded
    assert losses(dataclasses.replace(f, seed=4)) != a
    assert abs(np.mean(a) - 0.2) < 0.02
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, a, 0])))[::2]  # lengths of loss runs
    assert 4.0 < runs.mean() < 6.0  # mean burst length 5
    single = losses(Faults(loss=0.2, seed=3))
    assert np.diff(np.flatnonzero(np.diff(np.r_[0, single, 0])))[::2].mean() < 1.5


def test_lockstep_through_a_bad_link_equals_inprocess(tmp_path):
    """Loss, jitter, duplicates and reordering both ways: lockstep recovers every sample by
    resending, and refuses every stale, duplicated or reordered frame, so the trajectory is
    the in-process one bit for bit."""
    sc = load("paper").with_duration(1.5)
    faults = Faults(loss=0.15, jitter_ms=2.0, duplicate=0.2, reorder=0.2, reorder_ms=5.0, seed=11)
    r = launch.run(sc, "paper", "lockstep", tmp_path, faults=faults, gcs=())
    ref = inprocess.run(sc, "paper")
    for key in ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"):
        np.testing.assert_array_equal(r.states[key], ref.states[key], err_msg=key)
    np.testing.assert_array_equal(r.setpoints["time_usec"], ref.setpoints["time_usec"])
    assert _strictly_increasing(r)  # each set-point applied once, in order
    f = r.counts["faults"]
    for direction in ("plant_to_autopilot", "autopilot_to_plant"):
        assert f[direction]["lost"] > 0 and f[direction]["duplicated"] > 0 and f[direction]["reordered"] > 0
    # the run's link is signed: a copy repeats a signature time stamp, refused as a replay
    assert r.counts["plant"]["rejected"]["bad signature"] > 0
    assert r.counts["resends"] > 0


def test_realtime_duplicates_and_reordering_apply_each_setpoint_once_in_order(tmp_path):
    sc = load("paper").with_duration(4.0)
    faults = Faults(duplicate=0.3, reorder=0.3, reorder_ms=30.0, jitter_ms=5.0, seed=5)
    r = launch.run(sc, "paper", "realtime", tmp_path, faults=faults, gcs=())
    c = r.counts
    assert _strictly_increasing(r)
    # copies and late frames arrived and were refused: on the run's signed link as replays (their
    # signature time stamps are not newer than the last one taken), else by time_usec
    assert c["plant"]["rejected"]["bad signature"] > 0
    assert c["autopilot"]["rejected"]["bad signature"] > 0  # late telemetry refused, not taken for a restart
    assert c["autopilot"]["restarts"] == 0
    assert c["plant"]["setpoints_applied"] <= c["autopilot"]["setpoints_sent"]


@pytest.fixture(scope="module")
def degraded(tmp_path_factory):
    sc = load("paper").with_duration(6.0)  # 600 samples a rate: the checks are relative to the clean run
    sc = dataclasses.replace(sc, settle_time=3.0)
    out = tmp_path_factory.mktemp("degradation")
    return out, degradation.study(sc, out, seed=2)


def test_realtime_run_stays_bounded_at_5_20_and_50_percent_loss(degraded):
    _, rows = degraded
    clean = rows[0]
    assert [r["loss"] for r in rows] == [0.0, *degradation.LOSSES]
    for r in rows:
        assert r["samples"] == 600  # every step ran
        assert math.isfinite(r["rms_position_error_m"])
        assert r["max_position_error_m"] < clean["max_position_error_m"] + 1.0  # bounded: within 1 m of clean
        assert r["rms_vs_clean"] < 2.0
    for r in rows[1:]:
        for direction in ("plant_to_autopilot", "autopilot_to_plant"):
            d = r["faults"][direction]
            assert abs(d["lost"] / d["received"] - r["loss"]) < 0.08  # the proxy lost what it was asked to
        assert r["setpoints_applied"] < r["setpoints_sent"]
    assert rows[-1]["setpoints_applied"] < rows[1]["setpoints_applied"]  # the degradation is reported


def test_degradation_table_and_figure_are_written(degraded):
    out, rows = degraded
    table = (out / "degradation.md").read_text()
    assert table.count("\n| ") == len(rows) + 1 and "rms_vs_clean" in table
    assert json.loads((out / "degradation.json").read_text())["rows"][2]["loss"] == 0.2
    assert (out / "loss_vs_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_msv_hil_run_takes_fault_options_and_reports_them(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "paper", "--no-gcs", "--clock", "realtime",
                        "--duration", "2", "--settle-time", "1", "--loss", "0.2", "--burst", "2", "--duplicate", "0.1", "--reorder", "0.1",
                        "--delay-ms", "3", "--fault-seed", "7", "--compare", "none", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    faults = json.loads((out / "metrics.json").read_text())["counts"]["faults"]
    assert faults["faults"]["loss"] == 0.2 and faults["faults"]["seed"] == 7
    assert faults["plant_to_autopilot"]["lost"] > 0 and faults["autopilot_to_plant"]["forwarded"] > 0


@pytest.mark.parametrize("option", [["--loss", "1.5"], ["--burst", "0.5"], ["--delay-ms", "-1"]])
def test_bad_fault_option_exits_2(tmp_path, capsys, option):
    # in process (msv-hil's main, as tests/test_bad_input.py calls it): refused before anything starts
    assert cli.main(["run", "paper", "--no-gcs", "--clock", "realtime", *option, "--out", str(tmp_path / "out")]) == 2
    assert option[0].lstrip("-").replace("-", "_").split("_")[0] in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.soak
@pytest.mark.parametrize("burst", [1.0, 10.0], ids=["independent", "bursts of 10"])
def test_soak_two_minutes_bounded_at_every_loss_rate(tmp_path, burst):
    """The figure's runs (docs/reliability.md): 120 s real time per loss rate, errors after 60 s."""
    sc = load("paper").with_duration(120.0)
    rows = degradation.study(sc, tmp_path, burst=burst)
    for r in rows:
        assert r["samples"] == sc.samples
        assert r["max_position_error_m"] < 1.0  # bounded: a fifth of the circle's radius, after 60 s
        assert r["rms_position_error_m"] < 0.25
