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

from autopilot.params import ActuatorModelParams

__all__ = ["ActuatorModel", "ChannelModel"]

_HALF_SQRT_PI = 0.5 * math.sqrt(math.pi)


class ChannelModel:
    """One channel's believed dynamics; ``f`` is the believed output before saturation."""

    __slots__ = ("lo", "hi", "tau_plus", "tau_minus", "deadband", "step", "tc", "tc_rev", "rate", "rate_rev",
                 "f", "_dt", "_gains")

    def __init__(self, tc, tc_rev, rate, rate_rev, deadband, step, full_scale, bounds: tuple[float, float],
                 time_scale: float = 1.0, rate_scale: float = 1.0):
        self.tau_minus, self.tau_plus = bounds
        k = full_scale if full_scale > 0.0 else math.inf
        self.lo, self.hi = k * bounds[0], k * bounds[1]
        self.deadband, self.step = deadband, step
        self.tc, self.tc_rev = tc * time_scale, tc_rev * time_scale
        self.rate, self.rate_rev = rate * rate_scale, rate_rev * rate_scale
        self.f = 0.0
        self._dt = -1.0
        self._gains = ((1.0, math.inf), (1.0, math.inf))

    def _of_step(self, dt: float):
        """(lag gain, rate bound) ahead and astern for an interval dt (cached: dt rarely changes)."""
        if dt != self._dt:
            def pair(T, rate):
                return (1.0 if T == 0.0 else -math.expm1(-dt / T), math.inf if rate == 0.0 else rate * dt)
            self._dt = dt
            self._gains = (pair(self.tc, self.rate), pair(self.tc_rev, self.rate_rev))
        return self._gains

    def target(self, phi: float) -> float:
        phi = min(self.hi, max(self.lo, phi))
        if abs(phi) < self.deadband:
            return 0.0
        if self.step > 0.0:
            return round(phi / self.step) * self.step
        return phi

    def applied(self, phi: float, dt: float) -> float:
        c = self.target(phi)
        ahead, astern = self._of_step(dt)
        g, lim = astern if c < 0.0 else ahead
        df = (c - self.f) * g
        if df > lim:
            df = lim
        elif df < -lim:
            df = -lim
        f = self.f + df
        self.f = f
        tau_m = self.tau_plus if f >= 0.0 else self.tau_minus
        return tau_m * math.erf(_HALF_SQRT_PI / tau_m * f)  # eq. (4), corrected

    def bound(self) -> float:
        """The largest |tau_hat| the channel can report."""
        return max(-self.tau_minus, self.tau_plus)


class ActuatorModel:
    """Both channels (surge force, yaw moment) for the scenario's bounds."""

    __slots__ = ("surge", "yaw")

    def __init__(self, params: ActuatorModelParams | None, bounds_u=(-100.0, 200.0), bounds_r=(-10.0, 20.0)):
        p = params if params is not None else ActuatorModelParams()
        common = dict(full_scale=p.full_scale, time_scale=p.time_scale, rate_scale=p.rate_scale)
        self.surge = ChannelModel(p.tc_u, p.tc_rev_u, p.rate_u, p.rate_rev_u, p.deadband_u, p.step_u,
                                  bounds=tuple(bounds_u), **common)
        self.yaw = ChannelModel(p.tc_r, p.tc_rev_r, p.rate_r, p.rate_rev_r, p.deadband_r, p.step_r,
                                bounds=tuple(bounds_r), **common)

    def applied(self, held: Sequence[float], dt: float) -> tuple[float, float]:
        """Advance both channels over ``dt`` with ``held`` held; (tau_hat_u, tau_hat_r)."""
        return self.surge.applied(held[0], dt), self.yaw.applied(held[1], dt)
