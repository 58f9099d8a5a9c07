"""Adaptive neural backstepping trajectory-tracking law, eq. (9)-(19), in plain floats.

One call of ``compute(t, state, dt, held)`` is one control sample:

1. position error ``z_e = (x - x_r, y - y_r)``                               eq. (9)-(10)
2. virtual velocity ``alpha = -k11 z_e - k12 z_e/sqrt(|z_e|^2+delta^2) - v g_v(psi) + p_r'``  eq. (12)
   (as printed; by default the sway term is taken at psi*, see "deviations" below)
3. ``u*_c = |alpha|``, ``psi*_c = atan2(alpha_y, alpha_x)``; below ``alpha_eps`` the previous
   psi*_c is held (the first one defaults to the measured heading)              eq. (13)
4. command filters (dynamic surface control, ``autopilot.command_filter``) give
   ``u*, u*'`` and ``psi*, psi*'`` (angle mode); ``psi_e = wrap(psi - psi*)`` in (-pi, pi]
5. ``r*_c = -k31 psi_e - k32 psi_e/sqrt(psi_e^2+delta_psi^2) + psi*'``, clamped to
   ``+-r_star_max``; filtered to ``r*, r*'``                                    eq. (12)-(13)
6. ``u_e = u - u*``, ``r_e = r - r*``                                            eq. (14)
7. regressors (eq. 16, see below), adaptive laws (18)-(19) integrated over ``dt``
8. control, eq. (17) with the ``phi_r`` correction of the notes (``+ r*' - psi_e``):
   ``phi_u = m_u[-k21 u_e - k22 u_e/sqrt(u_e^2+zeta^2) - W_u.S_u + u*' - tanh(u_e/w_u) dhat_u]``
   ``phi_r = m_r[-k41 r_e - k42 r_e/sqrt(r_e^2+zeta^2) - W_r.S_r + r*' - psi_e - tanh(r_e/w_r) dhat_r]``

Anti-windup (the -aw variants, ``actuator_model`` given; docs/paper-mapping.md "Anti-windup"):
before step 6's errors are used, the actuator model is advanced over the last interval with
the command held in it, ``xi <- xi E + (1 - E)(tau_hat - held)/(m k_xi)`` (``E = exp(-k_xi dt)``),
and steps 7-8 run on ``z = e - xi`` with ``- k_xi xi`` added inside the brackets of eq. (17).
Without a model xi stays 0 and the law is the one above, bit for bit.

Two robustness deviations, ON by default (``sway_form = 0`` and ``r_star_max = 1e3``
restore the printed law):

* ``gains.sway_form = 1``: the sway term of eq. (12) is evaluated at psi* instead of psi
  and solved exactly (``a0 = -k11 z_e - k12 z_e/sqrt(...) + p_r'``, ``u* = sqrt(|a0|^2 - v^2)``,
  ``psi* = atan2(a0) - atan2(v, u*)``; identical to the printed form when psi = psi*). The
  printed ``-v g_v(psi)`` makes psi* rotate with psi when |v| is comparable to |alpha|, a
  positive feedback (psi*' -> r* -> r) that spins the boat up.
* ``gains.r_star_max = 0.3`` rad/s clamps the desired yaw rate r* before its filter.

Measured (docs/paper-mapping.md): the printed law lost the track (RMS 0.6-1.9 m, the boat
circling) in 6 of 10 scenario/reference pairs; with both deviations all 10 tracked to
<= 2 cm.

In the DSC manner the *filtered* virtual controls are the ones the next stage tracks
(``psi_e`` uses the filtered psi*, ``u_e``/``r_e`` the filtered u*/r*), so the
derivatives fed forward are exactly those of the signals tracked.

Regressors, eq. (16). The network must absorb ``f(u,v,r) + sigma(phi)/m``. The base
network is a Gaussian grid over ``xi = (u, v, r)``, shared by both channels (the paper
uses one ``sigma(eta)`` for both).

* ``saturation_aware=True`` (variant ``paper``): each channel's regressor is the base
  vector concatenated with a 1-D Gaussian grid over the command the actuator *holds*,
  normalised by its asymmetric bound: ``p = held / |tau_M(held)|`` (``tau_M = tau+`` for
  ``held >= 0``, ``tau-`` otherwise, so ``p = +-1`` exactly at either bound). Because
  ``sigma(phi) = |tau_M| (erf(sqrt(pi) p / 2) - p)``, ``f + sigma/m`` is additively
  separable in (u, v, r) and p, which is what the concatenation represents; this is
  where tau+ and tau- enter the design. ``held`` is the previous transmission, so there
  is no algebraic loop.
* ``saturation_aware=False`` (variant ``no-sat-comp``): the base network over (u, v, r)
  only, no knowledge of the bounds in the law (the bounds are used only by the
  numerical output clip below, which is physically inert).

Adaptive laws, eq. (18)-(19). Integrated over the step ``dt`` (time since the previous
sample, clamped to ``[0, dt_max]``, 0 at the first call) *exactly* for the errors and
regressor of the current sample held over the step (zero-order hold):
``W <- W E + (1 - E) sign(e) S / lambda`` with ``E = exp(-gamma lambda |e| dt)``, and
``dhat <- dhat E_d + (1 - E_d) tanh(e/w) e / lambda_d`` with ``E_d = exp(-gamma_d lambda_d dt)``.
To first order in dt this is the explicit Euler step of (18)-(19); unlike Euler it is
stable for any dt and keeps every weight within ``max(|W_i(0)|, 1/lambda)`` (each step is
a convex combination of W_i and +-S_i/lambda with 0 <= S_i <= 1). The updated W is used
in this sample's control.

Robustness: for finite input no NaN or inf leaves ``compute``. Position errors are
clamped to +-1e6 m and velocities to +-1e3 m/s (rad/s) before use (never reached
physically, they keep every intermediate finite); a non-finite state, time or reference
returns the last output unchanged (``faults`` counts these). Commands are clipped to
``+-phi_clip * max(|tau-|, |tau+|)``.
"""
from __future__ import annotations

