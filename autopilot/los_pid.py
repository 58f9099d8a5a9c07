"""Baseline autopilot: line-of-sight guidance on the reference trajectory + PID loops.

What an off-the-shelf autopilot flies, made a trajectory tracker so that it can be
compared with the backstepping law on the same reference:

* path frame at the reference point ``p_r(t)``: course ``chi = atan2(y_r', x_r')`` (held
  when the reference stands still; initially the bearing from the boat to the point, or
  the heading); along-track error ``s_e = (p - p_r) . (cos chi, sin chi)`` (> 0: ahead of
  the reference point) and cross-track error ``e_c = (p - p_r) . (-sin chi, cos chi)``
  (> 0: to starboard of the path);
* LOS heading to the look-ahead point ``Delta`` ahead on the tangent:
  ``psi_d = chi + atan2(-e_c, Delta)``;
* speed command regulating the along-track error (this is what makes it trajectory
  tracking rather than path following): ``u_d = clamp(|p_r'| - k_along s_e, 0, u_d_max)``;
* surge PID: ``phi_u = kp_u e_u + I_u + kd_u e_u'`` with ``e_u = u_d - u``,
  ``I_u = clamp(I_u + ki_u e_u dt, +-i_max_u)`` (clamped integrator = anti-windup), ``e_u'``
  from a command filter (only used when kd_u > 0);
* heading PID with crab-angle compensation: ``psi_d`` goes through an angle command
  filter (time constant ``tf_los``) giving ``psi_d*`` and ``psi_d*'``; the heading set-point
  is ``psi_d* - beta_f`` where ``beta_f`` is the measured crab angle ``atan2(v, u)`` low-pass
  filtered with ``tf_beta`` (0 when slower than 5 cm/s or backing), so that the course over
  ground follows the LOS course, as a GNSS autopilot does. CyberShip II side-slips by about
  0.3 rad in a 5 m circle: without the compensation a heading loop leaves a 0.8 m
  cross-track offset, and closing the loop directly on the unfiltered course oscillates
  (both measured). ``e_psi = wrap(psi_d* - beta_f - psi)``,
  ``phi_r = kp_psi e_psi + I_psi + kd_psi (psi_d*' - r)``, ``I_psi`` clamped to +-i_max_psi.

The look-ahead point is ``Delta`` ahead of the reference point on the reference's tangent
(Fossen's LOS applied to the moving point); on a straight reference it lies on the
trajectory itself.

No model knowledge (no masses, no damping, no bounds) except the numerical output clip
``+-5 max(|tau-|, |tau+|)`` shared with the backstepping law. Integration: explicit
Euler with the sample step (clamped to [0, 0.5] s).
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

from autopilot.backstepping import Signals, check_bounds, clamp_inputs, inputs_in_limits
from autopilot.command_filter import CommandFilter, wrap_angle
from autopilot.params import LosPidParams

__all__ = ["LosPid"]

_DT_MAX = 0.5
_CLIP = 5.0
_COG_MIN_SPEED2 = 0.05 ** 2  # (m/s)^2: below 5 cm/s (or when backing) steer on heading

LOS_SIGNAL_NAMES = ("x_r", "y_r", "x_e", "y_e", "psi_star", "psi_e", "u_star", "r_star", "u_e", "r_e",
                    "along_track", "cross_track", "psi_los", "crab")


class LosPid:
    """``compute(t, state, dt, held) -> (phi_u, phi_r)``, same contract as BacksteppingController."""

    saturation_aware = False

    def __init__(self, params: LosPidParams | None, reference: Callable[[float], Sequence[float]],
                 bounds_u=(-100.0, 200.0), bounds_r=(-10.0, 20.0)):
        p = params if params is not None else LosPidParams()
        if not callable(reference):
            raise TypeError("reference must be callable: ref(t) -> (x_r, y_r, xd, yd, xdd, ydd)")
        self.params = p
        self.reference = reference
        self.bounds_u = check_bounds(bounds_u, "bounds_u")
        self.bounds_r = check_bounds(bounds_r, "bounds_r")
        self._lim_u = _CLIP * max(-self.bounds_u[0], self.bounds_u[1])
        self._lim_r = _CLIP * max(-self.bounds_r[0], self.bounds_r[1])
        self.filter_psi = CommandFilter(p.tf_los, angle=True)
        self.filter_eu = CommandFilter(p.tf_los)
        self.filter_beta = CommandFilter(p.tf_beta, angle=True)
        self.i_u = 0.0
        self.i_psi = 0.0
        self._chi: float | None = None
        self.faults = 0
        self.samples = 0
        self.output = (0.0, 0.0)
        self._sig: tuple = (0.0,) * len(LOS_SIGNAL_NAMES)

    def retune(self, params: LosPidParams) -> None:
        """New gains from the next ``compute`` on; integrators and filters keep their state."""
        self.filter_psi.retune(params.tf_los)
        self.filter_eu.retune(params.tf_los)
        self.filter_beta.retune(params.tf_beta)
        self.params = params

    @property
    def signals(self) -> Signals:
        s = Signals(zip(LOS_SIGNAL_NAMES, self._sig))
        s.update(psi_star_c=s["psi_los"], u_star_c=s["u_star"], u_star_dot=0.0, r_star_c=s["r_star"],
                 r_star_dot=0.0, dhat_u=0.0, dhat_r=0.0, W_u_norm=0.0, W_r_norm=0.0,
                 i_u=self.i_u, i_psi=self.i_psi)
        return s

    def compute(self, t: float, state: Sequence[float], dt: float, held: Sequence[float]) -> tuple[float, float]:
        x, y, psi, u, v, r = state
        p = self.params
        try:
            xr, yr, xdr, ydr, _, _ = self.reference(t)
        except (ValueError, OverflowError, ArithmeticError):
            self.faults += 1
            return self.output
        dx, dy = x - xr, y - yr
        if not inputs_in_limits(dx, dy, psi, u, v, r, xdr, ydr):
            if not all(map(math.isfinite, (x, y, psi, u, v, r, xr, yr, xdr, ydr))):
                self.faults += 1
                return self.output
            dx, dy, psi, u, v, r, xdr, ydr = clamp_inputs(dx, dy, psi, u, v, r, xdr, ydr)
        if not 0.0 < dt <= _DT_MAX:
            dt = _DT_MAX if dt > _DT_MAX else 0.0
        self.samples += 1

        speed = math.sqrt(xdr * xdr + ydr * ydr)
        if speed > 1e-6:
            chi = math.atan2(ydr, xdr)
            self._chi = chi
        elif self._chi is not None:
            chi = self._chi
        else:
            chi = math.atan2(-dy, -dx) if dx * dx + dy * dy > 1e-12 else psi
            self._chi = chi
        c, s = math.cos(chi), math.sin(chi)
        along = c * dx + s * dy
        cross = -s * dx + c * dy
        psi_los = wrap_angle(chi + math.atan2(-cross, p.lookahead))
        u_d = speed - p.k_along * along
        u_d = 0.0 if u_d < 0.0 else p.u_d_max if u_d > p.u_d_max else u_d

        # surge PID
        e_u = u_d - u
        self.i_u = min(max(self.i_u + p.ki_u * e_u * dt, -p.i_max_u), p.i_max_u)
        phi_u = p.kp_u * e_u + self.i_u
        if p.kd_u > 0.0:
            _, de = self.filter_eu.update(e_u, dt)
            phi_u += p.kd_u * de

        # heading PID on the filtered LOS heading
        psi_d, psi_dd = self.filter_psi.update(psi_los, dt)
        # crab-angle compensation: steer the heading psi_d* - beta_f so that the course over
        # ground psi + beta follows psi_d*; beta = atan2(v, u) low-pass filtered (tf_beta)
        beta = math.atan2(v, u) if u * u + v * v > _COG_MIN_SPEED2 and u > 0.0 else 0.0
        beta_f, _ = self.filter_beta.update(beta, dt)
        e_psi = wrap_angle(psi_d - beta_f - psi)
        self.i_psi = min(max(self.i_psi + p.ki_psi * e_psi * dt, -p.i_max_psi), p.i_max_psi)
        phi_r = p.kp_psi * e_psi + self.i_psi + p.kd_psi * (psi_dd - r)

        phi_u = min(max(phi_u, -self._lim_u), self._lim_u)
        phi_r = min(max(phi_r, -self._lim_r), self._lim_r)
        if phi_u != phi_u or phi_r != phi_r:  # cannot happen for finite input; belt and braces
            self.faults += 1
            return self.output
        out = (phi_u, phi_r)
        self.output = out
        self._sig = (xr, yr, dx, dy, wrap_angle(psi_d - beta_f), -e_psi, u_d, psi_dd, -e_u, r - psi_dd, along,
                     cross, psi_los, beta_f)
        return out
