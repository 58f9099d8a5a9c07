"""3-DOF manoeuvring models of CyberShip II (plain floats and ``math`` only).

State ``(x, y, psi, u, v, r)``: NED position (m), heading (rad), body-fixed
velocities over ground (m/s, m/s, rad/s). Generalised force ``tau + d`` with
``tau = (tau_u, 0, tau_r)`` (no sway actuator) and ``d = (d_u, d_v, d_r)``.

Each model is one acceleration function ``accel(k, u, v, r, X, Y, N)`` (X, Y, N the
total surge force, sway force and yaw moment) over a tuple ``k`` of constants computed
once from the coefficients. ``rates`` adds kinematics eq. (5) and the ocean current;
``rk4_step`` is the one fused RK4 step. They are plain Python over floats (``math`` only):
the single ``Plant`` calls them as they are, and a campaign's batch engine compiles the same
functions into its loop over boats (`bridge.campaign.plant.advance`, through
``autopilot.jit.jitable``), so the plant core never imports numba.

Ocean current (Fossen, Handbook of Marine Craft Hydrodynamics, 2011, sec. 10.3):
a constant, irrotational NED current ``(V_c, beta_c)`` (speed, direction it flows
towards, from North) has body components ``nu_c = R(psi)^T (V_c cos beta_c,
V_c sin beta_c, 0)``. With ``nu_r = nu - nu_c`` the rigid-body terms satisfy
``M_RB nu' + C_RB(nu) nu = M_RB nu_r' + C_RB(nu_r) nu_r`` (his Property 10.1), so
``M nu_r' + C(nu_r) nu_r + D(nu_r) nu_r = tau + d``, ``nu' = nu_r' + nu_c'`` with
``nu_c' = (r v_c, -r u_c, 0)``, and the position rate ``R(psi) nu`` includes the
current. With no current the plain model is evaluated directly.
"""

import math

from .coefficients import Coefficients, coefficients

_cos = math.cos
_sin = math.sin


FOSSEN, PAPER_EQ7 = 0, 1  # model codes: which acceleration `accel` evaluates


def _fossen_constants(c: Coefficients) -> tuple:
    """The full 3-DOF model's constants (``fossen_accel``'s ``k``) from the coefficients."""
    m11, m22, m23, m33 = c.m11, c.m22, c.m23, c.m33
    det = m22 * m33 - m23 * m23
    # inverse of the symmetric sway-yaw block [[m22, m23], [m23, m33]]; D(nu) entries are
    # minus the hydrodynamic derivatives
    return (1.0 / m11, m33 / det, -m23 / det, m22 / det, m11 - m22, m11, m22, m23,
            -c.X_u, -c.X_uu, -c.X_uuu, -c.Y_v, -c.Y_vv, -c.Y_rv, -c.Y_r, -c.Y_vr, -c.Y_rr,
            -c.N_v, -c.N_vv, -c.N_rv, -c.N_r, -c.N_vr, -c.N_rr)


def fossen_accel(k, u, v, r, X, Y, N):
    """Full 3-DOF model: M nu' + C(nu) nu + D(nu) nu = tau + d."""
    (inv_m11, i22, i23, i33, dm, m11, m22, m23, Xu, Xuu, Xuuu, Yv, Yvv, Yrv, Yr, Yvr, Yrr,
     Nv, Nvv, Nrv, Nr, Nvr, Nrr) = k
    au = abs(u)
    av = abs(v)
    ar = abs(r)
    d11 = Xu + Xuu * au + Xuuu * u * u
    d22 = Yv + Yvv * av + Yrv * ar
    d23 = Yr + Yvr * av + Yrr * ar
    d32 = Nv + Nvv * av + Nrv * ar
    d33 = Nr + Nvr * av + Nrr * ar
    # C(nu) nu with c13 = -(m22 v + m23 r), c23 = m11 u, c31 = -c13, c32 = -c23
    a = m22 * v + m23 * r
    f_u = X + a * r - d11 * u
    f_v = Y - m11 * u * r - d22 * v - d23 * r
    f_r = N + dm * u * v - m23 * u * r - d32 * v - d33 * r
    return (inv_m11 * f_u, i22 * f_v + i23 * f_r, i23 * f_v + i33 * f_r)