import math
from operator import mul
from typing import Callable, Sequence

from autopilot.actuator_model import ActuatorModel
from autopilot.command_filter import CommandFilter, wrap_angle
from autopilot.params import BacksteppingGains, RbfParams
from autopilot.rbf import RBFNetwork

__all__ = ["BacksteppingController", "Signals", "check_bounds", "clamp_inputs", "base_network", "command_network"]

_POS_LIM = 1e6   # m
_VEL_LIM = 1e3   # m/s, rad/s
_PSI_LIM = 1e6   # rad (beyond: still finite, wrapped on the slow path)

_sqrt = math.sqrt
_hypot = math.hypot
_atan2 = math.atan2
_sin = math.sin
_cos = math.cos
_tanh = math.tanh
_exp = math.exp
_PI = math.pi
_TWO_PI = 2.0 * math.pi

SIGNAL_NAMES = ("x_r", "y_r", "x_e", "y_e", "psi_star_c", "psi_star", "psi_e", "u_star_c", "u_star",
                "u_star_dot", "r_star_c", "r_star", "r_star_dot", "u_e", "r_e")


def check_bounds(bounds, name: str) -> tuple[float, float]:
    """(tau_minus, tau_plus) with tau_minus < 0 < tau_plus, finite."""
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (tau_minus, tau_plus), got {bounds!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0.0 < hi):
        raise ValueError(f"{name}: expected finite tau_minus < 0 < tau_plus, got {bounds!r}")
    return lo, hi


def inputs_in_limits(xe, ye, psi, u, v, r, xdr, ydr) -> bool:
    """All inputs inside the limits `clamp_inputs` clips to (NaN and inf are not): the
    common case, in which the inputs are used as they are."""
    return (-_POS_LIM < xe < _POS_LIM and -_POS_LIM < ye < _POS_LIM and -_VEL_LIM < u < _VEL_LIM
            and -_VEL_LIM < v < _VEL_LIM and -_VEL_LIM < r < _VEL_LIM and -_PSI_LIM < psi < _PSI_LIM
            and -_VEL_LIM < xdr < _VEL_LIM and -_VEL_LIM < ydr < _VEL_LIM)


