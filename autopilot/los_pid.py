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

import numpy as np

from autopilot.backstepping import Signals, check_bounds, clamp_inputs, inputs_in_limits
from autopilot.command_filter import (FILTER_SIZE, check_time_constant, filter_update, forget_step, law_interval,
                                      wrap_angle)
from autopilot.jit import kernel, store
from autopilot.params import LosPidParams

__all__ = ["LosPid", "los_pid_law"]

DT_MAX = 0.5
_CLIP = 5.0
_COG_MIN_SPEED2 = 0.05 ** 2  # (m/s)^2: below 5 cm/s (or when backing) steer on heading

LOS_SIGNAL_NAMES = ("x_r", "y_r", "x_e", "y_e", "psi_star", "psi_e", "u_star", "r_star", "u_e", "r_e",
                    "along_track", "cross_track", "psi_los", "crab")
# the law's constants and state, one float array each per boat
(LOOKAHEAD, K_ALONG, U_D_MAX, KP_U, KI_U, KD_U, I_MAX_U, KP_PSI, KI_PSI, KD_PSI, I_MAX_PSI, TF_LOS, TF_BETA,
 LIM_U, LIM_R, N_CONSTANTS) = range(16)
I_U, I_PSI, CHI, HAS_CHI, OUT_U, OUT_R = range(6)
F_PSI, F_EU, F_BETA = 6, 6 + FILTER_SIZE, 6 + 2 * FILTER_SIZE  # command_filter.filter_update's state
N_STATE = 6 + 3 * FILTER_SIZE
PSI_E = LOS_SIGNAL_NAMES.index("psi_e")


@kernel
def los_pid_law(p, st, sig, xr, yr, dx, dy, psi, u, v, r, xdr, ydr, dt):
    """One sample of the LOS guidance and PID loops (module docstring) for one boat:
    ``(phi_u, phi_r, ok)``; not ok (NaN out, impossible for finite input) keeps the last output."""
    speed = math.sqrt(xdr * xdr + ydr * ydr)
    if speed > 1e-6:
        chi = math.atan2(ydr, xdr)
        st[CHI] = chi
        st[HAS_CHI] = 1.0
    elif st[HAS_CHI] != 0.0:
        chi = st[CHI]
    else:
        chi = math.atan2(-dy, -dx) if dx * dx + dy * dy > 1e-12 else psi
        st[CHI] = chi
        st[HAS_CHI] = 1.0
    c, s = math.cos(chi), math.sin(chi)
    along = c * dx + s * dy
    cross = -s * dx + c * dy
    psi_los = wrap_angle(chi + math.atan2(-cross, p[LOOKAHEAD]))
    u_d = speed - p[K_ALONG] * along
    u_d = 0.0 if u_d < 0.0 else p[U_D_MAX] if u_d > p[U_D_MAX] else u_d

    # surge PID
    e_u = u_d - u
    st[I_U] = min(max(st[I_U] + p[KI_U] * e_u * dt, -p[I_MAX_U]), p[I_MAX_U])
    phi_u = p[KP_U] * e_u + st[I_U]
    if p[KD_U] > 0.0:
        _, de = filter_update(st, F_EU, p[TF_LOS], e_u, dt, False)
        phi_u += p[KD_U] * de

    # heading PID on the filtered LOS heading
    psi_d, psi_dd = filter_update(st, F_PSI, p[TF_LOS], psi_los, dt, True)
    # crab-angle compensation: steer the heading psi_d* - beta_f so that the course over
    # ground psi + beta follows psi_d*; beta = atan2(v, u) low-pass filtered (tf_beta)
    beta = math.atan2(v, u) if u * u + v * v > _COG_MIN_SPEED2 and u > 0.0 else 0.0
    beta_f, _ = filter_update(st, F_BETA, p[TF_BETA], beta, dt, True)
    e_psi = wrap_angle(psi_d - beta_f - psi)
    st[I_PSI] = min(max(st[I_PSI] + p[KI_PSI] * e_psi * dt, -p[I_MAX_PSI]), p[I_MAX_PSI])
    phi_r = p[KP_PSI] * e_psi + st[I_PSI] + p[KD_PSI] * (psi_dd - r)

    phi_u = min(max(phi_u, -p[LIM_U]), p[LIM_U])
    phi_r = min(max(phi_r, -p[LIM_R]), p[LIM_R])
    if phi_u != phi_u or phi_r != phi_r:  # cannot happen for finite input; belt and braces
        return st[OUT_U], st[OUT_R], False
    st[OUT_U] = phi_u
    st[OUT_R] = phi_r
    store(sig, (xr, yr, dx, dy, wrap_angle(psi_d - beta_f), -e_psi, u_d, psi_dd, -e_u, r - psi_dd, along, cross,
                psi_los, beta_f))  # LOS_SIGNAL_NAMES
    return phi_u, phi_r, True


