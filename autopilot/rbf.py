"""Gaussian radial-basis-function network, eq. (1)-(3).

``S_i(xi) = exp(-sum_d ((xi_d - mu_id) / eps_d)^2)`` with centre ``mu_i`` and a spread
``eps`` per input dimension (eq. (3) gives ``eps_i`` in R^m; one value shared by all
nodes per dimension is what a grid needs, and a scalar spread is the same in every
dimension). With a scalar spread this is exactly ``exp(-|xi - mu_i|^2 / eps^2)``.

Hot path: a network built by ``RBFNetwork.grid`` uses the separability of the Gaussian,
``S = prod_d exp(-((xi_d - mu_d)/eps_d)^2)``: one exp per node *per dimension* (9 for a
3x3x3 grid) and a product per node, about 0.36 us for 27 nodes compiled (`grid3`). A network built from an
arbitrary list of centres evaluates each node directly.

Node order of a grid: the last dimension varies fastest (C order, like itertools.product).

The grid's activations are compiled kernels (`gaussians`, `grid3`), the one form that the
controller's law (`autopilot.backstepping.law`) and ``activations`` both run.
"""
from __future__ import annotations

import itertools
import math
from typing import Sequence

import numpy as np

from autopilot.jit import kernel

__all__ = ["RBFNetwork", "gaussians", "grid3"]

_exp = math.exp


@kernel(inline=True)
def gaussians(axis, x, inv, out, at):
    """eq. (3) along one grid axis: ``out[at + j] = exp(-((x - c_j)/eps)^2)`` for the nodes c_j."""
    for j in range(axis.shape[0]):
        c = axis[j]
        out[at + j] = math.exp((c - x) * (x - c) * inv)


@kernel(inline=True)
def grid3(a0, a1, a2, i0, i1, i2, x0, x1, x2, out, scratch):
    """S of a 3-D grid into ``out[:n0 n1 n2]``: node (j0, j1, j2) is g0[j0] (g1[j1] g2[j2]);
    ``scratch`` holds n0 + n1 + n2 + n1 n2 floats."""
    n0, n1, n2 = a0.shape[0], a1.shape[0], a2.shape[0]
    gaussians(a0, x0, i0, scratch, 0)
    gaussians(a1, x1, i1, scratch, n0)
    gaussians(a2, x2, i2, scratch, n0 + n1)
    g12 = n0 + n1 + n2
    for j1 in range(n1):
        p = scratch[n0 + j1]
        for j2 in range(n2):
            scratch[g12 + j1 * n2 + j2] = p * scratch[n0 + n1 + j2]
    n12 = n1 * n2
    for j0 in range(n0):
        p = scratch[j0]
        for j in range(n12):
            out[j0 * n12 + j] = p * scratch[g12 + j]


_GRIDS: dict = {}  # RBFNetwork.grid's networks by their arguments


