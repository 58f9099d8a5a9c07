"""Cost of one plant step: ``Plant.step()`` as built against a naive numpy RK4.

Both integrate the same Fossen 3-DOF model (Set B), the same held command and the
same 2-sinusoid disturbance from the same initial state; ``measure`` also reports
how far apart their final states are, so the comparison is like for like.

    python -m bridge.benchmarks.plant_step [--repeats 7] [--steps 20000]
"""

import argparse
import gc
import platform
import statistics
import time

import numpy as np

from bridge.results import spread
from plant_sim import Fossen3DOF, Plant, Sinusoids, coefficients, saturate

DT = 0.01
BOUNDS_U, BOUNDS_R = (-1.0, 2.0), (-0.75, 1.5)
COMMAND = (1.0, 0.3)  # phi_u N, phi_r N m: a steady turn
STATE0 = (0.0, 0.0, 0.0, 0.2, 0.0, 0.0)


def _disturbance():
    return Sinusoids([("u", 0.2, 0.5, 0.0), ("r", 0.05, 0.3, 1.0)])


class NumpyPlant:
    """Baseline: the textbook form with numpy arrays, M^-1 precomputed,
    nu' = M^-1 (tau + d - C(nu) nu - D(nu) nu), eta' = R(psi) nu."""

    def __init__(self, c, dt, tau, disturbance, state0):
        self.c = c
        self.minv = np.linalg.inv(np.array([[c.m11, 0.0, 0.0], [0.0, c.m22, c.m23], [0.0, c.m23, c.m33]]))
        self.dt = dt
        self.tau = np.array([tau[0], 0.0, tau[1]])
        self.disturbance = disturbance
        self.state = np.array(state0, dtype=float)
        self.k = 0

    def C(self, nu):
        c = self.c
        u, v, r = nu
        c13 = -(c.m22 * v + c.m23 * r)
        c23 = c.m11 * u
        return np.array([[0.0, 0.0, c13], [0.0, 0.0, c23], [-c13, -c23, 0.0]])

    def D(self, nu):
        c = self.c
        au, av, ar = np.abs(nu)
        return -np.array([
            [c.X_u + c.X_uu * au + c.X_uuu * au * au, 0.0, 0.0],
            [0.0, c.Y_v + c.Y_vv * av + c.Y_rv * ar, c.Y_r + c.Y_vr * av + c.Y_rr * ar],
            [0.0, c.N_v + c.N_vv * av + c.N_rv * ar, c.N_r + c.N_vr * av + c.N_rr * ar],
        ])

    def f(self, t, x):
        psi, nu = x[2], x[3:]
        cp, sp = np.cos(psi), np.sin(psi)
        rot = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
        d = np.array(self.disturbance(t))
        nu_dot = self.minv @ (self.tau + d - self.C(nu) @ nu - self.D(nu) @ nu)
        return np.concatenate((rot @ nu, nu_dot))

    def step(self):
        t, h, x = self.k * self.dt, self.dt, self.state
        k1 = self.f(t, x)
        k2 = self.f(t + h / 2, x + h / 2 * k1)
        k3 = self.f(t + h / 2, x + h / 2 * k2)
        k4 = self.f(t + h, x + h * k3)
        self.state = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.k += 1


def _built():
    p = Plant(Fossen3DOF(coefficients("B")), DT, BOUNDS_U, BOUNDS_R, disturbance=_disturbance(), state0=STATE0)
    p.set_command(*COMMAND)
    return p


def _naive():
    tau = (saturate(COMMAND[0], BOUNDS_U[1], BOUNDS_U[0]), saturate(COMMAND[1], BOUNDS_R[1], BOUNDS_R[0]))
    return NumpyPlant(coefficients("B"), DT, tau, _disturbance(), STATE0)


def _time_per_step_us(make, steps):
    plant = make()
    step = plant.step
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        start = time.perf_counter()
        for _ in range(steps):
            step()
        elapsed = time.perf_counter() - start
    finally:
        if gc_was_enabled:
            gc.enable()
    return elapsed / steps * 1e6, np.asarray(plant.state, dtype=float)


def measure(repeats: int = 7, steps: int = 20000) -> dict:
    """Microseconds per step, median and spread over ``repeats`` runs of ``steps``."""
    built, naive = [], []
    for _ in range(repeats):
        us, state_built = _time_per_step_us(_built, steps)
        built.append(us)
        us, state_naive = _time_per_step_us(_naive, steps)
        naive.append(us)
    return {
        "plant_step": spread(built, "_us"),
        "numpy_naive": spread(naive, "_us"),
        "speedup_median": statistics.median(naive) / statistics.median(built),
        "max_abs_state_difference": float(np.abs(state_built - state_naive).max()),
        "repeats": repeats,
        "steps": steps,
        "setup": f"Fossen3DOF Set B, RK4 dt={DT} s, 2-sinusoid disturbance, command {COMMAND}",
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args(argv)
    res = measure(args.repeats, args.steps)
    print(f"{res['setup']}; {res['repeats']} x {res['steps']} steps, Python {res['python']}")
    print(f"{'implementation':<22}{'median us':>11}{'min us':>9}{'max us':>9}")
    for key, label in (("plant_step", "Plant.step (floats)"), ("numpy_naive", "naive numpy RK4")):
        s = res[key]
        print(f"{label:<22}{s['median_us']:>11.2f}{s['min_us']:>9.2f}{s['max_us']:>9.2f}")
    print(f"speed-up (median): {res['speedup_median']:.1f}x; "
          f"final states agree to {res['max_abs_state_difference']:.1e}")


if __name__ == "__main__":
    main()
