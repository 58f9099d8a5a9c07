"""Reference trajectories: analytic derivatives against central finite differences."""
from __future__ import annotations

import inspect
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.reference import (REFERENCES, Circle, FigureEight, Sinusoid, StraightLine, make_reference,
                                 path_heading)

finite = dict(allow_nan=False, allow_infinity=False)
times = st.floats(0.0, 1000.0, **finite)
coords = st.tuples(st.floats(-100.0, 100.0, **finite), st.floats(-100.0, 100.0, **finite))


def _check_derivatives(ref, t: float, omega: float, d1max: float, d2max: float) -> None:
    """Central differences of position and velocity against the analytic velocity and
    acceleration. Step h ~ 1e-3 / (1 + omega) keeps the O(h^2) truncation error below
    1e-6 of the derivative's scale; float rounding is ~1e-9 for |x| <= 1e4."""
    h = 1e-3 / (1.0 + omega)
    _, _, xd, yd, xdd, ydd = ref(t)
    xp, yp, xdp, ydp, _, _ = ref(t + h)
    xm, ym, xdm, ydm, _, _ = ref(t - h)
    tol1 = 1e-6 * (1.0 + d1max)
    tol2 = 1e-6 * (1.0 + d2max)
    assert abs((xp - xm) / (2 * h) - xd) <= tol1
    assert abs((yp - ym) / (2 * h) - yd) <= tol1
    assert abs((xdp - xdm) / (2 * h) - xdd) <= tol2
    assert abs((ydp - ydm) / (2 * h) - ydd) <= tol2


@settings(max_examples=200, deadline=None)
@given(t=times, radius=st.floats(0.5, 100.0), speed=st.floats(-3.0, 3.0), center=coords,
       phase=st.floats(-10.0, 10.0))
def test_circle_derivatives(t, radius, speed, center, phase):
    ref = Circle(radius, speed, center, phase)
    w = abs(speed) / radius
    _check_derivatives(ref, t, w, abs(speed), abs(speed) * w)
    x, y, xd, yd, _, _ = ref(t)
    assert math.isclose(math.hypot(x - center[0], y - center[1]), radius, rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(math.hypot(xd, yd), abs(speed), rel_tol=1e-9, abs_tol=1e-12)


@settings(max_examples=200, deadline=None)
@given(t=times, amplitude=st.floats(0.0, 10.0), wavelength=st.floats(1.0, 100.0), speed=st.floats(-3.0, 3.0),
       heading=st.floats(-math.pi, math.pi), start=coords)
def test_sinusoid_derivatives(t, amplitude, wavelength, speed, heading, start):
    ref = Sinusoid(amplitude, wavelength, speed, heading, start)
    w = 2 * math.pi / wavelength * abs(speed)
    _check_derivatives(ref, t, w, abs(speed) + amplitude * w, amplitude * w * w)


@settings(max_examples=200, deadline=None)
@given(t=times, size=st.floats(0.5, 50.0), period=st.floats(10.0, 1000.0), center=coords)
def test_figure_eight_derivatives(t, size, period, center):
    ref = FigureEight(size, period, center)
    w = 2 * math.pi / period
    _check_derivatives(ref, t, 2 * w, 2 * size * w, 4 * size * w * w)


@settings(max_examples=100, deadline=None)
@given(t=times, start=coords, heading=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 3.0))
def test_straight_line_derivatives(t, start, heading, speed):
    ref = StraightLine(start, heading, speed)
    _check_derivatives(ref, t, 0.0, speed, 0.0)
    _, _, xd, yd, xdd, ydd = ref(t)
    assert (xdd, ydd) == (0.0, 0.0)
    if speed > 1e-6:
        assert math.isclose(path_heading(xd, yd), heading, abs_tol=1e-9)


def test_sinusoid_geometry():
    # along-track speed is `speed`; cross-track excursion is `amplitude` to starboard at a quarter wave
    ref = Sinusoid(2.0, 20.0, 0.5, heading=math.pi / 2, start=(1.0, 2.0))
    x, y, *_ = ref(10.0)  # s = 5 m = quarter wavelength
    assert math.isclose(y, 2.0 + 5.0, abs_tol=1e-12)  # along East
    assert math.isclose(x, 1.0 - 2.0, abs_tol=1e-12)  # starboard of East is South (-x)


def test_figure_eight_crosses_centre():
    ref = FigureEight(4.0, 100.0, (1.0, -1.0))
    for t in (0.0, 50.0, 100.0):
        x, y, *_ = ref(t)
        assert math.isclose(x, 1.0, abs_tol=1e-9) and math.isclose(y, -1.0, abs_tol=1e-9)
    xs = [ref(t)[0] for t in range(0, 100)]
    ys = [ref(t)[1] for t in range(0, 100)]
    assert max(xs) == pytest.approx(5.0, abs=1e-2) and max(ys) == pytest.approx(1.0, abs=1e-2)


def test_make_reference_and_registry():
    assert set(REFERENCES) == {"circle", "sinusoid", "figure_eight", "straight_line"}
    r = make_reference("circle", radius=5.0, speed=0.3, center=[1.0, 2.0])
    assert isinstance(r, Circle) and r.center == (1.0, 2.0)
    assert isinstance(make_reference("figure-eight", size=3.0, period=60.0), FigureEight)
    assert isinstance(make_reference("line", heading=1.0), StraightLine)
    with pytest.raises(ValueError):
        make_reference("spiral")
    with pytest.raises(ValueError):
        Circle(0.0, 1.0)
    with pytest.raises(ValueError):
        Sinusoid(1.0, -1.0, 1.0)
    with pytest.raises(ValueError):
        FigureEight(1.0, 0.0)
    with pytest.raises(ValueError):
        Circle(1.0, float("nan"))


def test_signatures_are_scenario_friendly():
    # bridge.scenario derives a TOML table from the signatures: every parameter is a float
    # (default float or none) or a pair with a tuple default
    for cls in REFERENCES.values():
        for p in inspect.signature(cls).parameters.values():
            d = p.default
            assert d is inspect.Parameter.empty or isinstance(d, float) or (
                isinstance(d, tuple) and len(d) == 2 and all(isinstance(v, float) for v in d)), (cls, p)


def test_returns_plain_floats():
    for ref in (Circle(5.0, 0.3), Sinusoid(1.0, 10.0, 0.3), FigureEight(3.0, 60.0), StraightLine()):
        out = ref(1.5)
        assert len(out) == 6 and all(type(v) is float for v in out)
