"""Reference trajectories: analytic derivatives against central finite differences."""
from __future__ import annotations

import inspect
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.reference import (REFERENCES, Circle, FigureEight, Sinusoid, StraightLine, make_reference,
                                 path_heading)

finite = dict(allow_nan=False, allow_infinity=False)
times = st.floats(0.0, 1000.0, **finite)
coords = st.tuples(st.floats(-100.0, 100.0, **finite), st.floats(-100.0, 100.0, **finite))


def _check_derivatives(ref, t: float, omega: float, d1max: float, d2max: float) -> None:
    """Central differences of position and velocity against the analytic velocity and
    acceleration. Step h ~ 1e-3 / (1 + omega) keeps the O(h^2) truncation error below
    1e-6 of the derivative's scale; float rounding is ~1e-9 for |x| <= 1e4."""
    h = 1e-3 / (1.0 + omega)
    _, _, xd, yd, xdd, ydd = ref(t)
    xp, yp, xdp, ydp, _, _ = ref(t + h)
    xm, ym, xdm, ydm, _, _ = ref(t - h)
    tol1 = 1e-6 * (1.0 + d1max)
    tol2 = 1e-6 * (1.0 + d2max)
    assert abs((xp - xm) / (2 * h) - xd) <= tol1
    assert abs((yp - ym) / (2 * h) - yd) <= tol1
    assert abs((xdp - xdm) / (2 * h) - xdd) <= tol2
    assert abs((ydp - ydm) / (2 * h) - ydd) <= tol2


@settings(max_examples=200, deadline=None)
@given(t=times, radius=st.floats(0.5, 100.0), speed=st.floats(-3.0, 3.0), center=coords,
       phase=st.floats(-10.0, 10.0))
def test_circle_derivatives(t, radius, speed, center, phase):
    ref = Circle(radius, speed, center, phase)
    w = abs(speed) / radius
    _check_derivatives(ref, t, w, abs(speed), abs(speed) * w)
    x, y, xd, yd, _, _ = ref(t)
    assert math.isclose(math.hypot(x - center[0], y - center[1]), radius, rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(math.hypot(xd, yd), abs(speed), rel_tol=1e-9, abs_tol=1e-12)


@settings(max_examples=200, deadline=None)
@given(t=times, amplitude=st.floats(0.0, 10.0), wavelength=st.floats(1.0, 100.0), speed=st.floats(-3.0, 3.0),
       heading=st.floats(-math.pi, math.pi), start=coords)
def test_sinusoid_derivatives(t, amplitude, wavelength, speed, heading, start):
    ref = Sinusoid(amplitude, wavelength, speed, heading, start)
    w = 2 * math.pi / wavelength * abs(speed)
    _check_derivatives(ref, t, w, abs(speed) + amplitude * w, amplitude * w * w)


@settings(max_examples=200, deadline=None)
@given(t=times, size=st.floats(0.5, 50.0), period=st.floats(10.0, 1000.0), center=coords)
def test_figure_eight_derivatives(t, size, period, center):
    ref = FigureEight(size, period, center)
    w = 2 * math.pi / period
    _check_derivatives(ref, t, 2 * w, 2 * size * w, 4 * size * w * w)


@settings(max_examples=100, deadline=None)
@given(t=times, start=coords, heading=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 3.0))
def test_straight_line_derivatives(t, start, heading, speed):
    ref = StraightLine(start, heading, speed)
    _check_derivatives(ref, t, 0.0, speed, 0.0)
    _, _, xd, yd, xdd, ydd = ref(t)
    assert (xdd, ydd) == (0.0, 0.0)
    if speed > 1e-6:
        assert math.isclose(path_heading(xd, yd), heading, abs_tol=1e-9)


def test_sinusoid_geometry():
    # along-track speed is `speed`; cross-track excursion is `amplitude` to starboard at a quarter wave
    ref = Sinusoid(2.0, 20.0, 0.5, heading=math.pi / 2, start=(1.0, 2.0))
    x, y, *_ = ref(10.0)  # s = 5 m = quarter wavelength
    assert math.isclose(y, 2.0 + 5.0, abs_tol=1e-12)  # along East
    assert math.isclose(x, 1.0 - 2.0, abs_tol=1e-12)  # starboard of East is South (-x)


