"""What the autopilot believes its actuators deliver: the -aw variants' actuator model.

The controller never sees the plant; it knows the thrusters from their datasheet
(`autopilot.params.ActuatorModelParams`, a scenario's ``[autopilot.actuators]``). Per
channel, over one control interval ``dt`` with the command ``phi`` held:

1. ESC clip to ``full_scale`` times the bounds, deadband (``|phi| < deadband`` gives 0),
   quantisation to ``step``: the target ``c``;
2. first-order lag ``f' = (c - f)/T``, exact over ``dt``: ``df = (c - f)(1 - exp(-dt/T))``;
3. rate limit ``|df| <= rate dt``; lag and rate astern while ``c < 0``;
4. the erf saturation of eq. (4) at the bounds: ``tau_hat = tau_M erf(sqrt(pi) f / (2 tau_M))``.

``applied(held, dt)`` advances the model by one interval and returns ``tau_hat`` for both
channels: the force the actuators are believed to have delivered while ``held`` was held.
With the model equal to the truth and one physics step per sample this is, step for step,
what `plant_sim.thrusters` and `plant_sim.saturation` apply (tests/test_actuator_model.py);
the two are kept apart on purpose: the plant is the truth, this is a belief that may be
wrong (``time_scale``, ``rate_scale``).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from autopilot.jit import kernel
from autopilot.params import ActuatorModelParams

__all__ = ["ActuatorModel", "ChannelModel", "channel_applied", "actuators_applied"]

_HALF_SQRT_PI = 0.5 * math.sqrt(math.pi)

# one channel's constants and state, a float array each
LO, HI, TAU_PLUS, TAU_MINUS, DEADBAND, STEP, TC, TC_REV, RATE, RATE_REV = range(10)
# (state: the believed output f, then the lag gains and rate bounds ahead and astern with
# the dt they belong to; DT < 0: stale)
F, DT, G_AHEAD, LIM_AHEAD, G_ASTERN, LIM_ASTERN = range(6)


@kernel(inline=True)
def channel_applied(p, st, phi, dt):
    """One channel over one interval ``dt`` with ``phi`` held: steps 1-4 of the module
    docstring; returns tau_hat."""
    if dt != st[DT]:
        st[DT] = dt
        st[G_AHEAD] = 1.0 if p[TC] == 0.0 else -math.expm1(-dt / p[TC])
        st[LIM_AHEAD] = math.inf if p[RATE] == 0.0 else p[RATE] * dt
        st[G_ASTERN] = 1.0 if p[TC_REV] == 0.0 else -math.expm1(-dt / p[TC_REV])
        st[LIM_ASTERN] = math.inf if p[RATE_REV] == 0.0 else p[RATE_REV] * dt
    c = min(p[HI], max(p[LO], phi))
    if abs(c) < p[DEADBAND]:
        c = 0.0
    elif p[STEP] > 0.0:
        c = round(c / p[STEP]) * p[STEP]
    if c < 0.0:
        g, lim = st[G_ASTERN], st[LIM_ASTERN]
    else:
        g, lim = st[G_AHEAD], st[LIM_AHEAD]
    df = (c - st[F]) * g
    if df > lim:
        df = lim
    elif df < -lim:
        df = -lim
    f = st[F] + df
    st[F] = f
    tau_m = p[TAU_PLUS] if f >= 0.0 else p[TAU_MINUS]
    return tau_m * math.erf(_HALF_SQRT_PI / tau_m * f)  # eq. (4), corrected


@kernel(inline=True)
def actuators_applied(P, ST, held_u, held_r, dt):
    """Both channels (rows 0 surge, 1 yaw of ``P`` and ``ST``): (tau_hat_u, tau_hat_r)."""
    return channel_applied(P[0], ST[0], held_u, dt), channel_applied(P[1], ST[1], held_r, dt)


class ChannelModel:
    """One channel's believed dynamics over a row of its model's arrays; ``f`` is the believed
    output before saturation."""

    __slots__ = ("p", "st")

    def __init__(self, p: np.ndarray, st: np.ndarray, tc, tc_rev, rate, rate_rev, deadband, step, full_scale,
                 bounds: tuple[float, float], time_scale: float = 1.0, rate_scale: float = 1.0):
        k = full_scale if full_scale > 0.0 else math.inf
        p[:] = (k * bounds[0], k * bounds[1], bounds[1], bounds[0], deadband, step, tc * time_scale,
                tc_rev * time_scale, rate * rate_scale, rate_rev * rate_scale)
        st[DT] = -1.0
        self.p, self.st = p, st

    tc = property(lambda self: float(self.p[TC]))
    tc_rev = property(lambda self: float(self.p[TC_REV]))
    rate = property(lambda self: float(self.p[RATE]))
    rate_rev = property(lambda self: float(self.p[RATE_REV]))

    @property
    def f(self) -> float:
        return float(self.st[F])

    @f.setter
    def f(self, value: float) -> None:
        self.st[F] = value

    def applied(self, phi: float, dt: float) -> float:
        return channel_applied(self.p, self.st, float(phi), float(dt))


class ActuatorModel:
    """Both channels (surge force, yaw moment) for the scenario's bounds; ``constants`` and
    ``state`` hold one row per channel (surge, yaw)."""

    __slots__ = ("surge", "yaw", "constants", "state")

    def __init__(self, params: ActuatorModelParams | None, bounds_u=(-100.0, 200.0), bounds_r=(-10.0, 20.0)):
        p = params if params is not None else ActuatorModelParams()
        self.constants = np.zeros((2, 10))
        self.state = np.zeros((2, 6))
        common = dict(full_scale=p.full_scale, time_scale=p.time_scale, rate_scale=p.rate_scale)
        self.surge = ChannelModel(self.constants[0], self.state[0], p.tc_u, p.tc_rev_u, p.rate_u, p.rate_rev_u,
                                  p.deadband_u, p.step_u, bounds=tuple(bounds_u), **common)
        self.yaw = ChannelModel(self.constants[1], self.state[1], p.tc_r, p.tc_rev_r, p.rate_r, p.rate_rev_r,
                                p.deadband_r, p.step_r, bounds=tuple(bounds_r), **common)

    def applied(self, held: Sequence[float], dt: float) -> tuple[float, float]:
        """Advance both channels over ``dt`` with ``held`` held; (tau_hat_u, tau_hat_r)."""
        return actuators_applied(self.constants, self.state, float(held[0]), float(held[1]), float(dt))