def clamp_inputs(xe, ye, psi, u, v, r, xdr, ydr) -> tuple[float, ...]:
    """The same finite inputs with position errors clipped to +-1e6 m, velocities and
    reference velocities to +-1e3 (m/s, rad/s) and the heading wrapped: beyond these no
    real boat goes, and the arithmetic stays finite."""
    return (min(max(xe, -_POS_LIM), _POS_LIM), min(max(ye, -_POS_LIM), _POS_LIM), wrap_angle(psi),
            min(max(u, -_VEL_LIM), _VEL_LIM), min(max(v, -_VEL_LIM), _VEL_LIM), min(max(r, -_VEL_LIM), _VEL_LIM),
            min(max(xdr, -_VEL_LIM), _VEL_LIM), min(max(ydr, -_VEL_LIM), _VEL_LIM))


def base_network(rbf: RbfParams | RBFNetwork | None) -> RBFNetwork:
    """The (u, v, r) network: built from RbfParams, or an RBFNetwork used as is (3 inputs)."""
    if isinstance(rbf, RBFNetwork):
        if rbf.dim != 3:
            raise ValueError(f"the state network needs 3 inputs (u, v, r), got {rbf.dim}")
        return rbf
    p = rbf if rbf is not None else RbfParams()
    return RBFNetwork.grid(p.ranges(), p.nodes_per_dim(), p.spreads())


def command_network(rbf: RbfParams | RBFNetwork | None) -> RBFNetwork:
    """The 1-D network over the normalised held command p = held/|tau_M(held)|."""
    p = rbf if isinstance(rbf, RbfParams) else RbfParams()
    return RBFNetwork.grid([(-p.phi_max, p.phi_max)], [p.n_phi], p.phi_spread_abs())


class Signals(dict):
    """Intermediate signals of the last sample (a plain dict, names in the module's SIGNAL_NAMES
    plus dhat_u, dhat_r, W_u_norm, W_r_norm and, for LOS-PID, along/cross-track errors)."""


