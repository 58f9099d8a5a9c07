"""Plant: held command, saturation, clock, disturbance timing, current wiring."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_sim import Fossen3DOF, PaperEq7, Plant, Sinusoids, saturate

BU, BR = (-100.0, 200.0), (-10.0, 20.0)  # the paper's simulation bounds


def _plant(**kw):
    return Plant(Fossen3DOF(), 0.01, BU, BR, **kw)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_set_command_refuses_non_finite_and_keeps_the_old_command(bad):
    p = _plant()
    p.set_command(3.0, -1.0)
    phi, tau = p.phi, p.tau
    for args in ((bad, 0.0), (0.0, bad)):
        with pytest.raises(ValueError):
            p.set_command(*args)
        assert p.phi == phi and p.tau == tau


@given(st.floats(-1e9, 1e9), st.floats(-1e9, 1e9))
def test_tau_is_the_saturated_command_inside_the_bounds(phi_u, phi_r):
    p = _plant()
    p.set_command(phi_u, phi_r)
    tau_u, tau_r = p.tau
    assert BU[0] <= tau_u <= BU[1] and BR[0] <= tau_r <= BR[1]
    assert p.tau == (saturate(phi_u, BU[1], BU[0]), saturate(phi_r, BR[1], BR[0]))
    assert p.phi == (phi_u, phi_r)


def test_initial_command_is_zero():
    p = _plant()
    assert p.phi == (0.0, 0.0) and p.tau == (0.0, 0.0) and p.k == 0 and p.t == 0.0


@pytest.mark.parametrize("dt, t0", [(0.01, 0.0), (0.1, 3.7), (1e-3, -2.0)])
def test_time_is_k_dt_exactly(dt, t0):
    p = Plant(Fossen3DOF(), dt, BU, BR, t0=t0)
    p.set_command(50.0, 5.0)
    for k in range(1, 2001):
        p.step()
        assert p.k == k and p.t == k * dt + t0


def test_zero_order_hold_and_disturbance_times():
    calls = []

    class Recording(Sinusoids):
        def __call__(self, t):
            calls.append(t)
            return super().__call__(t)

    dist = Recording([("u", 0.5, 1.0, 0.0)])
    p = Plant(Fossen3DOF(), 0.1, BU, BR, disturbance=dist, t0=2.0)
    p.set_command(10.0, 1.0)
    tau = p.tau
    p.step()
    p.step()
    assert p.tau == tau  # held over the steps
    assert calls == pytest.approx([2.0, 2.05, 2.1, 2.1, 2.15, 2.2])


def test_step_matches_model_rk4_and_returns_state():
    model = PaperEq7()
    p = Plant(model, 0.05, BU, BR, state0=(1.0, 2.0, 0.3, 0.2, 0.0, 0.1))
    p.set_command(5.0, 2.0)
    expected = model.rk4(p.state, *p.tau, p.t, p.dt, p.disturbance)
    assert p.step() == expected == p.state
    assert isinstance(p.state, tuple) and len(p.state) == 6


def test_current_is_applied_to_the_model():
    p = _plant(current=(0.2, 0.5))
    assert p.model.current == (0.2, 0.5)
    q = Plant(Fossen3DOF().with_current((0.2, 0.5)), 0.01, BU, BR)
    for plant in (p, q):
        plant.set_command(20.0, 1.0)
        for _ in range(100):
            plant.step()
    assert p.state == q.state
    with pytest.raises(ValueError, match="both"):
        Plant(Fossen3DOF(current=(0.1, 0.0)), 0.01, BU, BR, current=(0.2, 0.0))


@pytest.mark.parametrize(
    "kw",
    [dict(dt=0.0), dict(dt=-0.1), dict(dt=math.nan), dict(bounds_u=(1.0, 2.0)),
     dict(bounds_r=(-1.0, 0.0)), dict(state0=(0.0,) * 5), dict(state0=(math.nan,) + (0.0,) * 5),
     dict(t0=math.inf)],
)
def test_invalid_construction_raises(kw):
    args = dict(model=Fossen3DOF(), dt=0.01, bounds_u=BU, bounds_r=BR) | kw
    with pytest.raises(ValueError):
        Plant(**args)
