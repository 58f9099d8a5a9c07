"""Many CyberShip II plants as rows of arrays: each boat is the plant its single run builds
(`plant_sim.node.build_plant`), and the plant core's own functions (`plant_sim.dynamics.rk4_step`,
`plant_sim.disturbance.sines`, `plant_sim.thrusters.thruster_step`,
`plant_sim.saturation.erf_saturation`, plain Python) are compiled (`autopilot.jit.jitable`)
into ``advance``, which the campaign engine's loop over boats (`bridge.campaign.engine._fly`)
calls for each boat.

Each boat keeps its own model constants, current, bounds, initial state, disturbance and
thrusters; all share the step ``dt``, the model and the time grid. A boat's disturbance is
laid out as its parts (sinusoids, random multisine), each with its own number of components
per channel, so each boat's d(t) is the sum its single plant forms, in the same order, and
its trajectory equals its single plant's bit for bit.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from autopilot.jit import jitable, kernel
from bridge.scenario import Scenario
from plant_sim import dynamics, disturbance, saturation, thrusters
from plant_sim.disturbance import NoDisturbance, Sinusoids, Sum
from plant_sim.node import build_plant

for _fn in (dynamics.fossen_accel, dynamics.paper_eq7_accel, disturbance.sines, saturation.erf_saturation,
            thrusters.thruster_step):
    jitable(_fn, inline=True)
for _fn in (dynamics.rates, dynamics.rk4_step):
    jitable(_fn)
rates, rk4_step, sines, erf_saturation, thruster_step = (dynamics.rates, dynamics.rk4_step, disturbance.sines,
                                                         saturation.erf_saturation, thrusters.thruster_step)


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
def _disturbance(A, W, P, NC, i, t):
    """(d_u, d_v, d_r) of boat ``i`` at ``t``: its parts' sums added in order (``Sum``), each of
    the part's ``NC`` components on that channel."""
    d_u = d_v = d_r = 0.0
    for part in range(A.shape[0]):
        n = NC[part, 0, i]
        d_u += sines(A[part, 0, i, :n], W[part, 0, i, :n], P[part, 0, i, :n], t)
        n = NC[part, 1, i]
        d_v += sines(A[part, 1, i, :n], W[part, 1, i, :n], P[part, 1, i, :n], t)
        n = NC[part, 2, i]
        d_r += sines(A[part, 2, i, :n], W[part, 2, i, :n], P[part, 2, i, :n], t)
    return d_u, d_v, d_r


@kernel(inline=True)
def _thrust(TH, F, i, c, phi, bounds):
    """Channel ``c`` (0 surge, 1 yaw) of boat ``i``: one step of its thruster, then eq. (4)."""
    p = TH[i, c]
    F[i, c] = f = thruster_step(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], F[i, c], phi)
    return erf_saturation(f, bounds[i, 2 * c + 1], bounds[i, 2 * c])


@kernel(inline=True)
def advance(i, k0, steps, model, K, current, V, tau, A, W, P, NC, X, dt, thrust, TH, F, phi, bounds):
    """``steps`` RK4 steps of boat ``i`` (row i of X, its state) from step ``k0``; a boat with
    thrusters (``thrust[i]``) steps them before each RK4 step (``Plant.step``). The arguments
    after ``steps`` are ``BatchPlant.arrays``."""
    x, y, psi, u, v, r = X[i]
    vx, vy = V[i, 0], V[i, 1]
    tau_u, tau_r = tau[i, 0], tau[i, 1]
    for j in range(steps):
        if thrust[i]:
            tau_u = tau[i, 0] = _thrust(TH, F, i, 0, phi[i, 0], bounds)
            tau_r = tau[i, 1] = _thrust(TH, F, i, 1, phi[i, 1], bounds)
        t = 0.0 + (k0 + j) * dt  # Plant.step: t = t0 + k dt
        du0, dv0, dr0 = _disturbance(A, W, P, NC, i, t)
        duh, dvh, drh = _disturbance(A, W, P, NC, i, t + 0.5 * dt)
        du1, dv1, dr1 = _disturbance(A, W, P, NC, i, t + dt)
        x, y, psi, u, v, r = rk4_step(model, K[i], current[i], vx, vy, x, y, psi, u, v, r, tau_u, tau_r,
                                      du0, dv0, dr0, duh, dvh, drh, du1, dv1, dr1, dt)
    X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5] = x, y, psi, u, v, r


class BatchPlant:
    """Rows of every boat: ``X`` the state (x, y, psi, u, v, r), ``phi`` the held command, ``tau``
    the applied force and moment, ``bounds`` (tau_minus_u, tau_plus_u, tau_minus_r, tau_plus_r);
    ``thrust`` which boats have thrusters (``TH`` their constants, ``F`` their outputs);
    ``arrays`` what the engine's compiled loop steps a boat with (``advance``). The engine sets
    ``phi`` and, for a boat without thrusters, ``tau``."""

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
        self.thrust = np.array([p.thrusters is not None for p in plants], dtype=np.bool_)
        self.TH = np.zeros((n, 2, 8))
        self.F = np.zeros((n, 2))
        for i, p in enumerate(plants):
            for c, th in enumerate(p.thrusters or ()):
                self.TH[i, c] = th.constants
                self.F[i, c] = th.f
        self.X = np.array([p.state for p in plants]).reshape(n, 6)
        parts = [_parts(p.disturbance) for p in plants]
        n_parts = max((len(q) for q in parts), default=0)
        n_comp = max((len(ch[0]) for q in parts for part in q for ch in part.channels), default=0)
        self.A, self.W, self.P = (np.zeros((n_parts, 3, n, n_comp)) for _ in range(3))
        self.NC = np.zeros((n_parts, 3, n), dtype=np.int64)
        for i, q in enumerate(parts):
            for j, part in enumerate(q):
                for c, (a, w, p) in enumerate(part.channels):
                    self.NC[j, c, i] = len(a)
                    self.A[j, c, i, :len(a)], self.W[j, c, i, :len(a)], self.P[j, c, i, :len(a)] = a, w, p
        self.phi = np.zeros((n, 2))
        self.tau = np.array([p.tau for p in plants]).reshape(n, 2)

    @property
    def arrays(self) -> tuple:
        """What ``advance`` takes after its step arguments."""
        return (self.model, self.K, self.current, self.V, self.tau, self.A, self.W, self.P, self.NC, self.X,
                self.dt, self.thrust, self.TH, self.F, self.phi, self.bounds)


@kernel
def body_rates(i, t, model, K, current, V, tau, A, W, P, NC, X):
    """(u', v') of boat ``i`` now, with its applied force and the sea at ``t``
    (``Plant.acceleration``'s derivative: what its accelerometer feels)."""
    _, _, psi, u, v, r = X[i]
    du, dv, dr = _disturbance(A, W, P, NC, i, t)
    _, _, ud, vd, _ = rates(model, K[i], current[i], V[i, 0], V[i, 1], psi, u, v, r, tau[i, 0] + du, dv,
                            tau[i, 1] + dr)
    return ud, vd
