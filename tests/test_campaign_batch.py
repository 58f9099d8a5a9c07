"""The batch engine gives, per boat, what `msv-hil run --transport inprocess` gives for the
same scenario (the single-run core's campaign row, bridge.campaign.single): the same columns,
equal events, set-points and divergence, RMS and every error metric to 1e-9, on sampled
boats of every controller variant (drawn boats: mass, inertia, coefficients, the controller's
model, the -aw variants' actuator model, seas with random multisines, currents, initial
offsets, every reference kind, both guidance forms). Both run the same compiled kernels of
the autopilot core and the plant core's own RK4, so each boat's trajectory is its single run's
bit for bit: the maxima, the final error, the events and the saturated share are equal; only
the sums of the RMS and mean metrics are added in another order (at most 2.7e-15 measured)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from autopilot.reference import REFERENCES, reference_at, reference_from
from autopilot.variants import VARIANTS
from bridge.campaign import single, spec
from bridge.campaign.engine import simulate
from bridge.campaign.reference import BatchReference

CAMPAIGN = """
[campaign]
name = "equal"
scenario = "cs2-realistic"
controllers = ["paper"]
runs = 6
seed = 1

[set]
"scenario.duration" = 8.0
"scenario.settle_time" = 3.0
"controller.sway_form" = {sway_form}
"autopilot.actuators.tc_u" = 0.25
"autopilot.actuators.rate_r" = 3.0
"autopilot.actuators.deadband_u" = 1.0
"autopilot.actuators.step_u" = 0.5

[vary."plant.overrides.m"]
uniform = [0.7, 1.3]
relative = true

[vary."plant.overrides.I_z"]
uniform = [0.7, 1.3]
relative = true

[vary."plant.coefficients"]
choice = ["A", "B"]

[vary."controller.m_u"]
uniform = [0.7, 1.3]
relative = true

[vary."disturbance.scale"]
uniform = [0.0, 2.0]

[vary."disturbance.random.seed"]
integers = [0, 1000]

[vary."plant.initial_state[1]"]
uniform = [-1.0, 1.0]

[vary."autopilot.actuators.time_scale"]
uniform = [0.5, 2.0]

[vary."trigger.dwell"]
grid = [0.02, 0.08]

[vary."plant.current"]
grid = [{{speed = 0.0}}, {{speed = 0.05, direction = 1.0}}]

[vary."reference"]
choice = [{{kind = "circle", radius = 4.0, speed = 0.2, center = [4.0, 0.0]}},
          {{kind = "sinusoid", amplitude = 1.0, wavelength = 15.0, speed = 0.2}},
          {{kind = "figure_eight", size = 4.0, period = 90.0}},
          {{kind = "straight_line", heading = 0.5, speed = 0.2}}]
