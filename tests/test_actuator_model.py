"""The -aw variants: the autopilot's actuator model, the auxiliary system and what they buy."""
from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings, strategies as st

from autopilot.actuator_model import ActuatorModel
from autopilot.backstepping import BacksteppingController
from autopilot.params import ActuatorModelParams, BacksteppingGains
from autopilot.variants import ANTI_WINDUP, make_autopilot
from bridge import inprocess, scenario as scenarios
from bridge.config import ConfigError, load_toml
from bridge.results import metrics
from plant_sim.saturation import saturate
from plant_sim.thrusters import Thruster, ThrusterParams

BOUNDS = ((-1.0, 2.0), (-1.2, 1.5))  # cs2-hil's

channel = st.fixed_dictionaries({
    "time_constant": st.sampled_from([0.0, 0.05, 0.1, 0.3]),
    "time_constant_reverse": st.sampled_from([0.0, 0.15, 0.4]),
    "rate": st.sampled_from([0.0, 2.0, 8.0]),
    "rate_reverse": st.sampled_from([0.0, 1.0, 4.0]),
    "deadband": st.sampled_from([0.0, 0.02, 0.1]),
    "resolution": st.sampled_from([0.0, 0.01, 0.05]),
})
commands = st.lists(st.floats(-6.0, 6.0), min_size=1, max_size=60)


def _model_params(surge: dict, yaw: dict, full_scale: float) -> ActuatorModelParams:
    def of(c, s):
        return {f"tc_{s}": c["time_constant"], f"tc_rev_{s}": c["time_constant_reverse"], f"rate_{s}": c["rate"],
                f"rate_rev_{s}": c["rate_reverse"], f"deadband_{s}": c["deadband"], f"step_{s}": c["resolution"]}
    return ActuatorModelParams(**of(surge, "u"), **of(yaw, "r"), full_scale=full_scale)


@settings(max_examples=60, deadline=None)
@given(surge=channel, yaw=channel, full_scale=st.sampled_from([0.0, 1.5, 2.0]), cmd_u=commands, cmd_r=commands,
       dt=st.sampled_from([0.01, 0.02, 0.1]))
def test_the_model_equal_to_the_datasheet_predicts_the_plants_thrusters_step_by_step(surge, yaw, full_scale, cmd_u,
                                                                                    cmd_r, dt):
    """With its beliefs equal to the truth and one physics step per sample, the autopilot's
    model gives, to the bit, the force plant_sim's thrusters and erf saturation apply."""
    model = ActuatorModel(_model_params(surge, yaw, full_scale), *BOUNDS)
    plant = [Thruster(ThrusterParams(**c, full_scale=full_scale), dt, b) for c, b in zip((surge, yaw), BOUNDS)]
    for held in zip(cmd_u, cmd_r):
        predicted = model.applied(held, dt)
        applied = tuple(saturate(th.step(h), b[1], b[0]) for th, h, b in zip(plant, held, BOUNDS))
        assert predicted == applied


def test_time_and_rate_scales_change_what_the_model_believes():
    p = ActuatorModelParams(tc_u=0.1, rate_u=8.0, tc_r=0.1, rate_r=6.0)
    slow = ActuatorModel(dataclasses.replace(p, time_scale=2.0, rate_scale=0.5), *BOUNDS)
    nominal = ActuatorModel(p, *BOUNDS)
    assert (slow.surge.tc, slow.surge.rate, slow.yaw.tc, slow.yaw.rate) == (0.2, 4.0, 0.2, 3.0)
    assert abs(slow.applied((1.0, 1.0), 0.01)[0]) < abs(nominal.applied((1.0, 1.0), 0.01)[0])


def _circle(t):
    w = 0.05
    return (4.0 * math.sin(w * t), 4.0 - 4.0 * math.cos(w * t), 0.2 * math.cos(w * t), 0.2 * math.sin(w * t),
            0.0, 0.0)


@settings(max_examples=40, deadline=None)
@given(states=st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3.2, 3.2), st.floats(-1, 1),
                                 st.floats(-0.5, 0.5), st.floats(-1, 1)), min_size=2, max_size=40),
       helds=st.lists(st.tuples(st.floats(-10, 10), st.floats(-7.5, 7.5)), min_size=40, max_size=40),
       k_xi=st.sampled_from([0.5, 2.0, 10.0]))
