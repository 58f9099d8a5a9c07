"""State estimator: an extended Kalman filter fusing GNSS, heading and an IMU into
(x, y, psi, u, v, r) for the controller, with its covariance and health.

An aided inertial filter, as autopilots run them (PX4's EKF2, ArduPilot's EKF3), cut to
3-DOF. State `s = (x, y, psi, u, v, b_g, b_x, b_y)`: pose, body velocity, gyro bias and
accelerometer biases. The IMU drives the prediction, held over the sample interval `dt`:

    psi' = g - b_g = r,                       (g: gyro yaw rate)
    u'   = a_x - b_x + r v,  v' = a_y - b_y - r u,   (a: body-axis accelerometer)
    x'   = u cos psi - v sin psi,  y' = u sin psi + v cos psi,   (eq. 5)
    biases: random walks,

discretised with Euler steps and the Jacobian `F`; `Q = diag(q_pos, q_pos, N_g^2,
N_a^2 + q_vel, N_a^2 + q_vel, q_bias, q_abias, q_abias) dt` (N: the IMU's noise densities).
The yaw rate the controller gets is `r = g - b_g`. Aiding measurements:

- GNSS position of a fix valid `L` seconds ago: `p - L R(psi) (u, v)` (the position then,
  to first order; `L` from the fix's own time stamp), 2-D;
- GNSS velocity then, `R(psi - L r) (u, v)`, 2-D;
- heading: dual-antenna (with the fix) `psi - L r`, compass `psi`; innovations wrapped
  to (-pi, pi].

Every update is gated: a normalised innovation squared (NIS) above the gate rejects the
measurement (counted). `reset_after` GNSS fixes rejected in a row reset the position to
the fix. Health: `healthy` is False before the first fix and heading, when no GNSS
position was accepted for `gnss_timeout`, when the position standard deviation exceeds
`pos_sd_max`, or when anything is not finite; the autopilot then commands zero.

Compiled kernels over the filter's arrays (`autopilot.jit`): `s` (8), `P` (8 x 8), a
scratch `W` (3 x 8 x 8), `a` (the rest of its state: `A_FIELDS`) and its constants `c`
(`C_FIELDS`). `Estimator` holds them for one boat; a campaign's batch stacks one row per
boat and calls the same kernels (`bridge.campaign.sensing`). The matrix products are loops
in a fixed order (8 x 8: a few hundred multiply-adds, under a microsecond); see
docs/estimator.md for why not a library.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.command_filter import wrap_angle
from autopilot.jit import kernel
from autopilot.params import EstimatorParams

N = 8
X, Y, PSI, U, V, BG, BX, BY = range(N)
DT_MAX = 0.5  # s, a gap in the samples is propagated as at most this

# a: the time of the last sample (NaN: none yet), ready (0/1), the time of the last accepted
# fix, fixes rejected in a row, the IMU's last reading (held over the next interval), the
# output predictor's (x, y, psi, u, v), a heading waiting for the first fix (NaN: none), counts
A_FIELDS = ("t", "ready", "last_fix_t", "rejected_in_row", "g", "ax", "ay", "ox", "oy", "opsi", "ou", "ov",
            "pending_heading", "gnss_accepted", "gnss_rejected", "gnss_no_fix", "heading_rejected",
            "velocity_rejected", "resets")
(T, READY, LAST_FIX, REJ_ROW, G, AX, AY, OX, OY, OPSI, OU, OV, PENDING, N_ACCEPTED, N_REJECTED, N_NO_FIX,
 N_HEADING_REJ, N_VELOCITY_REJ, N_RESETS) = range(len(A_FIELDS))
COUNTS = A_FIELDS[N_ACCEPTED:]
# c: the process noise densities (8), then the 1-D and 2-D gates, the measurement variances
# and the rest of EstimatorParams the filter reads
C_FIELDS = ("q0", "q1", "q2", "q3", "q4", "q5", "q6", "q7", "gate1", "gate", "r_pos", "r_vel", "r_heading",
            "reset_after", "tau_out", "sd_pos", "sd_heading", "sd_vel", "sd_bias0", "sd_abias0", "gnss_timeout",
            "pos_sd_max")
(_, _, _, _, _, _, _, _, GATE1, GATE, R_POS, R_VEL, R_HEADING, RESET_AFTER, TAU_OUT, SD_POS, SD_HEADING, SD_VEL,
 SD_BIAS0, SD_ABIAS0, GNSS_TIMEOUT, POS_SD_MAX) = range(len(C_FIELDS))


def chi2_1dof(p: float) -> float:
    """The 1-degree-of-freedom chi-square quantile of probability p (erf inverted by bisection)."""
    lo, hi = 0.0, 100.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if math.erf(math.sqrt(mid / 2.0)) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def constants(p: EstimatorParams) -> np.ndarray:
    """The filter's constants `c` (C_FIELDS) for parameters `p`."""
    qv = p.accel_density ** 2 + p.q_vel
    return np.array([p.q_pos, p.q_pos, p.gyro_density ** 2, qv, qv, p.q_bias, p.q_abias, p.q_abias,
                     chi2_1dof(1.0 - math.exp(-p.gate / 2.0)),  # same probability as the 2-D gate
                     p.gate, p.sd_pos ** 2, p.sd_vel ** 2, p.sd_heading ** 2, p.reset_after, p.tau_out, p.sd_pos,
                     p.sd_heading, p.sd_vel, p.sd_bias0, p.sd_abias0, p.gnss_timeout, p.pos_sd_max])


