"""The vehicle's own watch, on its own: the geofence and the battery (pure modules), and the
vehicle firing their failsafes at the thresholds, marking waypoints, ending RTL in HOLD."""
from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.battery import CELLS, Battery, cell_ocv, thrust_power
from autopilot.fence import Fence, inside_polygon
from autopilot.params import VehicleParams
from autopilot.vehicle import AUTO, COMPLETE, GUIDED, HOLD, MANUAL, RTL, Vehicle


def _still(t):
    return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _vehicle(mode=GUIDED, **settings) -> Vehicle:
    v = Vehicle(_still, dataclasses.replace(VehicleParams(), **settings), armed=True, mode=mode)
    v.observe(0.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    return v


# ----------------------------------------------------------------------------- fence
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.5, 5), st.floats(0.5, 5))
def test_a_point_is_inside_a_rectangle_exactly_when_within_its_sides(x, y, a, b):
    rect = ((-a, -b), (a, -b), (a, b), (-a, b))
    if min(abs(abs(x) - a), abs(abs(y) - b)) > 1e-9:  # off the edges
        assert inside_polygon(x, y, rect) == (abs(x) < a and abs(y) < b)


def test_fence_zones_inclusion_and_exclusion():
    square = ((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0))
    fence = Fence(inclusion_polygons=(square,), exclusion_circles=(((2.0, 2.0), 1.0),))
    assert not fence.breached(0.0, 0.0)
    assert fence.breached(6.0, 0.0)  # outside the inclusion polygon
    assert fence.breached(2.5, 2.0)  # inside the exclusion circle
    both = Fence(inclusion_circles=(((0.0, 0.0), 3.0), ((4.0, 0.0), 3.0)))
    assert not both.breached(2.0, 0.0) and both.breached(-1.5, 0.0)  # inside every inclusion zone
    assert Fence().empty and not Fence().breached(1e6, 1e6)
    with pytest.raises(ValueError):
        Fence(inclusion_polygons=(((0.0, 0.0), (1.0, 0.0)),))


# ----------------------------------------------------------------------------- battery
def test_battery_voltage_falls_with_the_energy_the_thrusters_used():
    b = Battery(20000.0)
    assert b.voltage == pytest.approx(CELLS * 4.2)
    volts = []
    for _ in range(3600):
        b.drain(1.0, 1.0, 0.0)
        volts.append(b.voltage)
    assert all(v1 <= v0 + 1e-12 for v0, v1 in zip(volts, volts[1:]))
    # the charge counted is the current integrated; the power is what the thrust asked for
    assert b.voltage * b.current == pytest.approx(thrust_power(1.0, 0.0), rel=1e-9)
    assert 0 < b.remaining < 1 and b.energy_j > 0
    idle = Battery(20000.0)
    idle.drain(3600.0, 0.0, 0.0)
    assert idle.consumed_mah < b.consumed_mah  # hotel load only
    assert cell_ocv(0.0) == 3.0 and cell_ocv(1.0) == 4.2 and cell_ocv(0.5) < cell_ocv(0.6)


def test_battery_low_at_its_thresholds():
    b = Battery(100.0)
    assert not b.low(0.0, 0.0)  # both off
    while not b.low(11.0, 0.0):
        before = b.voltage
        b.drain(1.0, 1.0, 1.0)
    assert before >= 11.0 > b.voltage
    b = Battery(100.0)
    while not b.low(0.0, 40.0):
        left = b.capacity_mah - b.consumed_mah
        b.drain(1.0, 1.0, 1.0)
    assert left >= 40.0 > b.capacity_mah - b.consumed_mah