def test_figure_eight_crosses_centre():
    ref = FigureEight(4.0, 100.0, (1.0, -1.0))
    for t in (0.0, 50.0, 100.0):
        x, y, *_ = ref(t)
        assert math.isclose(x, 1.0, abs_tol=1e-9) and math.isclose(y, -1.0, abs_tol=1e-9)
    xs = [ref(t)[0] for t in range(0, 100)]
    ys = [ref(t)[1] for t in range(0, 100)]
    assert max(xs) == pytest.approx(5.0, abs=1e-2) and max(ys) == pytest.approx(1.0, abs=1e-2)


def test_make_reference_and_registry():
    assert set(REFERENCES) == {"circle", "sinusoid", "figure_eight", "straight_line"}
    r = make_reference("circle", radius=5.0, speed=0.3, center=[1.0, 2.0])
    assert isinstance(r, Circle) and r.center == (1.0, 2.0)
    assert isinstance(make_reference("figure-eight", size=3.0, period=60.0), FigureEight)
    assert isinstance(make_reference("line", heading=1.0), StraightLine)
    with pytest.raises(ValueError):
        make_reference("spiral")
    with pytest.raises(ValueError):
        Circle(0.0, 1.0)
    with pytest.raises(ValueError):
        Sinusoid(1.0, -1.0, 1.0)
    with pytest.raises(ValueError):
        FigureEight(1.0, 0.0)
    with pytest.raises(ValueError):
        Circle(1.0, float("nan"))


def test_signatures_are_scenario_friendly():
    # bridge.scenario derives a TOML table from the signatures: every parameter is a float
    # (default float or none) or a pair with a tuple default
    for cls in REFERENCES.values():
        for p in inspect.signature(cls).parameters.values():
            d = p.default
            assert d is inspect.Parameter.empty or isinstance(d, float) or (
                isinstance(d, tuple) and len(d) == 2 and all(isinstance(v, float) for v in d)), (cls, p)


def test_returns_plain_floats():
    for ref in (Circle(5.0, 0.3), Sinusoid(1.0, 10.0, 0.3), FigureEight(3.0, 60.0), StraightLine()):
        out = ref(1.5)
        assert len(out) == 6 and all(type(v) is float for v in out)


# ----------------------------------------------------------------------------- paths and the virtual target
from autopilot.guidance import (ACCEL_M_S2, BRAKE_M_S2, CHASE_TURN_SHARE, CORNER_SHARE, K_S, LOS_MIN_U,  # noqa: E402
                                 TURN_RATE_RAD_S, Target, legs, loiter, stop)

points = st.lists(st.tuples(st.floats(-20.0, 20.0, **finite), st.floats(-20.0, 20.0, **finite)), min_size=1, max_size=6)
headings = st.one_of(st.none(), st.floats(-math.pi, math.pi, **finite))


def _junctions(path):
    for prev, seg, j in zip(path.segments, path.segments[1:], range(1, len(path.segments))):
        yield prev.at(prev.length), seg.at(0.0), j


@settings(max_examples=100, deadline=None)
@given(start=coords, waypoints=points, heading=headings, speed=st.floats(0.05, 1.0), wp_radius=st.floats(0.1, 2.0))
def test_a_path_is_c1_or_stops_where_it_reverses(start, waypoints, heading, speed, wp_radius):
    path = legs(start, waypoints, speed, wp_radius, heading)
    for (x0, y0, tx0, ty0, _), (x1, y1, tx1, ty1, _), j in _junctions(path):
        assert math.hypot(x1 - x0, y1 - y0) < 1e-6  # C0 everywhere
        assert math.hypot(tx1 - tx0, ty1 - ty0) < 1e-6 or path.entry[j] == 0.0  # C1, or entered at rest
    assert path.end == pytest.approx(waypoints[-1], abs=2e-6) or path.length == 0.0  # (merged within 1e-6)
    if heading is not None and path.segments:  # leaves the start along the heading (a turn below 1 mrad: none)
        tx, ty = path.at(0.0)[2:4]
        assert abs(math.atan2(math.cos(heading) * ty - math.sin(heading) * tx,
                              math.cos(heading) * tx + math.sin(heading) * ty)) <= 1e-3 + 1e-12


