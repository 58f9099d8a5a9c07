"""Every controller variant over many boats: the autopilot core's own compiled kernels
(`autopilot.backstepping.law`, `autopilot.actuator_model.actuators_applied`,
`autopilot.los_pid.los_pid_law`, `autopilot.trigger.dynamic_decide`, `noise_aware_decide` and
`static_decide`) run in one compiled loop over boats.

Each boat's controller and triggers are built as its single run builds them
(`autopilot.node.build_autopilot`) and their arrays stacked into rows, one row per boat; nothing here is an
equation. A boat therefore computes exactly what its single run computes, bit for bit, with
two differences by design: the single form's guards against non-finite input (fault
counting, clamping beyond 1e6 m) are not run (a boat whose telemetry leaves the wire's
limits is marked diverged by the engine), and ``dt`` is not clamped to ``dt_max`` (the
campaign refuses a sample period above it).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from autopilot.actuator_model import actuators_applied
from autopilot.backstepping import PSI_E, law
from autopilot.jit import kernel
from autopilot.los_pid import PSI_E as LOS_PSI_E, LosPid, los_pid_law
from autopilot.trigger import DYNAMIC, NOISE_AWARE, STATIC, dynamic_decide, noise_aware_decide, static_decide
from autopilot.node import build_autopilot
from autopilot.variants import sample_interval
from bridge.scenario import Scenario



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
def _step_backstepping(K, N, ST, WU, WR, S, AP, AS, SIG, x, y, psi, u, v, r, ref, dt, hu, hr,
                       kind, PU, SU, PR, SR, t, fu, fr):
    aw = AP.shape[0] > 0  # the -aw variants: the actuator model of each boat (rows surge, yaw)
    for i in range(x.shape[0]):
        xr, yr = ref[0, i], ref[1, i]
        tau_u = tau_r = 0.0
        if aw and dt > 0.0:
            tau_u, tau_r = actuators_applied(AP[i], AS[i], hu[i], hr[i], dt)
        ou, orr = law(K[i], N[i], ST[i], WU[i], WR[i], S[i], SIG[i], xr, yr, x[i] - xr, y[i] - yr, psi[i], u[i],
                      v[i], r[i], ref[2, i], ref[3, i], dt, hu[i], hr[i], tau_u, tau_r)
        _triggers(kind, PU, SU, PR, SR, i, ou, orr, hu, hr, t, dt, fu, fr)


@kernel
def _step_los_pid(P, ST, SIG, x, y, psi, u, v, r, ref, dt, hu, hr, kind, PU, SU, PR, SR, t, fu, fr):
    for i in range(x.shape[0]):
        xr, yr = ref[0, i], ref[1, i]
        ou, orr, _ = los_pid_law(P[i], ST[i], SIG[i], xr, yr, x[i] - xr, y[i] - yr, psi[i], u[i], v[i], r[i],
                                 ref[2, i], ref[3, i], dt)
        _triggers(kind, PU, SU, PR, SR, i, ou, orr, hu, hr, t, dt, fu, fr)


def _rows(arrays: Sequence[np.ndarray], name: str) -> np.ndarray:
    shapes = {a.shape for a in arrays}
    if len(shapes) != 1:
        raise ValueError(f"{name}: every boat of a batch needs the same node counts, got {sorted(shapes)}")
    return np.stack(arrays)


class BatchAutopilot:
    """``autopilot.variants.Autopilot`` over many boats: ``step(t, state, ref) -> (fired_u, fired_r)``;
    ``held_u``, ``held_r`` are the commands the actuators hold after the step, ``psi_e`` the
    heading errors of the step."""

    def __init__(self, scenarios: Sequence[Scenario], variant: str):
        aps = [build_autopilot(s, variant) for s in scenarios]  # what a single run builds
        self.kind = aps[0].trigger_u.code
        self.triggers = tuple(np.stack([getattr(getattr(a, name), part) for a in aps])
                              for name in ("trigger_u", "trigger_r") for part in ("constants", "state"))
        self.los_pid = isinstance(aps[0].controller, LosPid)
        if self.los_pid:
            self.law = (np.stack([a.controller.constants for a in aps]), np.stack([a.controller.state for a in aps]))
            self.sig = np.stack([a.controller.sig for a in aps])
        else:
            arrays = [a.controller.arrays for a in aps]
            models = [a.controller.actuator_model for a in aps if a.controller.actuator_model is not None]
            self.law = tuple(_rows([getattr(a, name) for a in arrays], "rbf")
                             for name in ("constants", "grid", "state", "W_u", "W_r", "scratch")) \
                + ((np.stack([m.constants for m in models]), np.stack([m.state for m in models])) if models
                   else (np.zeros((0, 2, 10)), np.zeros((0, 2, 6))))
            self.sig = np.stack([a.signals for a in arrays])
        n = len(scenarios)
        self.held_u = np.zeros(n)
        self.held_r = np.zeros(n)
        self.fired_u = np.zeros(n, dtype=np.bool_)
        self.fired_r = np.zeros(n, dtype=np.bool_)
        self._t_prev = None

    @property
    def psi_e(self) -> np.ndarray:
        return self.sig[:, LOS_PSI_E if self.los_pid else PSI_E]

    def step(self, t: float, state: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample of every boat: ``state`` rows x, y, psi, u, v, r and ``ref`` rows x_r, y_r,
        xd_r, yd_r (float arrays, one column per boat). Returns the channels that fired (arrays
        the next step overwrites)."""
        dt = sample_interval(self._t_prev, t)
        self._t_prev = t
        x, y, psi, u, v, r = state
        fu, fr = self.fired_u, self.fired_r
        args = (x, y, psi, u, v, r, ref, float(dt), self.held_u, self.held_r, self.kind, *self.triggers,
                float(t), fu, fr)
        if self.los_pid:
            _step_los_pid(*self.law, self.sig, *args)
        else:
            _step_backstepping(*self.law, self.sig, *args)
        return fu, fr
