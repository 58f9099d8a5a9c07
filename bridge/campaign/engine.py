"""The lockstep loop of `msv-hil run --transport inprocess`, for many boats at once.

Per sample, for every boat: record the true state, encode it as the wire does (float32
pose and body rates, the heading through a float32 quaternion, the clock in integer
microseconds), or, on the realistic boat, let its sensors read it, their readings cross the
wire and its estimator take them (`bridge.campaign.sensing`); run the autopilot on it (while
the estimate is not healthy, one zero set-point and nothing else, as `autopilot.node`), and
on a transmission apply the set-point as the wire carries it (``phi / S`` clipped to +-1 in
float32, times S); then integrate ``sensor_every`` RK4 steps with the command held. The
metrics of `bridge.results.metrics` are accumulated on the way (no time series of a boat is
kept: memory stays a few kB per boat, and the part's clock, `wire_clock`, 32 bytes a sample).
It is
one compiled loop (``_fly``) that flies each boat a chunk of samples before the next: boats
are independent, so the order changes nothing but the cache.

A boat whose telemetry leaves the wire's limits (`bridge.link.wire.TELEMETRY_LIMITS`) or
stops being finite is marked ``diverged``: a single run would refuse that telemetry; the
batch keeps stepping it and its metrics mean only "lost".
"""
from __future__ import annotations

import gc
import math
import time
from typing import Callable, Sequence

import numpy as np

from bridge.campaign.control import BatchAutopilot, control
from bridge.campaign import sensing
from bridge.campaign.plant import BatchPlant, advance, body_rates
from bridge.campaign.reference import BatchReference
from bridge.campaign.sensing import HEALTHY, IMU_EVERY, UNHEALTHY, BatchSensing, sense
from autopilot.estimator import output
from autopilot.jit import jitable, kernel
from autopilot.reference import reference_at
from autopilot.variants import sample_interval
from bridge.link.wire import TELEMETRY_LIMITS, phi_scale, usec
from bridge.results import ESTIMATE_KEYS, SATURATED_SHARE, SEEN_KEY
from bridge.scenario import Scenario
from plant_sim.saturation import erf_saturation

jitable(sample_interval, inline=True)
_ACC = ("max_tau_u", "max_tau_r", "saturated", "sum_e2", "max_e", "err", "sum_psi2", "n_psi", "setpoints", "n_after",
        "logged", "est_x", "est_y", "est_psi", "est_u", "est_v", "est_r", "n_est", "sum_seen2")
(MAX_TAU_U, MAX_TAU_R, SATURATED, SUM_E2, MAX_E, ERR, SUM_PSI2, N_PSI, SETPOINTS, N_AFTER, LOGGED, EST,
 _, _, _, _, _, N_EST, SUM_SEEN2) = range(len(_ACC))
_EVENTS = ("count", "last", "min_gap", "sum_gap", "gaps")
COUNT, LAST, MIN_GAP, SUM_GAP, GAPS = range(len(_EVENTS))
UNIFORM = ("dt", "sensor_every", "duration", "settle_time", "model", "sensing")


def check_uniform(scenarios: Sequence[Scenario]) -> None:
    """A batch shares its time grid and model (a campaign may not vary these)."""
    for name in UNIFORM:
        values = {getattr(s, name) for s in scenarios}
        if len(values) > 1:
            raise ValueError(f"scenario.{name}: one value per batch, got {sorted(map(str, values))}")


def refusal(scenarios: Sequence[Scenario]) -> str | None:
    """Why the batch engine cannot fly these boats (a campaign flies them with the single-run
    core, bridge.campaign.single), or None when it can: it flies every variant, on ground truth
    or on the boat's sensors and estimator."""
    if scenarios and scenarios[0].sensing:
        return sensing.refusal(scenarios)
    return None