class BacksteppingController:
    """eq. (9)-(19); see the module docstring. ``compute(t, state, dt, held) -> (phi_u, phi_r)``."""

    __slots__ = ("gains", "reference", "saturation_aware", "bounds_u", "bounds_r", "network", "command_net",
                 "W_u", "W_r", "dhat_u", "dhat_r", "filter_u", "filter_psi", "filter_r", "faults", "samples",
                 "output", "_psi_c", "_sig", "_lim_u", "_lim_r", "_pos_u", "_neg_u", "_pos_r", "_neg_r",
                 "_d2", "_dp2", "_z2", "_gl_wu", "_gl_wr", "_r_max", "_crab", "_dt_d", "_Edu", "_Edr", "_k",
                 "_held_key", "_Sp", "actuator_model", "xi_u", "xi_r", "_kx", "_dt_x", "_Ex")

    def __init__(self, gains: BacksteppingGains | None, rbf: RbfParams | RBFNetwork | None,
                 reference: Callable[[float], Sequence[float]], saturation_aware: bool = True,
                 bounds_u=(-100.0, 200.0), bounds_r=(-10.0, 20.0), actuator_model: ActuatorModel | None = None):
        g = gains if gains is not None else BacksteppingGains()
        if not callable(reference):
            raise TypeError("reference must be callable: ref(t) -> (x_r, y_r, xd, yd, xdd, ydd)")
        self.reference = reference
        self.saturation_aware = bool(saturation_aware)
        self.bounds_u = check_bounds(bounds_u, "bounds_u")
        self.bounds_r = check_bounds(bounds_r, "bounds_r")
        self._build_networks(rbf)
        self.dhat_u = 0.0
        self.dhat_r = 0.0
        self.filter_u = CommandFilter(g.tf_u)
        self.filter_psi = CommandFilter(g.tf_psi, angle=True)
        self.filter_r = CommandFilter(g.tf_r)
        self.faults = 0
        self.samples = 0
        self.output = (0.0, 0.0)
        self._psi_c: float | None = None
        self._sig: tuple = (0.0,) * len(SIGNAL_NAMES)
        self.actuator_model = actuator_model
        self.xi_u = 0.0
        self.xi_r = 0.0
        self._set_gains(g)

    def _build_networks(self, rbf: RbfParams | RBFNetwork | None) -> None:
        self.network = base_network(rbf)
        self.command_net = command_network(rbf) if self.saturation_aware else None
        n = self.network.size + (self.command_net.size if self.command_net is not None else 0)
        self.W_u = [0.0] * n
        self.W_r = [0.0] * n
        self._held_key = (None, None)
        self._Sp = ([], [])

    def retune(self, gains: BacksteppingGains, rbf: RbfParams | None = None) -> None:
        """New gains from the next ``compute`` on, keeping the filters' and adaptive laws' state.
        A new ``rbf`` rebuilds the networks, whose weights then relearn from zero."""
        self.filter_u.retune(gains.tf_u)
        self.filter_psi.retune(gains.tf_psi)
        self.filter_r.retune(gains.tf_r)
        if rbf is not None:
            self._build_networks(rbf)
        self._set_gains(gains)

    def _set_gains(self, g: BacksteppingGains) -> None:
        """The gains and the constants of the hot path derived from them."""
        self.gains = g
        self._lim_u = g.phi_clip * max(-self.bounds_u[0], self.bounds_u[1])
        self._lim_r = g.phi_clip * max(-self.bounds_r[0], self.bounds_r[1])
        self._pos_u, self._neg_u = 1.0 / self.bounds_u[1], -1.0 / self.bounds_u[0]
        self._pos_r, self._neg_r = 1.0 / self.bounds_r[1], -1.0 / self.bounds_r[0]
        self._d2 = g.delta * g.delta
        self._dp2 = g.delta_psi * g.delta_psi
        self._z2 = g.zeta * g.zeta
        self._gl_wu = g.gamma_wu * g.lambda_wu
        self._gl_wr = g.gamma_wr * g.lambda_wr
        self._r_max = g.r_star_max
        self._crab = g.sway_form == 1
        self._dt_d = -1.0
        self._Edu = self._Edr = 1.0
        self._k = (g.k11, g.k12, g.k21, g.k22, g.k31, g.k32, g.k41, g.k42, g.m_u, g.m_r,
                   1.0 / g.w_u, 1.0 / g.w_r, g.alpha_eps, g.dt_max)
        # the auxiliary system's decay rates; 0 without an actuator model, so that the
        # -k_xi xi terms of the control law vanish exactly (xi stays 0)
        self._kx = (g.k_xi_u, g.k_xi_r) if self.actuator_model is not None else (0.0, 0.0)
        self._dt_x = -1.0
        self._Ex = (1.0, 1.0)

    # ------------------------------------------------------------------ logging
    @property
    def signals(self) -> Signals:
        s = Signals(zip(SIGNAL_NAMES, self._sig))
        s["dhat_u"] = self.dhat_u
        s["dhat_r"] = self.dhat_r
        s["W_u_norm"] = _hypot(*self.W_u)
        s["W_r_norm"] = _hypot(*self.W_r)
        s["xi_u"] = self.xi_u
        s["xi_r"] = self.xi_r
        return s

    # ------------------------------------------------------------------ control
    def compute(self, t: float, state: Sequence[float], dt: float, held: Sequence[float]) -> tuple[float, float]:
        x, y, psi, u, v, r = state
        k11, k12, k21, k22, k31, k32, k41, k42, m_u, m_r, iw_u, iw_r, alpha_eps, dt_max = self._k
        try:
            xr, yr, xdr, ydr, _, _ = self.reference(t)
        except (ValueError, OverflowError, ArithmeticError):
            return self._fault()
        xe = x - xr
        ye = y - yr
        if not inputs_in_limits(xe, ye, psi, u, v, r, xdr, ydr):
            vals = (x, y, psi, u, v, r, xr, yr, xdr, ydr, t)
            if not all(map(math.isfinite, vals)):
                return self._fault()
            xe, ye, psi, u, v, r, xdr, ydr = clamp_inputs(xe, ye, psi, u, v, r, xdr, ydr)
        if not 0.0 < dt <= dt_max:
            dt = dt_max if dt > dt_max else 0.0
        self.samples += 1

        # --- guidance, eq. (12)-(13)
        c = k11 + k12 / _sqrt(xe * xe + ye * ye + self._d2)
        if self._crab:
            # sway term evaluated at psi* instead of psi: alpha + v g_v(psi*) = a0, solved
            # exactly: u* = sqrt(|a0|^2 - v^2), psi* = atan2(a0) - atan2(v, u*)
            ax = xdr - c * xe
            ay = ydr - c * ye
            a2 = ax * ax + ay * ay
            if a2 > alpha_eps * alpha_eps:
                u2 = a2 - v * v
                u_c = _sqrt(u2) if u2 > 0.0 else 0.0
                psi_c = wrap_angle(_atan2(ay, ax) - _atan2(v, u_c))
                self._psi_c = psi_c
            else:
                u_c = 0.0
                psi_c = self._psi_c
                if psi_c is None:
                    psi_c = psi
        else:
            ax = xdr - c * xe + v * _sin(psi)      # - v g_v(psi) = (v sin psi, -v cos psi)
            ay = ydr - c * ye - v * _cos(psi)
            u_c = _sqrt(ax * ax + ay * ay)
            if u_c > alpha_eps:
                psi_c = _atan2(ay, ax)
                self._psi_c = psi_c
            else:
                psi_c = self._psi_c
                if psi_c is None:
                    psi_c = psi
        u_s, u_sd = self.filter_u.update(u_c, dt)
        psi_s, psi_sd = self.filter_psi.update(psi_c, dt)
        pe = psi - psi_s
        if not -_PI < pe <= _PI:
            pe = wrap_angle(pe)
        r_c = -k31 * pe - k32 * pe / _sqrt(pe * pe + self._dp2) + psi_sd
        rmax = self._r_max
        if not -rmax <= r_c <= rmax:
            r_c = rmax if r_c > 0.0 else -rmax
        r_s, r_sd = self.filter_r.update(r_c, dt)

        # --- velocity errors, eq. (14); with an actuator model (-aw variants) the law works
        # on z = e - xi, xi the auxiliary system's state (docs/paper-mapping.md, "Anti-windup")
        ue = e_u = u - u_s
        re = e_r = r - r_s
        if self.actuator_model is not None:
            if dt > 0.0:
                self._auxiliary(held, dt)
            ue = e_u - self.xi_u
            re = e_r - self.xi_r

        # --- regressors, eq. (16)
        S = self.network.activations((u, v, r))
        cn = self.command_net
        if cn is not None:
            if held != self._held_key:
                self._held_key = tuple(held)
                self._Sp = self._command_regressors(held)
            Spu, Spr = self._Sp
            Su = S + Spu
            Sr = S + Spr
        else:
            Su = Sr = S

        tu = _tanh(ue * iw_u)
        tr = _tanh(re * iw_r)

        # --- adaptive laws, eq. (18)-(19), exact over dt for the errors held
        Wu = self.W_u
        Wr = self.W_r
        if dt > 0.0:
            g = self.gains
            a = self._gl_wu * abs(ue) * dt
            if a > 0.0:
                E = _exp(-a)
                k = (1.0 - E) / g.lambda_wu
                if ue < 0.0:
                    k = -k
                Wu = [w * E + k * s for w, s in zip(Wu, Su)]
                self.W_u = Wu
            a = self._gl_wr * abs(re) * dt
            if a > 0.0:
                E = _exp(-a)
                k = (1.0 - E) / g.lambda_wr
                if re < 0.0:
                    k = -k
                Wr = [w * E + k * s for w, s in zip(Wr, Sr)]
                self.W_r = Wr
            if dt != self._dt_d:
                self._dt_d = dt
                self._Edu = _exp(-g.gamma_du * g.lambda_du * dt)
                self._Edr = _exp(-g.gamma_dr * g.lambda_dr * dt)
            E = self._Edu
            du = self.dhat_u * E + (1.0 - E) * tu * ue / g.lambda_du
            E = self._Edr
            dr = self.dhat_r * E + (1.0 - E) * tr * re / g.lambda_dr
            self.dhat_u = du if du < g.dhat_max else g.dhat_max
            self.dhat_r = dr if dr < g.dhat_max else g.dhat_max

        # --- control, eq. (17) (phi_r: + r*' - psi_e, see notes 3.6)
        z2 = self._z2
        kxu, kxr = self._kx
        phi_u = m_u * (-k21 * ue - k22 * ue / _sqrt(ue * ue + z2) - sum(map(mul, Wu, Su))
                       + u_sd - tu * self.dhat_u - kxu * self.xi_u)
        phi_r = m_r * (-k41 * re - k42 * re / _sqrt(re * re + z2) - sum(map(mul, Wr, Sr))
                       + r_sd - pe - tr * self.dhat_r - kxr * self.xi_r)
        lim = self._lim_u
        if not -lim <= phi_u <= lim:
            phi_u = lim if phi_u > 0.0 else -lim if phi_u < 0.0 else self.output[0]
        lim = self._lim_r
        if not -lim <= phi_r <= lim:
            phi_r = lim if phi_r > 0.0 else -lim if phi_r < 0.0 else self.output[1]
        out = (phi_u, phi_r)
        self.output = out
        self._sig = (xr, yr, xe, ye, psi_c, psi_s, pe, u_c, u_s, u_sd, r_c, r_s, r_sd, e_u, e_r)
        return out

    def _auxiliary(self, held: Sequence[float], dt: float) -> None:
        """xi' = -k_xi xi + (tau_hat - held)/m per channel, exact over dt for the deficit held
        over the interval (ZOH): each step is a convex combination of xi and the deficit's
        equilibrium (tau_hat - held)/(m k_xi), so |xi| stays within the larger of |xi(0)| and
        the largest |tau_hat - held|/(m k_xi)."""
        tau_u, tau_r = self.actuator_model.applied(held, dt)
        kxu, kxr = self._kx
        if dt != self._dt_x:
            self._dt_x = dt
            self._Ex = (_exp(-kxu * dt), _exp(-kxr * dt))
        Eu, Er = self._Ex
        g = self.gains
        self.xi_u = self.xi_u * Eu + (1.0 - Eu) * (tau_u - held[0]) / (g.m_u * kxu)
        self.xi_r = self.xi_r * Er + (1.0 - Er) * (tau_r - held[1]) / (g.m_r * kxr)

    def normalised_command(self, held: Sequence[float]) -> tuple[float, float]:
        """p = held / |tau_M(held)| per channel (+-1 at the bounds), clamped to +-1e6; NaN -> 0."""
        hu, hr = held
        pu = hu * (self._pos_u if hu >= 0.0 else self._neg_u)
        pr = hr * (self._pos_r if hr >= 0.0 else self._neg_r)
        pu = 0.0 if pu != pu else min(max(pu, -1e6), 1e6)
        pr = 0.0 if pr != pr else min(max(pr, -1e6), 1e6)
        return pu, pr

    def _command_regressors(self, held) -> tuple[list[float], list[float]]:
        pu, pr = self.normalised_command(held)
        cn = self.command_net
        return cn.activation1(pu), cn.activation1(pr)

    def _fault(self) -> tuple[float, float]:
        self.faults += 1
        return self.output
