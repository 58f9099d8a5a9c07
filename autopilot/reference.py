"""Reference trajectories eta_r(t) (Assumption 1: smooth, bounded first and second derivatives).

Each reference is a callable ``ref(t) -> (x_r, y_r, xd, yd, xdd, ydd)``: position (m,
NED: x North, y East), velocity (m/s) and acceleration (m/s^2), all analytic, plain
floats. Only the position is tracked; the heading command comes from the guidance law.

Constructor parameters are floats or 2-tuples with float defaults, so that
``bridge.scenario`` can derive a validated TOML table from the signatures.

The formulas are one compiled kernel, ``reference_at(code, p, t)`` over a kind's code and
its parameter array ``p``: what a single run calls through each object, and what a
campaign's batch loop calls for every boat.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from autopilot.jit import kernel

__all__ = ["Circle", "Sinusoid", "FigureEight", "StraightLine", "REFERENCES", "make_reference", "reference_from",
           "path_heading", "reference_at", "N_PARAMS"]

RefSample = tuple[float, float, float, float, float, float]
CIRCLE, SINUSOID, FIGURE_EIGHT, STRAIGHT_LINE = range(4)
N_PARAMS = 7  # the longest parameter array (a sinusoid's)


@kernel
def reference_at(code, p, t):
    """(x_r, y_r, xd, yd, xdd, ydd) at ``t`` of the reference of kind ``code`` with parameters ``p``
    (each class's ``params``)."""
    if code == CIRCLE:
        cx, cy, radius, w, phase = p[0], p[1], p[2], p[3], p[4]
        a = w * t + phase
        c = math.cos(a)
        s = math.sin(a)
        rw = radius * w
        rww = rw * w
        return cx + radius * c, cy + radius * s, -rw * s, rw * c, -rww * c, -rww * s
    if code == SINUSOID:
        x0, y0, V, k, A, ch, sh = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
        s = V * t
        ks = k * s
        sk, ck = math.sin(ks), math.cos(ks)
        c = A * sk
        cd = A * k * V * ck
        cdd = -A * k * k * V * V * sk
        return (x0 + s * ch - c * sh, y0 + s * sh + c * ch,
                V * ch - cd * sh, V * sh + cd * ch,
                -cdd * sh, cdd * ch)
    if code == FIGURE_EIGHT:
        cx, cy, a, w = p[0], p[1], p[2], p[3]
        b = 0.5 * a
        w2 = 2.0 * w
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(w2 * t), math.cos(w2 * t)
        return (cx + a * s1, cy + b * s2,
                a * w * c1, b * w2 * c2,
                -a * w * w * s1, -b * w2 * w2 * s2)
    x0, y0, vx, vy = p[0], p[1], p[2], p[3]
    return x0 + vx * t, y0 + vy * t, vx, vy, 0.0, 0.0


class _Kernel:
    """A reference evaluated by ``reference_at`` with the parameters in ``params``."""

    __slots__ = ()

    def __call__(self, t: float) -> RefSample:
        return reference_at(self.code, self.params, float(t))

    def interpreted(self, t: float) -> RefSample:
        """The same formulas run by the interpreter: for a few evaluations in a process that
        runs no kernel (a scenario's validation), without starting numba."""
        return tuple(float(v) for v in reference_at.__wrapped__(self.code, self.params, float(t)))


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name}: expected finite numbers, got {v!r}")


def _pair(name: str, p) -> tuple[float, float]:
    try:
        a, b = p
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a pair (x, y), got {p!r}") from None
    a, b = float(a), float(b)
    _finite(name, a, b)
    return a, b


def path_heading(xd: float, yd: float, default: float = 0.0) -> float:
    """Course of the reference, atan2(yd, xd); ``default`` when the reference stands still."""
    if xd * xd + yd * yd < 1e-18:
        return default
    return math.atan2(yd, xd)


class Circle(_Kernel):
    """Circle of ``radius`` (m) about ``center`` at constant ``speed`` (m/s).

    x_r = cx + R cos(w t + phase), y_r = cy + R sin(w t + phase), w = speed / R.
    With speed > 0 the circle is flown clockwise seen from above in NED (from North
    towards East); speed < 0 flies it anticlockwise. At t = 0 the point is at angle
    ``phase`` (rad, from North).
    """

    kind = "circle"
    code = CIRCLE
    __slots__ = ("radius", "speed", "center", "phase", "_cx", "_cy", "_w", "params")

    def __init__(self, radius: float, speed: float, center: tuple[float, float] = (0.0, 0.0),
                 phase: float = 0.0):
        radius, speed, phase = float(radius), float(speed), float(phase)
        _finite("Circle", radius, speed, phase)
        if radius <= 0:
            raise ValueError(f"Circle: radius must be > 0 m, got {radius!r}")
        self.radius, self.speed, self.phase = radius, speed, phase
        self.center = _pair("Circle.center", center)
        self._cx, self._cy = self.center
        self._w = speed / radius
        self.params = np.array([self._cx, self._cy, radius, self._w, phase])

    def __repr__(self) -> str:
        return f"Circle(radius={self.radius}, speed={self.speed}, center={self.center}, phase={self.phase})"


