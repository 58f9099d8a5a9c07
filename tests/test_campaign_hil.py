"""Campaigns fly the realistic boat: runs with sensors, the estimator and thrusters go through
the batch engine as the ideal boat's do (runs whose sensors differ in schedule through the
single-run core); thruster, sensor-grade, mass and path keys are drawn per run; a row equals
its printed single re-run (the trajectory's figures exactly, the sums of its RMS and means to
1e-9); the report draws categories per category."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from autopilot import variants
from bridge.campaign import single, spec
from bridge.config import load_toml

CAMPAIGNS = Path(spec.__file__).resolve().parent.parent / "campaigns"

HIL = """
[campaign]
name = "hil"
scenario = "cs2-hil"
controllers = ["noise-aware", "paper"]
runs = 2
seed = 3

[set]
"scenario.duration" = 10.0
"scenario.settle_time" = 2.0

[vary."thrusters.surge.time_constant"]
uniform = [0.5, 1.5]
relative = true
also = ["thrusters.surge.time_constant_reverse"]

[vary."thrusters.yaw.rate"]
log_uniform = [0.5, 2.0]
relative = true
also = ["thrusters.yaw.rate_reverse"]

[vary."sensors.gnss.grade"]
grid = ["rtk", "standard"]

[vary."sensors.seed"]
integers = [0, 1000000]

[vary."disturbance.scale"]
uniform = [0.0, 2.0]

[vary."plant.overrides.m"]
uniform = [0.7, 1.3]
relative = true
also = ["plant.overrides.I_z"]

[vary."reference"]
choice = [{kind = "circle", radius = 4.0, speed = 0.2, center = [4.0, 0.0]},
          {kind = "sinusoid", amplitude = 1.0, wavelength = 15.0, speed = 0.2}]
"""
RERUN_CLOSE = ("rms_position_error_m", "rms_heading_error_rad", "mean_inter_event_s")  # sums in another order
RERUN_EQUAL = [k for k in single.METRICS if k not in ("diverged", "wall_time_s", "steps_per_s") + RERUN_CLOSE]


def _write(tmp_path, text: str):
    path = tmp_path / "hil.toml"
    path.write_text(text)
    return path


def test_realistic_keys_are_drawn_per_run(tmp_path):
    camp = spec.load(_write(tmp_path, HIL))
    assert camp.paths == {"noise-aware": "batch", "paper": "batch"}  # sensors, estimator and thrusters
    for i, d in enumerate(camp.draws):
        sc = camp.scenario(i)
        surge, yaw = sc.thrusters
        # one factor on lag ahead and astern (cs2-hil: 0.1 s and 0.15 s) ...
        assert surge.time_constant_reverse / 0.15 == pytest.approx(surge.time_constant / 0.1, rel=1e-12)
        # ... and on a reverse rate the file leaves to default to the ahead one (6 N m/s)
        assert yaw.rate == yaw.rate_reverse == d["thrusters.yaw.rate"] and 3.0 <= yaw.rate <= 12.0
        assert sc.sensors["gnss"]["grade"] == ("rtk", "standard")[i % 2]
        assert sc.sensors["gnss"]["position_std"] == {"rtk": 0.0085, "standard": 0.4}[sc.sensors["gnss"]["grade"]]
        assert sc.sensors["seed"] == d["sensors.seed"]
        assert sc.coefficients.I_z / 1.76 == pytest.approx(sc.coefficients.m / 23.8, rel=1e-12)  # one factor
    assert camp.draws[0]["sensors.seed"] != camp.draws[1]["sensors.seed"]


def test_every_variant_takes_the_batch_path_on_the_ideal_boat(tmp_path):
    text = HIL.replace('scenario = "cs2-hil"', 'scenario = "paper"').split("[vary.")[0]
    listed = '["noise-aware", "paper"]'
    camp = spec.load(_write(tmp_path, text.replace(listed, json.dumps(list(variants.VARIANTS)))))
    assert camp.paths == {c: "batch" for c in variants.VARIANTS}  # no [sensors], no [thrusters]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    d = tmp_path_factory.mktemp("hil")
    path = _write(d, HIL)
    p = subprocess.run([sys.executable, "-m", "bridge.cli", "campaign", str(path), "--out", str(d / "out"),
                        "--workers", "1"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return d / "out", p


def test_the_realistic_path_runs_sensors_estimator_thrusters_and_noise_aware(flown):
    out, p = flown
    assert "hil: 4/4 runs" in p.stderr and "batch engine" in p.stderr  # progress, and which path
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    assert sorted((r["controller"], r["run"]) for r in rows) == [(c, i) for c in ("noise-aware", "paper")
                                                                  for i in range(2)]
    assert all(r["path"] == "batch" and r["setpoint_messages"] > 0 for r in rows)
    est = {(r["controller"], r["in.sensors.gnss.grade"]): r["rms_est_x_m"] for r in rows}
    for c in ("noise-aware", "paper"):  # the estimator ran on what the drawn receiver measured
        assert 0 < est[c, "rtk"] < 0.05 < est[c, "standard"]
    assert all(0 < r["rms_est_track_m"] < math.inf for r in rows)  # what the controller saw of its tracking
    assert all(r["saturated_fraction"] is not None and math.isfinite(r["rms_position_error_m"]) for r in rows)


def test_a_row_equals_its_printed_single_rerun(flown):
    out, _ = flown
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    command = next(c for c in (out / "worst" / "commands.txt").read_text().splitlines() if "noise-aware" in c)
    words = command.split()
    assert words[:2] == ["msv-hil", "run"] and "--transport" in words
    p = subprocess.run([sys.executable, "-m", "bridge.cli", *words[1:]], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "worst" / words[-1].rsplit("/", 1)[-1] / "metrics.json").read_text())
    run = int(words[2].rsplit("run", 1)[1].removesuffix(".toml"))
    row = next(r for r in rows if r["controller"] == "noise-aware" and r["run"] == run)
    for key in RERUN_EQUAL:
        assert row[key] == m[key], key  # the same kernels on the same scenario: the same trajectory
    for key in RERUN_CLOSE + tuple(k for k in row if k.startswith("rms_est_")):
        assert abs(row[key] - m[key]) <= 1e-9, key


def test_categories_are_drawn_per_category(flown):
    out, _ = flown
    assert (out / "figures" / "rms_by_category.png").stat().st_size > 10_000
    page = (out / "campaign.md").read_text()
    assert "### By sensors.gnss.grade" in page and "| standard | paper |" in page
    assert "p95 RMS (m) | holds 1 cm | holds 2 cm | holds 5 cm" in page
    assert "### What the controller saw, by sensors.gnss.grade" in page and "| seen: median / p95 RMS (m) |" in page
    assert "rms_by_category.png" in page


def test_the_packaged_realistic_campaign_is_the_issues():
    """bridge/campaigns/realistic.toml: >= 2,000 runs of 200 s of cs2-hil, every run on the
    batch engine, the variations asked for; the estimator is told each receiver's accuracy."""
    path = CAMPAIGNS / "realistic.toml"
    doc = load_toml(path)
    head = doc["campaign"]
    assert head["scenario"] == "cs2-hil" and head["runs"] * len(head["controllers"]) >= 2000
    assert set(head["controllers"]) == {"paper", "no-sat-comp", "periodic", "noise-aware", "paper-aw",
                                        "noise-aware-aw"}
    assert set(doc["vary"]) >= {"thrusters.surge.time_constant", "thrusters.surge.rate", "thrusters.yaw.time_constant",
                                "thrusters.yaw.rate", "autopilot.actuators.time_scale",
                                "autopilot.actuators.rate_scale", "sensors.gnss.grade", "sensors.seed",
                                "plant.overrides.m", "plant.overrides.I_z", "disturbance.scale",
                                "disturbance.random.seed", "reference"}
    camp = spec.load(path)
    assert set(camp.paths.values()) == {"batch"} and camp.scenario(0).duration == 200.0
    assert {(d["sensors.gnss.grade"], d["estimator.sd_pos"]) for d in camp.draws} == {("rtk", 0.0085),
                                                                                     ("standard", 1.3)}
    assert {d["reference"]["kind"] for d in camp.draws} == {"circle", "sinusoid", "figure_eight"}


