"""Thruster dynamics between the held command and the erf saturation.

Per channel (surge force, yaw moment), every physics step `dt`, the demanded
generalised force `phi` goes through

0. full scale: clipped to `full_scale` times the channel's bounds `(tau_minus, tau_plus)`,
   as an ESC clips its pulse width (at 2 |tau_M| the erf saturation gives 98.8 % of the
   bound; without the clip a controller asking 5 |tau_M| would wind the rate-limited
   state far beyond anything the propeller can deliver);
1. deadband: `|phi| < deadband` gives 0 (an ESC's neutral band, a propeller that does not
   turn over at tiny commands);
2. quantisation: to the nearest multiple of `resolution` (the ESC's command step);
3. first-order lag `f' = (target - f) / T`, integrated exactly over the step
   (`f += (target - f)(1 - exp(-dt/T))`; `T = 0`: no lag);
4. rate limit: the change per step is at most `rate dt` (`rate = 0`: no limit);

and the plant applies `saturate(f)`. Real thrusters are asymmetric: while the output
is in reverse (`target < 0`) the lag `T_reverse` and rate `rate_reverse` apply (a
fixed-pitch propeller designed for ahead thrust is slower and weaker astern; the weaker
thrust itself is the saturation's `tau_minus`).

Analytic step responses (tested): with no rate limit, from 0 to a target `c`,
`f(k dt) = c (1 - exp(-k dt / T))` exactly; with no lag, `f(k dt) = min(c, rate k dt)`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ThrusterParams:
    """One channel's dynamics (force units: N for surge, N m for yaw)."""

    time_constant: float = 0.0  # s, ahead
    time_constant_reverse: float = 0.0  # s, astern
    rate: float = 0.0  # units/s, ahead; 0: unlimited
    rate_reverse: float = 0.0  # units/s, astern; 0: unlimited
    deadband: float = 0.0  # units
    resolution: float = 0.0  # units; 0: continuous
    full_scale: float = 2.0  # command clip, times the bound on each side; 0: none

    def __post_init__(self):
        for name in ("time_constant", "time_constant_reverse", "rate", "rate_reverse", "deadband", "resolution",
                     "full_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"thruster {name} must be finite and >= 0, got {value!r}")


class Thruster:
    """The state `f` of one channel stepped at `dt`, for the channel's bounds
    `(tau_minus, tau_plus)`; `step(phi)` returns the new output."""

    def __init__(self, params: ThrusterParams, dt: float, bounds: tuple[float, float]):
        p = params
        self.params = p
        self.f = 0.0
        k = p.full_scale if p.full_scale > 0.0 else math.inf
        self.lo, self.hi = k * bounds[0], k * bounds[1]

        def gain(T):
            return 1.0 if T == 0.0 else -math.expm1(-dt / T)

        def limit(rate):
            return math.inf if rate == 0.0 else rate * dt

        # thruster_step's constants
        self.constants = (self.lo, self.hi, p.deadband, p.resolution, gain(p.time_constant), limit(p.rate),
                          gain(p.time_constant_reverse), limit(p.rate_reverse))

    def step(self, phi: float) -> float:
        self.f = thruster_step(*self.constants, self.f, phi)
        return self.f


def thruster_step(lo, hi, deadband, resolution, g_ahead, lim_ahead, g_astern, lim_astern, f, phi):
    """One step of one channel from output ``f`` with ``phi`` demanded (steps 0-4 above; ``g`` the
    lag's gain ``1 - exp(-dt/T)``, ``lim`` the rate bound ``rate dt``, ahead and astern): the new
    output. Plain Python: a campaign's batch compiles the same function."""
    phi = min(hi, max(lo, phi))
    if abs(phi) < deadband:
        target = 0.0
    elif resolution > 0.0:
        target = round(phi / resolution) * resolution
    else:
        target = phi
    g, lim = (g_astern, lim_astern) if target < 0.0 else (g_ahead, lim_ahead)
    df = (target - f) * g
    if df > lim:
        df = lim
    elif df < -lim:
        df = -lim
    return f + df
