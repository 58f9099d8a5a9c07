"""Command filter: derivative error bound, step convergence, angle mode."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.command_filter import CommandFilter, wrap_angle


def test_first_call_initialises_to_input():
    f = CommandFilter(0.1)
    assert f.update(2.5, 0.01) == (2.5, 0.0)
    fa = CommandFilter(0.1, angle=True)
    x, d = fa.update(3 * math.pi, 0.01)
    assert x == pytest.approx(math.pi) and d == 0.0


@settings(max_examples=60, deadline=None)
@given(T=st.floats(0.05, 1.0), w=st.floats(0.1, 5.0), A=st.floats(0.1, 10.0), dt_ratio=st.floats(0.01, 1.0),
       phase=st.floats(0.0, 2 * math.pi))
def test_sine_derivative_within_stated_bound(T, w, A, dt_ratio, phase):
    """|x_f' - x_c'| <= |x_c'(0)| e^{-t/T} + (T + dt/2) sup|x_c''| at every sample, and the lag
    term is not vacuous: after the transient the error reaches the continuous-time value."""
    dt = dt_ratio * T
    f = CommandFilter(T)
    n = int((20 * T + 4 * math.pi / w) / dt) + 2
    a2 = A * w * w
    d0 = abs(A * w * math.cos(phase))
    worst_late = 0.0
    for k in range(n):
        t = k * dt
        xc = A * math.sin(w * t + phase)
        _, d = f.update(xc, dt)
        err = abs(d - A * w * math.cos(w * t + phase))
        assert err <= d0 * math.exp(-t / T) + (T + dt / 2) * a2 + 1e-9
        if t > 15 * T + 2 * math.pi / w:
            worst_late = max(worst_late, err)
    steady = A * w * (w * T) / math.sqrt(1 + (w * T) ** 2)  # continuous-time error amplitude
    if w * dt <= 0.3:   # well sampled: the samples see the peak of the error
        assert worst_late >= 0.9 * steady


def test_stated_bound_is_about_T_times_second_derivative():
    # doc example: T = 0.1 s, dt = 0.01 s, sin(t): error after transient ~0.0996 <= 0.105
    f = CommandFilter(0.1)
    worst = 0.0
    for k in range(4000):
        t = k * 0.01
        _, d = f.update(math.sin(t), 0.01)
        if t > 5:
            worst = max(worst, abs(d - math.cos(t)))
    assert 0.09 < worst <= (0.1 + 0.005)


@settings(max_examples=50, deadline=None)
@given(T=st.floats(0.01, 2.0), dt_ratio=st.floats(0.01, 3.0), step=st.floats(-100.0, 100.0))
def test_step_converges_without_overshoot(T, dt_ratio, step):
    dt = dt_ratio * T
    f = CommandFilter(T)
    f.update(0.0, dt)
    n = int(12 * T / dt) + 3
    for _ in range(n):
        x, d = f.update(step, dt)
        assert min(0.0, step) - 1e-12 <= x <= max(0.0, step) + 1e-12   # monotone, no overshoot
        assert abs(d) <= abs(step) / T + 1e-12                          # derivative bounded by jump/T
    assert abs(x - step) <= 1e-4 * abs(step) + 1e-12
    assert abs(d) <= 1e-4 * abs(step) / T + 1e-12


def test_ramp_derivative_exact():
    # first-order-hold discretisation: a ramp's derivative is reproduced exactly after the transient
    f = CommandFilter(0.2)
    for k in range(400):
        x, d = f.update(0.3 * k * 0.02, 0.02)
    assert d == pytest.approx(0.3, rel=1e-9)
    assert x == pytest.approx(0.3 * 399 * 0.02 - 0.3 * 0.2, rel=1e-9)  # lag = rate * T


def test_angle_mode_wraps():
    f = CommandFilter(0.1, angle=True)
    rate = 0.5
    for k in range(2000):
        t = k * 0.01
        psi = wrap_angle(3.0 + rate * t)   # crosses +pi repeatedly
        x, d = f.update(psi, 0.01)
        assert -math.pi < x <= math.pi
        if t > 2.5:
            assert d == pytest.approx(rate, rel=1e-6)
            assert abs(wrap_angle(psi - x)) == pytest.approx(rate * 0.1, rel=1e-6)
    # without angle mode the same input would produce a spike of about 2 pi / T
    g = CommandFilter(0.1)
    spikes = 0
    for k in range(2000):
        _, d = g.update(wrap_angle(3.0 + rate * k * 0.01), 0.01)
        spikes += abs(d) > 10
    assert spikes > 0


def test_repeated_time_stamp_holds_output():
    f = CommandFilter(0.5)
    f.update(0.0, 0.1)
    x1, _ = f.update(1.0, 0.1)
    x2, d2 = f.update(2.0, 0.0)
    assert x2 == pytest.approx(x1) and d2 == pytest.approx((2.0 - x1) / 0.5)


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(0.0) == 0.0
    assert -math.pi < wrap_angle(1e6) <= math.pi


def test_invalid_time_constant():
    for T in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            CommandFilter(T)
