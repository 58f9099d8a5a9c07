"""Adaptive neural backstepping trajectory-tracking law, eq. (9)-(19): one compiled kernel, ``law``.

``law`` (`autopilot.jit`) computes one sample of one boat over its float arrays (LawArrays:
constants, state, weights); ``BacksteppingController.compute(t, state, dt, held)`` calls it
once per sample after its input guards, and a campaign's batch calls it for every boat
(`bridge.campaign.control`). One sample:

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
from typing import Callable, Sequence

import numpy as np

from autopilot.actuator_model import ActuatorModel
from autopilot.command_filter import (FILTER_SIZE, check_time_constant, filter_update, forget_step, law_interval,
                                      wrap_angle)
from autopilot.jit import kernel, store
from autopilot.params import BacksteppingGains, RbfParams
from autopilot.rbf import RBFNetwork, gaussians, grid3

__all__ = ["BacksteppingController", "Signals", "check_bounds", "clamp_inputs", "base_network", "command_network",
           "law", "LawArrays"]

_POS_LIM = 1e6   # m
_VEL_LIM = 1e3   # m/s, rad/s
_PSI_LIM = 1e6   # rad (beyond: still finite, wrapped on the slow path)

_PI = math.pi

SIGNAL_NAMES = ("x_r", "y_r", "x_e", "y_e", "psi_star_c", "psi_star", "psi_e", "u_star_c", "u_star",
                "u_star_dot", "r_star_c", "r_star", "r_star_dot", "u_e", "r_e")
PSI_E = SIGNAL_NAMES.index("psi_e")

# the law's constants, one float array per boat (LawArrays.constants)
(K11, K12, K21, K22, K31, K32, K41, K42, M_U, M_R, IW_U, IW_R, ALPHA_EPS, D2, DP2, Z2, GL_WU, GL_WR, R_MAX, CRAB,
 LAMBDA_WU, LAMBDA_WR, LAMBDA_DU, LAMBDA_DR, GAMMA_DU, GAMMA_DR, DHAT_MAX, KX_U, KX_R, LIM_U, LIM_R, POS_U, NEG_U,
 POS_R, NEG_R, TF_U, TF_PSI, TF_R, N_CONSTANTS) = range(39)
# its state, one float array per boat: the three command filters (FILTER_SIZE floats each,
# see command_filter.filter_update), the held heading command, xi, the last output, and the
# factors exp(-gamma lambda dt) of the dhat laws and exp(-k_xi dt) of xi with the dt they
# belong to (DT_D, DT_X < 0: stale)
(DHAT_U, DHAT_R, PSI_C, HAS_PSI_C, XI_U, XI_R, OUT_U, OUT_R, DT_D, E_DU, E_DR, DT_X, E_XU, E_XR) = range(14)
F_U, F_PSI, F_R = 14, 14 + FILTER_SIZE, 14 + 2 * FILTER_SIZE
N_STATE = 14 + 3 * FILTER_SIZE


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


@kernel(inline=True)
def normalised(held, pos, neg):
    """p = held / |tau_M(held)| (+-1 at the bounds; ``pos = 1/tau+``, ``neg = -1/tau-``),
    clamped to +-1e6; NaN -> 0."""
    p = held * (pos if held >= 0.0 else neg)
    return 0.0 if p != p else min(max(p, -1e6), 1e6)


@kernel(inline=True)
def _adapt(W, S, e, gl, lam, dt, nb, n, shift):
    """eq. (18) over dt, exact for the error ``e`` held: ``W <- W E + (1 - E) sign(e) S / lambda``
    with ``E = exp(-gamma lambda |e| dt)``; the channel's regressor is ``S[:nb]`` then
    ``S[nb + shift:n + shift]``."""
    a = gl * abs(e) * dt
    if a > 0.0:
        E = math.exp(-a)
        k = (1.0 - E) / lam
        if e < 0.0:
            k = -k
        for j in range(nb):
            W[j] = W[j] * E + k * S[j]
        for j in range(nb, n):
            W[j] = W[j] * E + k * S[j + shift]


@kernel(inline=True)
def _dot(W, S, nb, n, shift):
    """W . S for one channel's regressor (as in ``_adapt``), summed in node order."""
    acc = 0.0
    for j in range(nb):
        acc += W[j] * S[j]
    for j in range(nb, n):
        acc += W[j] * S[j + shift]
    return acc