def _paper_eq7_constants(c: Coefficients) -> tuple:
    """The paper's model's constants (``paper_eq7_accel``'s ``k``), padded to the full model's
    length so that boats of either model share one row layout."""
    m_u, m_v, m_r = c.m11, c.m22, c.m33
    return (1.0 / m_u, 1.0 / m_v, 1.0 / m_r, m_u - m_v, m_u, m_v, c.m23, c.X_u, c.X_uu,
            c.Y_v, c.Y_vv, c.Y_rv, c.Y_r, c.Y_vr, c.Y_rr, c.N_v, c.N_vv, c.N_rv, c.N_r, c.N_vr, c.N_rr,
            0.0, 0.0)


def paper_eq7_accel(k, u, v, r, X, Y, N):
    """The paper's eq. (6)-(7), three slips fixed (docs/plant.md, section 'eq. 7').

    Diagonal inertia m_u, m_v, m_r = m11, m22, m33. Fixes:
      f_u: '-Y_r r^2'  -> '+m23 r^2'   (lost dot: -Y_rdot r^2, i.e. m23 r^2; units)
      f_r: '+Y_r u r'  -> '-m23 u r'   (same lost dot)
      f_r: 'N_|v|r |v|r' printed twice -> 'N_|v|v |v|v + N_|v|r |v|r'
    Surge damping is linear + quadratic only, as printed (no X_uuu).
    """
    (inv_u, inv_v, inv_r, dm, m_u, m_v, m23, Xu, Xuu, Yv, Yvv, Yrv, Yr, Yvr, Yrr,
     Nv, Nvv, Nrv, Nr, Nvr, Nrr, _, _) = k
    av = abs(v)
    ar = abs(r)
    # eq. (6)-(7): nu' = f(nu) + [tau + d] / m
    f_u = m_v * v * r + m23 * r * r + Xu * u + Xuu * abs(u) * u
    f_v = (Yv + Yvv * av + Yrv * ar) * v + (Yr + Yvr * av + Yrr * ar) * r - m_u * u * r
    f_r = dm * u * v - m23 * u * r + (Nv + Nvv * av + Nrv * ar) * v + (Nr + Nvr * av + Nrr * ar) * r
    return (inv_u * (f_u + X), inv_v * (f_v + Y), inv_r * (f_r + N))


def _current_ned(current):
    """(V_c, beta_c) -> NED current velocity (V_x, V_y); None/zero -> None."""
    if current is None:
        return None
    speed, direction = (float(x) for x in current)
    if not (math.isfinite(speed) and math.isfinite(direction) and speed >= 0.0):
        raise ValueError(f"current must be (V_c >= 0, beta_c) finite, got {current!r}")
    if speed == 0.0:
        return None
    return speed * math.cos(direction), speed * math.sin(direction)


def rates(model, k, current, vx, vy, psi, u, v, r, X, Y, N):
    """(x', y', u', v', r') of ``model`` (FOSSEN or PAPER_EQ7) with constants ``k``; psi' = r is
    implicit. With ``current`` the NED current (vx, vy) applies (module docstring)."""
    c = _cos(psi)
    s = _sin(psi)
    if not current:
        if model == FOSSEN:
            ud, vd, rd = fossen_accel(k, u, v, r, X, Y, N)
        else:
            ud, vd, rd = paper_eq7_accel(k, u, v, r, X, Y, N)
        return (u * c - v * s, u * s + v * c, ud, vd, rd)  # eq. (5)
    uc = vx * c + vy * s  # nu_c = R(psi)^T V_c
    vc = vy * c - vx * s
    if model == FOSSEN:  # dynamics on nu_r
        ud, vd, rd = fossen_accel(k, u - uc, v - vc, r, X, Y, N)
    else:
        ud, vd, rd = paper_eq7_accel(k, u - uc, v - vc, r, X, Y, N)
    return (u * c - v * s, u * s + v * c, ud + r * vc, vd - r * uc, rd)  # eq. (5) on nu