@kernel(inline=True)
def _observe(i, X, tau, bounds, xr, yr, limits, sat_share, acc, diverged):
    """Boat ``i`` at one sample, before its controller runs: the plant's record (the saturated
    share, the largest |tau|, into ``acc`` rows MAX_TAU_U, MAX_TAU_R, SATURATED; the tracking
    error in ERR, returned with the telemetry), and its telemetry as the wire carries it
    (float32 pose and body rates, the heading through a float32 quaternion); ``diverged`` marks
    a boat whose telemetry leaves the wire's limits or is not finite."""
    x, y, psi, u, v, r = X[i]
    tu, tr = tau[i, 0], tau[i, 1]
    acc[MAX_TAU_U, i] = max(acc[MAX_TAU_U, i], abs(tu))
    acc[MAX_TAU_R, i] = max(acc[MAX_TAU_R, i], abs(tr))
    share_u = tu / bounds[i, 1] if tu >= 0.0 else tu / bounds[i, 0]
    share_r = tr / bounds[i, 3] if tr >= 0.0 else tr / bounds[i, 2]
    if share_u >= sat_share or share_r >= sat_share:
        acc[SATURATED, i] += 1.0
    err = math.hypot(x - xr, y - yr)  # bridge.results.position_error
    acc[ERR, i] = err
    q0 = np.float64(np.float32(math.cos(0.5 * psi)))
    q3 = np.float64(np.float32(math.sin(0.5 * psi)))
    meas = (np.float64(np.float32(x)), np.float64(np.float32(y)), 2.0 * math.atan2(q3, q0),
            np.float64(np.float32(u)), np.float64(np.float32(v)), np.float64(np.float32(r)))
    for j in range(6):
        if not abs(meas[j]) <= limits[j]:
            diverged[i] = True
    return err, meas


@kernel(inline=True)
def _score(i, err, after, acc):
    """A sample the autopilot logged (it steered on it): its tracking error counts from the
    settle time on (`bridge.results.metrics`: samples on the scenario's reference)."""
    acc[LOGGED, i] = 1.0
    if after:
        acc[SUM_E2, i] += err * err
        acc[N_AFTER, i] += 1.0
        m = acc[MAX_E, i]
        if err > m or err != err:  # np.maximum: NaN wins
            acc[MAX_E, i] = err


@kernel(inline=True)
def _score_estimate(i, X, est, after, acc):
    """The estimate the controller used against the truth (`bridge.results.estimator_rms`)."""
    if after and est[0] == est[0]:
        for j in range(6):
            e = est[j] - X[i, j]
            if j == 2:
                e = math.atan2(math.sin(e), math.cos(e))  # np.angle(np.exp(1j e))
            acc[EST + j, i] += e * e
        acc[N_EST, i] += 1.0


@kernel(inline=True)
def _event(fired, t_usec, ev, i):
    """A channel's event count and inter-event gaps on the wire's microsecond clock (rows
    COUNT, LAST, MIN_GAP, SUM_GAP, GAPS of ``ev``), boat ``i``."""
    if fired:
        last = ev[LAST, i]
        if last >= 0:
            gap = t_usec - last
            ev[MIN_GAP, i] = min(ev[MIN_GAP, i], gap)
            ev[SUM_GAP, i] += gap
            ev[GAPS, i] += 1
        ev[LAST, i] = t_usec
        ev[COUNT, i] += 1


@kernel
def _apply(i, acc, held_u, held_r, scale, phi, bounds, tau, thrust):
    """A set-point of the held commands as the wire carries it (``phi / S`` clipped to +-1 in
    float32, times S): applied through eq. (4), or by the boat's thrusters from its next step
    (``Plant.set_command``)."""
    acc[SETPOINTS, i] += 1.0
    c_u = held_u[i] / scale[i, 0]
    c_r = held_r[i] / scale[i, 1]
    c_u = 1.0 if c_u > 1.0 else (-1.0 if c_u < -1.0 else c_u)  # np.clip: NaN stays NaN
    c_r = 1.0 if c_r > 1.0 else (-1.0 if c_r < -1.0 else c_r)
    phi[i, 0] = np.float64(np.float32(c_u)) * scale[i, 0]
    phi[i, 1] = np.float64(np.float32(c_r)) * scale[i, 1]
    if not thrust[i]:
        tau[i, 0] = erf_saturation(phi[i, 0], bounds[i, 1], bounds[i, 0])
        tau[i, 1] = erf_saturation(phi[i, 1], bounds[i, 3], bounds[i, 2])


