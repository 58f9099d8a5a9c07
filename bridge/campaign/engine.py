"""The lockstep loop of `msv-hil run --transport inprocess`, for many boats at once.

Per sample, for every boat: record the true state, encode it as the wire does (float32
pose and body rates, the heading through a float32 quaternion, the clock in integer
microseconds), run the autopilot on it, and on a transmission apply the set-point as the
wire carries it (``phi / S`` clipped to +-1 in float32, times S); then integrate
``sensor_every`` RK4 steps with the command held. The metrics of `bridge.results.metrics`
are accumulated on the way (no time series is kept: memory stays a few kB per boat).

A boat whose telemetry leaves the wire's limits (`bridge.link.wire.TELEMETRY_LIMITS`) or
stops being finite is marked ``diverged``: a single run would refuse that telemetry; the
batch keeps stepping it and its metrics mean only "lost".
"""
from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from bridge.campaign.control import BatchAutopilot
from bridge.campaign.plant import BatchPlant
from bridge.campaign.reference import BatchReference
from bridge.link.wire import phi_scale, usec
from bridge.results import SATURATED_SHARE, outside_telemetry_limits
from bridge.scenario import Scenario

_F32 = np.float32
UNIFORM = ("dt", "sensor_every", "duration", "settle_time", "model")


def check_uniform(scenarios: Sequence[Scenario]) -> None:
    """A batch shares its time grid and model (a campaign may not vary these)."""
    for name in UNIFORM:
        values = {getattr(s, name) for s in scenarios}
        if len(values) > 1:
            raise ValueError(f"scenario.{name}: one value per batch, got {sorted(map(str, values))}")


def refusal(scenarios: Sequence[Scenario]) -> str | None:
    """Why the batch engine cannot fly these boats (a campaign flies them with the single-run
    core, bridge.campaign.single), or None when it can: it flies every variant."""
    for s in scenarios:
        if s.sensing or s.thrusters is not None:
            return "the batch engine flies ground truth and instant thrusters, not [sensors] or [thrusters]"
        if s.gains.dt_max < s.sensor_period:
            return f"controller.dt_max ({s.gains.dt_max:g} s) is below the sample period"
    return None


def _wire(a: np.ndarray) -> np.ndarray:
    return a.astype(_F32).astype(float)


class _Events:
    """Per-channel event counts and inter-event gaps on the wire's microsecond clock."""

    def __init__(self, n: int):
        self.count = np.zeros(n, dtype=np.int64)
        self.last = np.full(n, -1, dtype=np.int64)
        self.min_gap = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        self.sum_gap = np.zeros(n, dtype=np.int64)
        self.gaps = np.zeros(n, dtype=np.int64)

    def add(self, fired: np.ndarray, t_usec: int) -> None:
        seen = fired & (self.last >= 0)
        gap = t_usec - self.last
        self.min_gap = np.where(seen, np.minimum(self.min_gap, gap), self.min_gap)
        self.sum_gap += np.where(seen, gap, 0)
        self.gaps += seen
        self.last = np.where(fired, t_usec, self.last)
        self.count += fired