@kernel(signature="float64(float64[::1], float64)", inline=True)
def position_gain(K, e2):
    """eq. (12)'s gain c(|z_e|) = k11 + k12 / sqrt(|z_e|^2 + delta^2), for ``e2`` = |z_e|^2 (the law's,
    and what guidance's line-of-sight steering inverts)."""
    return K[K11] + K[K12] / math.sqrt(e2 + K[D2])


@kernel
def law(K, N, st, W_u, W_r, S, sig, xr, yr, xe, ye, psi, u, v, r, xdr, ydr, dt, held_u, held_r, tau_u, tau_r):
    """One sample of eq. (9)-(19) for one boat (see the module docstring): constants ``K``,
    network grid ``N`` (`LawArrays.grid`), state ``st``, weights ``W_u``, ``W_r``, scratch
    ``S``; writes the signals of SIGNAL_NAMES into ``sig`` and returns (phi_u, phi_r).
    ``dt`` in [0, dt_max]; ``tau_u``, ``tau_r``: the actuator model's force over the last
    interval (the -aw variants, ``K[KX_U] > 0``), else unused."""
    # --- guidance, eq. (12)-(13)
    c = position_gain(K, xe * xe + ye * ye)
    alpha_eps = K[ALPHA_EPS]
    if K[CRAB] != 0.0:
        # sway term evaluated at psi* instead of psi: alpha + v g_v(psi*) = a0, solved
        # exactly: u* = sqrt(|a0|^2 - v^2), psi* = atan2(a0) - atan2(v, u*)
        ax = xdr - c * xe
        ay = ydr - c * ye
        a2 = ax * ax + ay * ay
        if a2 > alpha_eps * alpha_eps:
            u2 = a2 - v * v
            u_c = math.sqrt(u2) if u2 > 0.0 else 0.0
            psi_c = wrap_angle(math.atan2(ay, ax) - math.atan2(v, u_c))
            st[PSI_C] = psi_c
            st[HAS_PSI_C] = 1.0
        else:
            u_c = 0.0
            psi_c = st[PSI_C] if st[HAS_PSI_C] != 0.0 else psi
    else:
        ax = xdr - c * xe + v * math.sin(psi)      # - v g_v(psi) = (v sin psi, -v cos psi)
        ay = ydr - c * ye - v * math.cos(psi)
        u_c = math.sqrt(ax * ax + ay * ay)
        if u_c > alpha_eps:
            psi_c = math.atan2(ay, ax)
            st[PSI_C] = psi_c
            st[HAS_PSI_C] = 1.0
        else:
            psi_c = st[PSI_C] if st[HAS_PSI_C] != 0.0 else psi
    u_s, u_sd = filter_update(st, F_U, K[TF_U], u_c, dt, False)
    psi_s, psi_sd = filter_update(st, F_PSI, K[TF_PSI], psi_c, dt, True)
    pe = psi - psi_s
    if not -_PI < pe <= _PI:
        pe = wrap_angle(pe)
    r_c = -K[K31] * pe - K[K32] * pe / math.sqrt(pe * pe + K[DP2]) + psi_sd
    rmax = K[R_MAX]
    if not -rmax <= r_c <= rmax:
        r_c = rmax if r_c > 0.0 else -rmax
    r_s, r_sd = filter_update(st, F_R, K[TF_R], r_c, dt, False)

    # --- velocity errors, eq. (14); with an actuator model (-aw variants) the law works
    # on z = e - xi: xi' = -k_xi xi + (tau_hat - held)/m, exact over dt for the deficit
    # held over the interval (ZOH), so |xi| stays within the larger of |xi(0)| and the
    # largest |tau_hat - held|/(m k_xi) (docs/paper-mapping.md, "Anti-windup")
    ue = e_u = u - u_s
    re = e_r = r - r_s
    kxu = K[KX_U]
    kxr = K[KX_R]
    if kxu > 0.0:
        if dt > 0.0:
            if dt != st[DT_X]:
                st[DT_X] = dt
                st[E_XU] = math.exp(-kxu * dt)
                st[E_XR] = math.exp(-kxr * dt)
            Eu = st[E_XU]
            Er = st[E_XR]
            st[XI_U] = st[XI_U] * Eu + (1.0 - Eu) * (tau_u - held_u) / (K[M_U] * kxu)
            st[XI_R] = st[XI_R] * Er + (1.0 - Er) * (tau_r - held_r) / (K[M_R] * kxr)
        ue = e_u - st[XI_U]
        re = e_r - st[XI_R]

    # --- regressors, eq. (16): the base grid over (u, v, r), then per channel the 1-D grid
    # over the normalised held command p = held/|tau_M(held)| (S[nb:nb+np] surge, S[nb+np:] yaw)
    n0, n1, n2, n_p = int(N[0]), int(N[1]), int(N[2]), int(N[3])
    at = 8
    a0 = N[at:at + n0]
    a1 = N[at + n0:at + n0 + n1]
    a2 = N[at + n0 + n1:at + n0 + n1 + n2]
    nb = n0 * n1 * n2
    grid3(a0, a1, a2, N[4], N[5], N[6], u, v, r, S, S[nb + 2 * n_p:])
    if n_p > 0:
        ap = N[at + n0 + n1 + n2:at + n0 + n1 + n2 + n_p]
        pu = normalised(held_u, K[POS_U], K[NEG_U])
        pr = normalised(held_r, K[POS_R], K[NEG_R])
        gaussians(ap, pu, N[7], S, nb)
        gaussians(ap, pr, N[7], S, nb + n_p)
    n = nb + n_p

    tu = math.tanh(ue * K[IW_U])
    tr = math.tanh(re * K[IW_R])

    # --- adaptive laws, eq. (18)-(19), exact over dt for the errors held
    if dt > 0.0:
        _adapt(W_u, S, ue, K[GL_WU], K[LAMBDA_WU], dt, nb, n, 0)
        _adapt(W_r, S, re, K[GL_WR], K[LAMBDA_WR], dt, nb, n, n_p)
        if dt != st[DT_D]:
            st[DT_D] = dt
            st[E_DU] = math.exp(-K[GAMMA_DU] * K[LAMBDA_DU] * dt)
            st[E_DR] = math.exp(-K[GAMMA_DR] * K[LAMBDA_DR] * dt)
        E = st[E_DU]
        du = st[DHAT_U] * E + (1.0 - E) * tu * ue / K[LAMBDA_DU]
        E = st[E_DR]
        dr = st[DHAT_R] * E + (1.0 - E) * tr * re / K[LAMBDA_DR]
        st[DHAT_U] = du if du < K[DHAT_MAX] else K[DHAT_MAX]
        st[DHAT_R] = dr if dr < K[DHAT_MAX] else K[DHAT_MAX]

    # --- control, eq. (17) (phi_r: + r*' - psi_e, see notes 3.6)
    z2 = K[Z2]
    phi_u = K[M_U] * (-K[K21] * ue - K[K22] * ue / math.sqrt(ue * ue + z2) - _dot(W_u, S, nb, n, 0)
                      + u_sd - tu * st[DHAT_U] - kxu * st[XI_U])
    phi_r = K[M_R] * (-K[K41] * re - K[K42] * re / math.sqrt(re * re + z2) - _dot(W_r, S, nb, n, n_p)
                      + r_sd - pe - tr * st[DHAT_R] - kxr * st[XI_R])
    lim = K[LIM_U]
    if not -lim <= phi_u <= lim:
        phi_u = lim if phi_u > 0.0 else -lim if phi_u < 0.0 else st[OUT_U]
    lim = K[LIM_R]
    if not -lim <= phi_r <= lim:
        phi_r = lim if phi_r > 0.0 else -lim if phi_r < 0.0 else st[OUT_R]
    st[OUT_U] = phi_u
    st[OUT_R] = phi_r
    store(sig, (xr, yr, xe, ye, psi_c, psi_s, pe, u_c, u_s, u_sd, r_c, r_s, r_sd, e_u, e_r))  # SIGNAL_NAMES
    return phi_u, phi_r