@kernel(inline=True)
def _record(i, fu, fr, t_usec, ev_u, ev_r, pe, after, acc, held_u, held_r, scale, phi, bounds, tau, thrust):
    """After boat ``i``'s controller: its events, its heading error ``pe`` (rows SUM_PSI2, N_PSI),
    and a set-point when one channel fired (``_apply``)."""
    _event(fu, t_usec, ev_u, i)
    _event(fr, t_usec, ev_r, i)
    if after and math.isfinite(pe):
        acc[SUM_PSI2, i] += pe * pe
        acc[N_PSI, i] += 1.0
    if fu or fr:
        _apply(i, acc, held_u, held_r, scale, phi, bounds, tau, thrust)


@kernel
def _fly(k0, k1, clock, every, codes, params, plant, autopilot, sensed, sensors, node, scale, limits, sat_share,
         psi_e, acc, ev_u, ev_r, diverged):
    """Samples ``k0`` to ``k1`` of every boat, one boat after the other (its rows stay in the
    cache): at each, its record and telemetry (``_observe``), on the realistic boat
    (``sensed``) its sensors and estimator instead (``sensing.sense``: while the estimate is
    not healthy one zero set-point and nothing else, and nothing at all for a sample whose
    HIL_SENSOR the autopilot refuses, as `autopilot.node` does), its reference
    on the wire's clock, its controller (``control``), the set-point as the wire carries it
    (``_record``), then ``every`` plant steps (``advance``). ``clock`` rows: the plant's time,
    the wire's time in microseconds and in seconds, and 1.0 from the settle time on;
    ``node``: per boat, the zero set-point sent (1.0) and the time of its last control step
    (NaN: none yet)."""
    (model, K, current, V, tau, A, W, P, NC, X, dt, thrust, TH, F, phi, bounds) = plant
    (los, LP, LST, LK, LN, ST, WU, WR, S, AP, AS, SIG, hu, hr, kind, PU, SU, PR, SR, fu, fr, dt_max) = autopilot
    (schedule, SC, SS, outage, RING, NG, NI, NCo, ES, EP, EW, EA, EC) = sensors
    zeroed, t_prev = node[0], node[1]
    for i in range(X.shape[0]):
        for k in range(k0, k1):
            t, t_usec, tt, after = clock[0, k], clock[1, k], clock[2, k], clock[3, k] != 0.0
            xr, yr, xdr, ydr, _, _ = reference_at(codes[i], params[i], t)
            err, meas = _observe(i, X, tau, bounds, xr, yr, limits, sat_share, acc, diverged)
            x, y, psi, u, v, r = meas
            steer = True
            seen = False  # scored against the reference at the control step (bridge.results.SEEN_KEY)
            if sensed:
                imu_due = k % schedule[IMU_EVERY] == 0
                acc_u = acc_v = 0.0
                if imu_due:
                    acc_u, acc_v = body_rates(i, t, model, K, current, V, tau, A, W, P, NC, X)
                status = sense(i, k, t, tt, X, imu_due, acc_u, acc_v, schedule, SC, SS, outage, RING, NG, NI, NCo,
                               ES, EP, EW, EA, EC)
                if status != HEALTHY:
                    steer = False
                    acc[LOGGED, i] = 0.0
                    if status == UNHEALTHY and zeroed[i] == 0.0:  # AutopilotNode._idle
                        hu[i] = hr[i] = 0.0
                        _apply(i, acc, hu, hr, scale, phi, bounds, tau, thrust)
                        zeroed[i] = 1.0
                else:
                    zeroed[i] = 0.0
                    est = output(ES[i], EA[i], EC[i])
                    _score_estimate(i, X, est, after, acc)
                    seen = after and est[0] == est[0]
                    x, y, psi, u, v, r = est
            if steer:
                _score(i, err, after, acc)
                dt_c = sample_interval(t_prev[i], tt)  # NaN: no control step yet
                t_prev[i] = tt
                if tt != t:  # the controller runs on the wire's clock
                    xr, yr, xdr, ydr, _, _ = reference_at(codes[i], params[i], tt)
                if seen:
                    acc[SUM_SEEN2, i] += (x - xr) ** 2 + (y - yr) ** 2
                control(i, tt, dt_c, x, y, psi, u, v, r, xr, yr, xdr, ydr, los, LP, LST, LK, LN, ST, WU, WR, S, AP,
                        AS, SIG, hu, hr, kind, PU, SU, PR, SR, fu, fr, dt_max)
                _record(i, fu[i], fr[i], np.int64(t_usec), ev_u, ev_r, SIG[i, psi_e], after, acc, hu, hr, scale,
                        phi, bounds, tau, thrust)
            advance(i, k * every, every, model, K, current, V, tau, A, W, P, NC, X, dt, thrust, TH, F, phi, bounds)


