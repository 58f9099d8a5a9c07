"""The autopilot's state estimator (autopilot.estimator) on the plant's sensors: its error
is consistent with its covariance (NEES inside chi-square bounds over Monte Carlo runs), it
coasts through a short GNSS outage, it refuses outliers, and it goes unhealthy (the
autopilot's failsafe) when GNSS is lost for too long. Also: cs2-hil in lockstep equals
in-process."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from autopilot.estimator import Estimator
from bridge import inprocess, launch
from bridge.scenario import load
from plant_sim.node import build_plant, build_sensors
from plant_sim.sensors import wrap

SCENARIO = load("cs2-hil")


def drive(seed: int, seconds: float, sensors_cfg=None, estimator=None):
    """Open-loop manoeuvre of the cs2-hil plant with its sensors fed to a fresh estimator;
    yields (t, truth state, truth biases, estimator) after each sample's updates."""
    sc = SCENARIO if sensors_cfg is None else dataclasses.replace(SCENARIO, sensors=sensors_cfg)
    sc = dataclasses.replace(sc, sensors={**sc.sensors, "seed": seed})
    plant, sensors = build_plant(sc), build_sensors(sc)
    est = Estimator(estimator or sc.estimator)
    for k in range(int(round(seconds / sc.dt))):
        t = plant.t
        plant.set_command(1.0 + 0.8 * math.sin(0.2 * t), 0.6 * math.sin(0.15 * t + seed))
        reading = sensors.read(k, t, plant.state, plant.acceleration)
        est.sample(t, reading.imu, reading.compass, reading.fix_tuples)
        imu = sensors.imu
        yield t, plant.state, (imu.gyro.bias, imu.accel[0].bias, imu.accel[1].bias), est
        plant.step()


def error(state, biases, est) -> np.ndarray:
    x, y, psi, u, v, _ = state
    truth = np.array([x, y, psi, u, v, *biases])
    e = est.s - truth
    e[2] = wrap(e[2])
    return e


def test_nees_inside_chi_square_bounds_over_monte_carlo_runs():
    """Bar-Shalom's test: the NEES averaged over M runs, times M, is chi-square with M n
    degrees of freedom; the average stays inside the 99 % two-sided interval for at least
    95 % of the samples (after the first 5 s), and its mean over time near n."""
    runs, seconds, n = 8, 40.0, 8
    nees = []
    for seed in range(runs):
        row = []
        for t, state, biases, est in drive(seed, seconds):
            if t >= 5.0 and est.ready and round(t * 100) % 10 == 0:
                e = error(state, biases, est)
                row.append(float(e @ np.linalg.solve(est.P, e)))
        nees.append(row)
    mean = np.mean(np.array(nees), axis=0)
    lo, hi = chi2.ppf(0.005, runs * n) / runs, chi2.ppf(0.995, runs * n) / runs
    inside = np.mean((mean >= lo) & (mean <= hi))
    assert inside >= 0.95, (inside, float(np.mean(mean)))
    assert 0.7 * n <= float(np.mean(mean)) <= 1.3 * n


def test_coasts_through_a_short_outage_and_fails_safe_on_a_long_one():
    cfg = SCENARIO.sensors
    short = {**cfg, "gnss": {**cfg["gnss"], "outage_starts": [10.0], "outage_duration": 1.0}}
    worst = 0.0
    for t, state, biases, est in drive(1, 14.0, short):
        assert est.healthy or t < 0.2
        if 10.0 <= t <= 11.2:
            worst = max(worst, math.hypot(*error(state, biases, est)[:2]))
    assert 0.0 < worst < 0.05  # dead reckoning on the IMU for 1 s
    long = {**cfg, "gnss": {**cfg["gnss"], "outage_starts": [10.0], "outage_duration": 10.0}}
    states = [(t, est.healthy) for t, _, _, est in drive(1, 16.0, long)]
    unhealthy = [t for t, ok in states if not ok and t > 1.0]
    assert unhealthy and unhealthy[0] == pytest.approx(10.0 + 0.11 + SCENARIO.estimator.gnss_timeout, abs=0.15)


def test_outlier_fix_refused_and_counted():
    est = None
    for t, state, biases, est in drive(2, 5.0):
        pass
    before = dict(est.counts)
    x, y = est.s[0], est.s[1]
    est.gnss(est.t, True, x + 3.0, y, 0.0, 0.0, None)  # 3 m off: far outside the gate
    assert est.counts["gnss_rejected"] == before["gnss_rejected"] + 1
    assert est.s[0] == pytest.approx(x)


def test_cs2_hil_lockstep_equals_inprocess(tmp_path):
    short = SCENARIO.with_duration(3.0)
    over_udp = launch.run(short, "paper", "lockstep", tmp_path, gcs=())
    ref = inprocess.run(short, "paper")
    for key in ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"):
        np.testing.assert_array_equal(over_udp.states[key], ref.states[key], err_msg=key)
    for key in ("x_hat", "y_hat", "psi_hat", "fired_u", "fired_r"):
        np.testing.assert_array_equal(over_udp.log[key], ref.log[key], err_msg=key)
    assert over_udp.counts["autopilot"]["estimator"]["gnss_accepted"] >= 25