def test_the_packaged_thrusters_campaign_is_the_realistic_one_without_sensing():
    """bridge/campaigns/thrusters.toml: realistic.toml's draws less the receiver, on cs2-hil-truth,
    every run on the batch engine."""
    camp = spec.load(CAMPAIGNS / "thrusters.toml")
    realistic = load_toml(CAMPAIGNS / "realistic.toml")
    assert camp.base["scenario"]["name"] == "cs2-hil-truth" and camp.scenario(0).duration == 200.0
    assert set(camp.paths.values()) == {"batch"} and camp.runs * len(camp.controllers) == 3000
    assert list(camp.controllers) == realistic["campaign"]["controllers"]
    assert set(camp.vary) == set(realistic["vary"]) - {"sensors.gnss.grade", "sensors.seed"}
    assert all(camp.scenario(i).thrusters is not None and not camp.scenario(i).sensing for i in range(3))


def test_categories_are_told_from_numbers_and_the_deciding_one_splits_the_page(tmp_path):
    import numpy as np
    from bridge.campaign import report
    rng = np.random.default_rng(1)
    n = 60
    grade = np.array(["rtk", "standard"] * (n // 2), dtype=object)
    kind = np.array(["circle", "sinusoid", "figure_eight"] * (n // 3), dtype=object)
    lag = rng.uniform(0.05, 0.15, n)
    rms = np.where(grade == "rtk", 0.01, 1.0) * (1 + 5 * lag) * rng.uniform(0.9, 1.1, n)
    rows = {"controller": np.array(["paper"] * n, dtype=object), "in.sensors.gnss.grade": grade,
            "in.reference.kind": kind, "in.thrusters.surge.time_constant": lag.astype(object),
            "in.thrusters.surge.time_constant_reverse": (1.5 * lag).astype(object),
            "in.sensors.seed": rng.integers(0, 1000, n).astype(object), "rms_position_error_m": rms.astype(object)}
    assert report.categorical_inputs(rows) == ["in.reference.kind", "in.sensors.gnss.grade"]
    assert report.split_of(rows, "paper") == "in.sensors.gnss.grade"  # the grade decides, not the path
    assert [t for t, _ in report.subsets(rows, "paper")] == [" (sensors.gnss.grade rtk)",
                                                            " (sensors.gnss.grade standard)"]
    # a key drawn with another (also) and a seed are not inputs to plot twice or at all
    assert report.top_numeric(rows, "paper", 3) == ["in.thrusters.surge.time_constant"]
    path = report.category_figure(rows, ["paper"], tmp_path / "c.png")
    assert path.stat().st_size > 10_000
