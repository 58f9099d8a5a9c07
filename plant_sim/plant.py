"""The simulated boat: held command, saturated actuators, fixed-step RK4."""

import math

from .disturbance import NoDisturbance
from .saturation import saturate
from .sensors import body_acceleration
from .thrusters import Thruster


class Plant:
    """CyberShip II plant stepped with fixed-step RK4.

    ``model``: a model instance (``Fossen3DOF`` or ``PaperEq7``); ``bounds_u`` and
    ``bounds_r`` are ``(tau_minus, tau_plus)`` for surge (N) and yaw (N m);
    ``disturbance``: a ``d(t)`` model (default none); ``current``: optional constant
    NED current ``(V_c m/s, beta_c rad)``, applied with ``model.with_current``;
    ``thrusters``: optional ``(ThrusterParams surge, ThrusterParams yaw)``.

    The command ``phi`` is held between ``set_command`` calls and the applied
    ``tau = saturate(phi)`` is constant over each step (zero-order hold). With thrusters
    the applied ``tau = saturate(f)``, ``f`` the thrusters' output after one step of their
    dynamics (``plant_sim.thrusters``), taken at the start of each step.
    """

    def __init__(self, model, dt, bounds_u, bounds_r, disturbance=None,
                 state0=(0.0,) * 6, t0=0.0, current=None, thrusters=None):
        dt, t0 = float(dt), float(t0)
        if not (math.isfinite(dt) and dt > 0.0 and math.isfinite(t0)):
            raise ValueError(f"need finite dt > 0 and finite t0, got dt={dt!r}, t0={t0!r}")
        state = tuple(float(s) for s in state0)
        if len(state) != 6 or not all(map(math.isfinite, state)):
            raise ValueError(f"state0 must be 6 finite numbers (x, y, psi, u, v, r), got {state0!r}")
        if current is not None:
            if model.current is not None and model.current[0] != 0.0:
                raise ValueError("current given both to the model and to the Plant")
            model = model.with_current(current)
        self.model = model
        self.dt = dt
        self.t0 = t0
        self.bounds_u = (float(bounds_u[0]), float(bounds_u[1]))
        self.bounds_r = (float(bounds_r[0]), float(bounds_r[1]))
        self.disturbance = NoDisturbance() if disturbance is None else disturbance
        self.state = state
        self.k = 0
        self.t = t0
        self.phi = (0.0, 0.0)
        self.tau = (self._saturate_u(0.0), self._saturate_r(0.0))  # also checks the bounds
        self._rk4 = model.rk4
        self.thrusters = None if thrusters is None else (Thruster(thrusters[0], dt, self.bounds_u),
                                                                    Thruster(thrusters[1], dt, self.bounds_r))

    def _saturate_u(self, phi_u):
        return saturate(phi_u, self.bounds_u[1], self.bounds_u[0])

    def _saturate_r(self, phi_r):
        return saturate(phi_r, self.bounds_r[1], self.bounds_r[0])

    def set_command(self, phi_u, phi_r):
        """Hold the command (phi_u N, phi_r N m) from now on; the actuators apply
        ``tau = saturate(phi)``. ValueError on NaN/inf (phi and tau unchanged)."""
        phi_u, phi_r = float(phi_u), float(phi_r)
        if not (math.isfinite(phi_u) and math.isfinite(phi_r)):
            raise ValueError(f"command must be finite, got ({phi_u!r}, {phi_r!r})")
        self.phi = (phi_u, phi_r)
        if self.thrusters is None:
            self.tau = (self._saturate_u(phi_u), self._saturate_r(phi_r))

    def acceleration(self) -> tuple[float, float]:
        """What a horizontal accelerometer at the origin of the body frame reads now (m/s^2,
        body axes): the inertial acceleration `(u' - r v, v' + r u)` (3-DOF: no gravity)."""
        tau_u, tau_r = self.tau
        _, _, _, u, v, r = self.state
        _, _, _, ud, vd, _ = self.model.derivative(self.state, tau_u, tau_r, *self.disturbance(self.t))
        return body_acceleration(u, v, r, ud, vd)

    def step(self):
        """Advance one RK4 step of dt with tau held; returns the new state."""
        if self.thrusters is not None:
            thr_u, thr_r = self.thrusters
            phi_u, phi_r = self.phi
            self.tau = (self._saturate_u(thr_u.step(phi_u)), self._saturate_r(thr_r.step(phi_r)))
        tau_u, tau_r = self.tau
        self.state = state = self._rk4(self.state, tau_u, tau_r, self.t, self.dt, self.disturbance)
        self.k = k = self.k + 1
        self.t = self.t0 + k * self.dt
        return state
