"""A mission as a reference trajectory: a smooth path in time through waypoints.

``WaypointPath(points, speed, t0)`` is a reference in the sense of ``autopilot.reference``
(``ref(t) -> (x_r, y_r, xd, yd, xdd, ydd)``, analytic derivatives): a clamped cubic
spline per coordinate through the points (local North, East, m), knots spaced in time by
chord length / ``speed``, starting at ``t0`` and with zero velocity at both ends, so the
path leaves the first point and arrives at the last one at rest (C2 in between: position,
velocity and acceleration continuous). Before ``t0`` it holds the first point, after the
last knot the last point. Consecutive duplicate points are merged.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from typing import Sequence

from autopilot.reference import RefSample

__all__ = ["WaypointPath"]


def _clamped_slopes(t: Sequence[float], y: Sequence[float]) -> list[float]:
    """Knot slopes of the C2 cubic spline through (t_i, y_i) with zero end slopes (Thomas algorithm)."""
    n = len(y)
    m = [0.0] * n
    if n < 3:
        return m
    h = [t[i + 1] - t[i] for i in range(n - 1)]
    # interior rows i = 1..n-2: h_i m_{i-1} + 2(h_{i-1}+h_i) m_i + h_{i-1} m_{i+1} = rhs_i
    a = [h[i] for i in range(1, n - 1)]
    b = [2.0 * (h[i - 1] + h[i]) for i in range(1, n - 1)]
    c = [h[i - 1] for i in range(1, n - 1)]
    d = [3.0 * (h[i] * (y[i] - y[i - 1]) / h[i - 1] + h[i - 1] * (y[i + 1] - y[i]) / h[i]) for i in range(1, n - 1)]
    k = len(b)
    for i in range(1, k):  # m_0 = m_{n-1} = 0, so the first a and the last c drop out
        w = a[i] / b[i - 1]
        b[i] -= w * c[i - 1]
        d[i] -= w * d[i - 1]
    sol = [0.0] * k
    sol[-1] = d[-1] / b[-1]
    for i in range(k - 2, -1, -1):
        sol[i] = (d[i] - c[i] * sol[i + 1]) / b[i]
    m[1:n - 1] = sol
    return m


class WaypointPath:
    """Clamped cubic spline through waypoints, timed at ``speed``; see the module docstring."""

    kind = "mission"

    def __init__(self, points: Sequence[tuple[float, float]], speed: float, t0: float = 0.0):
        speed, t0 = float(speed), float(t0)
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"WaypointPath: speed must be > 0 m/s, got {speed!r}")
        pts: list[tuple[float, float]] = []
        for p in points:
            x, y = float(p[0]), float(p[1])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"WaypointPath: waypoint {p!r} is not finite")
            if not pts or (x, y) != pts[-1]:
                pts.append((x, y))
        if not pts:
            raise ValueError("WaypointPath: no waypoints")
        self.points = tuple(pts)
        self.speed = speed
        self.t0 = t0
        knots = [t0]
        for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
            knots.append(knots[-1] + math.hypot(x1 - x0, y1 - y0) / speed)
        self.knots = knots
        self._mx = _clamped_slopes(knots, [p[0] for p in pts])
        self._my = _clamped_slopes(knots, [p[1] for p in pts])

    @property
    def t_end(self) -> float:
        """When the path reaches its last point."""
        return self.knots[-1]

    def __call__(self, t: float) -> RefSample:
        knots, pts = self.knots, self.points
        if len(pts) == 1 or t <= knots[0]:
            return (*pts[0], 0.0, 0.0, 0.0, 0.0)
        if t >= knots[-1]:
            return (*pts[-1], 0.0, 0.0, 0.0, 0.0)
        i = bisect_right(knots, t) - 1
        h = knots[i + 1] - knots[i]
        s = (t - knots[i]) / h
        s2, s3 = s * s, s * s * s
        # cubic Hermite basis, its first and second derivatives in s
        b = (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)
        db = (6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s)
        ddb = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
        out = []
        for j, m in ((0, self._mx), (1, self._my)):
            c = (pts[i][j], h * m[i], pts[i + 1][j], h * m[i + 1])
            out.append((sum(map(float.__mul__, b, c)), sum(map(float.__mul__, db, c)) / h,
                        sum(map(float.__mul__, ddb, c)) / (h * h)))
        (x, xd, xdd), (y, yd, ydd) = out
        return (x, y, xd, yd, xdd, ydd)

    def __repr__(self) -> str:
        return f"WaypointPath({len(self.points)} points, speed={self.speed}, t0={self.t0})"