"""
EXACT = ("events_u", "events_r", "setpoint_messages", "steps", "samples", "diverged", "max_position_error_m",
         "final_position_error_m", "setpoint_share", "min_inter_event_s", "max_abs_tau_u_N", "max_abs_tau_r_Nm",
         "saturated_fraction")
CLOSE = ("rms_position_error_m", "rms_heading_error_rad", "mean_inter_event_s")


def _sampled(scs) -> list[int]:
    """One boat of each reference kind and of each current (the first), at least two."""
    first = {}
    for i, s in enumerate(scs):
        first.setdefault(("kind", s.reference["kind"]), i)
        first.setdefault(("current", s.current), i)
    return sorted(set(first.values()) | {len(scs) - 1})


@pytest.fixture(scope="module", params=[1, 0], ids=["sway-form-1", "sway-form-0"])
def campaign(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("equal") / "equal.toml"
    path.write_text(CAMPAIGN.format(sway_form=request.param))
    return spec.load(path)


@pytest.mark.parametrize("variant", VARIANTS)
def test_batch_equals_single_runs(campaign, variant):
    if campaign.base["controller"]["sway_form"] == 0 and variant in ("periodic", "static-trigger", "los-pid"):
        pytest.skip("the printed guidance form only changes the backstepping law; checked on paper, no-sat-comp")
    scs = [campaign.scenario(i) for i in range(campaign.runs)]
    assert len({s.reference["kind"] for s in scs}) == 4  # every kind of autopilot.reference
    batch = simulate(scs, variant)
    assert set(batch) == set(single.METRICS)
    assert not batch["diverged"].any()
    sampled = _sampled(scs)
    assert len({scs[i].current for i in sampled}) == 2
    for i in sampled:
        one = single.row(scs[i], variant)
        for key in EXACT:
            assert batch[key][i] == one[key], (variant, i, key)
        for key in CLOSE:
            a, b = float(batch[key][i]), one[key]
            assert b is not None and math.isfinite(a)
            assert abs(a - b) <= 1e-9, (variant, i, key, a, b)


def test_batch_references_equal_the_core(rng=np.random.default_rng(5)):
    specs = [{"kind": "circle", "radius": 3.0, "speed": -0.4, "center": (1.0, 2.0), "phase": 0.3},
             {"kind": "sinusoid", "amplitude": 1.5, "wavelength": 12.0, "speed": 0.3, "heading": 1.0},
             {"kind": "figure_eight", "size": 5.0, "period": 80.0, "center": (-1.0, 0.5)},
             {"kind": "straight_line", "start": (2.0, -1.0), "heading": -0.7, "speed": 0.25}]
    assert {s["kind"] for s in specs} == set(REFERENCES)
    batch = BatchReference(specs)
    for t in rng.uniform(0.0, 500.0, 50):
        for i, s in enumerate(specs):
            got = reference_at(batch.codes[i], batch.params[i], float(t))
            assert got == reference_from(s)(float(t))


def _thrusters_campaign(tmp_path):
    """bridge/campaigns/thrusters.toml cut to 3 draws of 8 s (thruster lag, rates, the autopilot's
    model, mass, sea and path drawn as the packaged file draws them)."""
    text = (Path(spec.__file__).resolve().parent.parent / "campaigns" / "thrusters.toml").read_text()
    text = re.sub(r"^runs = .*$", "runs = 3", text, flags=re.M)
    text += '\n[set]\n"scenario.duration" = 8.0\n"scenario.settle_time" = 3.0\n'
    path = tmp_path / "thrusters.toml"
    path.write_text(text)
    return spec.load(path)


@pytest.mark.parametrize("variant", VARIANTS)
def test_batch_equals_single_runs_with_thrusters(tmp_path, variant):
    """The boat's thrusters (lag, rate limit, deadband, quantisation, stepped with the plant) in
    the batch engine: each boat flies its single run's trajectory."""
    camp = _thrusters_campaign(tmp_path)
    assert set(camp.paths.values()) == {"batch"}
    scs = [camp.scenario(i) for i in range(camp.runs)]
    assert all(s.thrusters is not None and not s.sensing for s in scs)
    assert len({s.thrusters for s in scs}) == camp.runs
    batch = simulate(scs, variant)
    assert not batch["diverged"].any()
    for i, sc in enumerate(scs):
        one = single.row(sc, variant)
        for key in EXACT:
            assert batch[key][i] == one[key], (variant, i, key)
        for key in CLOSE:
            assert abs(float(batch[key][i]) - one[key]) <= 1e-9, (variant, i, key)


SENSED = """
[campaign]
name = "sensed"
scenario = "cs2-hil"
controllers = ["paper"]
runs = 4
seed = 2

[set]
"scenario.duration" = 9.0
"scenario.settle_time" = 3.0
{set}

[vary."sensors.gnss.grade"]
grid = ["rtk", "standard"]

[vary."sensors.seed"]
integers = [0, 1000000]

[vary."thrusters.surge.time_constant"]
uniform = [0.5, 1.5]
relative = true
also = ["thrusters.surge.time_constant_reverse"]

[vary."autopilot.actuators.rate_scale"]
log_uniform = [0.5, 2.0]

[vary."plant.overrides.m"]
uniform = [0.7, 1.3]
relative = true

[vary."disturbance.scale"]
uniform = [0.0, 2.0]

[vary."reference"]
choice = [{{kind = "circle", radius = 4.0, speed = 0.2, center = [4.0, 0.0]}},
          {{kind = "figure_eight", size = 4.0, period = 90.0}}]
"""
# (the [set] lines, the variants flown): a dual-antenna heading and an outage the estimate
# coasts through (1 s); a compass, and an outage longer than the estimator's gnss_timeout
# (3 s): the failsafe's zero set-point, then control again; telemetry at 20 Hz (5 plant steps
# a sample), the IMU at 20 Hz and an outage that ends between two clocks' roundings of a
# fix's time (1.1 + 1.8 s); an accelerometer so noisy that the autopilot refuses some HIL_SENSOR
SENSED_CASES = {
    "dual-antenna": ('"sensors.gnss.outage_starts" = [4.0]\n"sensors.gnss.outage_duration" = 1.0', VARIANTS),
    "compass-failsafe": ('"sensors.gnss.outage_starts" = [4.0]\n"sensors.gnss.outage_duration" = 3.5\n'
                         '"sensors.heading.source" = "compass"\n"sensors.heading.rate" = 20.0',
                         ("paper", "no-sat-comp", "noise-aware", "paper-aw", "noise-aware-aw")),
    "20-hz-outage-edge": ('"scenario.sensor_every" = 5\n"sensors.imu.rate" = 20.0\n'
                          '"sensors.gnss.outage_starts" = [1.1]\n"sensors.gnss.outage_duration" = 1.8',
                          ("paper", "noise-aware-aw")),
    "refused-readings": ('"sensors.imu.accel_noise_density" = 5.0', ("paper", "noise-aware-aw")),
}


