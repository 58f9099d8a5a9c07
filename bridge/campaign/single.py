"""The runs a campaign cannot give the batch engine (sensing boats whose sensors differ in
schedule, `bridge.campaign.sensing.refusal`), flown one by one by the single-run core.

Each run is `bridge.inprocess.run(scenario, controller)`, exactly what
`msv-hil run SCENARIO --controller C --transport inprocess` executes: the plant node with its
sensors and thrusters, the autopilot node with its estimator and every variant of
`autopilot.variants.VARIANTS`, joined by the MAVLink codec. Its metrics are
`bridge.results.metrics` (one home per metric), cut to the columns the batch engine writes
(`engine.METRICS`) plus the estimator's RMS, so that a campaign's table does not depend on
which path flew a row, and a row of this path equals its printed single re-run exactly. The
tests hold the batch engine to these rows (tests/test_campaign_batch.py).
"""
from __future__ import annotations

from typing import Callable, Sequence

from bridge import inprocess
from bridge.results import diverged, estimator_rms, metrics
from bridge.scenario import Scenario

# the metric columns of a campaign row (bridge.campaign.engine.simulate writes the same)
METRICS = ("duration_s", "dt_s", "steps", "samples", "settle_time_s", "rms_position_error_m",
           "max_position_error_m", "final_position_error_m", "rms_heading_error_rad", "events_u", "events_r",
           "setpoint_messages", "setpoint_share", "min_inter_event_s", "mean_inter_event_s", "max_abs_tau_u_N",
           "max_abs_tau_r_Nm", "saturated_fraction", "diverged", "wall_time_s", "steps_per_s")


def row(scenario: Scenario, controller: str) -> dict:
    """One run's campaign metrics: METRICS and the estimator's RMS (None on ground truth)."""
    result = inprocess.run(scenario, controller)
    m = metrics(result)
    out = {k: m[k] for k in METRICS if k != "diverged"}
    out["diverged"] = diverged(result)
    out.update({k: m[k] for k in estimator_rms(result)})
    return out


def simulate(scenarios: Sequence[Scenario], controller: str,
             progress: Callable[[float], None] | None = None) -> dict[str, list]:
    """Every scenario under ``controller``, one after another; per-run metrics as columns (the
    form of bridge.campaign.engine.simulate, as lists: a metric a run lacks is None, as in its
    metrics.json)."""
    rows = []
    for i, sc in enumerate(scenarios):
        rows.append(row(sc, controller))
        if progress is not None:
            progress((i + 1) / len(scenarios))
    return {k: [r[k] for r in rows] for k in rows[0]}