def start(s: np.ndarray, P: np.ndarray, a: np.ndarray) -> None:
    """A filter before its first sample: nothing known (s 0, P the identity, no time yet)."""
    s[:] = 0.0
    P[:] = np.eye(N)
    a[:] = 0.0
    a[T] = a[PENDING] = math.nan
    a[LAST_FIX] = -math.inf


# -- health and output ----------------------------------------------------------------------
@kernel(inline=True)
def position_sd(P):
    return math.sqrt(max(0.0, P[X, X] + P[Y, Y]))


@kernel(inline=True)
def healthy(s, P, a, c):
    """False before the first fix and heading, when no GNSS position was accepted for
    gnss_timeout, when the position standard deviation exceeds pos_sd_max, or when the
    state is not finite."""
    if a[READY] == 0.0 or a[T] != a[T] or not a[T] - a[LAST_FIX] <= c[GNSS_TIMEOUT]:
        return False
    if not position_sd(P) <= c[POS_SD_MAX]:
        return False
    for j in range(N):
        if not math.isfinite(s[j]):
            return False
    return True


@kernel(inline=True)
def output(s, a, c):
    """The estimate (x, y, psi, u, v, r) the controller uses: the output predictor's when
    tau_out > 0, else the filter's state; r the last gyro reading less the bias."""
    r = a[G] - s[BG]
    if c[TAU_OUT] > 0.0:
        return a[OX], a[OY], a[OPSI], a[OU], a[OV], r
    return s[X], s[Y], s[PSI], s[U], s[V], r


# -- propagation ------------------------------------------------------------------------------
@kernel
def predict(s, P, W, a, c, t):
    """Propagate to `t` with the IMU's last reading (Euler, eq. 5; P <- F P F^T + Q dt)."""
    if a[T] != a[T] or a[READY] == 0.0:
        a[T] = t
        return
    dt = t - a[T]
    a[T] = t
    if not dt > 0.0:
        return
    dt = min(dt, DT_MAX)
    g, ax, ay = a[G], a[AX], a[AY]
    psi, u, v = s[PSI], s[U], s[V]
    r = g - s[BG]
    cs, sn = math.cos(psi), math.sin(psi)
    vn, ve = u * cs - v * sn, u * sn + v * cs
    F = W[0]
    for i in range(N):
        for j in range(N):
            F[i, j] = 0.0
        F[i, i] = 1.0
    F[X, PSI], F[X, U], F[X, V] = -ve * dt, cs * dt, -sn * dt
    F[Y, PSI], F[Y, U], F[Y, V] = vn * dt, sn * dt, cs * dt
    F[PSI, BG] = -dt
    F[U, V], F[U, BG], F[U, BX] = r * dt, -v * dt, -dt
    F[V, U], F[V, BG], F[V, BY] = -r * dt, u * dt, -dt
    s[X] += vn * dt
    s[Y] += ve * dt
    s[PSI] = wrap_angle(psi + r * dt)
    s[U] = u + (ax - s[BX] + r * v) * dt
    s[V] = v + (ay - s[BY] - r * u) * dt
    FP, A = W[1], W[2]
    for i in range(N):
        for j in range(N):
            acc = 0.0
            for k in range(N):
                acc += F[i, k] * P[k, j]
            FP[i, j] = acc
    for i in range(N):
        for j in range(N):
            acc = 0.0
            for k in range(N):
                acc += FP[i, k] * F[j, k]
            A[i, j] = acc
        A[i, i] += c[i] * dt
    for i in range(N):
        for j in range(N):
            P[i, j] = 0.5 * (A[i, j] + A[j, i])
    if c[TAU_OUT] > 0.0:
        _predict_output(s, a, c, dt, r, ax - s[BX], ay - s[BY])