def _constants(q: LosPidParams, lim_u: float, lim_r: float) -> np.ndarray:
    for T in (q.tf_los, q.tf_beta):
        check_time_constant(T)
    return np.array([q.lookahead, q.k_along, q.u_d_max, q.kp_u, q.ki_u, q.kd_u, q.i_max_u, q.kp_psi, q.ki_psi,
                     q.kd_psi, q.i_max_psi, q.tf_los, q.tf_beta, lim_u, lim_r], dtype=float)


class LosPid:
    """``compute(t, state, dt, held) -> (phi_u, phi_r)``, same contract as BacksteppingController."""

    saturation_aware = False

    def __init__(self, params: LosPidParams | None, reference: Callable[[float], Sequence[float]],
                 bounds_u=(-100.0, 200.0), bounds_r=(-10.0, 20.0)):
        p = params if params is not None else LosPidParams()
        if not callable(reference):
            raise TypeError("reference must be callable: ref(t) -> (x_r, y_r, xd, yd, xdd, ydd)")
        self.reference = reference
        self.bounds_u = check_bounds(bounds_u, "bounds_u")
        self.bounds_r = check_bounds(bounds_r, "bounds_r")
        self._lim_u = _CLIP * max(-self.bounds_u[0], self.bounds_u[1])
        self._lim_r = _CLIP * max(-self.bounds_r[0], self.bounds_r[1])
        self.constants = _constants(p, self._lim_u, self._lim_r)
        self.params = p
        self.state = np.zeros(N_STATE)
        forget_step(self.state, F_PSI, F_EU, F_BETA)
        self.sig = np.zeros(len(LOS_SIGNAL_NAMES))
        self.faults = 0
        self.samples = 0

    def retune(self, params: LosPidParams) -> None:
        """New gains from the next ``compute`` on; integrators and filters keep their state."""
        self.constants[:] = _constants(params, self._lim_u, self._lim_r)
        forget_step(self.state, F_PSI, F_EU, F_BETA)
        self.params = params

    output = property(lambda self: (float(self.state[OUT_U]), float(self.state[OUT_R])))
    i_u = property(lambda self: float(self.state[I_U]))
    i_psi = property(lambda self: float(self.state[I_PSI]))

    @property
    def signals(self) -> Signals:
        s = Signals(zip(LOS_SIGNAL_NAMES, self.sig.tolist()))
        s.update(psi_star_c=s["psi_los"], u_star_c=s["u_star"], u_star_dot=0.0, r_star_c=s["r_star"],
                 r_star_dot=0.0, dhat_u=0.0, dhat_r=0.0, W_u_norm=0.0, W_r_norm=0.0,
                 i_u=self.i_u, i_psi=self.i_psi)
        return s

    def compute(self, t: float, state: Sequence[float], dt: float, held: Sequence[float]) -> tuple[float, float]:
        x, y, psi, u, v, r = state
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
        dt = law_interval(dt, DT_MAX)
        self.samples += 1
        phi_u, phi_r, ok = los_pid_law(self.constants, self.state, self.sig, float(xr), float(yr), float(dx),
                                       float(dy), float(psi), float(u), float(v), float(r), float(xdr), float(ydr),
                                       float(dt))
        if not ok:
            self.faults += 1
        return phi_u, phi_r
