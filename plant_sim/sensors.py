"""What a real boat measures instead of its state: GNSS, heading and an IMU.

Pure and seeded: `Sensors(period, seed, gnss, heading, imu)` draws every noise sample
from its own `numpy.random.Generator` (one stream per sensor, spawned from `seed`), so a
seed gives the same readings on every transport and every run. `read(k, t, state)` is
called once per telemetry sample `k` (time `t`, true state `(x, y, psi, u, v, r)`) and
returns a `Reading` with whatever is due at that sample; a sensor of rate `f` fires every
`round(1 / (f period))` samples (the rate must be the sample rate over an integer).

Models (docs/plant.md has the numbers and their sources):

- GNSS position: truth + a first-order Gauss-Markov error (`drift_std`, `drift_time`:
  multipath and atmosphere, slow) + white noise (`position_std`) per horizontal axis;
  NED velocity: truth + white noise (`velocity_std`). A fix is valid at the sample it is
  taken and delivered `latency` later (rounded to a sample); during an outage
  (`outage_starts`, each `outage_duration` long) the receiver reports no fix.
- heading: `psi + bias + white noise`, from a dual-antenna GNSS (carried with the fix, so
  at the GNSS rate and lost with it) or from a compass (its own rate).
- IMU (gyro yaw rate and horizontal accelerometer, at one rate): each axis `truth + b +
  white noise`, the bias a random walk: a noise density `noise_density` (unit/sqrt(Hz))
  gives a per-sample standard deviation `noise_density sqrt(rate)`, a bias random walk
  density `bias_walk` (unit/s/sqrt(Hz)) a bias increment of standard deviation
  `bias_walk sqrt(1/rate)` per sample (the discrete forms of the continuous densities, as
  in IEEE Std 952 / Kalibr's IMU noise model). The accelerometer reads the body-axis
  inertial acceleration `(u' - r v, v' + r u)` (3-DOF: no tilt, no gravity).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap(angle: float) -> float:
    """An angle in (-pi, pi]."""
    a = float(np.fmod(angle + math.pi, TWO_PI))  # C fmod (numba, which compiles this for a batch, has no math.fmod)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


# Normal draws per reading, in the order the classes below take them (a campaign's batch
# takes them ahead, bridge.campaign.sensing, and checks that it used exactly these):
GNSS_DRIFT_DRAWS = 2  # every fix: the drift's step, North then East (also in an outage)
GNSS_FIX_DRAWS = 4  # a fix outside an outage: position North, East, velocity North, East (after the heading's one)
HEADING_DRAWS = 1  # a dual-antenna heading with the fix, or a compass reading
IMU_DRAWS = 6  # gyro walk, gyro noise, then each accelerometer axis walk, noise

# The sensors' equations, plain functions of numbers (the noise samples `n*` drawn by the
# caller in the order the classes below draw them): the single run's classes call them, and
# a campaign's batch compiles them into its loop over boats (bridge.campaign.sensing).
def gauss_markov(a: float, w: float, e: float, n: float) -> float:
    """One step of a first-order Gauss-Markov error: e <- a e + w n."""
    return a * e + w * n


def gnss_reading(x, y, psi, u, v, ex, ey, sp, sv, n_x, n_y, n_vn, n_ve):
    """A fix's NED position (truth + drift + white noise) and velocity (truth + white noise)."""
    c, s = math.cos(psi), math.sin(psi)
    return x + ex + sp * n_x, y + ey + sp * n_y, u * c - v * s + sv * n_vn, u * s + v * c + sv * n_ve


def heading_reading(psi: float, bias: float, std: float, n: float) -> float:
    """A heading sensor's reading: psi + bias + white noise, wrapped."""
    return wrap(psi + bias + std * n)


def inertial_reading(truth, bias, walk_std, noise_std, n_walk, n_noise):
    """One inertial axis: (the bias after its random-walk step, truth + bias + white noise)."""
    bias = bias + walk_std * n_walk
    return bias, truth + bias + noise_std * n_noise


def body_acceleration(u, v, r, ud, vd):
    """What a horizontal accelerometer at the body origin reads: (u' - r v, v' + r u) (3-DOF)."""
    return ud - r * v, vd + r * u


@dataclass(frozen=True)
class Fix:
    """One GNSS solution, valid at `t` (s). `valid` False: no fix (an outage)."""

    t: float
    valid: bool
    x: float = 0.0  # North, m
    y: float = 0.0  # East, m
    vn: float = 0.0  # m/s
    ve: float = 0.0  # m/s
    heading: float | None = None  # rad, dual-antenna heading; None: not available


@dataclass(frozen=True)
class Reading:
    """What the sensors give at one sample: IMU and compass (None when not due) and
    the GNSS fixes delivered at this sample."""

    t: float
    gyro: float | None
    accel: tuple[float, float] | None
    compass: float | None
    fixes: tuple[Fix, ...]

    @property
    def imu(self) -> tuple[float, float, float] | None:
        """(gyro, a_x, a_y), or None when the IMU did not read."""
        return None if self.gyro is None else (self.gyro, *self.accel)

    @property
    def fix_tuples(self) -> list[tuple]:
        """The fixes as (t, valid, x, y, vn, ve, heading)."""
        return [(f.t, f.valid, f.x, f.y, f.vn, f.ve, f.heading) for f in self.fixes]


