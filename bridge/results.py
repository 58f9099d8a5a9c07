"""What a run leaves behind: metrics.json, the time series as CSV, and the numbers behind them.

A `RunResult` gathers the plant's record (true state, held and applied commands), the
set-points the plant applied, the autopilot's record (control, trigger, errors) and the
counters of both ends and of the link. Metrics are computed from it the same way for
every transport.
"""
from __future__ import annotations

import csv
import io
import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autopilot.reference import reference_from
from bridge.link.wire import TELEMETRY_LIMITS
from bridge.record import write_text_whole, write_whole
from bridge.scenario import Scenario

SATURATED_SHARE = 0.9  # a channel is saturated when |tau| >= 0.9 |tau_M| on its side
_LIMITS = np.array(TELEMETRY_LIMITS)[:, None]


@dataclass
class RunResult:
    scenario: Scenario
    controller: str
    transport: str
    clock: str
    states: dict[str, np.ndarray]  # plant record, one row per telemetry sample
    setpoints: dict[str, np.ndarray]  # set-points applied by the plant
    log: dict[str, np.ndarray]  # autopilot record, one row per telemetry processed
    counts: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    latency_us: np.ndarray | None = None  # sensor-to-actuator, per set-point

    def aligned_log(self) -> dict[str, np.ndarray]:
        """Autopilot columns at the plant's sample times (NaN where no telemetry was processed)."""
        t = self.states["t"]
        lt = self.log["t"]
        idx = np.searchsorted(lt, t - 1e-9)
        ok = (idx < len(lt))
        ok[ok] = np.abs(lt[idx[ok]] - t[ok]) < 1e-7
        out = {}
        for k, v in self.log.items():
            col = np.full(len(t), np.nan)
            col[ok] = v[idx[ok]]
            out[k] = col
        return out


def position_error(result: RunResult) -> np.ndarray:
    reference = reference_from(result.scenario.reference)
    s = result.states
    xy_r = np.array([reference.interpreted(t)[:2] for t in s["t"]])  # no numba start in the launcher
    return np.hypot(s["x"] - xy_r[:, 0], s["y"] - xy_r[:, 1])


def outside_telemetry_limits(state) -> np.ndarray:
    """Per sample of the six columns ``(x, y, psi, u, v, r)`` of one run: True where one is not
    finite or beyond what the telemetry carries (TELEMETRY_LIMITS; the batch engine checks each
    boat's telemetry against the same limits as it encodes it, `bridge.campaign.engine`)."""
    return ~np.all(np.abs(np.stack(state)) <= _LIMITS, axis=0)


def diverged(result: RunResult) -> bool:
    """The boat left what the telemetry carries (a single run's telemetry would be refused) or
    its tracking error stopped being finite: its metrics mean only "lost"."""
    s = result.states
    psi = np.angle(np.exp(1j * s["psi"]))  # the heading as its quaternion carries it
    err = position_error(result)
    return bool(outside_telemetry_limits((s["x"], s["y"], psi, s["u"], s["v"], s["r"])).any()
                or not np.isfinite(err[-1:]).all())


def _inter_event(t: np.ndarray, fired: np.ndarray) -> np.ndarray:
    times = np.round(t[fired > 0.5] * 1e6)  # the wire's clock is integer microseconds
    return np.diff(times) * 1e-6 if len(times) > 1 else np.empty(0)


