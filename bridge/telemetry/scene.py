"""Foxglove's view of a rig's samples: the messages its Map, 3D, Plot and Log panels take as they are.

`Scene.messages(key, sample, t_ns)` turns one telemetry sample (as published on zenoh,
decoded from JSON) into Foxglove messages (the foxglove-sdk's own types, protobuf) and
derived JSON records, each with its topic:

- `state` -> `/<p>/<id>/fix` (foxglove.LocationFix, about `origin`), `/<p>/<id>/pose`
  (foxglove.PoseInFrame in frame `ned`), `/<p>/<id>/tf` (foxglove.FrameTransform `ned` ->
  `<p>/<id>/base`; one channel per vessel, so that each is monotonic in time in a fleet),
  `/<p>/<id>/tf_static` (`map` -> `ned`, a half turn about North, so that the 3D panel's
  `map` frame has z up; every TRACK_PERIOD_S, so that a seek finds it), and every
  TRACK_PERIOD_S of simulated time `/<p>/<id>/track` and `/<p>/<id>/reference` (foxglove.SceneUpdate: the track so far;
  the scenario's reference path REFERENCE_SPAN_S behind and ahead, and the reference
  point now). Every field Foxglove's JSON schemas require is filled (covariance unknown,
  zero translation, identity poses, lifetime 0: until replaced), so the messages stay
  valid when re-encoded to JSON;
- `setpoint` -> `/<p>/<id>/force` (JSON, FORCE_FIELDS): the held command in N and N·m,
  the force the erf saturation applies, the asymmetric bounds, and which channel's
  trigger fired;
- `event` -> `/<p>/<id>/log` (foxglove.Log, STATUSTEXT severity as the level), and a mode
  or state change in `heartbeat` -> a Log line too.

msv-log writes these into the MCAP beside the samples; `msv-hil view` streams them live or
replayed (docs/telemetry.md, "Live view").
"""
from __future__ import annotations

import math
import time
from collections import deque

from foxglove.messages import (Color, Duration, FrameTransform, LinePrimitive, LocationFix, Log, LogLevel, Point3,
                               Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp,
                               Vector3)

from autopilot.geodesy import DEFAULT_ORIGIN, to_global
from autopilot.reference import reference_from
from bridge.link.wire import phi_scale
from bridge.scenario import Scenario
from bridge.telemetry.schemas import object_schema
from plant_sim.saturation import saturate

TRACK_PERIOD_S = 0.5  # simulated s between track and reference-path updates
TRACK_PERIOD_NS = round(TRACK_PERIOD_S * 1e9)
TRACK_POINTS = 4000  # newest positions kept in the track
REFERENCE_SPAN_S = 20.0  # reference path drawn this long behind and ahead of now
REFERENCE_STEP_S = 0.25
_MAP_TO_NED = Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)  # half turn about North: z down -> z up
_ZERO = Vector3(x=0.0, y=0.0, z=0.0)
_IDENTITY = Pose(position=_ZERO, orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
_UNKNOWN_COVARIANCE = [0.0] * 9  # with position_covariance_type Unknown
_FOREVER = Duration(sec=0, nsec=0)  # a SceneEntity's lifetime: until replaced
_LEVELS = {"EMERGENCY": LogLevel.Fatal, "ALERT": LogLevel.Fatal, "CRITICAL": LogLevel.Fatal, "ERROR": LogLevel.Error,
           "WARNING": LogLevel.Warning, "NOTICE": LogLevel.Info, "INFO": LogLevel.Info, "DEBUG": LogLevel.Debug}
FORCE_FIELDS = {
    "t_sim": ("number", "s", "simulated time of the set-point"),
    "phi_u": ("number", "N", "surge command held until the next event (u_cmd x S_u)"),
    "phi_r": ("number", "N·m", "yaw command held until the next event (r_cmd x S_r)"),
    "tau_u": ("number", "N", "surge force the saturation applies (eq. 4)"),
    "tau_r": ("number", "N·m", "yaw moment the saturation applies (eq. 4)"),
    "tau_u_min": ("number", "N", "surge bound tau_minus"), "tau_u_max": ("number", "N", "surge bound tau_plus"),
    "tau_r_min": ("number", "N·m", "yaw bound tau_minus"), "tau_r_max": ("number", "N·m", "yaw bound tau_plus"),
    "event_u": ("boolean", "", "the surge channel's trigger fired (its command changed)"),
    "event_r": ("boolean", "", "the yaw channel's trigger fired (its command changed)"),
}
FORCE_SCHEMA = object_schema("msv.force", FORCE_FIELDS, "held command and applied force against the bounds")


class SampleClock:
    """The timeline time of each sample: its receive time, or (`sim`) its simulated time, and for
    a sample without one (events, heartbeats, stats) its vessel's latest (the newest of any
    vessel for keys of no vessel). Lockstep runs go far faster than the wall clock: on
    simulated time their timeline is the run's own."""

    def __init__(self, sim: bool):
        self.sim = sim
        self.latest: dict[str, int] = {}  # vessel -> its latest simulated time, ns

    def __call__(self, key: str, sample, t_recv_ns: int) -> int:
        if not self.sim:
            return t_recv_ns
        vessel = key.split("/")[1] if key.count("/") >= 2 else ""
        t_sim = sample.get("t_sim") if isinstance(sample, dict) else None
        if isinstance(t_sim, (int, float)):
            self.latest[vessel] = t = int(round(t_sim * 1e9))
            return t
        return self.latest.get(vessel, max(self.latest.values(), default=0))


def due(last_ns: int | None, t_ns: int, every_ns: int) -> bool:
    """A thinned channel's next message is due at `t_ns` (whole ns, so that 100 Hz samples
    thinned to 0.05 s give exactly every fifth, not every sixth after a rounding)."""
    return last_ns is None or t_ns - last_ns >= every_ns


def timestamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def yaw(psi: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * psi), w=math.cos(0.5 * psi))


