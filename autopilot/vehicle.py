"""What the boat is doing: armed or not, its mode, the reference the controller tracks, and
the vehicle's own watch (mission progress, geofence, battery).

Modes use ArduPilot Rover's numbers and behaviour (the boat is an ArduPilot Rover to the
ground station, docs/ground-station.md):

========  ==  ===============================================================
MANUAL     0  no control law: zero set-points (there is no RC to steer with)
HOLD       4  stop, braking at ``guidance.ACCEL_M_S2``, and hold where stopped
LOITER     5  circle the loiter point at half LOIT_RADIUS (``guidance.loiter``)
AUTO      10  fly the uploaded mission (legs and turns, ``autopilot.guidance``),
              resuming at the current waypoint; with no mission, the
              scenario's reference
RTL       11  go to the nearest of home and the rally points, then HOLD there
GUIDED    15  go to the last guided target at the mission speed, then hold it;
              no target yet: as HOLD
========  ==  ===============================================================

Every mode but AUTO on the scenario's reference flies a path (``autopilot.guidance``) with
a virtual target that waits for the boat: ``observe`` updates it once per sample with the
boat's (estimated) position, before the control step samples it; with the backstepping
law (``law``, the law's position gain, set by the autopilot node; not for LOS-PID) the
target also steers the boat by line of sight (``autopilot.guidance``). A new path (a mode, a
guided target, a mission or its current item, a speed) starts from the virtual target's
present position, course and speed, so the reference never jumps nor restarts from rest;
from the boat's position, heading and surge speed when no path is flown (the scenario's
reference, the first sample, a plant restart). Entering the mode the boat is in, or
sending the guided target it has (within SAME_TARGET_M), changes nothing (as ArduPilot).

The autopilot starts armed in AUTO on the scenario's reference unless told otherwise, so
a run without a ground station tracks the scenario exactly as before. Disarmed (or in
MANUAL), the plant gets zero set-points and the controller does not run.

At every telemetry sample (``observe``, on the telemetry's clock) the vehicle drains its
battery by the thrust held since the last sample, marks mission waypoints reached (within
WP_RADIUS or past it, in order: across the line square to the leg through it, at a corner
its bisector), ends RTL in HOLD on arrival, checks the geofence and the battery failsafe
(each fires its action once, on entry: RTL or HOLD, parameters FENCE_ACTION and
BATT_FS_LOW_ACT), and says "converged" once the boat has stayed within CONVERGED_M of the
scenario's reference for CONVERGED_FOR_S. Changes of state are queued as (severity, text)
``notices`` for the ground station's STATUSTEXT, reached waypoints in ``reached``, breaches
to tell at once (at most one a second, BREACH_TOLD_S) in ``breaches``.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Callable, Sequence

from autopilot.battery import Battery
from autopilot.fence import Fence
from autopilot import guidance
from autopilot.guidance import Target, legs, loiter, stop
from autopilot.modes import AUTO, GUIDED, HOLD, LOITER, MANUAL, MODE_NAMES, RTL  # noqa: F401  (the vehicle's modes, kept in a leaf)
from autopilot.params import VehicleParams

SAME_TARGET_M = 0.01  # a guided target this close to the one flown is the same (a stream of it)
MOVING_M_S = 0.02  # a virtual target slower than this starts a new path along the boat's heading
HOME = (0.0, 0.0)  # local North, East of home: the origin, as HOME_POSITION says
CONVERGED_M = 0.25  # within this of the scenario's reference ...
CONVERGED_FOR_S = 5.0  # ... for this long (vehicle time): "converged"
MAX_DRAIN_DT_S = 1.0  # a longer telemetry gap drains the battery for this long only
# ArduPilot's AC_Fence::record_breach: a new breach is told at once (FENCE_STATUS), but not within
# this long (vehicle clock) of the last one told so; the 1 Hz stream tells the rest
BREACH_TOLD_S = 1.0
BREACH_COUNT_MAX = 65500  # the count stops here (FENCE_STATUS carries it as a uint16; AC_Fence's)
# MAV_SEVERITY of the STATUSTEXT
CRITICAL, WARNING, NOTICE, INFO = 2, 4, 5, 6
# MISSION_STATE of MISSION_CURRENT
NO_MISSION, NOT_STARTED, ACTIVE, PAUSED, COMPLETE = 1, 2, 3, 4, 5
_ACTIONS = {0: "report only", 1: "RTL", 2: "HOLD"}  # FENCE_ACTION, BATT_FS_LOW_ACT

Point = tuple[float, float]


class Vehicle:
    def __init__(self, scenario_reference: Callable, settings: VehicleParams = VehicleParams(),
                 armed: bool = True, mode: int = AUTO, home: Point = HOME):
        if mode not in MODE_NAMES:
            raise ValueError(f"unknown mode {mode}; expected one of {MODE_NAMES}")
        self.scenario_reference = scenario_reference
        self.battery = Battery(settings.batt_capacity)
        self.settings = settings
        self.home = home
        self.armed = armed
        self.mode = mode
        self.waypoints: tuple[tuple[int, Point], ...] = ()  # (mission item seq, point) to fly through
        self.mission_speed: float | None = None  # set by DO_CHANGE_SPEED; None: WP_SPEED
        self.mission_rtl = False  # the mission ends with NAV_RETURN_TO_LAUNCH
        self.mission_total = 0  # mission items but home (MISSION_CURRENT's total)
        self.next_wp = 0  # index into waypoints of the one being flown to
        self._leg_start: Point = (0.0, 0.0)  # where the leg to waypoints[next_wp] starts
        self.mission_state = NO_MISSION
        self.reached: deque[int] = deque(maxlen=64)  # seqs reached, for MISSION_ITEM_REACHED
        self.rally: tuple[Point, ...] = ()
        self.fence = Fence()
        self.fence_breached = False
        self.breach_count = 0
        self.breach_t = 0.0
        self.breaches: deque[tuple[int, float]] = deque(maxlen=8)  # (count, t) of breaches to tell at once
        self._breach_told_t = -math.inf  # vehicle time of the last breach told at once
        self.battery_failsafe = False
        self.guided_target: Point | None = None
        self.target: Point | None = None  # where GUIDED or RTL goes, until reached
        self.loiter_point: Point | None = None  # the centre LOITER circles
        self.reference: Callable = scenario_reference
        self.t: float | None = None
        self.state: Sequence[float] | None = None
        self.converged = False
        self._close_since: float | None = None
        self.failsafe = False  # telemetry from the plant lost (set by msv-autopilot)
        self.notices: deque[tuple[int, str]] = deque(maxlen=32)
        self._engage_pending = mode != AUTO
        self.law = None  # the trajectory-tracking law's position gain c(|z_e|): paths are steered by line of sight

    @property
    def settings(self) -> VehicleParams:
        return self._settings

    @settings.setter
    def settings(self, value: VehicleParams) -> None:
        self._settings = value
        self.battery.capacity_mah = value.batt_capacity

    @property
    def active(self) -> bool:
        """The control law runs (armed, not MANUAL)."""
        return self.armed and self.mode != MANUAL

    @property
    def mode_name(self) -> str:
        return MODE_NAMES[self.mode]

    @property
    def speed(self) -> float:
        return self.mission_speed or self.settings.wp_speed

    @property
    def current_seq(self) -> int:
        """MISSION_CURRENT's seq: the waypoint flown to (the last one when complete)."""
        if not self.waypoints:
            return 0
        return self.waypoints[min(self.next_wp, len(self.waypoints) - 1)][0]

    def observe(self, t: float, state: Sequence[float], held: tuple[float, float] = (0.0, 0.0)) -> None:
        """A new telemetry sample (before the control step); ``held``: the thrust held since the
        previous one, as fractions (-1..1) of the actuator bounds (``autopilot.battery``)."""
        if self.t is not None and t > self.t:
            self.battery.drain(min(t - self.t, MAX_DRAIN_DT_S), *held)
        self.t, self.state = t, state
        if self._engage_pending:
            self._engage()
        if isinstance(self.reference, Target) and self.active:
            self.reference.update(t, state)  # the path parameter's update law, at this sample
        self._watch()

    def restart(self) -> None:
        """The plant restarted (its clock went back): the mode's reference starts again,
        from the next sample's position and time."""
        self.state = None
        self.t = None
        self._breach_told_t = -math.inf  # a time on the old plant's clock
        self.reference = self.scenario_reference  # the old path is on the old plant's clock
        self._engage()

    def arm(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.notices.append((NOTICE, "Armed" if armed else "Disarmed"))

    def set_mode(self, mode: int) -> bool:
        """Enter ``mode`` (the mode the boat is in: nothing changes); False if it is unknown."""
        if mode not in MODE_NAMES:
            return False
        if mode != self.mode:
            self._switch(mode)
            self._engage()
        return True

    def _switch(self, mode: int) -> None:
        if self.mode == AUTO and mode != AUTO and self.mission_state == ACTIVE:
            self.mission_state = PAUSED
        self.mode = mode
        self.notices.append((NOTICE, f"Mode {MODE_NAMES[mode]}"))

    def set_mission(self, waypoints: Sequence[tuple[int, Point]], speed: float | None = None,
                    rtl_at_end: bool = False, total: int | None = None) -> None:
        """A new mission: (item seq, local North/East m) waypoints, the speed its DO_CHANGE_SPEED
        gives (None: WP_SPEED), whether it ends in RTL and its count of items (home excluded;
        default: the waypoints); flown from the next entry into AUTO, at once if in AUTO."""
        self.waypoints = tuple(waypoints)
        self.mission_total = len(self.waypoints) if total is None else total
        self.mission_speed = speed
        self.mission_rtl = rtl_at_end
        self.next_wp = 0
        self.mission_state = NOT_STARTED if self.waypoints else NO_MISSION
        self.notices.append((NOTICE, f"Mission of {len(self.waypoints)} waypoints"))
        if self.mode == AUTO:
            self._engage()

    def set_mission_current(self, seq: int) -> bool:
        """Fly to the first waypoint at or after item ``seq`` (DO_SET_MISSION_CURRENT); False if none."""
        index = next((i for i, (s, _) in enumerate(self.waypoints) if s >= seq), None)
        if index is None:
            return False
        self.next_wp = index
        if self.mission_state == COMPLETE:
            self.mission_state = PAUSED
        if self.mode == AUTO:
            self._engage()
        return True

    def start_mission(self, seq: int = 0) -> bool:
        """MISSION_START: AUTO from the waypoint at or after item ``seq``; False without a mission."""
        if not self.waypoints or not self.set_mission_current(seq):
            return False
        if self.mode != AUTO:
            self.set_mode(AUTO)
        elif self.mission_state != ACTIVE:  # in AUTO on the scenario's reference
            self._engage()
        return True

    def set_speed(self, speed: float) -> None:
        """DO_CHANGE_SPEED: the speed from now on; a path being flown continues at it."""
        if float(speed) == self.speed:
            return
        self.mission_speed = float(speed)
        self.notices.append((INFO, f"Speed {speed:g} m/s"))
        if self.mode in (AUTO, GUIDED, RTL, LOITER) and isinstance(self.reference, Target):
            self._engage()

    def set_guided_target(self, x: float, y: float) -> None:
        """The guided target; the one flown again (a stream of it) changes nothing."""
        old = self.guided_target
        if old is not None and math.hypot(x - old[0], y - old[1]) < SAME_TARGET_M:
            return
        self.guided_target = (x, y)
        if self.mode == GUIDED:
            self._engage()

    def set_fence(self, fence: Fence) -> None:
        self.fence = fence
        self.fence_breached = False
        self.notices.append((NOTICE, "Fence cleared" if fence.empty else "Fence accepted"))

    def rtl_point(self, here: Point) -> Point:
        """Home or the nearest rally point, whichever is nearer (ArduPilot Rover's RTL)."""
        return min((self.home, *self.rally), key=lambda p: math.hypot(p[0] - here[0], p[1] - here[1]))

    def tracking_error(self) -> float:
        """Distance from the boat to its reference at the last sample (m); NaN before the first."""
        if self.state is None:
            return math.nan
        xr, yr = self.reference(self.t)[:2]
        return math.hypot(self.state[0] - xr, self.state[1] - yr)

    # -- the watch at every sample --------------------------------------------------
    def _watch(self) -> None:
        x, y = self.state[0], self.state[1]
        radius = self.settings.wp_radius
        if self.mode == AUTO and self.mission_state == ACTIVE:
            seq, (wx, wy) = self.waypoints[self.next_wp]
            nx, ny = self._past_direction()
            # within WP_RADIUS, or past it: across the line through it square to the leg (as ArduPilot),
            # or at a corner the corner's bisector, which the path's turn crosses at its apex
            if math.hypot(x - wx, y - wy) < radius or (x - wx) * nx + (y - wy) * ny > 0:
                self._leg_start = (wx, wy)
                self._reached_waypoint(seq)
        elif self.target is not None and math.hypot(x - self.target[0], y - self.target[1]) < radius:
            target, self.target = self.target, None
            if self.mode == RTL:  # HOLD on the RTL path, which stops at the point
                self.notices.append((NOTICE, "Reached home" if target == self.home else "Reached rally point"))
                self._switch(HOLD)
            else:
                self.notices.append((INFO, "Reached guided target"))
        self._watch_fence(x, y)
        self._watch_battery()
        self._watch_convergence()

    def _past_direction(self) -> Point:
        """A boat at p is past the waypoint w flown to when (p - w) . n > 0: n along the leg into
        it (the line square to the leg through it, ArduPilot's test), or, where the mission
        turns there, the sum of the unit vectors along the legs in and out (the corner's bisector:
        the turn cuts the corner, so a boat on it may never cross the square line)."""
        wx, wy = self.waypoints[self.next_wp][1]
        px, py = self._leg_start
        ix, iy = wx - px, wy - py
        n_in = math.hypot(ix, iy)
        if n_in > 0.0:
            ix, iy = ix / n_in, iy / n_in
        if self.next_wp + 1 < len(self.waypoints) and n_in > 0.0:
            cx, cy = self.waypoints[self.next_wp + 1][1]
            ox, oy = cx - wx, cy - wy
            n_out = math.hypot(ox, oy)
            if n_out > 0.0:
                bx, by = ix + ox / n_out, iy + oy / n_out
                if math.hypot(bx, by) > 1e-6:  # not a reversal
                    return bx, by
        return ix, iy

    def _reached_waypoint(self, seq: int) -> None:
        self.reached.append(seq)
        self.notices.append((INFO, f"Reached waypoint #{seq}"))
        self.next_wp += 1
        if self.next_wp == len(self.waypoints):
            self.mission_state = COMPLETE
            self.notices.append((NOTICE, f"Mission complete: {len(self.waypoints)} waypoints"
                                 + (", RTL" if self.mission_rtl else "")))
            if self.mission_rtl:
                self.set_mode(RTL)

    def _watch_fence(self, x: float, y: float) -> None:
        breached = bool(self.settings.fence_enable) and not self.fence.empty and self.fence.breached(x, y)
        if breached and not self.fence_breached:
            self.breach_count = min(self.breach_count + 1, BREACH_COUNT_MAX)
            self.breach_t = self.t
            if self.t - self._breach_told_t > BREACH_TOLD_S:
                self._breach_told_t = self.t
                self.breaches.append((self.breach_count, self.t))
            action = self.settings.fence_action
            self.notices.append((CRITICAL, f"Fence breach: {_ACTIONS[action]}"))
            self._failsafe_action(action)
        elif self.fence_breached and not breached:
            self.notices.append((NOTICE, "Fence breach cleared"))
        self.fence_breached = breached

    def _watch_battery(self) -> None:
        s, b = self.settings, self.battery
        if not self.battery_failsafe and b.low(s.batt_low_volt, s.batt_low_mah):
            self.battery_failsafe = True
            self.notices.append((CRITICAL, f"Battery failsafe: {b.voltage:.2f} V, {b.consumed_mah:.0f} mAh used: "
                                           f"{_ACTIONS[s.batt_fs_low_act]}"))
            self._failsafe_action(s.batt_fs_low_act)

    def _failsafe_action(self, action: int) -> None:
        mode = {1: RTL, 2: HOLD}.get(action)
        if self.active and mode is not None and self.mode != mode:
            self.set_mode(mode)

    def _watch_convergence(self) -> None:
        if not self.active or self.converged or self.reference is not self.scenario_reference:
            return
        if self.tracking_error() >= CONVERGED_M:
            self._close_since = None
        elif self._close_since is None:
            self._close_since = self.t
        elif self.t - self._close_since >= CONVERGED_FOR_S:
            self.converged = True
            self.notices.append((NOTICE, f"Converged: within {CONVERGED_M:g} m of the reference "
                                         f"for {CONVERGED_FOR_S:g} s"))

    def _start(self) -> tuple[Point, float, float]:
        """Where a new path starts: the virtual target's position, course and speed; the boat's
        position, heading and surge speed when no path is flown or the target is at rest."""
        x, y, psi, u = self.state[:4]
        ref = self.reference
        if isinstance(ref, Target):
            tx, ty, course = ref.course()
            return (tx, ty), (course if ref.sd >= MOVING_M_S else psi), ref.sd
        return (x, y), psi, max(0.0, u)

    def _engage(self) -> None:
        """Pick the reference of the current mode, continuing from the present one."""
        self.converged = False
        self._close_since = None
        self.target = None
        self.loiter_point = None
        if self.state is None:  # position unknown until the first sample
            self._engage_pending = self.mode != AUTO or bool(self.waypoints)
            return
        self._engage_pending = False
        if self.mode == AUTO and not self.waypoints:
            self.reference = self.scenario_reference
            return
        here, course, speed = self._start()
        s = self.settings
        if self.mode == AUTO:
            if self.mission_state == COMPLETE:
                self.next_wp = 0
            self.mission_state = ACTIVE
            self._leg_start = here
            path = legs(here, [p for _, p in self.waypoints[self.next_wp:]], self.speed, s.wp_radius, course)
        elif self.mode == GUIDED and self.guided_target is not None or self.mode == RTL:
            self.target = self.guided_target if self.mode == GUIDED else self.rtl_point(self.state[:2])
            path = legs(here, [self.target], self.speed, s.wp_radius, course)
        elif self.mode == LOITER:
            path = loiter(here, course, 0.5 * s.loit_radius, self.speed)
            self.loiter_point = path.point
        else:  # HOLD, GUIDED without target, MANUAL (the controller does not run)
            path = stop(here, course, speed)
        old = self.reference
        self.reference = Target(path, self.t, speed, s.wp_preview, self.law if guidance.LOS else None)
        if isinstance(old, Target):  # the line-of-sight steering goes on as it was (its crab angle, its turn)
            self.reference.carry(old)