@pytest.fixture(scope="module")
def sensed_campaigns(tmp_path_factory):
    out = {}
    for case, (lines, _) in SENSED_CASES.items():
        path = tmp_path_factory.mktemp("sensed") / f"{case}.toml"
        path.write_text(SENSED.format(set=lines))
        out[case] = spec.load(path)
    return out


@pytest.mark.parametrize("case, variant", [(c, v) for c, (_, vs) in SENSED_CASES.items() for v in vs])
def test_batch_equals_single_runs_with_sensors(sensed_campaigns, case, variant):
    """The realistic boat in the batch engine: each boat's sensors (its noise drawn ahead from
    its single run's generators), the wire's HIL_GPS and HIL_SENSOR and what the autopilot
    refuses of them, its estimator and the estimate's failsafe, with thrusters: each boat
    flies its single run's trajectory."""
    camp = sensed_campaigns[case]
    assert set(camp.paths.values()) == {"batch"}
    scs = [camp.scenario(i) for i in range(camp.runs)]
    assert {s.sensors["gnss"]["grade"] for s in scs} == {"rtk", "standard"} and all(s.thrusters for s in scs)
    batch = simulate(scs, variant)
    for i, sc in enumerate(scs):
        one = single.row(sc, variant)
        assert set(one) == set(batch)
        for key in EXACT:
            assert batch[key][i] == one[key] or (key == "final_position_error_m" and one[key] is None
                                                 and math.isnan(batch[key][i])), (variant, i, key)
        for key in CLOSE + tuple(k for k in one if k.startswith("rms_est_")):
            assert abs(float(batch[key][i]) - one[key]) <= 1e-9, (variant, i, key)


@pytest.mark.parametrize("case", ["compass-failsafe", "refused-readings", "20-hz-outage-edge"])
def test_the_sensed_cases_go_where_they_say(sensed_campaigns, case):
    """Each case takes the path it is there for, in the single run the batch is held to: the
    compass case's estimate fails safe in the outage (the estimator's gnss_timeout, 3 s) and
    control resumes after it; the noisy accelerometer's HIL_SENSOR is refused now and then; the
    20 Hz case's outage ends on a fix time that the plant's clock and k times the sample period
    round differently."""
    from bridge import inprocess
    sc = sensed_campaigns[case].scenario(0)
    result = inprocess.run(sc, "paper")
    counts = result.counts["autopilot"]
    if case == "compass-failsafe":
        assert counts["estimator"]["failsafes"] >= 1
        assert (result.log["t"] > 4.0 + 3.5 + 0.5).sum() > 50  # steering again after the outage
    elif case == "refused-readings":
        assert 0 < counts["refused"]["non-finite or out-of-range telemetry"] < sc.samples // 2
    else:
        k = round(2.9 / sc.sensor_period)
        end = 1.1 + 1.8
        assert (k * sc.sensor_every) * sc.dt < end <= k * sc.sensor_period  # the edge, as the plant sees it


def test_batch_equals_single_runs_with_gaps_longer_than_dt_max():
    """Samples further apart than controller.dt_max: the laws integrate over dt_max in the batch
    as in the single run (`autopilot.command_filter.law_interval`), the triggers over the gap."""
    import dataclasses
    from bridge.scenario import load
    sc = load("paper").with_duration(8.0, 2.0)
    sc = dataclasses.replace(sc, gains=dataclasses.replace(sc.gains, dt_max=0.004))
    for variant in ("paper", "los-pid", "noise-aware-aw"):
        batch, one = simulate([sc], variant), single.row(sc, variant)
        for key in EXACT:
            assert batch[key][0] == one[key], (variant, key)


def test_sensors_on_another_schedule_fly_the_single_run_core(tmp_path):
    """Boats whose sensors differ in rate, latency, outages or heading source cannot share the
    batch's schedule: their campaign takes the single-run core."""
    text = SENSED.format(set="") + '\n[vary."sensors.gnss.latency"]\ngrid = [0.1, 0.2]\n'
    path = tmp_path / "schedule.toml"
    path.write_text(text)
    assert spec.load(path).paths == {"paper": "single"}