def wire_clock(samples: int, every: int, dt: float, settle: float) -> np.ndarray:
    """Per sample: the plant's time (``Plant.step``'s t0 + k dt), the wire's time in integer
    microseconds and as the controller reads it, and 1.0 once the plant's time reaches ``settle``."""
    clock = np.zeros((4, samples))
    for k in range(samples):
        t = 0.0 + (k * every) * dt
        t_usec = usec(t)
        clock[:, k] = t, t_usec, t_usec * 1e-6, t >= settle
    return clock


GROUP = 1024  # boats per part: each part is built, flown and dropped in turn (its progress shown)
CHUNK = 50  # samples a boat flies at least before the next boat: its rows are read from memory once per chunk


def simulate(scenarios: Sequence[Scenario], variant: str,
             progress: Callable[[float], None] | None = None) -> dict[str, np.ndarray]:
    """Run every scenario under ``variant``; per-boat metrics (the keys of metrics.json).
    More than GROUP boats run as consecutive groups of at most GROUP."""
    check_uniform(scenarios)
    why = refusal(scenarios)
    if why is not None:
        raise ValueError(why)
    parts = []
    starts = range(0, len(scenarios), GROUP)
    for j, i in enumerate(starts):
        def part_progress(f, j=j):
            if progress is not None:
                progress((j + f) / len(starts))
        parts.append(_simulate(scenarios[i:i + GROUP], variant, part_progress))
    if len(parts) == 1:
        return parts[0]
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    total = sum(p["wall_time_s"][0] * len(p["wall_time_s"]) for p in parts)
    out["wall_time_s"] = np.full(len(scenarios), total / len(scenarios))
    out["steps_per_s"] = np.full(len(scenarios), out["steps"][0] * len(scenarios) / total)
    return out


