"""Parameters of the autopilot: frozen dataclasses whose fields carry metadata.

Every field has ``metadata = {"unit", "min", "max", "doc"}`` (plus ``"min_exclusive"``
where the lower bound itself is not allowed), so scenario validation, documentation and
a MAVLink parameter table can be generated from these classes. Field names are at most
12 characters of ``[a-z0-9_]``: upper-cased they are valid MAVLink parameter ids and leave
room for a 4-character group prefix (e.g. ``BS_``, ``NN_``, ``ET_``, ``LOS_``); names are
unique across the four classes, so no prefix is needed to disambiguate.

Every value is a scalar (float or int), never a tuple, so each maps to one MAVLink
parameter. Values are range-checked in ``__post_init__`` (``ValueError``).

Defaults: the paper's gains k11..k42 (section "Simulation"); every other constant is not
given by the paper and is chosen here, with the reason in the field's ``doc`` and in
``docs/paper-mapping.md`` (notes section 6: ``delta`` about 0.5 m, ``gamma = lambda = 1``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Iterator

from autopilot.modes import MODE_NAMES

__all__ = [
    "BacksteppingGains", "RbfParams", "TriggerParams", "LosPidParams", "ActuatorModelParams", "EstimatorParams",
    "VehicleParams", "CompatParams", "param_items", "PARAM_CLASSES", "WIRE_TYPES",
]


WIRE_TYPES = {"INT8": 2, "INT16": 4, "INT32": 6, "REAL32": 9}  # MAV_PARAM_TYPE_<name>: a parameter's type on the wire


def _p(default, unit: str, lo: float, hi: float, doc: str, *, lo_open: bool = False, wire: str | None = None):
    """A field's metadata; ``wire``: its MAVLink parameter type where ArduPilot declares the
    parameter (AP_Int8 INT8, AP_Int16 INT16, AP_Int32 INT32, AP_Float REAL32), else derived
    from the field (``autopilot.parameters.wire_type``)."""
    meta: dict[str, Any] = {"unit": unit, "min": float(lo), "max": float(hi), "doc": doc}
    if lo_open:
        meta["min_exclusive"] = True
    if wire is not None:
        assert wire in WIRE_TYPES, wire
        meta["wire"] = wire
    return field(default=default, metadata=meta)


def _validate(obj) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        meta = f.metadata
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{type(obj).__name__}.{f.name}: expected a number, got {value!r}")
        if isinstance(f.default, int) and not isinstance(f.default, bool) and not isinstance(value, int):
            raise ValueError(f"{type(obj).__name__}.{f.name}: expected an integer, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{type(obj).__name__}.{f.name}: expected a finite value, got {value!r}")
        lo, hi = meta["min"], meta["max"]
        if (value <= lo if meta.get("min_exclusive") else value < lo) or value > hi:
            op = ">" if meta.get("min_exclusive") else ">="
            raise ValueError(f"{type(obj).__name__}.{f.name} = {value!r} is out of range "
                             f"(expected {op} {lo:g} and <= {hi:g} {meta['unit']})")


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains and constants of the adaptive neural backstepping law, eq. (12)-(19)."""

    # --- paper's gains (section "Simulation") -------------------------------------------
    k11: float = _p(0.1, "1/s", 0.0, 100.0, "eq. (12): linear position-error gain (paper: 0.1)")
    k12: float = _p(0.1, "m/s", 0.0, 100.0, "eq. (12): smoothed-sign position-error gain (paper: 0.1)")
    k21: float = _p(0.2, "1/s", 0.0, 100.0, "eq. (17): linear surge-error gain (paper: 0.2)")
    k22: float = _p(0.1, "m/s^2", 0.0, 100.0, "eq. (17): smoothed-sign surge-error gain (paper: 0.1)")
    k31: float = _p(0.2, "1/s", 0.0, 100.0, "eq. (12)-(13): linear heading-error gain (paper: 0.2)")
    k32: float = _p(0.05, "rad/s", 0.0, 100.0, "eq. (12)-(13): smoothed-sign heading-error gain (paper: 0.05)")
    k41: float = _p(0.4, "1/s", 0.0, 100.0, "eq. (17): linear yaw-rate-error gain (paper: 0.4)")
    k42: float = _p(0.05, "rad/s^2", 0.0, 100.0, "eq. (17): smoothed-sign yaw-rate-error gain (paper: 0.05)")
    # --- smoothing constants the paper does not give --------------------------------------
    delta: float = _p(0.5, "m", 1e-6, 100.0,
                      "eq. (12): smoothing of z_e/sqrt(|z_e|^2+delta^2); 0.5 m, since 0.1 m let psi* swing "
                      "near convergence and spin the boat (notes 6)")
    delta_psi: float = _p(0.5, "rad", 1e-6, 10.0,
                          "eq. (12)-(13): smoothing of psi_e/sqrt(psi_e^2+delta^2); the paper reuses delta, "
                          "kept separate because the units differ; same number as delta")
    zeta: float = _p(0.1, "m/s | rad/s", 1e-6, 100.0,
                     "eq. (17): smoothing of u_e/sqrt(u_e^2+zeta^2) and r_e/sqrt(r_e^2+zeta^2); about the "
                     "size of the velocity errors expected in a turn")
    w_u: float = _p(0.1, "m/s", 1e-6, 100.0,
                    "eq. (17), (19): width of tanh(u_e/w_u) in the robust term (paper's varpi_u); Lemma 2 "
                    "residual 0.2785 w_u")
    w_r: float = _p(0.1, "rad/s", 1e-6, 100.0,
                    "eq. (17), (19): width of tanh(r_e/w_r) (paper's varpi_r)")
    # --- adaptive laws eq. (18)-(19) ------------------------------------------------------
    gamma_wu: float = _p(1.0, "1", 0.0, 1000.0, "eq. (18): adaptation rate of W_u (gamma = 1: notes 6, "
                         "gamma 2 with lambda 0.01 wound up)")
    lambda_wu: float = _p(1.0, "1", 1e-6, 1000.0, "eq. (18): leakage of W_u; > 0 also bounds every weight by "
                          "max(|W(0)|, 1/lambda)")
    gamma_wr: float = _p(1.0, "1", 0.0, 1000.0, "eq. (18): adaptation rate of W_r")
    lambda_wr: float = _p(1.0, "1", 1e-6, 1000.0, "eq. (18): leakage of W_r (> 0)")
    gamma_du: float = _p(1.0, "1", 0.0, 1000.0, "eq. (19): adaptation rate of dhat_u")
    lambda_du: float = _p(1.0, "1", 1e-6, 1000.0, "eq. (19): leakage of dhat_u (> 0)")
    gamma_dr: float = _p(1.0, "1", 0.0, 1000.0, "eq. (19): adaptation rate of dhat_r")
    lambda_dr: float = _p(1.0, "1", 1e-6, 1000.0, "eq. (19): leakage of dhat_r (> 0)")
    # --- command filters (derivatives u*', psi*', r*') ------------------------------------
    tf_u: float = _p(0.1, "s", 1e-4, 10.0, "time constant of the command filter giving u* and u*'")
    tf_psi: float = _p(0.1, "s", 1e-4, 10.0, "time constant of the (angle) command filter giving psi* and "
                       "psi*'; 0.1 s measured good, 0.05 s and 0.3 s lost a 5 m circle (docs/paper-mapping.md)")
    tf_r: float = _p(0.1, "s", 1e-4, 10.0, "time constant of the command filter giving r* and r*' (see tf_psi)")
    # --- nominal model and numerical guards -----------------------------------------------
    m_u: float = _p(25.8, "kg", 1e-3, 1e5, "eq. (17): surge mass the controller uses (CyberShip II "
                    "m - X_udot = 25.8)")
    m_r: float = _p(2.76, "kg m^2", 1e-3, 1e5, "eq. (17): yaw inertia the controller uses (CyberShip II "
                    "I_z - N_rdot = 2.76)")
    alpha_eps: float = _p(1e-3, "m/s", 1e-9, 10.0, "below this |alpha| the heading psi* = atan2(alpha) is "
                          "undefined and the previous psi* is held")
    sway_form: int = _p(1, "1", 0, 1, "eq. (12) sway term: 1 (default) = evaluated at psi* and solved exactly "
                        "(u* = sqrt(|a0|^2-v^2), psi* = atan2(a0) - atan2(v, u*)); 0 = as printed, -v g_v(psi), "
                        "which spins the boat up in 6 of 10 measured scenarios (docs/paper-mapping.md)")
    r_star_max: float = _p(0.3, "rad/s", 1e-3, 1e3, "clamp of the desired yaw rate r* (a guidance limit; "
                           "circles need U/R ~ 0.06 rad/s); 1e3 = off, the printed law")
    dt_max: float = _p(0.5, "s", 1e-4, 60.0, "longest step the filters and adaptive laws integrate over; a "
                       "longer telemetry gap is integrated as dt_max")
    phi_clip: float = _p(5.0, "1", 1.0, 1000.0, "commands are clipped to +-phi_clip*max(|tau-|,|tau+|); at "
                         "5 the erf saturation is flat to 1e-9, so the clip never changes the applied force")
    dhat_max: float = _p(1e3, "m/s^2 | rad/s^2", 1e-6, 1e9, "upper clamp of the adaptive bounds dhat_u, "
                         "dhat_r (numerical guard only)")
    k_xi_u: float = _p(2.0, "1/s", 1e-3, 100.0, "-aw variants: decay rate of the surge auxiliary state xi_u "
                       "(xi' = -k_xi xi + (tau_hat - phi)/m, docs/paper-mapping.md)", lo_open=True)
    k_xi_r: float = _p(2.0, "1/s", 1e-3, 100.0, "-aw variants: decay rate of the yaw auxiliary state xi_r",
                       lo_open=True)

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class RbfParams:
    """Gaussian RBF network, eq. (3), (16): a grid over (u, v, r) plus, for the
    saturation-aware law, a 1-D grid over the held command normalised by its bound."""

    n_u: int = _p(3, "1", 1, 15, "nodes along surge speed u")
    n_v: int = _p(3, "1", 1, 15, "nodes along sway speed v")
    n_r: int = _p(3, "1", 1, 15, "nodes along yaw rate r")
    u_min: float = _p(-0.5, "m/s", -20.0, 20.0, "first node along u")
    u_max: float = _p(1.0, "m/s", -20.0, 20.0, "last node along u (CyberShip II: about 0.4 m/s at 1 N)")
    v_min: float = _p(-0.3, "m/s", -20.0, 20.0, "first node along v")
    v_max: float = _p(0.3, "m/s", -20.0, 20.0, "last node along v")
    r_min: float = _p(-0.6, "rad/s", -20.0, 20.0, "first node along r")
    r_max: float = _p(0.6, "rad/s", -20.0, 20.0, "last node along r")
    spread: float = _p(1.0, "node spacing", 0.0, 100.0, "Gaussian width eps of eq. (3) per dimension, as a "
                       "multiple of that dimension's node spacing (neighbours overlap at exp(-1))", lo_open=True)
    n_phi: int = _p(5, "1", 1, 31, "paper variant only: nodes of the 1-D network over the held command "
                    "normalised by its asymmetric bound, p = phi/|tau_M(phi)|")
    phi_max: float = _p(2.0, "1", 0.0, 100.0, "nodes over p span [-phi_max, phi_max] (p = +-1 at the "
                        "bounds tau+ and tau-)", lo_open=True)
    phi_spread: float = _p(1.0, "node spacing", 0.0, 100.0, "width of the p nodes as a multiple of their "
                           "spacing", lo_open=True)

    def __post_init__(self):
        _validate(self)
        for lo, hi, n in (("u_min", "u_max", "n_u"), ("v_min", "v_max", "n_v"), ("r_min", "r_max", "n_r")):
            if getattr(self, hi) < getattr(self, lo) or (getattr(self, n) > 1 and getattr(self, hi) == getattr(self, lo)):
                raise ValueError(f"RbfParams: {lo} must be below {hi}")

    def ranges(self) -> tuple[tuple[float, float], ...]:
        return ((self.u_min, self.u_max), (self.v_min, self.v_max), (self.r_min, self.r_max))

    def nodes_per_dim(self) -> tuple[int, int, int]:
        return (self.n_u, self.n_v, self.n_r)

    def spreads(self) -> tuple[float, float, float]:
        """Absolute Gaussian widths per dimension (spread x node spacing)."""
        return tuple(self.spread * _spacing(lo, hi, n) for (lo, hi), n in zip(self.ranges(), self.nodes_per_dim()))

    def phi_spread_abs(self) -> float:
        return self.phi_spread * _spacing(-self.phi_max, self.phi_max, self.n_phi)


