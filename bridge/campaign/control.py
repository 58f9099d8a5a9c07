"""Every controller variant over many boats: the autopilot core's own compiled kernels
(`autopilot.backstepping.law`, `autopilot.actuator_model.actuators_applied`,
`autopilot.los_pid.los_pid_law`, `autopilot.trigger.dynamic_decide`, `noise_aware_decide` and
`static_decide`) run for each boat in the campaign engine's compiled loop (``control``).

Each boat's controller and triggers are built as its single run builds them
(`autopilot.node.build_autopilot`) and their arrays stacked into rows, one row per boat; nothing here is an
equation. A boat therefore computes exactly what its single run computes, bit for bit, with
one difference by design: the single form's guards against non-finite input (fault
counting, clamping beyond 1e6 m) are not run (a boat whose telemetry leaves the wire's
limits is marked diverged by the engine). The law's interval is clamped to ``dt_max`` as the
single form clamps it (`autopilot.command_filter.law_interval`): after an estimate failsafe
of the realistic boat the gap since the last control step is longer.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from autopilot.actuator_model import actuators_applied
from autopilot.backstepping import PSI_E, law
from autopilot.command_filter import law_interval
from autopilot.jit import jitable, kernel
from autopilot.los_pid import DT_MAX as LOS_DT_MAX, PSI_E as LOS_PSI_E, LosPid, los_pid_law
from autopilot.trigger import DYNAMIC, NOISE_AWARE, STATIC, dynamic_decide, noise_aware_decide, static_decide
from autopilot.node import build_autopilot
from bridge.scenario import Scenario

jitable(law_interval, inline=True)


@kernel(inline=True)
def _decide(kind, p, st, omega, held, t, dt):
    if kind == DYNAMIC:
        return dynamic_decide(p, st, omega, held, t, dt)
    if kind == NOISE_AWARE:
        return noise_aware_decide(p, st, omega, held, t, dt)
    if kind == STATIC:
        return static_decide(p, st, omega, held, t)
    return True


@kernel(inline=True)
def _triggers(kind, PU, SU, PR, SR, i, ou, orr, hu, hr, t, dt, fu, fr):
    """Both channels' triggers of boat ``i``; the held commands follow the events."""
    fu[i] = _decide(kind, PU[i], SU[i], ou, hu[i], t, dt)
    fr[i] = _decide(kind, PR[i], SR[i], orr, hr[i], t, dt)
    if fu[i]:
        hu[i] = ou
    if fr[i]:
        hr[i] = orr


@kernel
def control(i, t, dt, x, y, psi, u, v, r, xr, yr, xdr, ydr, los, P, PST, K, N, ST, WU, WR, S, AP, AS, SIG,
            hu, hr, kind, PU, SU, PR, SR, fu, fr, dt_max):
    """One sample of boat ``i``'s controller and triggers on its telemetry (x .. r) and reference
    (xr, yr, xdr, ydr), ``dt`` after its last (the law integrates over it clamped to its
    ``dt_max``, the triggers over all of it, as ``Autopilot.step``); the arguments after ``ydr`` are
    ``BatchAutopilot.arrays``. Writes the channels that fired into ``fu``, ``fr`` and the held
    commands into ``hu``, ``hr``."""
    dt_law = law_interval(dt, dt_max[i])
    if los:
        ou, orr, _ = los_pid_law(P[i], PST[i], SIG[i], xr, yr, x - xr, y - yr, psi, u, v, r, xdr, ydr, dt_law)
    else:
        tau_u = tau_r = 0.0
        if AP.shape[0] > 0 and dt_law > 0.0:  # the -aw variants: the actuator model of each boat (rows surge, yaw)
            tau_u, tau_r = actuators_applied(AP[i], AS[i], hu[i], hr[i], dt_law)
        ou, orr = law(K[i], N[i], ST[i], WU[i], WR[i], S[i], SIG[i], xr, yr, x - xr, y - yr, psi, u, v, r,
                      xdr, ydr, dt_law, hu[i], hr[i], tau_u, tau_r)
    _triggers(kind, PU, SU, PR, SR, i, ou, orr, hu, hr, t, dt, fu, fr)


def _rows(arrays: Sequence[np.ndarray], name: str) -> np.ndarray:
    shapes = {a.shape for a in arrays}
    if len(shapes) != 1:
        raise ValueError(f"{name}: every boat of a batch needs the same node counts, got {sorted(shapes)}")
    return np.stack(arrays)


class BatchAutopilot:
    """``autopilot.variants.Autopilot`` over many boats, as the rows ``arrays`` that the engine's
    compiled loop steps each boat with (``control``): ``held_u``, ``held_r`` the commands the
    actuators hold, ``fired_u``, ``fired_r`` the channels that fired at the boat's last sample,
    ``psi_e_column`` the column of the signals holding the heading error."""

    def __init__(self, scenarios: Sequence[Scenario], variant: str):
        aps = [build_autopilot(s, variant) for s in scenarios]  # what a single run builds
        n = len(scenarios)
        kind = aps[0].trigger_u.code
        triggers = tuple(np.stack([getattr(getattr(a, name), part) for a in aps])
                         for name in ("trigger_u", "trigger_r") for part in ("constants", "state"))
        los = isinstance(aps[0].controller, LosPid)
        empty = np.zeros((0, 0))
        if los:
            pid = (np.stack([a.controller.constants for a in aps]), np.stack([a.controller.state for a in aps]))
            backstepping = (empty,) * 6 + (np.zeros((0, 2, 10)), np.zeros((0, 2, 6)))
            sig = np.stack([a.controller.sig for a in aps])
        else:
            arrays = [a.controller.arrays for a in aps]
            models = [a.controller.actuator_model for a in aps if a.controller.actuator_model is not None]
            pid = (empty, empty)
            backstepping = tuple(_rows([getattr(a, name) for a in arrays], "rbf")
                                 for name in ("constants", "grid", "state", "W_u", "W_r", "scratch")) \
                + ((np.stack([m.constants for m in models]), np.stack([m.state for m in models])) if models
                   else (np.zeros((0, 2, 10)), np.zeros((0, 2, 6))))
            sig = np.stack([a.signals for a in arrays])
        self.psi_e_column = LOS_PSI_E if los else PSI_E
        self.held_u = np.zeros(n)
        self.held_r = np.zeros(n)
        self.fired_u = np.zeros(n, dtype=np.bool_)
        self.fired_r = np.zeros(n, dtype=np.bool_)
        self.dt_max = np.array([LOS_DT_MAX if los else s.gains.dt_max for s in scenarios])
        self.arrays = (los, *pid, *backstepping, sig, self.held_u, self.held_r, kind, *triggers,
                       self.fired_u, self.fired_r, self.dt_max)
