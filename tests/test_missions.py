"""The operator's modes flown in process on the paper's plant (``bridge.missions.Rig``: plant
and autopilot nodes over a MemoryLink, the ground station fed real frames): a square mission
from a boat facing away from it, guided targets streamed and changed, LOITER. Short runs;
the full measurement (8 headings, cs2-hil) is ``python -m bridge.missions``."""
from __future__ import annotations

import math

import pytest

from autopilot.guidance import Target
from autopilot.vehicle import AUTO, GUIDED, HOLD, LOITER
from bridge.missions import Rig, guided, loiter, square, square_across
from bridge.scenario import load


@pytest.fixture(scope="module")
def paper():
    return load("paper")


def test_a_square_mission_from_a_boat_facing_away_passes_every_corner_in_time(paper):
    fig, track, legs = square(paper, 135)
    assert fig["complete"] and fig["corners_within_radius"]
    assert fig["time_over_legs_time"] <= 1.3  # measured 1.19 (docs/ground-station.md)
    assert fig["max_cross_track_m"] <= 0.3  # measured 0.13 after the first leg is captured
    assert fig["modes"]["AUTO mission"]["samples"] == len(track)
    assert math.dist(track[-1], legs[-1]) < 0.5


def test_a_streamed_guided_target_is_flown_as_one_sent_once(paper):
    once, streamed = guided(paper, None, t_max=40.0), guided(paper, 50.0, t_max=40.0)
    assert once["reached"] and streamed["reached"]
    assert streamed["time_s"] <= 1.2 * once["time_s"]


def _guided_for_15_s(scenario, target):
    """A rig in GUIDED, 15 s on its way to ``target``."""
    rig = Rig(scenario, 0.0, mode=GUIDED)
    rig.ready()
    rig.position_target(*target)
    rig.run(lambda: False, 15.0)
    return rig, rig.vehicle


def _bare(target: Target, preview: bool = False) -> Target:
    """The same virtual target on its path without the line-of-sight steering (the velocity along
    the path) and, unless ``preview``, without the course preview."""
    bare = Target(target.path, target.t, target.sd, target.preview if preview else 0.0)
    bare.s, bare.sdd = target.s, target.sdd
    return bare


def test_a_new_target_continues_from_the_virtual_target_and_a_repeated_one_changes_nothing(paper):
    rig, v = _guided_for_15_s(paper, (4.0, 0.0))
    first = v.reference
    for _ in range(5):  # the same target again, as a stream sends it
        rig.position_target(4.0, 0.0)
        rig.step()
    assert v.reference is first and first.sd > 0.1
    before = _bare(first, preview=True)(v.t)
    rig.position_target(4.0, 3.0)  # a new one, between two samples
    after = v.reference
    assert after is not first and after.path.end == pytest.approx((4.0, 3.0))
    assert (after.beta_f, after.err) == (first.beta_f, first.err)  # the line-of-sight steering goes on
    now = _bare(after, preview=True)(v.t)
    assert now[:2] == pytest.approx(before[:2], abs=1e-9)  # same place and speed: no restart
    assert math.hypot(*now[2:4]) == pytest.approx(math.hypot(*before[2:4]), abs=1e-9)
    # the same course too, but for the course preview (WP_PREVIEW) that already looks into the new turn
    turn = math.atan2(before[2] * now[3] - before[3] * now[2], before[2] * now[2] + before[3] * now[3])
    assert 0.0 < turn < 0.2
    assert _bare(after)(v.t)[:4] == pytest.approx(_bare(first)(v.t)[:4], abs=1e-9)  # without it: the same velocity
    rig.run(lambda: after.done, 60.0)
    assert after.done and math.dist(rig.position, (4.0, 3.0)) < 0.3


def test_a_mission_started_from_a_boat_holding_in_guided_gets_under_way(paper):
    """The timeline of a ground station's day that deadlocked (tests/test_gcs_pymavlink.py on a
    fast host): disarmed 18.73 s, armed, GUIDED at 32.28 s (holding where it drifted to), AUTO at
    56.07 s. The new path's target started 0.86 m off, beyond its leash, so it waited while the
    boat chased it at 0.2 m/s, whose turn at the r* clamp (0.3 rad/s) has a radius of 0.67 m: the boat
    orbited it at 0.7 m for 900 s. Chased no faster than it can turn onto it, it gets there."""
    rig = Rig(paper, 0.0, mode=HOLD)
    v = rig.vehicle
    v.arm(False)
    rig.run(lambda: False, 18.73)
    v.arm(True)
    rig.run(lambda: False, 32.28 - 18.73)
    v.set_mode(GUIDED)
    rig.run(lambda: False, 56.07 - 32.28)
    v.set_mission([(1, (4.0, 0.0)), (2, (4.0, 4.0)), (3, (0.0, 4.0))])
    v.set_mode(AUTO)
    assert rig.run(lambda: v.next_wp > 0, 60.0)  # the first waypoint, 4.5 m on: 27.6 s (stuck before)


def test_hold_after_guided_stops_on_the_virtual_targets_course(paper):
    rig, v = _guided_for_15_s(paper, (10.0, 0.0))
    x, y, course = v.reference.course()
    speed = v.reference.sd
    v.set_mode(HOLD)
    hold = v.reference
    assert isinstance(hold, Target) and hold.sd == speed
    end = hold.path.end
    assert math.atan2(end[1] - y, end[0] - x) == pytest.approx(course, abs=1e-9)
    assert v.set_mode(HOLD) and v.reference is hold  # entering the mode it is in changes nothing


def test_loiter_keeps_the_boat_within_loit_radius(paper):
    fig, track = loiter(paper, duration=60.0)
    assert fig["share_within"] >= 0.95 and fig["max_distance_m"] <= fig["loit_radius_m"] + 0.1
    assert fig["modes"]["LOITER"]["samples"] == len(track)
    rig = Rig(paper, 0.0)
    rig.ready()
    rig.vehicle.set_mode(LOITER)
    assert math.dist(rig.vehicle.loiter_point, rig.position) == pytest.approx(0.5 * rig.vehicle.settings.loit_radius,
                                                                              abs=0.01)


def test_a_square_across_processes_in_lockstep_is_the_one_in_process_bit_for_bit(paper, tmp_path):
    """msv-autopilot and msv-plant on their UDP link, the mission uploaded and started by a
    pymavlink ground station before the plant runs: the same figures, to the last bit."""
    inside, _, _ = square(paper, 90)
    across = square_across("paper", 90, "lockstep", tmp_path)
    for key in ("complete", "mission_time_s", "rms_cross_track_m", "max_cross_track_m", "capture_time_s",
                "corner_closest_m", "path_length_m"):
        assert across[key] == inside[key], key