def _spacing(lo: float, hi: float, n: int) -> float:
    if n > 1:
        return (hi - lo) / (n - 1)
    return (hi - lo) if hi > lo else 1.0


@dataclass(frozen=True)
class TriggerParams:
    """Event triggers, eq. (20)-(22) with the sign corrected (Girard 2015), an absolute
    threshold and a dwell time. Each channel fires when
    ``eta + h4 (h2 |omega| + abs - h3 |e|) < 0`` with ``eta' = -h1 eta + h2 |omega| + abs - h3 |e|``."""

    h1_u: float = _p(1.0, "1/s", 0.0, 1000.0, "surge: decay rate of eta_u (paper h11)")
    h2_u: float = _p(0.05, "1", 0.0, 100.0, "surge: relative threshold weight of |omega_u| (paper h12)")
    h3_u: float = _p(1.0, "1", 1e-6, 100.0, "surge: weight of the transmission error |e_u| (paper h13)")
    h4_u: float = _p(1.0, "s", 1e-6, 1000.0, "surge: weight of the static part in the firing test (paper "
                     "h14); eta stays >= 0 between events if dt <= ln(1+h1*h4)/h1")
    h1_r: float = _p(1.0, "1/s", 0.0, 1000.0, "yaw: decay rate of eta_r (paper h21)")
    h2_r: float = _p(0.05, "1", 0.0, 100.0, "yaw: relative threshold weight of |omega_r| (paper h22)")
    h3_r: float = _p(1.0, "1", 1e-6, 100.0, "yaw: weight of |e_r| (paper h23)")
    h4_r: float = _p(1.0, "s", 1e-6, 1000.0, "yaw: weight of the static part (paper h24)")
    eta0_u: float = _p(0.0, "N s", 0.0, 1e6, "surge: eta_u(0) >= 0")
    eta0_r: float = _p(0.0, "N m s", 0.0, 1e6, "yaw: eta_r(0) >= 0")
    abs_u: float = _p(0.05, "N", 0.0, 1e5, "surge: absolute threshold added to h2|omega| (bounds inter-event "
                      "times away from zero when omega -> 0); about 3 % of a 1.5 N cruise force")
    abs_r: float = _p(0.01, "N m", 0.0, 1e5, "yaw: absolute threshold added to h2|omega|")
    dwell: float = _p(0.05, "s", 0.0, 60.0, "minimum time between two events of one channel (guaranteed "
                      "minimum inter-event time)")
    static_rel: float = _p(0.05, "1", 0.0, 100.0, "static-trigger variant: fire when |e| > static_rel*|omega| "
                           "+ abs (same abs_u/abs_r and dwell)")

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class LosPidParams:
    """Baseline autopilot: line-of-sight guidance to a look-ahead point on the reference
    trajectory, PID on surge speed and heading (what an off-the-shelf autopilot flies)."""

    lookahead: float = _p(2.5, "m", 1e-3, 1000.0, "LOS look-ahead distance Delta, about 2 boat lengths "
                          "(CyberShip II L = 1.255 m)")
    k_along: float = _p(0.2, "1/s", 0.0, 100.0, "speed command u_d = |p_r'| - k_along * along-track error "
                        "(trajectory tracking, not only path following)")
    u_d_max: float = _p(1.0, "m/s", 1e-3, 20.0, "upper clamp of the commanded speed")
    kp_u: float = _p(10.0, "N s/m", 0.0, 1e5, "surge PID: proportional gain (closed-loop time constant "
                     "about m_u/(kp_u + d11) = 2.2 s)")
    ki_u: float = _p(2.0, "N/m", 0.0, 1e5, "surge PID: integral gain")
    kd_u: float = _p(0.0, "N s^2/m", 0.0, 1e5, "surge PID: derivative gain on the filtered speed error")
    i_max_u: float = _p(2.0, "N", 0.0, 1e5, "surge PID: clamp of the integral term (anti-windup)")
    kp_psi: float = _p(2.0, "N m/rad", 0.0, 1e5, "heading PID: proportional gain (natural frequency "
                       "sqrt(kp/m33) = 0.85 rad/s)")
    ki_psi: float = _p(0.2, "N m/(rad s)", 0.0, 1e5, "heading PID: integral gain")
    kd_psi: float = _p(2.0, "N m s/rad", 0.0, 1e5, "heading PID: derivative gain on (psi_d' - r) (damping "
                       "about 0.8 with N_r)")
    i_max_psi: float = _p(1.0, "N m", 0.0, 1e5, "heading PID: clamp of the integral term (anti-windup)")
    tf_los: float = _p(0.2, "s", 1e-4, 10.0, "time constant of the angle command filter giving psi_d'")
    tf_beta: float = _p(2.0, "s", 1e-4, 100.0, "low-pass time constant of the measured crab angle atan2(v, u) "
                        "subtracted from the LOS heading (course compensation)")

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class EstimatorParams:
    """Tuning of the state estimator (autopilot.estimator, docs/estimator.md): the IMU's noise
    it propagates with, slack for what it does not model, the noise it assumes for each
    aiding sensor, the innovation gate and its health limits. Not on the ground-station
    parameter table."""

    gyro_density: float = _p(1.4e-4, "rad/s/sqrt(Hz)", 0.0, 1.0, "gyro noise density (ADIS16470: 0.008 deg/s/sqrt(Hz))")
    accel_density: float = _p(6.2e-4, "m/s^2/sqrt(Hz)", 0.0, 10.0, "accelerometer noise density (ADIS16470: "
                              "velocity random walk 0.037 m/s/sqrt(h))")
    q_pos: float = _p(1e-8, "m^2/s", 0.0, 1e3, "position random walk (unmodelled drift)")
    q_vel: float = _p(1e-7, "m^2/s^3", 0.0, 1e3, "velocity slack density (what the 3-DOF accelerometer model "
                      "misses: sway at the sensor, tilt)")
    q_bias: float = _p(4e-10, "rad^2/s^3", 0.0, 1.0, "gyro bias random walk density squared")
    q_abias: float = _p(1e-10, "m^2/s^5", 0.0, 1.0, "accelerometer bias random walk density squared")
    sd_pos: float = _p(0.0085, "m", 1e-6, 100.0, "GNSS position noise per axis (1 sigma; ZED-F9P RTK: 1 cm CEP)")
    sd_vel: float = _p(0.05, "m/s", 1e-6, 100.0, "GNSS velocity noise per axis (1 sigma)")
    sd_heading: float = _p(0.005, "rad", 1e-6, 1.0, "heading noise (1 sigma)")
    sd_bias0: float = _p(0.005, "rad/s", 1e-7, 1.0, "gyro bias uncertainty at start (1 sigma)")
    sd_abias0: float = _p(0.003, "m/s^2", 1e-7, 10.0, "accelerometer bias uncertainty at start (1 sigma)")
    tau_out: float = _p(0.25, "s", 0.0, 10.0, "time constant of the output predictor that blends each "
                        "fusion's correction into what the controller gets (PX4 EKF2_TAU_POS/EKF2_TAU_VEL: "
                        "0.25 s); 0: the filter's state as it is")
    gate: float = _p(13.8, "1", 1.0, 1e6, "innovation gate on the normalised innovation squared of a "
                     "2-D measurement (13.8: chi-square 99.9 %); 1-D measurements use the quantile of "
                     "the same probability")
    reset_after: int = _p(5, "fixes", 1, 1000, "this many GNSS fixes rejected in a row reset the position "
                          "to the fix")
    gnss_timeout: float = _p(3.0, "s", 0.0, 600.0, "no GNSS position accepted for this long: estimate "
                             "unhealthy, failsafe (zero command)", lo_open=True)
    pos_sd_max: float = _p(0.5, "m", 0.0, 1e3, "position standard deviation above this: estimate "
                           "unhealthy, failsafe", lo_open=True)

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class ActuatorModelParams:
    """What the autopilot believes its actuators do to a held command (the -aw variants'
    model, autopilot.actuator_model): per channel (``_u`` surge force, ``_r`` yaw moment)
    the ESC's full-scale clip, deadband and command step, then a first-order lag and a rate
    limit (each slower astern), then the erf saturation at the scenario's bounds. Written
    from the thrusters' datasheet (a scenario's ``[autopilot.actuators]``), never read from
    the plant; defaults: instant actuators, the erf saturation only. ``time_scale`` and
    ``rate_scale`` multiply every believed time constant and rate (a mismatch study)."""

    tc_u: float = _p(0.0, "s", 0.0, 10.0, "surge: lag time constant ahead (0: none)")
    tc_rev_u: float = _p(0.0, "s", 0.0, 10.0, "surge: lag time constant astern (0: none)")
    rate_u: float = _p(0.0, "N/s", 0.0, 1e6, "surge: rate limit ahead (0: none)")
    rate_rev_u: float = _p(0.0, "N/s", 0.0, 1e6, "surge: rate limit astern (0: none)")
    deadband_u: float = _p(0.0, "N", 0.0, 1e4, "surge: |command| below this gives no thrust")
    step_u: float = _p(0.0, "N", 0.0, 1e4, "surge: command quantisation step (0: none)")
    tc_r: float = _p(0.0, "s", 0.0, 10.0, "yaw: lag time constant (0: none)")
    tc_rev_r: float = _p(0.0, "s", 0.0, 10.0, "yaw: lag time constant while the output is negative (0: none)")
    rate_r: float = _p(0.0, "N m/s", 0.0, 1e6, "yaw: rate limit (0: none)")
    rate_rev_r: float = _p(0.0, "N m/s", 0.0, 1e6, "yaw: rate limit while the output is negative (0: none)")
    deadband_r: float = _p(0.0, "N m", 0.0, 1e4, "yaw: |command| below this gives no moment")
    step_r: float = _p(0.0, "N m", 0.0, 1e4, "yaw: command quantisation step (0: none)")
    full_scale: float = _p(2.0, "1", 0.0, 100.0, "commands clipped to this times the bounds (the ESC's "
                           "pulse-width range; 0: no clip)")
    time_scale: float = _p(1.0, "1", 0.0, 100.0, "every believed time constant times this (mismatch studies)",
                           lo_open=True)
    rate_scale: float = _p(1.0, "1", 0.0, 100.0, "every believed rate limit times this (mismatch studies)",
                           lo_open=True)

    def __post_init__(self):
        _validate(self)