def forget(st: np.ndarray) -> None:
    """Mark every cached factor of the step stale (new constants)."""
    st[DT_D] = st[DT_X] = -1.0
    forget_step(st, F_U, F_PSI, F_R)


def _grid_array(net: RBFNetwork, command: RBFNetwork | None) -> np.ndarray:
    """``[n0, n1, n2, n_p, 1/eps0^2, 1/eps1^2, 1/eps2^2, 1/eps_p^2, axis0, axis1, axis2, axis_p]``
    (n_p = 0 without the command network)."""
    if net.axes is None or command is not None and command.axes is None:
        raise ValueError("the law's networks must be grids (RBFNetwork.grid)")
    axes = list(net.axes)
    inv = list(net._inv_axes)
    n_p = 0
    if command is not None:
        axes.append(command.axes[0])
        inv.append(command._inv_axes[0])
        n_p = len(command.axes[0])
    else:
        inv.append(1.0)
    counts = [len(a) for a in net.axes] + [n_p]
    return np.array(counts + inv + [c for a in axes for c in a], dtype=float)


def _constants(g: BacksteppingGains, bounds_u, bounds_r, anti_windup: bool) -> np.ndarray:
    K = np.zeros(N_CONSTANTS)
    K[K11:M_R + 1] = (g.k11, g.k12, g.k21, g.k22, g.k31, g.k32, g.k41, g.k42, g.m_u, g.m_r)
    K[IW_U], K[IW_R], K[ALPHA_EPS] = 1.0 / g.w_u, 1.0 / g.w_r, g.alpha_eps
    K[D2], K[DP2], K[Z2] = g.delta * g.delta, g.delta_psi * g.delta_psi, g.zeta * g.zeta
    K[GL_WU], K[GL_WR] = g.gamma_wu * g.lambda_wu, g.gamma_wr * g.lambda_wr
    K[R_MAX], K[CRAB] = g.r_star_max, 1.0 if g.sway_form == 1 else 0.0
    K[LAMBDA_WU:DHAT_MAX + 1] = (g.lambda_wu, g.lambda_wr, g.lambda_du, g.lambda_dr, g.gamma_du, g.gamma_dr,
                                 g.dhat_max)
    # the auxiliary system's decay rates; 0 without an actuator model, so that the
    # -k_xi xi terms of the control law vanish exactly (xi stays 0)
    K[KX_U], K[KX_R] = (g.k_xi_u, g.k_xi_r) if anti_windup else (0.0, 0.0)
    K[LIM_U] = g.phi_clip * max(-bounds_u[0], bounds_u[1])
    K[LIM_R] = g.phi_clip * max(-bounds_r[0], bounds_r[1])
    K[POS_U], K[NEG_U] = 1.0 / bounds_u[1], -1.0 / bounds_u[0]
    K[POS_R], K[NEG_R] = 1.0 / bounds_r[1], -1.0 / bounds_r[0]
    K[TF_U], K[TF_PSI], K[TF_R] = g.tf_u, g.tf_psi, g.tf_r
    return K