def test_telemetry_has_the_truth_the_sensors_and_the_estimate(tmp_path):
    """docs/telemetry.md: with sensors, msv/1/state is the truth (the plant's tap), the
    sensors come as hil_gps and hil_sensor, and the estimate as local_position_ned; the
    estimate is within a few centimetres of the truth at the same simulated time. In real time:
    the ground-station streams are wall-clock rates (LOCAL_POSITION_NED 5 Hz), so a lockstep run
    faster than real time leaves it a sample or two, by luck past the first second."""
    import json
    r = launch.run(SCENARIO.with_duration(4.0), "paper", "realtime", tmp_path, telemetry=True, gcs=())
    keys = r.counts["telemetry"]["keys"]
    for key in ("msv/1/state", "msv/1/hil_gps", "msv/1/hil_sensor", "msv/1/local_position_ned"):
        assert keys[key]["samples"] > 0, key
    truth, estimate = {}, []
    with open(tmp_path / "telemetry" / "telemetry.jsonl") as fh:
        for line in fh:
            rec = json.loads(line)
            p = rec["sample"]
            if rec.get("key") == "msv/1/state":
                truth[round(p["t_sim"], 2)] = (p["x"], p["y"])
            elif rec.get("key") == "msv/1/local_position_ned" and p["time_boot_ms"] > 1000:
                estimate.append((round(p["time_boot_ms"] * 1e-3, 2), p["x"], p["y"]))
    assert estimate
    for t, x, y in estimate:
        tx, ty = truth[t]
        assert math.hypot(x - tx, y - ty) < 0.05


def test_output_predictor_blends_the_fixes_in():
    """With tau_out the controller's position moves smoothly at a fix while the filter's state
    steps; both stay within millimetres of each other and of the truth."""
    steps_state, steps_out, gaps = [], [], []
    prev = None
    for t, state, biases, est in drive(3, 10.0):
        if t < 2.0:
            prev = None
            continue
        now = (float(est.s[0]), est.state[0])
        if prev is not None:
            steps_state.append(abs(now[0] - prev[0]))
            steps_out.append(abs(now[1] - prev[1]))
        gaps.append(abs(now[1] - state[0]))
        prev = now
    def jerk(steps):  # 99th percentile of the step-to-step change of the per-sample motion
        return np.percentile(np.abs(np.diff(steps)), 99)

    assert jerk(steps_out) < 0.5 * jerk(steps_state)
    assert max(gaps) < 0.02


def test_compass_heading_source_instead_of_dual_antenna():
    """heading.source = "compass": heading comes in HIL_SENSOR at its own rate (here 20 Hz,
    0.02 rad noise, 0.01 rad bias); the estimate stays healthy and within the compass's error."""
    cfg = SCENARIO.sensors
    compass = {**cfg, "heading": {"source": "compass", "rate": 20.0, "std": 0.02, "bias": 0.01}}
    errors = []

    def fed(seed):
        sc = dataclasses.replace(SCENARIO, sensors={**compass, "seed": seed})
        plant, sensors = build_plant(sc), build_sensors(sc)
        est = Estimator(dataclasses.replace(sc.estimator, sd_heading=0.02))
        for k in range(2000):
            t = plant.t
            plant.set_command(1.0, 0.4 * math.sin(0.2 * t))
            rd = sensors.read(k, t, plant.state, plant.acceleration)
            assert all(f.heading is None for f in rd.fixes)
            est.sample(t, rd.imu, rd.compass, rd.fix_tuples)
            if t > 5.0:
                assert est.healthy
                errors.append(wrap(est.s[2] - plant.state[2]))
            plant.step()
    fed(4)
    assert abs(np.mean(errors) - 0.01) < 0.01  # the compass's bias is not observable: it stays
    assert np.std(errors) < 0.01


def test_long_gnss_outage_stops_the_boat_and_control_resumes_after():
    """Through the autopilot node (in-process link): a 6 s outage makes the estimate unhealthy
    after gnss_timeout; the autopilot sends one zero set-point, says so, and resumes when
    fixes come back."""
    cfg = SCENARIO.sensors
    sc = dataclasses.replace(SCENARIO, sensors={**cfg, "gnss": {**cfg["gnss"], "outage_starts": [20.0],
                                                                 "outage_duration": 6.0}}).with_duration(35.0)
    r = inprocess.run(sc, "paper")
    est = r.counts["autopilot"]["estimator"]
    assert est["failsafes"] == 1 and est["gnss_no_fix"] == 60
    sp = r.setpoints
    # the last fix before the outage (valid at 19.9 s) arrived at 20.01 s; unhealthy past the timeout
    t_stop = 20.01 + sc.estimator.gnss_timeout
    zero = (np.abs(sp["t"] - t_stop) <= 0.011) & (sp["phi_u"] == 0.0) & (sp["phi_r"] == 0.0)
    assert zero.sum() == 1  # the one zero set-point at the failsafe
    assert not ((sp["t"] > t_stop + 0.011) & (sp["t"] < 26.1)).any()  # nothing more until fixes return
    assert (sp["t"] >= 26.11 - 1e-9).sum() > 10  # control resumed with the first fix after it (26.0 + 0.11 s)