def _tau_bound_share(tau: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    tau_minus, tau_plus = bounds
    return np.where(tau >= 0, tau / tau_plus, tau / tau_minus)


def mode_metrics(result: RunResult, log: dict[str, np.ndarray]) -> dict:
    """Per mode the boat was flown in (the autopilot's ``mode`` column; samples it did not
    control, disarmed or MANUAL, are ``idle``): samples, and the RMS distance to the reference
    it tracked then; for missions (AUTO off the scenario's reference) also the cross-track
    error, the tracking error's part square to the path's direction."""
    if "mode" not in log:
        return {}
    from autopilot.vehicle import AUTO, MODE_NAMES
    s = result.states
    mode, on_scenario = log["mode"], log["on_scenario"]
    out: dict[str, dict] = {}
    idle = ~np.isfinite(mode)
    if idle.any():
        out["idle"] = {"samples": int(idle.sum())}
    ex, ey = s["x"] - log["x_r"], s["y"] - log["y_r"]
    for number, name in MODE_NAMES.items():
        for scenario in (True, False):
            sel = (mode == number) & ((on_scenario > 0.5) == scenario)
            if not sel.any():
                continue
            key = name if number != AUTO else ("AUTO scenario" if scenario else "AUTO mission")
            err = np.hypot(ex[sel], ey[sel])
            entry = {"samples": int(sel.sum()), "rms_tracking_error_m": float(np.sqrt(np.mean(err ** 2)))}
            if number == AUTO and not scenario:
                tx, ty = np.gradient(log["x_r"]), np.gradient(log["y_r"])  # the path's direction
                norm = np.hypot(tx, ty)
                moving = sel & (norm > 1e-9)
                cross = np.abs(ex * ty - ey * tx)[moving] / norm[moving]
                if len(cross):
                    entry.update(rms_cross_track_m=float(np.sqrt(np.mean(cross ** 2))),
                                 max_cross_track_m=float(np.max(cross)))
            out[key] = entry
    return out


ESTIMATED = (("x", "m"), ("y", "m"), ("psi", "rad"), ("u", "m/s"), ("v", "m/s"), ("r", "rad/s"))
ESTIMATE_KEYS = tuple(f"rms_est_{k}_{unit.replace('/', 'p')}" for k, unit in ESTIMATED)
SEEN_KEY = "rms_est_track_m"  # the estimate against the reference: the tracking error the controller saw


def estimator_rms(result: RunResult) -> dict:
    """RMS of estimate minus truth per state over t >= settle_time (heading wrapped), and
    SEEN_KEY: of the estimated position's distance to the reference the controller tracked
    (the truth's error is within this and the estimate's own, added or taken away: a triangle's
    sides, sample by sample); None for each when the run used ground
    truth (nothing was estimated)."""
    keys = ESTIMATE_KEYS
    if not result.scenario.sensing:
        return dict.fromkeys((*keys, SEEN_KEY))
    s = result.states
    log = result.aligned_log()
    after = (s["t"] >= result.scenario.settle_time - 1e-9) & np.isfinite(log["x_hat"])
    out = {}
    for key, (k, _) in zip(keys, ESTIMATED):
        e = log[f"{k}_hat"][after] - s[k][after]
        if k == "psi":
            e = np.angle(np.exp(1j * e))
        out[key] = float(np.sqrt(np.mean(e ** 2))) if len(e) else None
    seen = np.hypot(log["x_hat"][after] - log["x_r"][after], log["y_hat"][after] - log["y_r"][after])
    out[SEEN_KEY] = float(np.sqrt(np.mean(seen ** 2))) if len(seen) else None
    return out


def metrics(result: RunResult) -> dict:
    sc = result.scenario
    s = result.states
    log = result.aligned_log()
    t = s["t"]
    err = position_error(result)
    # the scenario's tracking error counts only samples flown on the scenario's reference
    on_scenario = log["on_scenario"] > 0.5 if "on_scenario" in log else np.ones(len(t), bool)
    after = (t >= sc.settle_time - 1e-9) & on_scenario
    psi_e = log["psi_e"][after]
    psi_e = psi_e[np.isfinite(psi_e)]
    iu = _inter_event(result.log["t"], result.log["fired_u"])
    ir = _inter_event(result.log["t"], result.log["fired_r"])
    intervals = np.concatenate([iu, ir])
    steps = len(t) * sc.sensor_every
    sat = (_tau_bound_share(s["tau_u"], sc.bounds_u) >= SATURATED_SHARE) | \
          (_tau_bound_share(s["tau_r"], sc.bounds_r) >= SATURATED_SHARE)
    wall = result.wall_time_s

    def f(x):
        return None if x is None or not math.isfinite(x) else float(x)

    return {
        "scenario": sc.name,
        "controller": result.controller,
        "transport": result.transport,
        "clock": result.clock,
        "coefficients": sc.coefficients.name,
        "model": sc.model,
        "duration_s": f(len(t) * sc.sensor_period),
        "dt_s": sc.dt,
        "steps": steps,
        "samples": len(t),
        "settle_time_s": sc.settle_time,
        "scenario_samples": int(after.sum()),
        "rms_position_error_m": f(np.sqrt(np.mean(err[after] ** 2))) if after.any() else None,
        "max_position_error_m": f(np.max(err[after])) if after.any() else None,
        "final_position_error_m": f(err[-1]) if len(err) and on_scenario[-1] else None,
        "rms_heading_error_rad": f(np.sqrt(np.mean(psi_e ** 2))) if len(psi_e) else None,
        "events_u": int(np.sum(result.log["fired_u"] > 0.5)),
        "events_r": int(np.sum(result.log["fired_r"] > 0.5)),
        "setpoint_messages": int(len(result.setpoints["t"])),
        "setpoint_share": f(len(result.setpoints["t"]) / steps) if steps else None,
        "min_inter_event_s": f(intervals.min()) if len(intervals) else None,
        "mean_inter_event_s": f(intervals.mean()) if len(intervals) else None,
        "max_abs_tau_u_N": f(np.max(np.abs(s["tau_u"]))),
        "max_abs_tau_r_Nm": f(np.max(np.abs(s["tau_r"]))),
        "saturated_fraction": f(np.mean(sat)),
        **estimator_rms(result),
        "wall_time_s": f(wall),
        "steps_per_s": f(steps / wall) if wall > 0 else None,
        "real_time_factor": f(len(t) * sc.sensor_period / wall) if wall > 0 else None,
        "modes": mode_metrics(result, log),
    }


def spread(values, unit: str = "") -> dict:
    """Median, min and max of `values`, each key ending in `unit` (e.g. "_us")."""
    return {f"median{unit}": statistics.median(values), f"min{unit}": min(values), f"max{unit}": max(values)}


def latency_summary(latency_us: np.ndarray | None) -> dict | None:
    """Count, p50, p99 and max of latencies in µs; None if there are none."""
    if latency_us is None or len(latency_us) == 0:
        return None
    p50, p99 = np.percentile(latency_us, [50, 99])
    return {"n": int(len(latency_us)), "p50_us": float(p50), "p99_us": float(p99),
            "max_us": float(np.max(latency_us))}


def write_csv(result: RunResult, path: Path) -> None:
    s = result.states
    log = result.aligned_log()
    err = position_error(result)
    cols = list(s) + [k for k in log if k != "t"] + ["position_error"]
    data = [s[k] for k in s] + [log[k] for k in log if k != "t"] + [err]
    def write(raw) -> None:
        fh = io.TextIOWrapper(raw, newline="", write_through=True)
        w = csv.writer(fh)
        w.writerow(cols)
        for row in zip(*data):
            w.writerow([f"{v:.10g}" for v in row])
        fh.flush()
        fh.detach()

    write_whole(path, write)  # whole or not at all


def write_metrics(result: RunResult, path: Path, extra: dict | None = None) -> dict:
    m = metrics(result)
    m["counts"] = result.counts
    lat = latency_summary(result.latency_us)
    if lat is not None:
        m["latency_us"] = lat
    if extra:
        m.update(extra)
    write_text_whole(path, json.dumps(m, indent=2, sort_keys=False) + "\n")
    return m


def cell(v, digits: int = 4) -> str:
    """A value as a markdown table cell: floats to `digits` significant figures, None as '-'."""
    if v is None:
        return "-"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)