class LawArrays:
    """What `law` works on for one boat: ``constants``, ``grid``, ``state``, ``W_u``, ``W_r`` and
    the scratch, signals; a campaign stacks these of many boats into rows."""

    __slots__ = ("constants", "grid", "state", "W_u", "W_r", "scratch", "signals")

    def __init__(self, constants: np.ndarray, grid: np.ndarray):
        n0, n1, n2, n_p = (int(c) for c in grid[:4])
        n = n0 * n1 * n2 + n_p
        self.constants = constants
        self.grid = grid
        self.state = np.zeros(N_STATE)
        forget(self.state)
        self.W_u = np.zeros(n)
        self.W_r = np.zeros(n)
        self.scratch = np.zeros(n + n_p + n0 + n1 + n2 + n1 * n2)
        self.signals = np.zeros(len(SIGNAL_NAMES))


class BacksteppingController:
    """eq. (9)-(19); see the module docstring. ``compute(t, state, dt, held) -> (phi_u, phi_r)``."""

    __slots__ = ("gains", "reference", "saturation_aware", "bounds_u", "bounds_r", "network", "command_net",
                 "faults", "samples", "arrays", "actuator_model", "_dt_max")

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
        self.actuator_model = actuator_model
        self.faults = 0
        self.samples = 0
        for T in (g.tf_u, g.tf_psi, g.tf_r):
            check_time_constant(T)
        self.gains = g
        self._dt_max = g.dt_max
        self._build_networks(rbf)

    def _build_networks(self, rbf: RbfParams | RBFNetwork | None, keep: LawArrays | None = None) -> None:
        self.network = base_network(rbf)
        self.command_net = command_network(rbf) if self.saturation_aware else None
        arrays = LawArrays(_constants(self.gains, self.bounds_u, self.bounds_r, self.actuator_model is not None),
                           _grid_array(self.network, self.command_net))
        if keep is not None:
            arrays.state[:] = keep.state
            arrays.signals[:] = keep.signals
            forget(arrays.state)
        self.arrays = arrays

    def retune(self, gains: BacksteppingGains, rbf: RbfParams | None = None) -> None:
        """New gains from the next ``compute`` on, keeping the filters' and adaptive laws' state.
        A new ``rbf`` rebuilds the networks, whose weights then relearn from zero."""
        for T in (gains.tf_u, gains.tf_psi, gains.tf_r):
            check_time_constant(T)
        self.gains = gains
        self._dt_max = gains.dt_max
        if rbf is not None:
            self._build_networks(rbf, keep=self.arrays)
        else:
            self.arrays.constants[:] = _constants(gains, self.bounds_u, self.bounds_r, self.actuator_model is not None)
            forget(self.arrays.state)

    # ------------------------------------------------------------------ state, read back
    @property
    def W_u(self) -> list[float]:
        return self.arrays.W_u.tolist()

    @property
    def W_r(self) -> list[float]:
        return self.arrays.W_r.tolist()

    dhat_u = property(lambda self: float(self.arrays.state[DHAT_U]))
    dhat_r = property(lambda self: float(self.arrays.state[DHAT_R]))
    xi_u = property(lambda self: float(self.arrays.state[XI_U]))
    xi_r = property(lambda self: float(self.arrays.state[XI_R]))

    @property
    def output(self) -> tuple[float, float]:
        st = self.arrays.state
        return float(st[OUT_U]), float(st[OUT_R])

    @property
    def signals(self) -> Signals:
        a = self.arrays
        st = a.state.tolist()
        s = Signals(zip(SIGNAL_NAMES, a.signals.tolist()))
        s["dhat_u"] = st[DHAT_U]
        s["dhat_r"] = st[DHAT_R]
        s["W_u_norm"] = math.sqrt(a.W_u.dot(a.W_u))
        s["W_r_norm"] = math.sqrt(a.W_r.dot(a.W_r))
        s["xi_u"] = st[XI_U]
        s["xi_r"] = st[XI_R]
        return s

    # ------------------------------------------------------------------ control
    def compute(self, t: float, state: Sequence[float], dt: float, held: Sequence[float]) -> tuple[float, float]:
        x, y, psi, u, v, r = state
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
        dt = law_interval(dt, self._dt_max)
        self.samples += 1
        hu, hr = held
        tau_u = tau_r = 0.0
        if self.actuator_model is not None and dt > 0.0:
            tau_u, tau_r = self.actuator_model.applied(held, dt)
        a = self.arrays
        return law(a.constants, a.grid, a.state, a.W_u, a.W_r, a.scratch, a.signals, float(xr), float(yr),
                   float(xe), float(ye), float(psi), float(u), float(v), float(r), float(xdr), float(ydr),
                   float(dt), float(hu), float(hr), float(tau_u), float(tau_r))

    def normalised_command(self, held: Sequence[float]) -> tuple[float, float]:
        """p = held / |tau_M(held)| per channel (+-1 at the bounds), clamped to +-1e6; NaN -> 0."""
        K = self.arrays.constants
        return (normalised(float(held[0]), K[POS_U], K[NEG_U]), normalised(float(held[1]), K[POS_R], K[NEG_R]))

    def _fault(self) -> tuple[float, float]:
        self.faults += 1
        return self.output