@kernel(inline=True)
def _predict_output(s, a, c, dt, r, ax, ay):
    """The output the controller gets: propagated with the same IMU readings, then pulled
    towards the filter's state with time constant tau_out, so a fusion's correction
    reaches the controller as a smooth blend instead of a step at each fix."""
    ox, oy, opsi, ou, ov = a[OX], a[OY], a[OPSI], a[OU], a[OV]
    cs, sn = math.cos(opsi), math.sin(opsi)
    ox += (ou * cs - ov * sn) * dt
    oy += (ou * sn + ov * cs) * dt
    opsi += r * dt
    ou, ov = ou + (ax + r * ov) * dt, ov + (ay - r * ou) * dt
    k = min(1.0, dt / c[TAU_OUT])
    a[OX] = ox + k * (s[X] - ox)
    a[OY] = oy + k * (s[Y] - oy)
    a[OPSI] = wrap_angle(opsi + k * wrap_angle(s[PSI] - opsi))
    a[OU] = ou + k * (s[U] - ou)
    a[OV] = ov + k * (s[V] - ov)


# -- updates ----------------------------------------------------------------------------------
@kernel
def _update2(s, P, W, i0, i1, r, gate):
    """One gated 2-D EKF update with H the rows of W[0] and the innovation (i0, i1), noise
    variance r per axis; False (and nothing changed) if the NIS is above `gate`."""
    H, PHt = W[0], W[1]  # PHt in columns 0-1 of W[1], the gain K in columns 2-3
    for k in range(N):
        acc0 = acc1 = 0.0
        for j in range(N):
            acc0 += P[k, j] * H[0, j]
            acc1 += P[k, j] * H[1, j]
        PHt[k, 0], PHt[k, 1] = acc0, acc1
    s00 = s01 = s10 = s11 = 0.0
    for j in range(N):
        s00 += H[0, j] * PHt[j, 0]
        s01 += H[0, j] * PHt[j, 1]
        s10 += H[1, j] * PHt[j, 0]
        s11 += H[1, j] * PHt[j, 1]
    sa, sb, sd = s00 + r, 0.5 * (s01 + s10), s11 + r
    det = sa * sd - sb * sb
    if not det > 0.0:
        return False
    ia, ib, idd = sd / det, -sb / det, sa / det  # S^-1, 2 x 2, symmetric positive definite
    nis = i0 * (ia * i0 + ib * i1) + i1 * (ib * i0 + idd * i1)
    if not nis <= gate:
        return False
    for k in range(N):
        PHt[k, 2] = PHt[k, 0] * ia + PHt[k, 1] * ib
        PHt[k, 3] = PHt[k, 0] * ib + PHt[k, 1] * idd
    for k in range(N):
        s[k] += PHt[k, 2] * i0 + PHt[k, 3] * i1
    s[PSI] = wrap_angle(s[PSI])
    for k in range(N):
        for j in range(N):
            P[k, j] -= PHt[k, 2] * PHt[j, 0] + PHt[k, 3] * PHt[j, 1]
    return True


