"""Disturbance models: bounds hold, seeding is reproducible, levels are as stated."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_sim import NoDisturbance, RandomMultisine, Sinusoids, Sum

times = st.floats(-1e7, 1e7)
components = st.lists(
    st.tuples(st.sampled_from("uvr"), st.floats(-1e3, 1e3), st.floats(0, 1e2), st.floats(-10, 10)),
    max_size=8,
)
multisines = st.builds(
    lambda seed, levels, w0, w1, n, use_rms: RandomMultisine(
        seed, band=(min(w0, w1), max(w0, w1)), n_components=n,
        **({"rms": levels} if use_rms else {"amplitude": levels})),
    st.integers(0, 2**32), st.tuples(*[st.floats(0, 10)] * 3), st.floats(0, 20), st.floats(0, 20),
    st.integers(1, 12), st.booleans(),
)


def _within(d, t):
    return all(abs(x) <= b for x, b in zip(d(t), d.bound))


@given(components, st.lists(times, min_size=1, max_size=20))
def test_sinusoids_within_bound(comps, ts):
    d = Sinusoids(comps)
    assert all(_within(d, t) for t in ts)
    for ch, b in zip("uvr", d.bound):
        assert b == pytest.approx(sum(abs(a) for c, a, _, _ in comps if c == ch))


@given(multisines, st.lists(times, min_size=1, max_size=20))
def test_multisine_within_bound(d, ts):
    assert all(_within(d, t) for t in ts)


@given(st.lists(st.one_of(st.builds(Sinusoids, components), multisines), max_size=4),
       st.lists(times, min_size=1, max_size=20))
def test_sum_within_bound_and_adds(parts, ts):
    d = Sum(*parts)
    for t in ts:
        assert _within(d, t)
        expected = np.sum([p(t) for p in parts], axis=0) if parts else np.zeros(3)
        np.testing.assert_allclose(d(t), expected, rtol=1e-12, atol=1e-9)
    assert d.bound == pytest.approx(np.sum([p.bound for p in parts], axis=0) if parts else (0, 0, 0))


def test_bound_is_attained_in_the_limit():
    # the bound is tight: two in-phase components reach a + b
    d = Sinusoids([("v", 2.0, 1.0, 0.0), ("v", 0.5, 1.0, 0.0)])
    assert d(math.pi / 2) == (0.0, 2.5, 0.0) and d.bound == (0.0, 2.5, 0.0)


def test_same_seed_same_values_different_seed_different_values():
    kw = dict(rms=(0.3, 0.1, 0.05), band=(0.1, 2.0), n_components=6)
    ts = np.linspace(0.0, 50.0, 101)
    a, b, c = RandomMultisine(42, **kw), RandomMultisine(42, **kw), RandomMultisine(43, **kw)
    assert [a(t) for t in ts] == [b(t) for t in ts]
    assert a.bound == c.bound
    assert all(a(t) != c(t) for t in ts[1:])


def test_rms_and_amplitude_levels():
    rms = (0.3, 0.0, 0.05)
    d = RandomMultisine(1, rms=rms, band=(0.2, 1.8), n_components=8)
    t = np.arange(0.0, 4000.0, 0.05)
    values = np.array([d(x) for x in t])
    np.testing.assert_allclose(np.sqrt((values ** 2).mean(axis=0)), rms, rtol=0.02)
    assert d.bound == pytest.approx(tuple(x * 4.0 for x in rms))  # rms * sqrt(2 n)
    assert np.all(values[:, 1] == 0.0)
    peak = RandomMultisine(1, amplitude=(1.0, 2.0, 3.0), band=(0.2, 1.8), n_components=8)
    assert peak.bound == pytest.approx((1.0, 2.0, 3.0))
    omegas = sorted({w for _, _, w, _ in peak.components})
    assert omegas == pytest.approx([0.3 + 0.2 * i for i in range(8)])  # cell centres


def test_no_disturbance():
    d = NoDisturbance()
    assert d(12.3) == (0.0, 0.0, 0.0) and d.bound == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "make",
    [lambda: Sinusoids([("x", 1.0, 1.0, 0.0)]),
     lambda: Sinusoids([("u", math.nan, 1.0, 0.0)]),
     lambda: RandomMultisine(0, band=(0.1, 1.0)),
     lambda: RandomMultisine(0, rms=(1, 1, 1), amplitude=(1, 1, 1), band=(0.1, 1.0)),
     lambda: RandomMultisine(0, rms=(1, 1), band=(0.1, 1.0)),
     lambda: RandomMultisine(0, rms=(1, -1, 1), band=(0.1, 1.0)),
     lambda: RandomMultisine(0, rms=(1, 1, 1), band=(1.0, 0.1)),
     lambda: RandomMultisine(0, rms=(1, 1, 1), band=(0.1, 1.0), n_components=0)],
)
def test_invalid_models_raise(make):
    with pytest.raises(ValueError):
        make()
