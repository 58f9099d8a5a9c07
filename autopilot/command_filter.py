"""First-order command filter (dynamic surface control) giving a signal and its derivative.

Continuous model: ``x_f' = (x_c - x_f) / T``. The filter output ``x_f`` replaces the
virtual control in the next backstepping stage, and ``x_f'`` (known exactly from the
filter state) replaces the derivative the paper needs but does not say how to get
(u*', psi*', r*'; they depend on unmeasured accelerations).

Discretisation. The filter keeps the lag ``eps = x_c - x_f`` and integrates the model
*exactly* for an input that is linear between two samples (first-order hold):
``s = (x_c[k] - x_c[k-1]) / dt``, ``eps <- s T + (eps - s T) exp(-dt/T)``,
``x_f = x_c - eps``, ``x_f' = eps / T``. A zero-order-hold update evaluated as
``(x_c - x_f)/T`` after the step is biased by about ``dt/(2T) |x_c'|`` (measured: a 2.5x
larger error at dt = T/2); this form is not. A step in the input is seen as a ramp over
one sample, so ``|x_f'| <= |jump| / T`` still.

Derivative error (stated bound, tested in tests/test_command_filter.py). The error
``d = x_f' - x_c'`` obeys ``d' = -d/T - x_c''`` in continuous time, so

    |x_f'(t) - x_c'(t)| <= |x_c'(t0)| exp(-(t - t0)/T) + T sup|x_c''|        (continuous)
    |x_f'(t_k) - x_c'(t_k)| <= |x_c'(t0)| exp(-(t_k - t0)/T) + (T + dt/2) sup|x_c''|  (sampled)

The first term is the start-up transient (the filter starts at its first input with
derivative 0); the lag term is tight: for ``x_c = A sin(w t)`` the steady error amplitude
is ``A w^2 T / sqrt(1 + w^2 T^2)``.

Angle mode (``angle=True``, for psi*): increments and the output are wrapped to
(-pi, pi], so a heading command crossing +-pi gives a small, correctly signed derivative.

``dt == 0`` after the first call (a repeated time stamp): the filter state cannot move
in zero time, so ``x_f`` is kept and only the lag (and reported derivative) changes.
``dt < 0`` is treated as 0.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.jit import kernel

__all__ = ["CommandFilter", "wrap_angle", "filter_update", "FILTER_SIZE", "forget_step", "law_interval"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi

# the filter's state, five floats: started (0/1), the last input x_c, the lag eps, and
# exp(-dt/T) with the dt it belongs to (DT_E < 0: not computed yet, or T changed)
STARTED, XC, EPS, E, DT_E = 0, 1, 2, 3, 4
FILTER_SIZE = 5


def law_interval(dt: float, dt_max: float) -> float:
    """The interval a control law integrates over: ``dt`` clamped to [0, dt_max] (a longer
    telemetry gap is integrated as dt_max; NaN as 0). A plain function: the single laws call it
    from Python, the batch engine compiles it into its loop (bridge.campaign.control)."""
    if not 0.0 < dt <= dt_max:
        return dt_max if dt > dt_max else 0.0
    return dt


@kernel(signature="float64(float64)", inline=True)
def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    if -_PI < a <= _PI:
        return a
    a = np.fmod(a + _PI, _TWO_PI)  # C fmod, as math.fmod (numba has no math.fmod)
    if a <= 0.0:
        a += _TWO_PI
    return a - _PI


@kernel(inline=True)
def filter_update(st, i, T, x_c, dt, angle):
    """One update of the filter whose state is ``st[i:i+FILTER_SIZE]`` with time constant ``T``:
    returns ``(x_f, x_f')``, exact for an input linear between samples."""
    if st[i + STARTED] == 0.0:
        if angle:
            x_c = wrap_angle(x_c)
        st[i + STARTED] = 1.0
        st[i + XC] = x_c
        st[i + EPS] = 0.0
        return x_c, 0.0
    if angle:
        x_c = wrap_angle(x_c)
        inc = wrap_angle(x_c - st[i + XC])
    else:
        inc = x_c - st[i + XC]
    st[i + XC] = x_c
    if dt > 0.0:
        if dt != st[i + DT_E]:
            st[i + DT_E] = dt
            st[i + E] = math.exp(-dt / T)
        sT = inc * T / dt
        eps = sT + (st[i + EPS] - sT) * st[i + E]
    else:
        eps = st[i + EPS] + inc
    st[i + EPS] = eps
    if angle:
        x = wrap_angle(x_c - eps)
    else:
        x = x_c - eps
    return x, eps / T


def forget_step(st, *filters: int) -> None:
    """Mark the cached exp(-dt/T) of the filters at these offsets stale (their T changed)."""
    for i in filters:
        st[i + DT_E] = -1.0


def check_time_constant(time_constant) -> float:
    T = float(time_constant)
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f"CommandFilter: time constant must be a finite number > 0 s, got {time_constant!r}")
    return T


class CommandFilter:
    """``update(x_c, dt) -> (x_f, x_f_dot)``; initialises to the first input with derivative 0."""

    __slots__ = ("time_constant", "angle", "x", "xdot", "state")

    def __init__(self, time_constant: float, angle: bool = False):
        self.retune(time_constant)
        self.angle = bool(angle)
        self.x = 0.0
        self.xdot = 0.0
        self.state = np.zeros(FILTER_SIZE)
        forget_step(self.state, 0)

    def retune(self, time_constant: float) -> None:
        """A new time constant from the next update on; the filter state is kept."""
        self.time_constant = check_time_constant(time_constant)
        if hasattr(self, "state"):
            forget_step(self.state, 0)

    def update(self, x_c: float, dt: float) -> tuple[float, float]:
        x, xdot = filter_update(self.state, 0, self.time_constant, float(x_c), float(dt), self.angle)
        self.x = x
        self.xdot = xdot
        return x, xdot

    @property
    def lag(self) -> float:
        """x_c - x_f at the last update (wrapped in angle mode)."""
        return float(self.state[EPS])
