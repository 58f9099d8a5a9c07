"""What the boat is doing: armed or not, its mode, and the reference the controller tracks.

Modes use ArduRover's numbers (what pymavlink, MAVProxy and QGroundControl show for a
surface boat):

========  ==  ===============================================================
MANUAL     0  no control law: zero set-points (there is no RC to steer with)
HOLD       4  hold the position where the mode was entered
AUTO      10  fly the uploaded mission (a smooth path through its waypoints,
              ``autopilot.mission``) from where AUTO was entered; with no
              mission, the scenario's reference
GUIDED    15  go to the last guided target at the mission speed, then hold it;
              no target yet: hold the position where the mode was entered
========  ==  ===============================================================

The autopilot starts armed in AUTO on the scenario's reference unless told otherwise, so
a run without a ground station tracks the scenario exactly as before. Disarmed (or in
MANUAL), the plant gets zero set-points and the controller does not run.

Changes of state are queued as (severity, text) ``notices`` for the ground station's
STATUSTEXT.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Callable, Sequence

from autopilot.mission import WaypointPath

MANUAL, HOLD, AUTO, GUIDED = 0, 4, 10, 15
MODE_NAMES = {MANUAL: "MANUAL", HOLD: "HOLD", AUTO: "AUTO", GUIDED: "GUIDED"}
CONVERGED_M = 0.25  # tracking error below which the boat is said to have converged (STATUSTEXT)
NOTICE = 5  # MAV_SEVERITY_NOTICE of the STATUSTEXT


class Vehicle:
    def __init__(self, scenario_reference: Callable, mission_speed: float, armed: bool = True, mode: int = AUTO):
        if mode not in MODE_NAMES:
            raise ValueError(f"unknown mode {mode}; expected one of {MODE_NAMES}")
        if not (math.isfinite(mission_speed) and mission_speed > 0):
            raise ValueError(f"mission speed must be > 0 m/s, got {mission_speed!r}")
        self.scenario_reference = scenario_reference
        self.mission_speed = float(mission_speed)
        self.armed = armed
        self.mode = mode
        self.mission: tuple[tuple[float, float], ...] = ()
        self.guided_target: tuple[float, float] | None = None
        self.reference: Callable = scenario_reference
        self.t: float | None = None
        self.state: Sequence[float] | None = None
        self.converged = False
        self.failsafe = False  # telemetry from the plant lost (set by msv-autopilot)
        self.notices: deque[tuple[int, str]] = deque(maxlen=32)
        self._engage_pending = mode != AUTO

    @property
    def active(self) -> bool:
        """The control law runs (armed, not MANUAL)."""
        return self.armed and self.mode != MANUAL

    @property
    def mode_name(self) -> str:
        return MODE_NAMES[self.mode]

    def observe(self, t: float, state: Sequence[float]) -> None:
        """A new telemetry sample (before the control step)."""
        self.t, self.state = t, state
        if self._engage_pending:
            self._engage()

    def restart(self) -> None:
        """The plant restarted (its clock went back): the mode's reference starts again,
        from the next sample's position and time."""
        self.state = None
        self._engage()

    def arm(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.notices.append((NOTICE, "Armed" if armed else "Disarmed"))

    def set_mode(self, mode: int) -> bool:
        """Enter ``mode`` (re-entering restarts it); False if the mode is unknown."""
        if mode not in MODE_NAMES:
            return False
        self.mode = mode
        self.notices.append((NOTICE, f"Mode {MODE_NAMES[mode]}"))
        self._engage()
        return True

    def set_mission(self, points: Sequence[tuple[float, float]], speed: float | None = None) -> None:
        """A new mission (local North, East, m; ``speed`` m/s along it and to guided targets from
        now on, if given); flown from the next entry into AUTO, at once if in AUTO."""
        self.mission = tuple(points)
        if speed is not None:
            self.mission_speed = float(speed)
        self.notices.append((NOTICE, f"Mission of {len(self.mission)} waypoints"))
        if self.mode == AUTO:
            self._engage()

    def set_guided_target(self, x: float, y: float) -> None:
        self.guided_target = (x, y)
        if self.mode == GUIDED:
            self._engage()

    def tracking_error(self) -> float:
        """Distance from the boat to its reference at the last sample (m); NaN before the first."""
        if self.state is None:
            return math.nan
        xr, yr = self.reference(self.t)[:2]
        return math.hypot(self.state[0] - xr, self.state[1] - yr)

    def check_converged(self) -> None:
        """Queue a notice the first time the tracking error falls below CONVERGED_M after an engage."""
        if self.active and not self.converged and self.tracking_error() < CONVERGED_M:
            self.converged = True
            self.notices.append((NOTICE, f"Converged: tracking error below {CONVERGED_M:g} m"))

    def _engage(self) -> None:
        """Pick the reference of the current mode, starting here and now."""
        self.converged = False
        if self.state is None:  # position unknown until the first sample
            self._engage_pending = self.mode != AUTO or bool(self.mission)
            return
        self._engage_pending = False
        here = (self.state[0], self.state[1])
        if self.mode == AUTO:
            self.reference = (WaypointPath((here, *self.mission), self.mission_speed, self.t)
                              if self.mission else self.scenario_reference)
        elif self.mode == GUIDED and self.guided_target is not None:
            self.reference = WaypointPath((here, self.guided_target), self.mission_speed, self.t)
        else:  # HOLD, GUIDED without target, MANUAL (the controller does not run)
            self.reference = WaypointPath((here,), self.mission_speed, self.t)