GROUP = 1024  # boats stepped together: past about a thousand, numpy's temporaries leave the cache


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
    plant = BatchPlant(scenarios)
    ap = BatchAutopilot(scenarios, variant)
    ref = BatchReference([s.reference for s in scenarios])
    scale_u = np.array([phi_scale(s.bounds_u) for s in scenarios])
    scale_r = np.array([phi_scale(s.bounds_r) for s in scenarios])
    samples, every, settle = sc0.samples, sc0.sensor_every, sc0.settle_time - 1e-9
    ev_u, ev_r = _Events(n), _Events(n)
    sum_e2 = np.zeros(n)
    max_e = np.zeros(n)
    err = np.full(n, np.nan)
    sum_psi2 = np.zeros(n)
    n_psi = np.zeros(n, dtype=np.int64)
    n_after = 0
    saturated = np.zeros(n, dtype=np.int64)
    max_tau_u = np.zeros(n)
    max_tau_r = np.zeros(n)
    setpoints = np.zeros(n, dtype=np.int64)
    diverged = np.zeros(n, dtype=bool)
    report = max(1, samples // 100)
    with np.errstate(all="ignore"):
        for k in range(samples):
            t = plant.t
            x, y, psi, u, v, r = plant.state
            # the plant's record at this sample (before this sample's set-point)
            tu_, tr_ = plant.tau_u, plant.tau_r
            max_tau_u = np.maximum(max_tau_u, np.abs(tu_))
            max_tau_r = np.maximum(max_tau_r, np.abs(tr_))
            share_u = np.where(tu_ >= 0, tu_ / plant.tau_plus_u, tu_ / plant.tau_minus_u)
            share_r = np.where(tr_ >= 0, tr_ / plant.tau_plus_r, tr_ / plant.tau_minus_r)
            saturated += (share_u >= SATURATED_SHARE) | (share_r >= SATURATED_SHARE)
            ref_t = ref(t)
            err = np.hypot(x - ref_t[0], y - ref_t[1])  # bridge.results.position_error
            after = t >= settle
            if after:
                n_after += 1
                sum_e2 += err * err
                max_e = np.maximum(max_e, err)
            # telemetry as the wire carries it
            t_usec = usec(t)
            tt = t_usec * 1e-6
            half = 0.5 * psi
            q0 = _wire(np.cos(half))
            q3 = _wire(np.sin(half))
            meas = (_wire(x), _wire(y), 2.0 * np.arctan2(q3, q0), _wire(u), _wire(v), _wire(r))
            diverged |= outside_telemetry_limits(meas)
            fu, fr = ap.step(tt, meas, ref(tt) if tt != t else ref_t)  # the controller runs on the wire's clock
            if after:
                pe = ap.psi_e
                ok = np.isfinite(pe)
                sum_psi2 += np.where(ok, pe * pe, 0.0)
                n_psi += ok
            ev_u.add(fu, t_usec)
            ev_r.add(fr, t_usec)
            sent = fu | fr
            setpoints += sent
            if sent.any():
                c_u = _wire(np.clip(ap.held_u / scale_u, -1.0, 1.0))
                c_r = _wire(np.clip(ap.held_r / scale_r, -1.0, 1.0))
                plant.set_command(sent, c_u * scale_u, c_r * scale_r)
            plant.advance(every)
            if k % report == 0:
                progress(k / samples)
    wall = time.perf_counter() - t0
    steps = samples * every
    gaps = ev_u.gaps + ev_r.gaps
    min_gap = np.minimum(np.where(ev_u.gaps > 0, ev_u.min_gap, np.iinfo(np.int64).max),
                         np.where(ev_r.gaps > 0, ev_r.min_gap, np.iinfo(np.int64).max))
    with np.errstate(all="ignore"):
        return {
            "duration_s": np.full(n, samples * sc0.sensor_period),
            "dt_s": np.full(n, sc0.dt),
            "steps": np.full(n, steps),
            "samples": np.full(n, samples),
            "settle_time_s": np.full(n, sc0.settle_time),
            "rms_position_error_m": np.sqrt(sum_e2 / n_after) if n_after else np.full(n, np.nan),
            "max_position_error_m": max_e if n_after else np.full(n, np.nan),
            "final_position_error_m": err,
            "rms_heading_error_rad": np.where(n_psi > 0, np.sqrt(sum_psi2 / np.maximum(n_psi, 1)), np.nan),
            "events_u": ev_u.count,
            "events_r": ev_r.count,
            "setpoint_messages": setpoints,
            "setpoint_share": setpoints / steps,
            "min_inter_event_s": np.where(gaps > 0, min_gap * 1e-6, np.nan),
            "mean_inter_event_s": np.where(gaps > 0, (ev_u.sum_gap + ev_r.sum_gap) * 1e-6 / np.maximum(gaps, 1),
                                           np.nan),
            "max_abs_tau_u_N": max_tau_u,
            "max_abs_tau_r_Nm": max_tau_r,
            "saturated_fraction": saturated / samples,
            "diverged": diverged | ~np.isfinite(err),
            "wall_time_s": np.full(n, wall / n),
            "steps_per_s": np.full(n, steps * n / wall),
        }