def every(rate: float, period: float, what: str) -> int:
    """Samples between two readings of a sensor of `rate` Hz; ValueError if the rate is not
    the sample rate (1/period) over an integer."""
    n = round(1.0 / (rate * period))
    if n < 1 or abs(n * rate * period - 1.0) > 1e-6:
        prefix = f"{what}: " if what else ""
        raise ValueError(f"{prefix}{rate:g} Hz is not the sample rate {1.0 / period:g} Hz over an integer")
    return n


class Gnss:
    """GNSS receiver (position, NED velocity, optionally dual-antenna heading)."""

    def __init__(self, rng: np.random.Generator, period: float, rate: float, latency: float,
                 position_std: float, velocity_std: float, drift_std: float, drift_time: float,
                 outage_starts=(), outage_duration: float = 0.0, heading_std: float | None = None,
                 heading_bias: float = 0.0):
        self.rng = rng
        self.every = every(rate, period, "gnss.rate")
        self.delay = int(round(latency / period))
        self.position_std = position_std
        self.velocity_std = velocity_std
        dt = self.every * period
        # Gauss-Markov: e <- a e + w, stationary standard deviation drift_std
        self.drift_a = math.exp(-dt / drift_time) if drift_time > 0 else 0.0
        self.drift_w = drift_std * math.sqrt(1.0 - self.drift_a ** 2)
        self.drift = (drift_std * rng.standard_normal(), drift_std * rng.standard_normal())
        self.outages = tuple((float(s), float(s) + outage_duration) for s in outage_starts)
        self.heading_std = heading_std
        self.heading_bias = heading_bias
        self.queue: deque[tuple[int, Fix]] = deque()

    def in_outage(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.outages)

    def _measure(self, t: float, state) -> Fix:
        x, y, psi, u, v, _ = state
        n = self.rng.standard_normal
        ex, ey = self.drift
        self.drift = (gauss_markov(self.drift_a, self.drift_w, ex, n()), gauss_markov(self.drift_a, self.drift_w, ey, n()))
        if self.in_outage(t):
            return Fix(t, False)
        heading = None
        if self.heading_std is not None:
            heading = heading_reading(psi, self.heading_bias, self.heading_std, n())
        return Fix(t, True, *gnss_reading(x, y, psi, u, v, ex, ey, self.position_std, self.velocity_std,
                                          n(), n(), n(), n()), heading)

    def read(self, k: int, t: float, state) -> tuple[Fix, ...]:
        if k % self.every == 0:
            self.queue.append((k + self.delay, self._measure(t, state)))
        out = []
        q = self.queue
        while q and q[0][0] <= k:
            out.append(q.popleft()[1])
        return tuple(out)


class Inertial:
    """One inertial axis: white noise and a random-walk bias."""

    def __init__(self, rng: np.random.Generator, rate: float, noise_density: float, bias0: float,
                 bias_walk: float):
        self.n = rng.standard_normal
        self.noise_std = noise_density * math.sqrt(rate)
        self.walk_std = bias_walk * math.sqrt(1.0 / rate)
        self.bias = bias0

    def read(self, truth: float) -> float:
        n = self.n
        self.bias, out = inertial_reading(truth, self.bias, self.walk_std, self.noise_std, n(), n())
        return out


class Imu:
    """Yaw-rate gyro and two-axis horizontal accelerometer sampled together."""

    def __init__(self, rng: np.random.Generator, period: float, p: dict):
        rate = p["rate"]
        self.rng = rng
        self.every = every(rate, period, "imu.rate")
        self.gyro = Inertial(rng, rate, p["noise_density"], p["bias0"], p["bias_walk"])
        self.accel = [Inertial(rng, rate, p["accel_noise_density"], b, p["accel_bias_walk"])
                      for b in p["accel_bias0"]]

    def read(self, k: int, r: float, acceleration) -> tuple[float | None, tuple[float, float] | None]:
        if k % self.every:
            return None, None
        ax, ay = acceleration()
        return self.gyro.read(r), (self.accel[0].read(ax), self.accel[1].read(ay))


class Compass:
    """Magnetic heading with a constant bias (motor and hull interference) and white noise."""

    def __init__(self, rng: np.random.Generator, period: float, rate: float, std: float, bias: float):
        self.rng = rng
        self.every = every(rate, period, "heading.rate")
        self.std = std
        self.bias = bias

    def read(self, k: int, psi: float) -> float | None:
        if k % self.every:
            return None
        return heading_reading(psi, self.bias, self.std, self.rng.standard_normal())


class Sensors:
    """The boat's sensor suite; see the module docstring. `gnss`, `heading`, `imu` are the
    scenario's `[sensors.*]` tables as plain mappings."""

    def __init__(self, period: float, seed: int, gnss: dict, heading: dict, imu: dict):
        rng_gnss, rng_heading, rng_imu = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
        dual = heading["source"] == "gnss"
        self.gnss = Gnss(rng_gnss, period, gnss["rate"], gnss["latency"], gnss["position_std"],
                         gnss["velocity_std"], gnss["drift_std"], gnss["drift_time"], gnss["outage_starts"],
                         gnss["outage_duration"], heading["std"] if dual else None, heading["bias"])
        self.compass = None if dual else Compass(rng_heading, period, heading["rate"], heading["std"],
                                                 heading["bias"])
        self.imu = Imu(rng_imu, period, imu)

    def read(self, k: int, t: float, state, acceleration) -> Reading:
        """The readings due at sample `k`; `acceleration()` gives the true body-axis
        acceleration (called only when the IMU is due)."""
        compass = self.compass.read(k, state[2]) if self.compass is not None else None
        gyro, accel = self.imu.read(k, state[5], acceleration)
        return Reading(t, gyro, accel, compass, self.gnss.read(k, t, state))
