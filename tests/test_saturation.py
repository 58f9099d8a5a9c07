"""Saturation model eq. (4), corrected: tau = tau_M erf(sqrt(pi)/(2 tau_M) phi)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_sim import saturate

phis = st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False)
tau_plus = st.floats(1e-2, 1e4)
tau_minus = st.floats(-1e4, -1e-2)


def _erf_arg(phi, tp, tm):
    tau_m = tp if phi >= 0 else tm
    return math.sqrt(math.pi) / (2 * tau_m) * phi


@pytest.mark.parametrize(
    "phi, expected, tol",
    [(10.0, 4.93906, 5e-6), (-10.0, -2.49999866, 5e-9), (1.0, 0.98963, 5e-6),
     (-1.0, -0.95965, 5e-6), (3.0, 2.73971, 5e-6)],
)
def test_fig2_values(phi, expected, tol):
    # Fig. 2 of the paper: tau+ = 5, tau- = -2.5 (values measured in the notes)
    assert saturate(phi, 5.0, -2.5) == pytest.approx(expected, abs=tol)


@given(phis, tau_plus, tau_minus)
def test_sign_follows_command(phi, tp, tm):
    tau = saturate(phi, tp, tm)
    assert math.copysign(1.0, tau) == math.copysign(1.0, phi) or phi == 0.0
    assert (tau == 0.0) == (phi == 0.0)


@given(phis, tau_plus, tau_minus)
def test_inside_bounds(phi, tp, tm):
    tau = saturate(phi, tp, tm)
    assert tm <= tau <= tp
    # strictly inside wherever erf(x) < 1 is representable (|x| <= 5; erf(5) = 1 - 1.5e-12)
    if abs(_erf_arg(phi, tp, tm)) <= 5.0:
        assert tm < tau < tp


@given(phis, phis, tau_plus, tau_minus)
def test_monotone_non_decreasing(a, b, tp, tm):
    lo, hi = min(a, b), max(a, b)
    assert saturate(lo, tp, tm) <= saturate(hi, tp, tm)


@given(tau_plus, tau_minus)
def test_unit_slope_at_zero_from_both_sides(tp, tm):
    h = 1e-6 * min(tp, -tm)
    right = (saturate(h, tp, tm) - saturate(0.0, tp, tm)) / h
    left = (saturate(0.0, tp, tm) - saturate(-h, tp, tm)) / h
    assert right == pytest.approx(1.0, abs=1e-9)
    assert left == pytest.approx(1.0, abs=1e-9)


@given(st.lists(phis, min_size=1, max_size=50), tau_plus, tau_minus)
def test_scalar_and_array_agree(values, tp, tm):
    arr = saturate(np.array(values), tp, tm)
    assert isinstance(arr, np.ndarray) and arr.shape == (len(values),)
    scalar = np.array([saturate(v, tp, tm) for v in values])
    # math.erf and scipy.special.erf differ by up to 3 ulp (measured over 2e6 points);
    # atol covers subnormal intermediate results near phi = 0
    np.testing.assert_allclose(arr, scalar, rtol=1e-15, atol=1e-300)


def test_scalar_path_returns_float():
    assert type(saturate(1.0, 5.0, -2.5)) is float
    assert type(saturate(2, 5.0, -2.5)) is float


@pytest.mark.parametrize(
    "tp, tm",
    [(5.0, 2.5), (-5.0, -2.5), (0.0, -2.5), (5.0, 0.0), (-5.0, 2.5),
     (math.inf, -1.0), (1.0, -math.inf), (math.nan, -1.0), (1.0, math.nan)],
)
def test_bad_bounds_raise(tp, tm):
    with pytest.raises(ValueError):
        saturate(1.0, tp, tm)
    with pytest.raises(ValueError):
        saturate(np.array([1.0]), tp, tm)


def test_nan_scalar_raises_array_propagates():
    with pytest.raises(ValueError):
        saturate(math.nan, 5.0, -2.5)
    out = saturate(np.array([math.nan, 1.0]), 5.0, -2.5)
    assert math.isnan(out[0]) and out[1] == pytest.approx(0.98963, abs=5e-6)