@settings(max_examples=100, deadline=None)
@given(waypoints=st.lists(st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)), min_size=2, max_size=5),
       wp_radius=st.floats(0.1, 2.0))
def test_every_corner_is_passed_within_its_share_of_the_acceptance_radius(waypoints, wp_radius):
    assume_distinct = all(math.dist(p, q) > 0.5 for p, q in zip(waypoints, waypoints[1:]))
    path = legs(waypoints[0], waypoints[1:], 0.2, wp_radius)
    if assume_distinct:
        for corner in waypoints[1:]:
            assert path.distance(*corner) <= CORNER_SHARE * wp_radius + 1e-6


@settings(max_examples=100, deadline=None)
@given(waypoints=points, heading=headings, s=st.floats(0.0, 1.0))
def test_the_tangent_and_curvature_are_the_derivatives_of_the_path(waypoints, heading, s):
    path = legs((0.0, 0.0), waypoints, 0.3, 0.5, heading)
    if path.length < 1e-3:
        return
    d = s * path.length
    if any(abs(d - start) < 1e-4 for start in (*path.starts, path.length)):
        return  # derivatives at a junction are one-sided
    h = 1e-6
    xm, ym, txm, tym, _ = path.at(d - h)
    xp, yp, txp, typ, _ = path.at(d + h)
    _, _, tx, ty, k = path.at(d)
    assert (xp - xm) / (2 * h) == pytest.approx(tx, abs=1e-5) and (yp - ym) / (2 * h) == pytest.approx(ty, abs=1e-5)
    assert (txp - txm) / (2 * h) == pytest.approx(-k * ty, abs=1e-3 * (1 + abs(k)))
    assert (typ - tym) / (2 * h) == pytest.approx(k * tx, abs=1e-3 * (1 + abs(k)))


@settings(max_examples=200, deadline=None)
@given(bearing=st.floats(-math.pi, math.pi), dist=st.floats(0.0, 10.0), heading=st.floats(-math.pi, math.pi),
       speed=st.floats(0.05, 0.5))
def test_a_target_beyond_its_leash_is_chased_no_faster_than_the_boat_can_turn_onto_it(bearing, dist, heading, speed):
    """Chasing a waiting target (beyond its leash) the boat is asked a speed over ground U at which
    the circle through the target, curvature 2 sin(eta) / d (eta its bearing off the bow), needs no
    more than CHASE_TURN_SHARE of the r* clamp at any bearing the boat turns through on the way
    to the target ahead (from eta to 0: abeam on the way from abaft the beam):
    U 2 max|sin| / d <= that (U at least LOS_MIN_U). Faster, the boat orbits a target as far
    off as its turn is wide, and the target waits for ever."""
    path = legs((0.0, 0.0), [(20.0, 0.0)], speed, 0.5)
    target = Target(path, 0.0, law=lambda z: 0.0)
    x, y = target(0.0)[:2]
    d = path.leash + 1e-3 + dist
    boat = (x - d * math.cos(bearing), y - d * math.sin(bearing), heading, 0.0, 0.0, 0.0)
    target.update(0.1, boat)
    assert target.sd == 0.0  # it waits
    off = abs(math.remainder(bearing - heading, 2.0 * math.pi))  # the bearing off the bow, 0..pi
    worst = 1.0 if off > math.pi / 2.0 else math.sin(off)  # the largest |sin| on the way to 0
    turn = target.u_d * 2.0 * worst / d  # the yaw rate the circle through it asks (no sway: u_d = U)
    assert turn <= CHASE_TURN_SHARE * TURN_RATE_RAD_S * (1 + 1e-9) or target.u_d == LOS_MIN_U
    assert target.u_d <= path.top_speed