def test_the_auxiliary_state_stays_within_the_largest_deficit_over_m_k_xi(states, helds, k_xi):
    """|xi| <= max |tau_hat - held| / (m k_xi) over the run: each exact step is a convex
    combination of xi and that equilibrium."""
    gains = BacksteppingGains(k_xi_u=k_xi, k_xi_r=k_xi)
    model = ActuatorModel(ActuatorModelParams(tc_u=0.1, rate_u=8.0, tc_r=0.1, rate_r=6.0), *BOUNDS)
    ctrl = BacksteppingController(gains, None, _circle, bounds_u=BOUNDS[0], bounds_r=BOUNDS[1], actuator_model=model)
    probe = ActuatorModel(ActuatorModelParams(tc_u=0.1, rate_u=8.0, tc_r=0.1, rate_r=6.0), *BOUNDS)
    worst_u = worst_r = 0.0
    for k, (state, held) in enumerate(zip(states, helds)):
        tau_u, tau_r = probe.applied(held, 0.05)
        worst_u = max(worst_u, abs(tau_u - held[0]) / (gains.m_u * k_xi))
        worst_r = max(worst_r, abs(tau_r - held[1]) / (gains.m_r * k_xi))
        ctrl.compute(0.05 * k, state, 0.05, held)
        assert abs(ctrl.xi_u) <= worst_u * (1 + 1e-12) and abs(ctrl.xi_r) <= worst_r * (1 + 1e-12)


def test_with_nothing_saturating_and_nothing_lagging_the_aw_law_is_its_base():
    """Instant actuators and bounds far above every command: the deficit is the erf's
    residual, below 1e-9 of the command, so paper-aw gives paper's commands."""
    wide = ((-1e6, 1e6), (-1e6, 1e6))
    base = make_autopilot("paper", _circle, bounds_u=wide[0], bounds_r=wide[1])
    aw = make_autopilot("paper-aw", _circle, bounds_u=wide[0], bounds_r=wide[1])
    state = [0.5, -0.3, 0.2, 0.0, 0.0, 0.0]
    worst = 0.0
    for k in range(400):
        t = 0.05 * k
        out_b, out_a = base.step(t, state), aw.step(t, state)
        assert (out_b is None) == (out_a is None)
        worst = max(worst, *(abs(a - b) for a, b in zip(base.omega, aw.omega)))
        u = 0.1 + 0.05 * math.sin(0.3 * t)
        state = [state[0] + 0.05 * u * math.cos(state[2]), state[1] + 0.05 * u * math.sin(state[2]),
                 state[2] + 0.05 * 0.05, u, 0.01, 0.05]
    assert 0.0 < worst < 1e-6
    assert aw.controller.xi_u != 0.0


@pytest.mark.parametrize("variant", ANTI_WINDUP)
def test_aw_variants_build_with_the_scenarios_actuator_model(variant):
    sc = scenarios.load("cs2-hil")
    from autopilot.node import build_autopilot
    ap = build_autopilot(sc, variant)
    assert ap.controller.actuator_model.surge.tc == sc.thrusters[0].time_constant
    assert ap.controller.actuator_model.yaw.rate == sc.thrusters[1].rate


def test_a_ground_station_write_of_an_am_parameter_reaches_the_model():
    from autopilot.node import AutopilotNode
    node = AutopilotNode(scenarios.load("cs2-hil"), "noise-aware-aw", lockstep=True)
    assert node.parameters.set("AM_TC_U", 0.3) is None
    node.apply_parameters(rebuild_networks=False)
    assert node.autopilot.controller.actuator_model.surge.tc == pytest.approx(0.3)


@pytest.mark.parametrize("table, key", [({"actuators": {"tc_u": -1.0}}, "autopilot.actuators"),
                                        ({"actuators": {"lag": 0.1}}, "autopilot.actuators.lag"),
                                        ({"thrusters": {}}, "autopilot.thrusters"),
                                        ({"gain": 1.0}, "autopilot.gain")])
def test_a_bad_autopilot_section_names_the_key(table, key):
    doc = dict(load_toml(scenarios.resolve("cs2-hil")), autopilot=table)
    with pytest.raises(ConfigError) as info:
        scenarios.from_document(doc, "x.toml")
    assert key in str(info.value) and "x.toml" in str(info.value)


@pytest.mark.parametrize("scale", [dict(time_scale=0.5), dict(time_scale=2.0)], ids=str)
def test_cs2_hil_holds_2_cm_with_the_actuator_model_off_by_half_or_double(scale):
    """Beliefs off by x0.5 or x2 in every time constant on the realistic
    boat: 100 s, errors from 60 s against the truth (200 s figures: docs/paper-mapping.md)."""
    sc = scenarios.load("cs2-hil").with_duration(100.0)
    am = dataclasses.replace(sc.actuator_model, **scale)
    m = metrics(inprocess.run(dataclasses.replace(sc, actuator_model=am), "noise-aware-aw"))
    assert m["rms_position_error_m"] < 0.02
    assert m["setpoint_messages"] < 0.10 * m["samples"]