class Sinusoid(_Kernel):
    """Sinusoid about a straight line from ``start`` along ``heading`` (rad from North).

    Along-track s = speed t (``speed`` is the along-track speed, m/s; the speed over
    ground is larger where the curve is steep); cross-track c = A sin(2 pi s / wavelength),
    positive to starboard of the line. Position = start + s (cos h, sin h) + c (-sin h, cos h).
    """

    kind = "sinusoid"
    code = SINUSOID
    __slots__ = ("amplitude", "wavelength", "speed", "heading", "start", "_k", "_ch", "_sh", "_x0", "_y0", "params")

    def __init__(self, amplitude: float, wavelength: float, speed: float,
                 heading: float = 0.0, start: tuple[float, float] = (0.0, 0.0)):
        amplitude, wavelength, speed, heading = float(amplitude), float(wavelength), float(speed), float(heading)
        _finite("Sinusoid", amplitude, wavelength, speed, heading)
        if wavelength <= 0:
            raise ValueError(f"Sinusoid: wavelength must be > 0 m, got {wavelength!r}")
        self.amplitude, self.wavelength, self.speed, self.heading = amplitude, wavelength, speed, heading
        self.start = _pair("Sinusoid.start", start)
        self._x0, self._y0 = self.start
        self._k = 2.0 * math.pi / wavelength
        self._ch, self._sh = math.cos(heading), math.sin(heading)
        self.params = np.array([self._x0, self._y0, speed, self._k, amplitude, self._ch, self._sh])

    def __repr__(self) -> str:
        return (f"Sinusoid(amplitude={self.amplitude}, wavelength={self.wavelength}, speed={self.speed}, "
                f"heading={self.heading}, start={self.start})")


class FigureEight(_Kernel):
    """Figure eight (1:2 Lissajous / lemniscate of Gerono shape) about ``center``.

    x_r = cx + size sin(w t), y_r = cy + (size / 2) sin(2 w t), w = 2 pi / period: lobes
    along North (+-size m), crossing at the centre, one full eight per ``period`` s.
    Peak speed is size*w*sqrt(2) at the crossing.
    """

    kind = "figure_eight"
    code = FIGURE_EIGHT
    __slots__ = ("size", "period", "center", "_w", "_cx", "_cy", "params")

    def __init__(self, size: float, period: float, center: tuple[float, float] = (0.0, 0.0)):
        size, period = float(size), float(period)
        _finite("FigureEight", size, period)
        if size <= 0:
            raise ValueError(f"FigureEight: size must be > 0 m, got {size!r}")
        if period <= 0:
            raise ValueError(f"FigureEight: period must be > 0 s, got {period!r}")
        self.size, self.period = size, period
        self.center = _pair("FigureEight.center", center)
        self._cx, self._cy = self.center
        self._w = 2.0 * math.pi / period
        self.params = np.array([self._cx, self._cy, size, self._w])

    def __repr__(self) -> str:
        return f"FigureEight(size={self.size}, period={self.period}, center={self.center})"


class StraightLine(_Kernel):
    """Straight line from ``start`` along ``heading`` (rad from North) at ``speed`` (m/s).

    All three have defaults (origin, North, 0.3 m/s) because ``start`` is a pair and
    must carry a default for the scenario reader; speed 0 gives a fixed point.
    """

    kind = "straight_line"
    code = STRAIGHT_LINE
    __slots__ = ("start", "heading", "speed", "_x0", "_y0", "_vx", "_vy", "params")

    def __init__(self, start: tuple[float, float] = (0.0, 0.0), heading: float = 0.0, speed: float = 0.3):
        heading, speed = float(heading), float(speed)
        _finite("StraightLine", heading, speed)
        self.start = _pair("StraightLine.start", start)
        self.heading, self.speed = heading, speed
        self._x0, self._y0 = self.start
        self._vx, self._vy = speed * math.cos(heading), speed * math.sin(heading)
        self.params = np.array([self._x0, self._y0, self._vx, self._vy])

    def __repr__(self) -> str:
        return f"StraightLine(start={self.start}, heading={self.heading}, speed={self.speed})"


REFERENCES: dict[str, type] = {
    "circle": Circle,
    "sinusoid": Sinusoid,
    "figure_eight": FigureEight,
    "straight_line": StraightLine,
}

_ALIASES = {"figure8": "figure_eight", "eight": "figure_eight", "line": "straight_line",
            "straight": "straight_line", "sine": "sinusoid"}


def make_reference(kind: str, **params) -> Callable[[float], RefSample]:
    """Build a reference by name (``REFERENCES`` keys; '-' and '_' are interchangeable)."""
    key = str(kind).strip().lower().replace("-", "_")
    key = _ALIASES.get(key, key)
    try:
        cls = REFERENCES[key]
    except KeyError:
        raise ValueError(f"unknown reference kind {kind!r}; expected one of {', '.join(REFERENCES)}") from None
    params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    return cls(**params)


def reference_from(spec: Mapping[str, Any]) -> Callable[[float], RefSample]:
    """A reference from its mapping ``{"kind": ..., **params}`` (a scenario's [reference])."""
    params = dict(spec)
    return make_reference(params.pop("kind"), **params)