@settings(max_examples=40, deadline=None)
@given(waypoints=points, heading=headings, boat=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
       speed=st.floats(0.05, 0.5), entry=st.floats(0.0, 1.0))
def test_the_target_only_goes_forward_and_waits_for_a_boat_that_stands_still(waypoints, heading, boat, speed, entry):
    """s' >= 0, bounded acceleration and braking; with the boat still, the target never gets
    more than its leash and a braking distance from it, and stops."""
    path = legs((0.0, 0.0), waypoints, speed, 0.5, heading)
    entry *= min(speed, math.sqrt(BRAKE_M_S2 * path.length))  # a path long enough to brake on
    target = Target(path, 0.0, entry)
    dt, s_prev, sd_prev = 0.1, 0.0, target.sd
    # from where it starts (U/K_S along the path when entered at rest): at most its leash or that far
    bound = max(math.dist(boat, target(0.0)[:2]), path.leash) + max(speed, entry) ** 2 / (2 * BRAKE_M_S2) + speed * dt
    for k in range(1, 3000):
        target.update(k * dt, boat)
        assert target.s >= s_prev and target.sd >= 0.0
        end = path.length - target.s < 2 * sd_prev * dt  # the last steps of the braking profile
        assert -BRAKE_M_S2 * dt * 1.0001 <= target.sd - sd_prev or end
        assert target.sd - sd_prev <= ACCEL_M_S2 * dt * 1.0001
        assert math.dist(target(k * dt)[:2], boat) <= bound + 1e-6
        s_prev, sd_prev = target.s, target.sd
        if target.sd < 1e-3 and k > 10:
            break
    assert target.sd < 1e-3  # it stopped and waits


@settings(max_examples=60, deadline=None)
@given(start=coords, heading=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 1.0))
def test_hold_runs_on_straight_and_stops_at_the_braking_distance(start, heading, speed):
    path = stop(start, heading, speed)
    target = Target(path, 0.0, speed)
    x, y = start
    for k in range(1, 100000):
        x, y = target(k * 0.01)[:2]
        target.update(k * 0.01, (x, y))  # a boat exactly on it
        if target.done:
            break
    run = math.dist(start, target(1e9)[:2])
    assert target.done and run == pytest.approx(speed ** 2 / (2 * ACCEL_M_S2), abs=1e-6)
    assert target(1e9)[2:] == (0.0, 0.0, 0.0, 0.0)


@given(start=coords, heading=st.floats(-math.pi, math.pi), radius=st.floats(0.2, 10.0), s=st.floats(0.0, 100.0))
def test_the_loiter_circle_passes_the_entry_point_along_its_course_and_stays_at_its_radius(start, heading, radius, s):
    path = loiter(start, heading, radius, 0.2)
    x0, y0, tx, ty, _ = path.at(0.0)
    assert math.dist((x0, y0), start) < 1e-9 and math.hypot(tx - math.cos(heading), ty - math.sin(heading)) < 1e-9
    x, y = path.at(s)[:2]
    assert math.dist((x, y), path.point) == pytest.approx(radius)
    assert path.speed(s) == pytest.approx(min(0.2, 0.3 * radius))


def test_after_a_gap_in_the_samples_the_target_moves_on_by_at_most_one_short_step():
    target = Target(legs((0.0, 0.0), [(10.0, 0.0)], 0.2, 0.5), 0.0, 0.2)
    target.update(0.01, (0.0, 0.0))
    s = target.s
    target.update(600.0, (0.0, 0.0))  # ten minutes disarmed
    assert 0.0 < target.s - s <= 0.2 * 0.1 + 1e-12


@settings(max_examples=100, deadline=None)
@given(waypoints=points, heading=headings, s=st.floats(0.0, 1.0), speed=st.floats(0.0, 0.5),
       preview=st.floats(0.0, 1.0))