def _simulate(scenarios: Sequence[Scenario], variant: str, progress: Callable[[float], None]) -> dict[str, np.ndarray]:
    sc0 = scenarios[0]
    n = len(scenarios)
    t0 = time.perf_counter()
    collecting = gc.isenabled()
    gc.disable()  # thousands of small objects built and dropped: the collector's passes cost a third
    try:
        plant = BatchPlant(scenarios)
        ap = BatchAutopilot(scenarios, variant)
        ref = BatchReference([s.reference for s in scenarios])
        samples, every, settle = sc0.samples, sc0.sensor_every, sc0.settle_time - 1e-9
        clock = wire_clock(samples, every, plant.dt, settle)
        sensed = bool(sc0.sensing)
        sensors = BatchSensing(scenarios, clock[0]) if sensed else None
    finally:
        if collecting:
            gc.enable()
    scale = np.array([(phi_scale(s.bounds_u), phi_scale(s.bounds_r)) for s in scenarios]).reshape(n, 2)
    limits = np.array(TELEMETRY_LIMITS)
    acc = np.zeros((len(_ACC), n))
    acc[ERR] = np.nan
    ev_u, ev_r = (np.zeros((len(_EVENTS), n), dtype=np.int64) for _ in range(2))
    for ev in (ev_u, ev_r):
        ev[LAST] = -1
        ev[MIN_GAP] = np.iinfo(np.int64).max
    diverged = np.zeros(n, dtype=np.bool_)
    node = np.zeros((2, n))
    node[1] = np.nan
    chunk = max(CHUNK, samples // 100)  # about a hundred progress steps
    for k0 in range(0, samples, chunk):
        k1 = min(samples, k0 + chunk)
        if sensed:
            sensors.draw(k0, k1)
        _fly(k0, k1, clock, every, ref.codes, ref.params, plant.arrays, ap.arrays, sensed,
             sensors.arrays if sensed else NO_SENSORS, node, scale, limits, SATURATED_SHARE, ap.psi_e_column, acc,
             ev_u, ev_r, diverged)
        if sensed:
            sensors.check(k0, k1)
        progress(k1 / samples)
    wall = time.perf_counter() - t0
    steps = samples * every
    gaps = ev_u[GAPS] + ev_r[GAPS]
    big = np.iinfo(np.int64).max
    min_gap = np.minimum(np.where(ev_u[GAPS] > 0, ev_u[MIN_GAP], big), np.where(ev_r[GAPS] > 0, ev_r[MIN_GAP], big))
    setpoints = acc[SETPOINTS].astype(np.int64)
    n_psi = acc[N_PSI].astype(np.int64)
    n_after = acc[N_AFTER]
    err = acc[ERR]
    with np.errstate(all="ignore"):
        out = {
            "duration_s": np.full(n, samples * sc0.sensor_period),
            "dt_s": np.full(n, sc0.dt),
            "steps": np.full(n, steps),
            "samples": np.full(n, samples),
            "settle_time_s": np.full(n, sc0.settle_time),
            "rms_position_error_m": np.where(n_after > 0, np.sqrt(acc[SUM_E2] / n_after), np.nan),
            "max_position_error_m": np.where(n_after > 0, acc[MAX_E], np.nan),
            "final_position_error_m": np.where(acc[LOGGED] > 0, err, np.nan),
            "rms_heading_error_rad": np.where(n_psi > 0, np.sqrt(acc[SUM_PSI2] / np.maximum(n_psi, 1)), np.nan),
            "events_u": ev_u[COUNT],
            "events_r": ev_r[COUNT],
            "setpoint_messages": setpoints,
            "setpoint_share": setpoints / steps,
            "min_inter_event_s": np.where(gaps > 0, min_gap * 1e-6, np.nan),
            "mean_inter_event_s": np.where(gaps > 0, (ev_u[SUM_GAP] + ev_r[SUM_GAP]) * 1e-6 / np.maximum(gaps, 1),
                                           np.nan),
            "max_abs_tau_u_N": acc[MAX_TAU_U],
            "max_abs_tau_r_Nm": acc[MAX_TAU_R],
            "saturated_fraction": acc[SATURATED].astype(np.int64) / samples,
            "diverged": diverged | ~np.isfinite(err),
            "wall_time_s": np.full(n, wall / n),
            "steps_per_s": np.full(n, steps * n / wall),
        }
        if sensed:  # bridge.results.estimator_rms
            n_est = acc[N_EST]
            for j, key in enumerate(ESTIMATE_KEYS):
                out[key] = np.where(n_est > 0, np.sqrt(acc[EST + j] / n_est), np.nan)
            out[SEEN_KEY] = np.where(n_est > 0, np.sqrt(acc[SUM_SEEN2] / n_est), np.nan)
    return out


# the sensing arrays of a batch on ground truth (``_fly`` reads none of them)
NO_SENSORS = (np.ones(7, dtype=np.int64), np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0, dtype=np.bool_),
              np.zeros((0, 0, 0)), *(np.zeros((0, 0)),) * 4, np.zeros((0, 0, 0)), np.zeros((0, 0, 0, 0)),
              np.zeros((0, 0)), np.zeros((0, 0)))