@kernel
def _update1(s, P, W, h_bg, innovation, r, gate1):
    """A scalar gated update of the heading (h = e_psi + h_bg e_bg; no matrix inverse)."""
    Ph = W[1, 0]
    for k in range(N):
        Ph[k] = P[k, PSI] + h_bg * P[k, BG]
    sv = Ph[PSI] + h_bg * Ph[BG] + r
    if not innovation * innovation <= gate1 * sv:
        return False
    for k in range(N):
        s[k] += Ph[k] / sv * innovation
    s[PSI] = wrap_angle(s[PSI])
    for k in range(N):
        kk = Ph[k] / sv
        for j in range(N):
            P[k, j] -= kk * Ph[j]
    return True


@kernel
def heading(s, P, W, a, c, z):
    """A compass heading (rad); before the first fix it waits for it."""
    if a[READY] == 0.0:
        a[PENDING] = z
        return
    if not _update1(s, P, W, 0.0, wrap_angle(z - s[PSI]), c[R_HEADING], c[GATE1]):
        a[N_HEADING_REJ] += 1.0


@kernel
def gnss(s, P, W, a, c, t_fix, valid, x, y, vn, ve, heading):
    """A fix valid at `t_fix` (s) with NED position (m), velocity (m/s) and a dual-antenna
    heading (rad; NaN: none); `valid` False: a no-fix report."""
    if not valid:
        a[N_NO_FIX] += 1.0
        return
    if a[READY] == 0.0:
        psi = heading if heading == heading else a[PENDING]
        if psi == psi:
            _initialise(s, P, a, c, t_fix, x, y, psi, vn, ve)
        return
    lag = max(0.0, a[T] - t_fix)
    if heading == heading:
        if not _update1(s, P, W, lag, wrap_angle(heading - (s[PSI] - lag * (a[G] - s[BG]))), c[R_HEADING],
                        c[GATE1]):
            a[N_HEADING_REJ] += 1.0
    psi, u, v = s[PSI], s[U], s[V]
    cs, sn = math.cos(psi), math.sin(psi)
    vn_hat, ve_hat = u * cs - v * sn, u * sn + v * cs
    H = W[0]
    for j in range(N):
        H[0, j] = H[1, j] = 0.0
    H[0, X], H[0, PSI], H[0, U], H[0, V] = 1.0, lag * ve_hat, -lag * cs, lag * sn
    H[1, Y], H[1, PSI], H[1, U], H[1, V] = 1.0, -lag * vn_hat, -lag * sn, -lag * cs
    if _update2(s, P, W, x - (s[X] - lag * vn_hat), y - (s[Y] - lag * ve_hat), c[R_POS], c[GATE]):
        a[N_ACCEPTED] += 1.0
        a[LAST_FIX] = a[T]
        a[REJ_ROW] = 0.0
    else:
        a[N_REJECTED] += 1.0
        a[REJ_ROW] += 1.0
        if a[REJ_ROW] >= c[RESET_AFTER]:
            _reset_position(s, P, a, c, x + lag * vn_hat, y + lag * ve_hat)
        return
    # velocity then: the body velocity turned by the heading then, psi - lag r
    psi_l = s[PSI] - lag * (a[G] - s[BG])
    u, v = s[U], s[V]
    cs, sn = math.cos(psi_l), math.sin(psi_l)
    dvn, dve = -(u * sn + v * cs), u * cs - v * sn  # d/dpsi of R(psi) (u, v)
    for j in range(N):
        H[0, j] = H[1, j] = 0.0
    H[0, PSI], H[0, U], H[0, V], H[0, BG] = dvn, cs, -sn, lag * dvn
    H[1, PSI], H[1, U], H[1, V], H[1, BG] = dve, sn, cs, lag * dve
    if not _update2(s, P, W, vn - (u * cs - v * sn), ve - (u * sn + v * cs), c[R_VEL], c[GATE]):
        a[N_VELOCITY_REJ] += 1.0


# -- start and reset --------------------------------------------------------------------------
@kernel(inline=True)
def _initialise(s, P, a, c, t_fix, x, y, psi, vn, ve):
    cs, sn = math.cos(psi), math.sin(psi)
    u, v = cs * vn + sn * ve, -sn * vn + cs * ve
    t = a[T] if a[T] == a[T] else t_fix
    lag = max(0.0, t - t_fix)
    s[X], s[Y], s[PSI], s[U], s[V] = x + lag * vn, y + lag * ve, wrap_angle(psi), u, v
    s[BG] = s[BX] = s[BY] = 0.0
    sd = (c[SD_POS], c[SD_POS], c[SD_HEADING], c[SD_VEL], c[SD_VEL], c[SD_BIAS0], c[SD_ABIAS0], c[SD_ABIAS0])
    for i in range(N):
        for j in range(N):
            P[i, j] = 0.0
        P[i, i] = sd[i] ** 2
    a[READY] = 1.0
    a[LAST_FIX] = t
    a[OX], a[OY], a[OPSI], a[OU], a[OV] = s[X], s[Y], s[PSI], s[U], s[V]