def test_the_course_preview_keeps_the_targets_place_and_speed_and_looks_ahead_along_the_path(
        waypoints, heading, s, speed, preview):
    """With WP_PREVIEW the reference's velocity is the target's speed along the tangent a
    preview ahead; its position is the target's, its speed unchanged; on a straight leg, and
    with no preview, it is the plain derivative of the target's motion."""
    path = legs((0.0, 0.0), waypoints, 0.5, 0.5, heading)
    bare, ahead = Target(path, 0.0, speed), Target(path, 0.0, speed, preview)
    bare.s = ahead.s = s * path.length
    r0, r1 = bare(0.0), ahead(0.0)
    assert r1[:2] == r0[:2]
    assert math.hypot(*r1[2:4]) == pytest.approx(math.hypot(*r0[2:4]), abs=1e-12)
    tx, ty = path.at(ahead.s + ahead.sd * preview)[2:4]
    sd = 0.0 if ahead.s >= path.length and not path.periodic else ahead.sd
    assert r1[2:4] == pytest.approx((tx * sd, ty * sd), abs=1e-12)
    if preview == 0.0:
        assert r1 == r0


def test_the_course_preview_changes_nothing_on_a_straight_leg():
    path = legs((0.0, 0.0), [(10.0, 0.0)], 0.2, 0.5)
    bare, ahead = Target(path, 0.0, 0.2), Target(path, 0.0, 0.2, 0.6)
    for k in range(1, 200):
        bare.update(0.1 * k, (0.02 * k, 0.0))
        ahead.update(0.1 * k, (0.02 * k, 0.0))
        assert ahead(0.1 * k) == bare(0.1 * k)


@settings(max_examples=50, deadline=None)
@given(length=st.floats(0.01, 20.0), course=st.floats(-math.pi, math.pi), speed=st.floats(0.05, 1.0))
def test_from_rest_the_target_starts_where_the_update_law_holds_it_for_a_still_boat(length, course, speed):
    """U/K_S along the path (or its end), and there it stays while the boat does not move."""
    goal = (length * math.cos(course), length * math.sin(course))
    path = legs((0.0, 0.0), [goal], speed, 0.5)
    target = Target(path, 0.0)
    start = min(speed / K_S, path.length)
    assert target.s == pytest.approx(start) and target.sd == 0.0
    for k in range(1, 200):
        target.update(0.05 * k, (0.0, 0.0))
        assert target.s == pytest.approx(start) and target.sd < 1e-12  # (a rounding of U - K_S U / K_S)


def _law_gain(distance):
    """The backstepping law's position gain at its default gains (k11 = k12 = 0.1, delta = 0.5 m)."""
    return 0.1 + 0.1 / math.sqrt(distance * distance + 0.25)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-2.0, 2.0), y=st.floats(-2.0, 2.0), psi=st.floats(-math.pi, math.pi), u=st.floats(0.0, 0.4),
       v=st.floats(-0.2, 0.2), r=st.floats(-0.4, 0.4), steps=st.integers(1, 30))