def rk4_step(model, k, current, vx, vy, x, y, psi, u, v, r, tau_u, tau_r,
             du0, dv0, dr0, duh, dvh, drh, du1, dv1, dr1, dt):
    """One classical RK4 step of ``dt`` with (tau_u, tau_r) held (zero-order hold); the
    disturbance d = (d_u, d_v, d_r) is given at t (``d*0``), t + dt/2 (``d*h``) and t + dt
    (``d*1``). Returns the new (x, y, psi, u, v, r). The one step every plant takes: the
    single plant from Python, a campaign's batch compiled in its loop over boats."""
    h = 0.5 * dt
    x1, y1, u1, v1, r1 = rates(model, k, current, vx, vy, psi, u, v, r, tau_u + du0, dv0, tau_r + dr0)
    X = tau_u + duh
    N = tau_r + drh
    p2 = r + h * r1  # psi' = r at each stage
    x2, y2, u2, v2, r2 = rates(model, k, current, vx, vy, psi + h * r, u + h * u1, v + h * v1, p2, X, dvh, N)
    p3 = r + h * r2
    x3, y3, u3, v3, r3 = rates(model, k, current, vx, vy, psi + h * p2, u + h * u2, v + h * v2, p3, X, dvh, N)
    p4 = r + dt * r3
    x4, y4, u4, v4, r4 = rates(model, k, current, vx, vy, psi + dt * p3, u + dt * u3, v + dt * v3, p4,
                               tau_u + du1, dv1, tau_r + dr1)
    s = dt / 6.0
    return (
        x + s * (x1 + 2.0 * (x2 + x3) + x4),
        y + s * (y1 + 2.0 * (y2 + y3) + y4),
        psi + s * (r + 2.0 * (p2 + p3) + p4),
        u + s * (u1 + 2.0 * (u2 + u3) + u4),
        v + s * (v1 + 2.0 * (v2 + v3) + v4),
        r + s * (r1 + 2.0 * (r2 + r3) + r4),
    )


class _Model:
    """Shared interface: ``derivative`` for analysis, ``rk4`` for the plant; ``code`` and
    ``constants`` are what ``rk4_step`` takes."""

    code = None  # set by subclasses: FOSSEN or PAPER_EQ7
    _constants = None  # set by subclasses: Coefficients -> constants tuple

    def __init__(self, coeffs: Coefficients | None = None, current=None):
        self.coeffs = coefficients("B") if coeffs is None else coeffs
        self.current = None if current is None else tuple(float(x) for x in current)
        self.constants = type(self)._constants(self.coeffs)
        ned = _current_ned(current)
        self.current_ned = (0.0, 0.0) if ned is None else ned
        self.has_current = ned is not None

    def with_current(self, current):
        """The same model in the constant NED current ``(V_c, beta_c)``."""
        return type(self)(self.coeffs, current)

    def __repr__(self):
        return f"{type(self).__name__}(coefficients({self.coeffs.name!r}), current={self.current})"

    def derivative(self, state, tau_u, tau_r, d_u, d_v, d_r):
        """Time derivative of ``state = (x, y, psi, u, v, r)``, a tuple of 6."""
        _, _, psi, u, v, r = state
        vx, vy = self.current_ned
        xd, yd, ud, vd, rd = rates(self.code, self.constants, self.has_current, vx, vy, psi, u, v, r,
                                   tau_u + d_u, d_v, tau_r + d_r)
        return (xd, yd, r, ud, vd, rd)

    def rk4(self, state, tau_u, tau_r, t, dt, dist):
        """One classical RK4 step of ``dt`` with (tau_u, tau_r) held (zero-order
        hold); ``dist(t) -> (d_u, d_v, d_r)`` is evaluated at t, t + dt/2, t + dt."""
        vx, vy = self.current_ned
        return rk4_step(self.code, self.constants, self.has_current, vx, vy, *state, tau_u, tau_r,
                        *dist(t), *dist(t + 0.5 * dt), *dist(t + dt), dt)


class Fossen3DOF(_Model):
    """Full 3-DOF Fossen model with the m23 = m32 = m x_g sway-yaw coupling."""

    code = FOSSEN
    _constants = staticmethod(_fossen_constants)


class PaperEq7(_Model):
    """The paper's design model, eq. (6)-(7), with its slips fixed (reproduction)."""

    code = PAPER_EQ7
    _constants = staticmethod(_paper_eq7_constants)


MODELS = {"fossen": Fossen3DOF, "paper-eq7": PaperEq7}