@kernel(inline=True)
def _reset_position(s, P, a, c, x, y):
    s[X], s[Y] = x, y
    a[OX], a[OY] = x, y
    for j in range(N):
        P[X, j] = P[Y, j] = P[j, X] = P[j, Y] = 0.0
    P[X, X] = P[Y, Y] = c[SD_POS] ** 2
    a[REJ_ROW] = 0.0
    a[LAST_FIX] = a[T]
    a[N_RESETS] += 1.0


class Estimator:
    """The EKF of one boat over its arrays; see the module docstring. Feed it once per sample
    with `sample(t, imu, compass, fixes)`: `predict(t)`, then that sample's readings
    (`inertial`, `heading`, `gnss`)."""

    def __init__(self, params: EstimatorParams | None = None):
        self.params = params if params is not None else EstimatorParams()
        self.c = constants(self.params)
        self.s = np.zeros(N)
        self.P = np.eye(N)
        self.W = np.zeros((3, N, N))
        self.a = np.zeros(len(A_FIELDS))
        start(self.s, self.P, self.a)

    # -- health ------------------------------------------------------------------------
    @property
    def t(self) -> float | None:
        t = float(self.a[T])
        return None if t != t else t

    @property
    def ready(self) -> bool:
        return bool(self.a[READY])

    @property
    def last_fix_t(self) -> float:
        return float(self.a[LAST_FIX])

    @property
    def counts(self) -> dict[str, int]:
        return {k: int(self.a[N_ACCEPTED + j]) for j, k in enumerate(COUNTS)}

    @property
    def position_sd(self) -> float:
        return position_sd(self.P)

    @property
    def healthy(self) -> bool:
        return bool(healthy(self.s, self.P, self.a, self.c))

    @property
    def state(self) -> tuple[float, float, float, float, float, float]:
        """The estimate (x, y, psi, u, v, r) the controller uses (the smoothed output when
        `tau_out` > 0, else the filter's state)."""
        return tuple(float(v) for v in output(self.s, self.a, self.c))

    @property
    def r(self) -> float:
        """Yaw rate: the last gyro reading less the estimated bias."""
        return float(self.a[G] - self.s[BG])

    def sample(self, t: float, imu: tuple[float, float, float] | None, compass: float | None, fixes) -> None:
        """One telemetry sample: predict to `t`, then fuse its readings: `imu` = (gyro, a_x, a_y)
        or None when the IMU did not read, `compass` heading or None, `fixes` an iterable of
        (t_fix, valid, x, y, vn, ve, heading) as `gnss` takes them."""
        self.predict(t)
        if imu is not None:
            self.inertial(*imu)
        if compass is not None:
            self.heading(compass)
        for fix in fixes:
            self.gnss(*fix)

    def predict(self, t: float) -> None:
        predict(self.s, self.P, self.W, self.a, self.c, float(t))

    def inertial(self, g: float, ax: float, ay: float) -> None:
        """The IMU's reading of this sample (used from now over the next interval)."""
        self.a[G], self.a[AX], self.a[AY] = g, ax, ay

    def heading(self, z: float) -> None:
        heading(self.s, self.P, self.W, self.a, self.c, float(z))

    def gnss(self, t_fix: float, valid: bool, x: float, y: float, vn: float, ve: float,
             heading: float | None = None) -> None:
        """A fix valid at `t_fix` (s) with NED position (m), velocity (m/s) and optionally
        a dual-antenna heading (rad); `valid` False: a no-fix report."""
        gnss(self.s, self.P, self.W, self.a, self.c, float(t_fix), bool(valid), float(x), float(y), float(vn),
             float(ve), math.nan if heading is None else float(heading))