# ----------------------------------------------------------------------------- the vehicle's failsafes
@pytest.mark.parametrize("action, mode", [(0, GUIDED), (1, RTL), (2, HOLD)])
def test_fence_breach_fires_its_action_at_the_boundary(action, mode):
    v = _vehicle(fence_action=action)
    v.set_fence(Fence(inclusion_circles=(((0.0, 0.0), 2.0),)))
    x = 0.0
    while not v.fence_breached:
        assert v.breach_count == 0 and v.mode == GUIDED
        x += 0.01
        v.observe(x, (x, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert x - 0.01 <= 2.0 < x and v.breach_count == 1 and v.mode == mode  # the first sample outside
    assert ("Fence breach: " + ("report only", "RTL", "HOLD")[action]) in [t for _, t in v.notices]
    v.observe(x + 1, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # back inside: cleared, counted once
    assert not v.fence_breached and v.breach_count == 1


def test_breaches_told_at_once_at_most_once_a_second_on_each_plant_clock_and_counted_to_65500():
    """AC_Fence::record_breach: a new breach is queued to be told at once unless one was told
    within the last second of the vehicle's clock; a plant restart starts that clock again."""
    v = _vehicle(fence_action=0)
    v.set_fence(Fence(inclusion_circles=(((0.0, 0.0), 2.0),)))

    def flicker(t0: float, n: int) -> None:  # out and back in every 0.1 s: a new breach each time
        for k in range(n):
            v.observe(t0 + 0.1 * k, (3.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            v.observe(t0 + 0.1 * k + 0.05, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    flicker(10.0, 25)
    assert v.breach_count == 25 and [n for n, _ in v.breaches] == [1, 12, 23]  # at 10.0, 11.1, 12.2 s
    v.breaches.clear()
    v.restart()  # the plant's clock went back to 0: a breach at once, although 0.0 < 12.2 + 1
    flicker(0.0, 1)
    assert list(v.breaches) == [(26, 0.0)]
    v.breach_count = 65499
    flicker(5.0, 2)
    assert v.breach_count == 65500  # FENCE_STATUS carries it as a uint16


def test_a_disabled_fence_never_fires():
    v = _vehicle(fence_enable=0)
    v.set_fence(Fence(inclusion_circles=(((0.0, 0.0), 2.0),)))
    v.observe(1.0, (5.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert not v.fence_breached and v.mode == GUIDED


def test_battery_failsafe_fires_once_when_the_charge_left_falls_below_its_threshold():
    v = _vehicle(mode=AUTO, batt_capacity=10, batt_low_mah=5.0, batt_fs_low_act=2)
    t = 0.0
    while not v.battery_failsafe:
        left = v.battery.capacity_mah - v.battery.consumed_mah
        t += 0.1
        v.observe(t, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), held=(1.0, 0.5))
    assert left >= 5.0 > v.battery.capacity_mah - v.battery.consumed_mah
    assert v.mode == HOLD
    v.set_mode(AUTO)  # the operator takes over: it does not fire again
    v.observe(t + 1, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), held=(1.0, 0.5))
    assert v.mode == AUTO and sum("Battery failsafe" in text for _, text in v.notices) == 1


def test_disarmed_a_failsafe_is_reported_and_the_mode_kept():
    v = _vehicle(batt_capacity=1, batt_low_mah=0.9)
    v.arm(False)
    for t in range(1, 2000):  # the hotel load alone
        v.observe(float(t), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert v.battery_failsafe and v.mode == GUIDED


# ----------------------------------------------------------------------------- modes and progress
def _fly(v: Vehicle, t_end: float, dt: float = 0.1) -> None:
    """The boat exactly on its reference (a perfect controller), to t_end."""
    t = v.t
    while t < t_end:
        t += dt
        x, y = v.reference(t)[:2]
        v.observe(t, (x, y, 0.0, 0.0, 0.0, 0.0))


def test_mission_progress_and_rtl_at_the_end_then_hold_at_home():
    v = _vehicle(mode=HOLD)
    v.set_mission([(1, (2.0, 0.0)), (2, (2.0, 2.0))], speed=0.5, rtl_at_end=True, total=3)
    assert v.start_mission(1) and v.mode == AUTO and v.current_seq == 1
    _fly(v, 120.0)
    assert list(v.reached) == [1, 2] and v.mission_state == COMPLETE
    texts = [t for _, t in v.notices]
    assert "Mission complete: 2 waypoints, RTL" in texts and "Reached home" in texts
    assert v.mode == HOLD and v.reference(1e6)[:4] == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-6)


def test_rtl_goes_to_the_nearer_rally_point():
    v = _vehicle(mode=HOLD)
    v.observe(0.1, (4.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    v.rally = ((3.0, 1.0), (-9.0, 0.0))
    v.set_mode(RTL)
    assert v.target == (3.0, 1.0)
    _fly(v, 60.0)
    assert v.mode == HOLD and "Reached rally point" in [t for _, t in v.notices]


def test_converged_only_after_staying_close_to_the_scenario_reference():
    v = Vehicle(_still, VehicleParams(), armed=True, mode=AUTO)
    v.observe(0.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    v.observe(4.9, (0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert not v.converged
    v.observe(5.0, (3.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # off again: the count restarts
    v.observe(9.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    v.observe(13.9, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert not v.converged
    v.observe(14.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert v.converged
    hold = _vehicle(mode=HOLD)  # a mode's own reference starts at the boat: no "converged" there
    _fly(hold, 10.0)
    assert not hold.converged and not any("Converged" in t for _, t in hold.notices)
    assert MANUAL not in (v.mode, hold.mode)


@given(turn=st.floats(-2.8, 2.8).filter(lambda a: abs(a) > 0.1), inside=st.floats(0.0, 2.0),
       before=st.floats(0.05, 2.0))
def test_a_corner_is_reached_where_the_boat_crosses_its_bisector_however_far_inside(turn, inside, before):
    """A boat that cuts a corner (the path's turn does) reaches the waypoint on the corner's
    bisector, even farther than WP_RADIUS inside it; not before it."""
    import math
    v = _vehicle(mode=AUTO, wp_radius=0.1)
    corner = (5.0, 0.0)
    after = (corner[0] + 5.0 * math.cos(turn), 5.0 * math.sin(turn))
    v.set_mission([(1, corner), (2, after)])
    # the bisector's inner side: halfway between -leg in and leg out
    bx, by = -1.0 + math.cos(turn), math.sin(turn)
    n = math.hypot(bx, by)
    p = (corner[0] + inside * bx / n, inside * by / n)
    back = (p[0] - before, p[1])  # a bit earlier along leg 1's direction: before the bisector
    v.observe(1.0, (*back, 0.0, 0.0, 0.0, 0.0))
    assert v.next_wp == 0 or math.dist(back, corner) < 0.1
    v.observe(2.0, (p[0] + 1e-3 * math.cos(turn / 2), p[1] + 1e-3 * math.sin(turn / 2), 0.0, 0.0, 0.0, 0.0))
    assert v.next_wp == 1 and list(v.reached) == [1]