PARAM_CLASSES = (BacksteppingGains, RbfParams, TriggerParams, LosPidParams, ActuatorModelParams)


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle around the controller (navigation, geofence, battery), named as ArduPilot
    Rover names them (the ground station's parameter id is the upper-cased field name, no
    prefix) and of the type ArduPilot declares them, so QGroundControl, MAVProxy and MAVSDK
    users find them where they expect. Not part of a scenario file: the ground station sets
    them (or ``--params FILE``)."""

    wp_speed: float = _p(0.2, "m/s", 0.01, 2.0, "speed along a mission, to a guided target and home "
                         "(MAV_CMD_DO_CHANGE_SPEED changes it)", wire="REAL32")
    wp_radius: float = _p(0.5, "m", 0.01, 100.0, "a waypoint, guided target or home counts as reached "
                          "within this distance (MISSION_ITEM_REACHED, RTL then HOLD)", wire="REAL32")
    wp_preview: float = _p(0.6, "s", 0.0, 1.0, "course preview of paths (autopilot.guidance): the reference's "
                           "velocity points along the path this many seconds of travel ahead of the virtual target, so "
                           "the heading leads into turns; 0 = off")
    loit_radius: float = _p(2.0, "m", 0.2, 100.0, "LOITER keeps the boat within this distance of its loiter "
                            "point, circling it at half this radius (autopilot.guidance.loiter)", wire="REAL32")
    fence_enable: int = _p(1, "1", 0, 1, "1: an uploaded geofence is checked at every telemetry sample "
                           "(MAV_CMD_DO_FENCE_ENABLE sets it); 0: not checked", wire="INT8")
    fence_action: int = _p(1, "1", 0, 2, "on a geofence breach: 0 report only, 1 RTL, 2 HOLD (Rover's numbers)",
                           wire="INT8")
    batt_capacity: int = _p(5000, "mAh", 1, 1_000_000, "capacity of the simulated battery (3S Li-ion, "
                            "autopilot.battery)", wire="INT32")
    batt_low_volt: float = _p(10.5, "V", 0.0, 100.0, "battery failsafe below this voltage under load "
                              "(3.5 V a cell); 0 = off", wire="REAL32")
    batt_low_mah: float = _p(0.0, "mAh", 0.0, 1e6, "battery failsafe when less than this charge remains; 0 = off",
                             wire="REAL32")
    batt_fs_low_act: int = _p(1, "1", 0, 2, "battery failsafe action: 0 report only, 1 RTL, 2 HOLD "
                              "(Rover's numbers)", wire="INT8")

    def __post_init__(self):
        _validate(self)


# --- ArduPilot Rover's compatibility parameters -------------------------------------------
# What QGroundControl's ArduPilot plugin reads unguarded once the parameters are loaded
# (docs/ground-station.md, "What QGroundControl reads"), and MAVSDK and Mission Planner
# expect, for hardware this boat does not have or that is simulated calibrated. Each is
# (name, default, unit, min, max, ArduPilot's type, meaning). A range of one value is
# fixed: a write of another value is refused with the reason, since it would promise a
# behaviour the boat does not have. Every other one is inert and stored: a write in range
# is kept (read back, saved with --params) and changes nothing on the boat, except where
# its meaning says what it does here.
_INERT_RC = "no RC receiver on this boat: inert, stored"
_RC_CHANNELS = range(1, 9)  # RC1..RC8: the mapped sticks (1-4) and the mode channel (MODE_CH 8)
_COMPAT = [
    ("frame_class", 2, "1", 2, 2, "INT8", "2 = boat (Rover's FRAME_CLASS); fixed. QGC's Frame page is complete "
     "when it is non-zero"),
    ("frame_type", 0, "1", 0, 0, "INT8", "0 = undefined (Rover uses it for vectored frames only); fixed"),
    ("rcmap_roll", 1, "channel", 1, 16, "INT8", f"RC channel of roll input; {_INERT_RC}"),
    ("rcmap_pitch", 2, "channel", 1, 16, "INT8", f"RC channel of pitch input; {_INERT_RC}"),
    ("rcmap_throttle", 3, "channel", 1, 16, "INT8", f"RC channel of throttle input; {_INERT_RC}"),
    ("rcmap_yaw", 4, "channel", 1, 16, "INT8", f"RC channel of yaw (steering) input; {_INERT_RC}"),
    *((f"rc{n}_{key}", default, unit, lo, hi, wire, f"RC{n} {what}; {_INERT_RC}")
      for n in _RC_CHANNELS
      for key, default, unit, lo, hi, wire, what in (
          ("min", 1000, "PWM", 800, 2200, "INT16", "minimum (a calibrated range: QGC's Radio page is complete "
           "when a mapped channel differs from 1100/1900/1500)"),
          ("max", 2000, "PWM", 800, 2200, "INT16", "maximum"),
          ("trim", 1500, "PWM", 800, 2200, "INT16", "trim"),
          ("reversed", 0, "1", 0, 1, "INT8", "reversed"),
          ("option", 0, "1", 0, 0, "INT16", "auxiliary function: 0 = none, fixed"))),
    ("mode_ch", 8, "channel", 0, 16, "INT8", f"RC channel of the mode switch; {_INERT_RC}"),
    *((f"mode{n}", mode, "mode", 0, 127, "INT8", f"mode at mode-switch position {n} ({name}); one of the "
       f"boat's modes (custom_mode numbers, docs/ground-station.md); {_INERT_RC}")
      for n, (mode, name) in enumerate(((0, "MANUAL"), (4, "HOLD"), (10, "AUTO"), (15, "GUIDED"), (11, "RTL"),
                                        (4, "HOLD")), 1)),
    *((f"compass_dev_id{s}", dev, "1", 0, 16_777_215, "INT32",
       f"compass {n} device id: {what}; inert, stored")
      for n, s, dev, what in ((1, "", 97539, "ArduPilot SITL's simulated compass, here the heading the plant's "
                               "telemetry gives"), (2, "2", 0, "none"), (3, "3", 0, "none"))),
    *((f"compass_use{s}", 1, "1", 0, 1, "INT8", f"use compass {n} (ArduPilot's default 1); inert, stored")
      for n, s in ((1, ""), (2, "2"), (3, "3"))),
    *((f"compass_ofs{s}_{axis}", ofs, "mGauss", -400.0, 400.0, "REAL32",
       f"compass {n} offset {axis.upper()}: " + ("a calibrated simulated compass's (the simulated heading has no "
                                                 "offset to remove)" if n == 1 else "no such compass")
       + "; inert, stored")
      for n, s, offsets in ((1, "", (5.0, 13.0, -18.0)), (2, "2", (0.0,) * 3), (3, "3", (0.0,) * 3))
      for axis, ofs in zip("xyz", offsets)),
    *((f"ins_accoffs_{axis}", 0.001, "m/s^2", -3.5, 3.5, "REAL32",
       f"accelerometer offset {axis.upper()} of a calibrated simulated IMU (ArduPilot SITL's 0.001); the "
       "simulated IMU has none to remove; inert, stored") for axis in "xyz"),
    ("ahrs_orientation", 0, "1", 0, 0, "INT8", "board orientation: 0 = none (the simulated sensors are aligned "
     "with the hull); fixed"),
    ("arming_check", 1, "1", 0, 1, "INT32", "pre-arm checks (docs/ground-station.md, Modes and arming): 1 all, "
     "0 none (arming is then always accepted); ArduPilot's single-check bits are not offered"),
    ("arming_require", 1, "1", 1, 1, "INT8", "1: the boat must be armed to drive (the process starts armed "
     "unless --disarmed, a start state of its command line); fixed"),
    ("batt_monitor", 4, "1", 4, 4, "INT8", "4 = analog voltage and current: what the simulated battery "
     "reports (BATTERY_STATUS, SYS_STATUS); fixed"),
    ("batt_crt_volt", 0.0, "V", 0.0, 0.0, "REAL32", "critical battery voltage: no critical failsafe, 0 = off; fixed"),
    ("batt_crt_mah", 0.0, "mAh", 0.0, 0.0, "REAL32", "critical battery charge: no critical failsafe, 0 = off; fixed"),
    ("batt_fs_crt_act", 0, "1", 0, 0, "INT8", "critical battery failsafe action: none, 0; fixed"),
    ("fs_action", 2, "1", 0, 2, "INT8", "action of the RC and ground-station failsafes (0 nothing, 1 RTL, "
     "2 HOLD); neither exists (FS_THR_ENABLE, FS_GCS_ENABLE 0): inert, stored"),
    ("fs_timeout", 1.5, "s", 1.0, 100.0, "REAL32", "failsafe delay of those failsafes: inert, stored (the "
     "telemetry failsafe's timeout is the scenario's link.telemetry_timeout)"),
    ("fs_thr_enable", 0, "1", 0, 0, "INT8", "throttle (RC loss) failsafe: no RC, off; fixed"),
    ("fs_thr_value", 910, "PWM", 910, 1100, "INT16", f"throttle failsafe PWM; {_INERT_RC}"),
    ("fs_gcs_enable", 0, "1", 0, 0, "INT8", "ground-station failsafe: not implemented, off; fixed"),
    ("fs_gcs_timeout", 5.0, "s", 2.0, 120.0, "REAL32", "ground-station failsafe timeout: inert, stored"),
    ("fs_crash_check", 0, "1", 0, 0, "INT8", "crash check: off; fixed"),
    ("fs_options", 0, "1", 0, 0, "INT32", "failsafe options: none; fixed"),
]
MODE_PARAMS = tuple(f"mode{n}" for n in range(1, 7))


def _compat_post_init(self):
    _validate(self)
    for name in MODE_PARAMS:
        if getattr(self, name) not in MODE_NAMES:
            raise ValueError(f"CompatParams.{name}: not one of {' '.join(map(str, sorted(MODE_NAMES)))}")


CompatParams = dataclasses.make_dataclass(
    "CompatParams",
    [(name, type(default), _p(default, unit, lo, hi, doc, wire=wire)) for name, default, unit, lo, hi, wire, doc in
     _COMPAT],
    frozen=True, namespace={"__post_init__": _compat_post_init, "__module__": __name__, "__doc__":
                            "ArduPilot Rover's compatibility parameters (see _COMPAT above)."})


def param_items(obj) -> Iterator[tuple[str, float, dict]]:
    """(name, value, metadata) for every field of a parameter object."""
    for f in dataclasses.fields(obj):
        yield f.name, getattr(obj, f.name), dict(f.metadata)
