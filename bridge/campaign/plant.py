"""Many CyberShip II plants stepped at once: each boat is the plant its single run builds
(`plant_sim.node.build_plant`), and the plant core's own functions (`plant_sim.dynamics.rk4_step`,
`plant_sim.disturbance.sines`, `plant_sim.saturation.erf_saturation`, plain Python) are
compiled into one loop over boats (`autopilot.jit.jitable`).

Each boat keeps its own model constants, current, bounds, initial state and disturbance; all
share the step ``dt``, the model and the time grid. A boat's disturbance is laid out as its
parts (sinusoids, random multisine) of components padded to one length: a padded component
has amplitude 0 and adds exactly 0, so each boat's d(t) is the sum its single plant forms,
in the same order, and its trajectory equals its single plant's bit for bit.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from autopilot.jit import jitable, kernel
from bridge.scenario import Scenario
from plant_sim import dynamics, disturbance, saturation
from plant_sim.disturbance import NoDisturbance, Sinusoids, Sum
from plant_sim.node import build_plant

for _fn in (dynamics.fossen_accel, dynamics.paper_eq7_accel, disturbance.sines, saturation.erf_saturation):
    jitable(_fn, inline=True)
for _fn in (dynamics.rates, dynamics.rk4_step):
    jitable(_fn)
rk4_step, sines, erf_saturation = dynamics.rk4_step, disturbance.sines, saturation.erf_saturation


def _parts(d) -> list[Sinusoids]:
    """The sinusoid parts of a single plant's disturbance, in its order of summation."""
    if isinstance(d, NoDisturbance):
        return []
    if isinstance(d, Sum):
        return [q for p in d.parts for q in _parts(p)]
    if isinstance(d, Sinusoids):
        return [d]
    raise ValueError(f"the batch engine has no array form of the disturbance {d!r}")


@kernel(inline=True)
def _disturbance(A, W, P, i, t):
    """(d_u, d_v, d_r) of boat ``i`` at ``t``: its parts' sums added in order (``Sum``)."""
    d_u = d_v = d_r = 0.0
    for part in range(A.shape[0]):
        d_u += sines(A[part, 0, i], W[part, 0, i], P[part, 0, i], t)
        d_v += sines(A[part, 1, i], W[part, 1, i], P[part, 1, i], t)
        d_r += sines(A[part, 2, i], W[part, 2, i], P[part, 2, i], t)
    return d_u, d_v, d_r


@kernel
def _advance(model, K, current, V, tau, A, W, P, X, k0, dt, steps):
    """``steps`` RK4 steps of every boat from step ``k0``: row i of X is boat i's state."""
    for i in range(X.shape[0]):
        x, y, psi, u, v, r = X[i]
        vx, vy = V[i, 0], V[i, 1]
        tau_u, tau_r = tau[i, 0], tau[i, 1]
        for j in range(steps):
            t = 0.0 + (k0 + j) * dt  # Plant.step: t = t0 + k dt
            du0, dv0, dr0 = _disturbance(A, W, P, i, t)
            duh, dvh, drh = _disturbance(A, W, P, i, t + 0.5 * dt)
            du1, dv1, dr1 = _disturbance(A, W, P, i, t + dt)
            x, y, psi, u, v, r = rk4_step(model, K[i], current[i], vx, vy, x, y, psi, u, v, r, tau_u, tau_r,
                                          du0, dv0, dr0, duh, dvh, drh, du1, dv1, dr1, dt)
        X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5] = x, y, psi, u, v, r


@kernel
def _command(mask, phi, bounds, tau):
    """Boats in ``mask`` hold the new command: tau = eq. (4) of phi (``Plant.set_command``)."""
    for i in range(mask.shape[0]):
        if mask[i]:
            tau[i, 0] = erf_saturation(phi[i, 0], bounds[i, 1], bounds[i, 0])
            tau[i, 1] = erf_saturation(phi[i, 1], bounds[i, 3], bounds[i, 2])


class BatchPlant:
    """``state`` = (x, y, psi, u, v, r) arrays; ``set_command(mask, phi_u, phi_r)``; ``advance(n)``."""

    def __init__(self, scenarios: Sequence[Scenario]):
        plants = [build_plant(s) for s in scenarios]  # what a single run builds
        n = len(plants)
        self.n = n
        self.dt = plants[0].dt
        self.model = plants[0].model.code
        self.K = np.array([p.model.constants for p in plants])
        self.current = np.array([p.model.has_current for p in plants], dtype=np.bool_)
        self.V = np.array([p.model.current_ned for p in plants]).reshape(n, 2)
        self.bounds = np.array([(*p.bounds_u, *p.bounds_r) for p in plants]).reshape(n, 4)
        self.tau_minus_u, self.tau_plus_u, self.tau_minus_r, self.tau_plus_r = self.bounds.T
        self.X = np.array([p.state for p in plants]).reshape(n, 6)
        parts = [_parts(p.disturbance) for p in plants]
        n_parts = max((len(q) for q in parts), default=0)
        n_comp = max((len(ch[0]) for q in parts for part in q for ch in part.channels), default=0)
        self.A, self.W, self.P = (np.zeros((n_parts, 3, n, n_comp)) for _ in range(3))
        for i, q in enumerate(parts):
            for j, part in enumerate(q):
                for c, (a, w, p) in enumerate(part.channels):
                    self.A[j, c, i, :len(a)], self.W[j, c, i, :len(a)], self.P[j, c, i, :len(a)] = a, w, p
        self.k = 0
        self.t = 0.0
        self.phi = np.zeros((n, 2))
        self.tau = np.array([p.tau for p in plants]).reshape(n, 2)

    @property
    def state(self) -> tuple[np.ndarray, ...]:
        return tuple(self.X.T)

    @property
    def tau_u(self) -> np.ndarray:
        return self.tau[:, 0]

    @property
    def tau_r(self) -> np.ndarray:
        return self.tau[:, 1]

    def set_command(self, mask: np.ndarray, phi_u: np.ndarray, phi_r: np.ndarray) -> None:
        """Boats in ``mask`` hold the new command (``Plant.set_command``: tau = saturate(phi))."""
        self.phi[mask, 0] = phi_u[mask]
        self.phi[mask, 1] = phi_r[mask]
        _command(mask, self.phi, self.bounds, self.tau)

    def advance(self, steps: int) -> None:
        _advance(self.model, self.K, self.current, self.V, self.tau, self.A, self.W, self.P, self.X, self.k,
                 self.dt, steps)
        self.k += steps
        self.t = 0.0 + self.k * self.dt