class _Vessel:
    def __init__(self):
        self.last_pose_ns = None  # simulated time (ns) of the last pose, fix and tf
        self.last_pose_wall = -math.inf
        self.last_track_ns = None
        self.track: deque[Point3] = deque(maxlen=TRACK_POINTS)
        self.command = None  # last (u_cmd, r_cmd)
        self.mode = None


class Scene:
    """Per-rig state (tracks, last commands, modes); `every` > 0 thins pose, fix and tf to one per
    `every` simulated seconds (the sample's `t_sim`, or its timeline time if it has none; the
    logger's MCAP and the replay), `every_wall` > 0 to one per `every_wall` seconds of this
    process's clock (the live view: a lockstep run goes far faster than a
    screen needs, and the view must not take the loop's CPU)."""

    def __init__(self, scenario: Scenario | None = None, origin: tuple[float, float] = DEFAULT_ORIGIN,
                 every: float = 0.0, every_wall: float = 0.0):
        self.scenario = scenario
        self.reference = reference_from(scenario.reference) if scenario else None
        self.origin = origin
        self.every_ns = round(every * 1e9)  # thinning in whole ns: in floats 0.06 - 0.01 < 0.05
        self.every_wall = every_wall
        self.vessels: dict[str, _Vessel] = {}

    def topics(self, base: str) -> list[tuple[str, type]]:
        """(topic, message type) of every Foxglove channel of vessel `base` (`/<p>/<id>`)."""
        out = [(f"{base}/fix", LocationFix), (f"{base}/pose", PoseInFrame), (f"{base}/tf", FrameTransform),
               (f"{base}/tf_static", FrameTransform), (f"{base}/track", SceneUpdate), (f"{base}/log", Log)]
        if self.reference is not None:
            out.append((f"{base}/reference", SceneUpdate))
        if self.scenario is not None:
            out.append((f"{base}/force", dict))
        return out

    def reset(self) -> None:
        """Forget tracks and commands (a replay that seeks)."""
        self.vessels.clear()

    def messages(self, key: str, sample: dict, t_ns: int) -> list[tuple[str, object]]:
        parts = key.split("/")
        if len(parts) < 3 or not parts[1].isdigit() or not isinstance(sample, dict):
            return []
        base, kind = "/" + "/".join(parts[:2]), "/".join(parts[2:])
        vessel = self.vessels.get(base)
        if vessel is None:
            vessel = self.vessels[base] = _Vessel()
        if kind == "state":
            return self._state(base, vessel, sample, t_ns)
        if kind == "setpoint" and self.scenario is not None:
            return [(f"{base}/force", self._force(vessel, sample))]
        if kind == "event":
            return [(f"{base}/log", self._log(base, t_ns, sample["text"], sample.get("severity", "")))]
        if kind == "heartbeat" and (sample.get("mode"), sample.get("system_status")) != vessel.mode:
            vessel.mode = (sample.get("mode"), sample.get("system_status"))
            return [(f"{base}/log", self._log(base, t_ns, "mode %s, %s" % vessel.mode, "INFO"))]
        return []

    def _state(self, base: str, vessel: _Vessel, s: dict, t_ns: int) -> list:
        t_sim = s.get("t_sim")  # 0.0 is a time: only a sample without one takes its timeline time
        t = round(t_sim * 1e9) if isinstance(t_sim, (int, float)) else t_ns
        out = []
        now = time.monotonic() if self.every_wall else 0.0
        if due(vessel.last_pose_ns, t, self.every_ns) and now - vessel.last_pose_wall >= self.every_wall:
            vessel.last_pose_ns, vessel.last_pose_wall = t, now
            stamp = timestamp(t_ns)
            x, y, psi = s["x"], s["y"], s["psi"]
            lat, lon = to_global(x, y, self.origin)
            out += [(f"{base}/fix", LocationFix(timestamp=stamp, frame_id=f"{base[1:]}/base", latitude=lat,
                                                longitude=lon, heading=psi,
                                                position_covariance=_UNKNOWN_COVARIANCE)),
                    (f"{base}/pose", PoseInFrame(timestamp=stamp, frame_id="ned", pose=Pose(
                        position=Vector3(x=x, y=y, z=0.0), orientation=yaw(psi)))),
                    (f"{base}/tf", FrameTransform(timestamp=stamp, parent_frame_id="ned",
                                                  child_frame_id=f"{base[1:]}/base",
                                                  translation=Vector3(x=x, y=y, z=0.0), rotation=yaw(psi)))]
        if due(vessel.last_track_ns, t, TRACK_PERIOD_NS):
            vessel.last_track_ns = t
            vessel.track.append(Point3(x=s["x"], y=s["y"], z=0.0))
            out += self._slow(base, vessel, t * 1e-9, t_ns)
        return out

    def _slow(self, base: str, vessel: _Vessel, t: float, t_ns: int) -> list:
        stamp = timestamp(t_ns)
        out = [(f"{base}/tf_static", FrameTransform(timestamp=stamp, parent_frame_id="map", child_frame_id="ned",
                                             translation=_ZERO, rotation=_MAP_TO_NED)),
               (f"{base}/track", SceneUpdate(entities=[SceneEntity(
                   timestamp=stamp, frame_id="ned", id=f"{base}/track", lifetime=_FOREVER, lines=[LinePrimitive(
                       pose=_IDENTITY, thickness=2.0, scale_invariant=True, points=list(vessel.track),
                       color=Color(r=0.2, g=0.6, b=1.0, a=1.0))])]))]
        if self.reference is not None:
            n = int(REFERENCE_SPAN_S / REFERENCE_STEP_S)
            path = [self.reference.interpreted(max(0.0, t + k * REFERENCE_STEP_S))[:2] for k in range(-n, n + 1)]
            x_r, y_r = self.reference.interpreted(t)[:2]
            out.append((f"{base}/reference", SceneUpdate(entities=[SceneEntity(
                timestamp=stamp, frame_id="ned", id=f"{base}/reference", lifetime=_FOREVER,
                lines=[LinePrimitive(pose=_IDENTITY, thickness=1.5, scale_invariant=True,
                                     points=[Point3(x=a, y=b, z=0.0) for a, b in path],
                                     color=Color(r=1.0, g=0.5, b=0.0, a=0.9))],
                spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=x_r, y=y_r, z=0.0), orientation=yaw(0.0)),
                                         size=Vector3(x=0.15, y=0.15, z=0.15),
                                         color=Color(r=1.0, g=0.5, b=0.0, a=1.0))])])))
        return out

    def _force(self, vessel: _Vessel, s: dict) -> dict:
        (lo_u, hi_u), (lo_r, hi_r) = self.scenario.bounds_u, self.scenario.bounds_r
        phi_u = s["u_cmd"] * phi_scale(self.scenario.bounds_u)
        phi_r = s["r_cmd"] * phi_scale(self.scenario.bounds_r)
        before = vessel.command or (None, None)
        vessel.command = (s["u_cmd"], s["r_cmd"])
        return {"t_sim": s.get("t_sim"), "phi_u": phi_u, "phi_r": phi_r,
                "tau_u": saturate(phi_u, hi_u, lo_u), "tau_r": saturate(phi_r, hi_r, lo_r),
                "tau_u_min": lo_u, "tau_u_max": hi_u, "tau_r_min": lo_r, "tau_r_max": hi_r,
                "event_u": before[0] != s["u_cmd"], "event_r": before[1] != s["r_cmd"]}

    @staticmethod
    def _log(base: str, t_ns: int, text: str, severity: str) -> Log:
        return Log(timestamp=timestamp(t_ns), level=_LEVELS.get(severity.removeprefix("MAV_SEVERITY_"), LogLevel.Info),
                   message=text, name=base[1:])
