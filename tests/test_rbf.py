"""Gaussian RBF network, eq. (3)."""
from __future__ import annotations

import math
import timeit

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.params import RbfParams
from autopilot.rbf import RBFNetwork

RANGES = [(-0.5, 1.0), (-0.3, 0.3), (-0.6, 0.6)]
NET = RBFNetwork.grid(RANGES, 3, (0.75, 0.3, 0.6))
inside = st.tuples(st.floats(-0.5, 1.0), st.floats(-0.3, 0.3), st.floats(-0.6, 0.6))


def test_grid_size_and_centres():
    assert NET.size == len(NET) == 27 and NET.dim == 3
    net = RBFNetwork.grid([(0.0, 1.0), (0.0, 2.0)], [4, 2], 0.5)
    assert net.size == 8
    assert net.centres[0] == (0.0, 0.0) and net.centres[1] == (0.0, 2.0) and net.centres[-1] == (1.0, 2.0)
    assert RBFNetwork.grid([(1.0, 3.0)], 1, 1.0).centres == ((2.0,),)
    p = RbfParams()
    assert RBFNetwork.grid(p.ranges(), p.nodes_per_dim(), p.spreads()).size == p.n_u * p.n_v * p.n_r


@settings(max_examples=200, deadline=None)
@given(xi=inside)
def test_activations_in_unit_interval(xi):
    s = NET.activations(xi)
    assert len(s) == 27
    assert all(type(v) is float for v in s)
    assert all(0.0 < v <= 1.0 for v in s)


@settings(max_examples=100, deadline=None)
@given(xi=st.tuples(*(st.floats(-1e300, 1e300, allow_nan=False),) * 3))
def test_far_inputs_give_zero_not_errors(xi):
    s = NET.activations(xi)
    assert all(0.0 <= v <= 1.0 for v in s)


def test_equals_one_at_centre_only():
    for i, mu in enumerate(NET.centres):
        s = NET.activations(mu)
        assert s[i] == 1.0
        assert all(v < 1.0 for j, v in enumerate(s) if j != i)


@settings(max_examples=100, deadline=None)
@given(xi=inside)
def test_matches_eq3_and_generic_path(xi):
    # separable grid fast path == direct evaluation of eq. (3) == generic (non-grid) path
    generic = RBFNetwork(NET.centres, NET.spread)
    direct = [math.exp(-sum(((x - c) / e) ** 2 for x, c, e in zip(xi, mu, NET.spread))) for mu in NET.centres]
    for a, b, c in zip(NET.activations(xi), generic.activations(xi), direct):
        assert a == pytest.approx(c, rel=1e-12, abs=1e-300)
        assert b == pytest.approx(c, rel=1e-12, abs=1e-300)


def test_scalar_spread_is_euclidean_form():
    net = RBFNetwork([(0.0, 0.0), (1.0, 2.0)], 0.7)
    xi = (0.3, -0.4)
    expected = [math.exp(-(0.3 ** 2 + 0.4 ** 2) / 0.49), math.exp(-((0.3 - 1) ** 2 + (-0.4 - 2) ** 2) / 0.49)]
    assert net.activations(xi) == pytest.approx(expected, rel=1e-12)


def test_one_dimensional_fast_path():
    net = RBFNetwork.grid([(-2.0, 2.0)], [5], 1.0)
    assert net.activation1(1.0) == pytest.approx(net.activations((1.0,)))
    assert net.activation1(1.0)[3] == 1.0


def test_invalid_networks():
    with pytest.raises(ValueError):
        RBFNetwork([], 1.0)
    with pytest.raises(ValueError):
        RBFNetwork([(0.0,), (0.0, 1.0)], 1.0)
    with pytest.raises(ValueError):
        RBFNetwork([(0.0,)], 0.0)
    with pytest.raises(ValueError):
        RBFNetwork([(0.0, 0.0)], (1.0,))
    with pytest.raises(ValueError):
        RBFNetwork.grid([(1.0, 0.0)], 3, 1.0)


def test_hot_path_cost():
    # 27-node 3-D grid: a few microseconds (generous bound: shared CI machines are noisy)
    xi = (0.3, 0.01, 0.05)
    n = 20000
    per_call = min(timeit.repeat(lambda: NET.activations(xi), number=n, repeat=3)) / n
    assert per_call < 20e-6
