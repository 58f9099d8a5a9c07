"""Bounded environmental disturbances ``d(t) -> (d_u, d_v, d_r)`` (N, N, N m).

Each model is a pure function of time (the RK4 stages evaluate it at t, t + dt/2
and t + dt) with a ``bound = (b_u, b_v, b_r)`` such that ``|d_i(t)| <= b_i`` for
every t, also in floating point:

* ``math.sin`` returns values in [-1, 1], so ``|fl(a * sin(.))| <= |a|``;
* the bound adds the ``|a|`` in the same order as the call adds the terms, and
  round-to-nearest is monotone and odd, so by induction every partial sum obeys
  ``|fl(S_k)| <= fl(B_k)``. ``Sum`` repeats the argument over its parts.
"""

import math

import numpy as np

_CHANNELS = ("u", "v", "r")
_sin = math.sin


def sines(amplitude, omega, phase, t):
    """``sum_j a_j sin(w_j t + p_j)``, added in component order (a campaign's batch compiles
    the same function; a padded component of amplitude 0 adds exactly 0)."""
    d = 0.0
    for j in range(len(amplitude)):
        d += amplitude[j] * _sin(omega[j] * t + phase[j])
    return d


def _bound_of(terms):
    b = 0.0
    for a, _, _ in terms:
        b += abs(a)
    return b


class Sinusoids:
    """Sum of sinusoids; each component ``(channel, amplitude, omega, phase)``
    with channel 'u', 'v' or 'r', amplitude in N (N m for 'r'), omega in rad/s,
    phase in rad: ``d_channel(t) += amplitude * sin(omega t + phase)``."""

    def __init__(self, components):
        per_channel = {ch: [] for ch in _CHANNELS}
        for comp in components:
            channel, amplitude, omega, phase = comp
            if channel not in per_channel:
                raise ValueError(f"channel must be one of {_CHANNELS}, got {channel!r}")
            a, w, p = float(amplitude), float(omega), float(phase)
            if not all(map(math.isfinite, (a, w, p))):
                raise ValueError(f"non-finite sinusoid component {comp!r}")
            per_channel[channel].append((a, w, p))
        self.components = tuple(
            (ch, a, w, p) for ch in _CHANNELS for a, w, p in per_channel[ch]
        )
        # per channel u, v, r: (amplitudes, omegas, phases)
        self.channels = tuple(tuple(zip(*per_channel[ch])) or ((), (), ()) for ch in _CHANNELS)
        self.bound = tuple(_bound_of(per_channel[ch]) for ch in _CHANNELS)

    def __call__(self, t):
        (au, wu, pu), (av, wv, pv), (ar, wr, pr) = self.channels
        return (sines(au, wu, pu, t), sines(av, wv, pv, t), sines(ar, wr, pr, t))

    def __repr__(self):
        return f"{type(self).__name__}({list(self.components)!r})"


class RandomMultisine(Sinusoids):
    """Seeded random-phase multisine per channel (a stationary random process
    over the seed; the same seed gives identical values).

    ``n_components`` frequencies at the centres of ``n_components`` equal cells of
    ``band = (w_min, w_max)`` rad/s, the same for every channel; independent phases
    uniform in [0, 2 pi) from ``numpy.random.default_rng(seed)``. Give exactly one
    of, per channel (u, v, r):
      ``rms``: each component has amplitude ``rms * sqrt(2 / n)`` (time RMS = rms),
               so the bound is ``rms * sqrt(2 n)``;
      ``amplitude``: the peak bound; each component has ``amplitude / n``.
    """

    def __init__(self, seed, *, band, rms=None, amplitude=None, n_components=8):
        if (rms is None) == (amplitude is None):
            raise ValueError("give exactly one of rms or amplitude (per channel u, v, r)")
        levels = tuple(float(x) for x in (rms if amplitude is None else amplitude))
        if len(levels) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in levels):
            raise ValueError(f"need three finite non-negative levels (u, v, r), got {levels!r}")
        w_min, w_max = (float(w) for w in band)
        if not (math.isfinite(w_max) and 0.0 <= w_min <= w_max):
            raise ValueError(f"band must satisfy 0 <= w_min <= w_max < inf, got {band!r}")
        n = int(n_components)
        if n < 1:
            raise ValueError(f"n_components must be >= 1, got {n_components!r}")
        scale = math.sqrt(2.0 / n) if amplitude is None else 1.0 / n
        cell = (w_max - w_min) / n
        omegas = [w_min + (i + 0.5) * cell for i in range(n)]
        phases = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, size=(3, n))
        super().__init__(
            (ch, level * scale, w, float(p))
            for ch, level, row in zip(_CHANNELS, levels, phases)
            if level > 0.0
            for w, p in zip(omegas, row)
        )
        self.seed = seed


class Sum:
    """Sum of disturbance models; bound is the sum of the parts' bounds."""

    def __init__(self, *parts):
        self.parts = parts
        bu = bv = br = 0.0
        for part in parts:
            pu, pv, pr = part.bound
            bu += pu
            bv += pv
            br += pr
        self.bound = (bu, bv, br)

    def __call__(self, t):
        du = dv = dr = 0.0
        for part in self.parts:
            pu, pv, pr = part(t)
            du += pu
            dv += pv
            dr += pr
        return (du, dv, dr)

    def __repr__(self):
        return f"Sum{self.parts!r}"


class NoDisturbance:
    """d(t) = 0."""

    bound = (0.0, 0.0, 0.0)

    def __call__(self, t):
        return (0.0, 0.0, 0.0)

    def __repr__(self):
        return "NoDisturbance()"