def test_line_of_sight_hands_the_law_the_velocity_it_turns_into_psi_d_and_u_d(x, y, psi, u, v, r, steps):
    """The law's guidance (eq. 12-13, sway term at psi*) on the reference handed gives exactly
    the target's psi_d and u_d; the position handed is the target's own."""
    path = legs((0.0, 0.0), [(3.0, 0.0), (3.0, 3.0)], 0.2, 0.5, 0.3)
    target = Target(path, 0.0, 0.0, 0.6, _law_gain)
    for k in range(1, steps + 1):
        boat = (x + 0.01 * k, y, psi, u, v, r)
        target.update(0.1 * k, boat)
    t = 0.1 * steps
    xr, yr, xd, yd = target(t)[:4]
    assert (xr, yr) == path.at(target.s)[:2]  # the target's own point (its s waits while the boat faces away)
    if target.blend < 1.0:
        return
    bx, by = x + 0.01 * steps, y
    c = _law_gain(math.hypot(bx - xr, by - yr))
    ax, ay = xd - c * (bx - xr), yd - c * (by - yr)  # a0 of the law
    u_c = math.sqrt(max(ax * ax + ay * ay - v * v, 0.0))
    psi_c = math.atan2(ay, ax) - math.atan2(v, u_c)
    assert u_c == pytest.approx(target.u_d, abs=1e-9)
    assert math.remainder(psi_c - target.psi_d, 2.0 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert abs(math.remainder(target.psi_d - psi, 2.0 * math.pi)) <= 2.5 + 1e-9  # never more than LOS_MAX_ERR off


@settings(max_examples=100, deadline=None)
@given(heading=st.floats(-math.pi, math.pi), u=st.floats(0.0, 0.3), v=st.floats(-0.2, 0.2),
       steps=st.integers(1, 40))
def test_on_the_start_turn_the_heading_asked_turns_from_the_boats_as_fast_as_its_surge_allows(heading, u, v, steps):
    """From the boat's heading, at most LOS_START_R_MIN + LOS_START_KAPPA u rad/s while the
    target is on the start turn (a boat at rest gathers way before it turns), and never more
    than LOS_MAX_ERR off the boat's heading."""
    from autopilot.guidance import LOS_MAX_ERR, LOS_START_KAPPA, LOS_START_R_MIN
    path = legs((0.0, 0.0), [(3.0, 0.0), (3.0, 3.0)], 0.2, 0.5, heading)
    from autopilot.guidance import _Arc, _Spiral
    # the start turn: an arc, or an arc and the clothoid it ends in
    turn = sum(seg.length for seg in path.segments[:2] if isinstance(seg, (_Arc, _Spiral)))
    assert path.start_turn == pytest.approx(turn if abs(heading) >= 1e-3 else 0.0, abs=1e-12)
    target = Target(path, 0.0, 0.0, 0.6, _law_gain)
    dt, asked = 0.1, heading
    for k in range(1, steps + 1):
        target.update(k * dt, (0.0, 0.0, heading, u, v, 0.0))
        if target.s < path.start_turn:
            assert abs(math.remainder(target.psi_d - asked, 2.0 * math.pi)) <= dt * (LOS_START_R_MIN + LOS_START_KAPPA * u) + 1e-9
        assert abs(math.remainder(target.psi_d - heading, 2.0 * math.pi)) <= LOS_MAX_ERR + 1e-9
        asked = target.psi_d


@pytest.mark.parametrize("heading_deg", [45, 90, 135, 180, 225, 270, 315])
def test_a_start_turn_goes_to_the_side_with_less_turning_and_leaves_its_arc_through_a_clothoid(heading_deg):
    """On the 3 m square, the start turn's side weighs the first corner after it (from 135 and
    180 deg: to starboard, the square's own way); where that corner turns the same way the arc
    ends in a clothoid whose curvature falls to 0, continuous in position, tangent and
    curvature, and the line after it points at the first waypoint."""
    from autopilot.guidance import _Arc, _Line, _Spiral
    square = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0), (0.0, 0.0)]
    path = legs((0.0, 0.0), square, 0.2, 0.5, math.radians(heading_deg))
    arc = path.segments[0]
    assert isinstance(arc, _Arc)
    assert arc.turn == (-1 if heading_deg in (45, 90) else 1)
    spiral = isinstance(path.segments[1], _Spiral)
    assert spiral == (arc.turn == 1)  # the square turns to starboard at every corner
    turn_segments = path.segments[:2] if spiral else path.segments[:1]
    for a, b in zip(path.segments, path.segments[1:4]):
        ea, sb = a.at(a.length), b.at(0.0)
        assert math.hypot(ea[0] - sb[0], ea[1] - sb[1]) < 1e-9
        assert math.hypot(ea[2] - sb[2], ea[3] - sb[3]) < 1e-9
    if spiral:
        assert path.segments[1].at(0.0)[4] == pytest.approx(arc.at(arc.length)[4])
        assert path.segments[1].at(path.segments[1].length)[4] == pytest.approx(0.0, abs=1e-12)
    line = path.segments[len(turn_segments)]
    assert isinstance(line, _Line)
    x, y, tx, ty, _ = line.at(0.0)
    assert math.atan2(-y, 3.0 - x) == pytest.approx(math.atan2(ty, tx), abs=1e-9)
    assert path.start_turn == pytest.approx(sum(s.length for s in turn_segments))