class RBFNetwork:
    """Gaussian RBF vector S(xi), eq. (3)."""

    __slots__ = ("centres", "spread", "dim", "size", "_inv", "_axes", "_inv_axes", "_arrays", "_scratch")

    def __init__(self, centres: Sequence[Sequence[float]], spread: float | Sequence[float]):
        cs = [tuple(float(c) for c in mu) for mu in centres]
        if not cs:
            raise ValueError("RBFNetwork: at least one centre is needed")
        dim = len(cs[0])
        if dim == 0 or any(len(mu) != dim for mu in cs):
            raise ValueError("RBFNetwork: every centre must have the same, non-zero dimension")
        if isinstance(spread, (int, float)):
            spreads = (float(spread),) * dim
        else:
            spreads = tuple(float(s) for s in spread)
            if len(spreads) != dim:
                raise ValueError(f"RBFNetwork: {len(spreads)} spreads for {dim} input dimensions")
        for s in spreads:
            if not (math.isfinite(s) and s > 0.0 and math.isfinite(1.0 / (s * s))):
                raise ValueError(f"RBFNetwork: spreads must be finite and > 0, got {spread!r}")
        for mu in cs:
            for c in mu:
                if not math.isfinite(c):
                    raise ValueError(f"RBFNetwork: centres must be finite, got {mu!r}")
        self.centres: tuple[tuple[float, ...], ...] = tuple(cs)
        self.spread: tuple[float, ...] = spreads
        self.dim = dim
        self.size = len(cs)
        self._inv = tuple(1.0 / (s * s) for s in spreads)  # 1/eps_d^2
        self._axes: tuple[tuple[float, ...], ...] | None = None
        self._inv_axes: tuple[float, ...] | None = None
        self._arrays: tuple[np.ndarray, ...] = ()
        self._scratch = None

    @classmethod
    def grid(cls, ranges: Sequence[tuple[float, float]], nodes_per_dim: int | Sequence[int],
             spread: float | Sequence[float]) -> "RBFNetwork":
        """Centres on a regular grid: ``nodes_per_dim[d]`` nodes evenly over ``ranges[d] = (lo, hi)``
        (one node sits at the middle of the range); ``spread`` absolute, scalar or per dimension.
        A grid built before is copied (a campaign builds thousands of equal ones)."""
        key = (cls, tuple((float(lo), float(hi)) for lo, hi in ranges),
               nodes_per_dim if isinstance(nodes_per_dim, int) else tuple(int(n) for n in nodes_per_dim),
               float(spread) if isinstance(spread, (int, float)) else tuple(float(x) for x in spread))
        built = _GRIDS.get(key)
        if built is None:
            built = _GRIDS[key] = cls._grid(ranges, nodes_per_dim, spread)
        net = object.__new__(cls)
        for name in RBFNetwork.__slots__:
            setattr(net, name, getattr(built, name))
        net._scratch = np.empty_like(built._scratch)  # its own: the arrays are only read
        return net

    @classmethod
    def _grid(cls, ranges, nodes_per_dim, spread) -> "RBFNetwork":
        ranges = [(float(lo), float(hi)) for lo, hi in ranges]
        if isinstance(nodes_per_dim, int):
            counts = [nodes_per_dim] * len(ranges)
        else:
            counts = [int(n) for n in nodes_per_dim]
        if len(counts) != len(ranges) or not ranges:
            raise ValueError("RBFNetwork.grid: one node count per range is needed")
        axes = []
        for (lo, hi), n in zip(ranges, counts):
            if n < 1:
                raise ValueError(f"RBFNetwork.grid: node counts must be >= 1, got {n}")
            if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
                raise ValueError(f"RBFNetwork.grid: bad range ({lo}, {hi})")
            if n == 1:
                axes.append((0.5 * (lo + hi),))
            else:
                step = (hi - lo) / (n - 1)
                axes.append(tuple(lo + i * step for i in range(n)))
        net = cls(list(itertools.product(*axes)), spread)
        net._axes = tuple(axes)
        net._inv_axes = net._inv
        net._arrays = tuple(np.array(a) for a in axes)
        net._scratch = np.empty(sum(counts) + (counts[1] * counts[2] if len(counts) == 3 else 0))
        return net

    def __len__(self) -> int:
        return self.size

    @property
    def axes(self) -> tuple[tuple[float, ...], ...] | None:
        """Node positions per dimension for a grid network, else None."""
        return self._axes

    def activations(self, xi: Sequence[float]) -> list[float]:
        """S(xi): list of ``size`` floats in [0, 1] (exactly 1 at a centre; > 0 unless the
        point is so far from a node that exp underflows)."""
        axes = self._axes
        if axes is not None:
            inv = self._inv_axes
            if self.dim == 3:
                out = np.empty(self.size)
                x0, x1, x2 = xi
                grid3(*self._arrays, *inv, float(x0), float(x1), float(x2), out, self._scratch)
                return out.tolist()
            if self.dim == 1:
                return self.activation1(xi[0])
            out = [1.0]
            for x, ax, i in zip(xi, axes, inv):
                g = [_exp((c - x) * (x - c) * i) for c in ax]
                out = [p * q for p in out for q in g]
            return out
        inv = self._inv
        res = []
        for mu in self.centres:
            d2 = 0.0
            for x, c, i in zip(xi, mu, inv):
                z = x - c
                d2 += z * z * i
            res.append(_exp(-d2))
        return res

    def activation1(self, x: float) -> list[float]:
        """Fast path for a 1-D network: S(x) for a scalar x."""
        i0 = self._inv[0]
        if self._axes is not None:
            out = np.empty(self.size)
            gaussians(self._arrays[0], float(x), i0, out, 0)
            return out.tolist()
        return [_exp((mu[0] - x) * (x - mu[0]) * i0) for mu in self.centres]

    def __repr__(self) -> str:
        return f"RBFNetwork(size={self.size}, dim={self.dim}, spread={self.spread})"
