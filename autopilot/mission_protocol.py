"""The MAVLink mission protocol for the boat's three lists: mission, geofence and rally points.

Upload (any ``mission_type``): MISSION_COUNT -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT
(or MISSION_ITEM) (0) -> ... -> MISSION_ACK. A list is accepted only whole; anything it
cannot take gets MISSION_ACK UNSUPPORTED / UNSUPPORTED_FRAME / INVALID and leaves the stored
list as it was. Positions are a global frame (latitude/longitude, converted to local
North/East about the origin) or MAV_FRAME_LOCAL_NED (x, y in m; * 1e4 in MISSION_ITEM_INT).

- MISSION (ArduPilot's conventions): item 0 is home and is not flown (what was uploaded there
  is not kept: a download gives the boat's home position at item 0, as ArduPilot's
  ``AP_Mission::read_cmd_from_storage`` does, and an item 0 that is not a waypoint within
  WP_RADIUS of home is also said in a STATUSTEXT WARNING, so that a client that put its first
  waypoint there, as MAVSDK's Mission plugin does, sees it was not flown); then
  MAV_CMD_NAV_WAYPOINT (a point of the path), MAV_CMD_DO_CHANGE_SPEED (param2 m/s > 0, the
  speed along the path) and, as the last item, MAV_CMD_NAV_RETURN_TO_LAUNCH (RTL at the
  end). An accepted mission becomes the AUTO reference (``Vehicle.set_mission``).
- FENCE: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (param1 = the polygon's
  vertex count, its vertices consecutive), MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION
  (param1 = radius m), MAV_CMD_NAV_FENCE_RETURN_POINT -> ``Vehicle.set_fence``.
- RALLY: MAV_CMD_NAV_RALLY_POINT -> ``Vehicle.rally`` (RTL goes to the nearest of home and
  these).

A MISSION_COUNT of 0 or MISSION_CLEAR_ALL clears a list. Download: MISSION_REQUEST_LIST ->
MISSION_COUNT(n) -> MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT(seq) (MISSION_REQUEST ->
MISSION_ITEM), every field as uploaded (``current`` included), but the mission's item 0: home. MISSION_SET_CURRENT flies to
that item (MISSION_CURRENT answers).

Guided target (ArduPilot's convention, what MAVProxy's ``guided`` and QGroundControl's
fallback Go-to send): a MISSION_ITEM_INT or MISSION_ITEM with ``current = 2`` outside an
upload, in GUIDED -> ``Vehicle.set_guided_target`` and MISSION_ACK ACCEPTED (outside GUIDED:
MISSION_ACK ERROR, as ArduPilot answers).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.fence import Fence
from autopilot.geodesy import to_global, to_local
from autopilot.vehicle import GUIDED, Vehicle
from bridge.link.wire import Codec, mavlink

MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
TYPES = (MISSION, FENCE, RALLY)
GLOBAL_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
MAX_ITEMS = 1000
_POLYGONS = {mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: "inclusion_polygons",
             mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: "exclusion_polygons"}
_CIRCLES = {mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: "inclusion_circles",
            mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: "exclusion_circles"}


class Refused(Exception):
    """A list the boat cannot take: ``result`` is the MAV_MISSION_RESULT to answer."""

    def __init__(self, result: int):
        super().__init__(result)
        self.result = result


@dataclass(frozen=True)
class Item:
    """One item as uploaded, positions as MISSION_ITEM_INT has them (1e-7 deg, or m * 1e4)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def of(cls, m) -> "Item":
        x, y = m.x, m.y
        if m.get_type() == "MISSION_ITEM":  # floats: degrees, or metres in a local frame
            scale = 1e7 if m.frame in GLOBAL_FRAMES else 1e4
            x, y = int(round(x * scale)), int(round(y * scale))
        return cls(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3, m.param4,
                   x, y, m.z)


class MissionProtocol:
    def __init__(self, codec: Codec, vehicle: Vehicle, origin: tuple[float, float]):
        self.codec = codec
        self.vehicle = vehicle
        self.origin = origin
        self.items: dict[int, list[Item]] = {t: [] for t in TYPES}  # the stored lists, as uploaded
        self.upload: list[Item] | None = None  # items received so far
        self.upload_type = MISSION
        self.upload_count = 0
        self.results: dict[str, int] = {}  # MISSION_ACK results sent, by name

    def handle(self, m) -> list[bytes]:
        kind = m.get_type()
        if kind == "MISSION_COUNT":
            return self._count(m)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(m)
        if kind == "MISSION_REQUEST_LIST":
            n = len(self.items.get(m.mission_type, ()))
            return [self.codec.pack(self.codec.mav.mission_count_encode(*self._to(m), n, m.mission_type))]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._send_item(m)
        if kind == "MISSION_CLEAR_ALL":
            if m.mission_type not in TYPES:
                return [self._ack(m, mavlink.MAV_MISSION_UNSUPPORTED, m.mission_type)]
            self._store(m.mission_type, [])
            return [self._ack(m, mavlink.MAV_MISSION_ACCEPTED, m.mission_type)]
        if kind == "MISSION_SET_CURRENT":
            self.vehicle.set_mission_current(m.seq)
            return []  # MISSION_CURRENT, streamed, says where the mission is
        return []  # MISSION_ACK from the ground station after a download: nothing to do

    # -- upload ---------------------------------------------------------------------
    def _count(self, m) -> list[bytes]:
        kind = m.mission_type
        if kind not in TYPES:
            return [self._ack(m, mavlink.MAV_MISSION_UNSUPPORTED, kind)]
        if m.count > MAX_ITEMS:
            return [self._ack(m, mavlink.MAV_MISSION_NO_SPACE, kind)]
        if m.count == 0:
            return [self._ack(m, self._store(kind, []), kind)]
        self.upload, self.upload_type, self.upload_count = [], kind, m.count
        return [self._request(m, 0)]

    def _item(self, m) -> list[bytes]:
        if self.upload is None:
            if m.current == 2:  # guided "go to"
                point = self._point(Item.of(m))
                if point is None:
                    return [self._ack(m, mavlink.MAV_MISSION_UNSUPPORTED_FRAME)]
                if self.vehicle.mode != GUIDED:
                    return [self._ack(m, mavlink.MAV_MISSION_ERROR)]
                self.vehicle.set_guided_target(*point)
                return [self._ack(m, mavlink.MAV_MISSION_ACCEPTED)]
            return [self._ack(m, mavlink.MAV_MISSION_ERROR, m.mission_type)]  # no upload in progress
        expected = len(self.upload)
        if m.seq != expected or m.mission_type != self.upload_type:  # a repeat or out of order: ask again
            return [self._request(m, expected)]
        self.upload.append(Item.of(m))
        if len(self.upload) < self.upload_count:
            return [self._request(m, expected + 1)]
        items, self.upload = self.upload, None
        return [self._ack(m, self._store(self.upload_type, items), self.upload_type)]

    def _store(self, kind: int, items: list[Item]) -> int:
        try:
            {MISSION: self._mission, FENCE: self._fence, RALLY: self._rally}[kind](items)
        except Refused as r:
            return r.result
        self.items[kind] = list(items)
        return mavlink.MAV_MISSION_ACCEPTED

    def _mission(self, items: list[Item]) -> None:
        waypoints, speed, rtl = [], None, False
        for it in items[1:]:  # item 0: home, not flown
            if rtl:
                raise Refused(mavlink.MAV_MISSION_UNSUPPORTED)  # nothing after RETURN_TO_LAUNCH
            if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                if not 0 < it.param2 <= 2.0:
                    raise Refused(mavlink.MAV_MISSION_INVALID_PARAM2)
                speed = it.param2
            elif it.command == mavlink.MAV_CMD_NAV_WAYPOINT:
                waypoints.append((it.seq, self._required_point(it)))
            elif it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                rtl = True
            else:
                raise Refused(mavlink.MAV_MISSION_UNSUPPORTED)
        if items:
            self._home_item(items[0])
        self.vehicle.set_mission(waypoints, speed, rtl, max(0, len(items) - 1))

    def _home_item(self, it: Item) -> None:
        """Item 0 is home, not flown: say so unless it is a waypoint at home (within WP_RADIUS)."""
        point = self._point(it) if it.command == mavlink.MAV_CMD_NAV_WAYPOINT else None
        home = self.vehicle.home
        off = None if point is None else math.hypot(point[0] - home[0], point[1] - home[1])
        if off is None or off > self.vehicle.settings.wp_radius:
            self.vehicle.notices.append((mavlink.MAV_SEVERITY_WARNING, "Item 0 is home, not flown" + (
                "" if off is None else f": {off:.1f} m from home")))

    def _home(self, m) -> bytes:
        """Mission item 0 as downloaded: the home position (ArduPilot: a NAV_WAYPOINT, frame GLOBAL)."""
        lat, lon = to_global(*self.vehicle.home, self.origin)
        head = (*self._to(m), 0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0)
        if m.get_type() == "MISSION_REQUEST_INT":
            return self.codec.pack(self.codec.mav.mission_item_int_encode(
                *head, int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, MISSION))
        return self.codec.pack(self.codec.mav.mission_item_encode(*head, lat, lon, 0.0, MISSION))

    def _fence(self, items: list[Item]) -> None:
        zones: dict[str, list] = {name: [] for name in (*_POLYGONS.values(), *_CIRCLES.values())}
        back, i = None, 0
        while i < len(items):
            it = items[i]
            if it.command in _POLYGONS:
                n = int(it.param1)
                vertices = items[i:i + n]
                if n < 3 or len(vertices) < n or any(v.command != it.command for v in vertices):
                    raise Refused(mavlink.MAV_MISSION_INVALID_PARAM1)
                zones[_POLYGONS[it.command]].append(tuple(self._required_point(v) for v in vertices))
                i += n
                continue
            if it.command in _CIRCLES:
                if not it.param1 > 0:
                    raise Refused(mavlink.MAV_MISSION_INVALID_PARAM1)
                zones[_CIRCLES[it.command]].append((self._required_point(it), float(it.param1)))
            elif it.command == mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT:
                back = self._required_point(it)
            else:
                raise Refused(mavlink.MAV_MISSION_UNSUPPORTED)
            i += 1
        self.vehicle.set_fence(Fence(**{k: tuple(v) for k, v in zones.items()}, return_point=back))

    def _rally(self, items: list[Item]) -> None:
        if any(it.command != mavlink.MAV_CMD_NAV_RALLY_POINT for it in items):
            raise Refused(mavlink.MAV_MISSION_UNSUPPORTED)
        self.vehicle.rally = tuple(self._required_point(it) for it in items)

    def _point(self, it: Item) -> tuple[float, float] | None:
        if it.frame in GLOBAL_FRAMES:
            return to_local(it.x * 1e-7, it.y * 1e-7, self.origin)
        if it.frame == mavlink.MAV_FRAME_LOCAL_NED:
            return it.x * 1e-4, it.y * 1e-4
        return None

    def _required_point(self, it: Item) -> tuple[float, float]:
        point = self._point(it)
        if point is None:
            raise Refused(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        return point

    # -- download -------------------------------------------------------------------
    def _send_item(self, m) -> list[bytes]:
        items = self.items.get(m.mission_type, [])
        if not 0 <= m.seq < len(items):
            return [self._ack(m, mavlink.MAV_MISSION_INVALID_SEQUENCE, m.mission_type)]
        if m.seq == 0 and m.mission_type == MISSION:
            return [self._home(m)]
        it = items[m.seq]
        head = (*self._to(m), it.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4)
        if m.get_type() == "MISSION_REQUEST_INT":
            out = self.codec.mav.mission_item_int_encode(*head, it.x, it.y, it.z, m.mission_type)
        else:
            scale = 1e-7 if it.frame in GLOBAL_FRAMES else 1e-4
            out = self.codec.mav.mission_item_encode(*head, it.x * scale, it.y * scale, it.z, m.mission_type)
        return [self.codec.pack(out)]

    # -- frames ---------------------------------------------------------------------
    def _to(self, m) -> tuple[int, int]:
        return m.get_srcSystem(), m.get_srcComponent()

    def _request(self, m, seq: int) -> bytes:
        return self.codec.pack(self.codec.mav.mission_request_int_encode(*self._to(m), seq, self.upload_type))

    def _ack(self, m, result: int, mission_type: int = MISSION) -> bytes:
        name = mavlink.enums["MAV_MISSION_RESULT"][result].name
        self.results[name] = self.results.get(name, 0) + 1
        return self.codec.pack(self.codec.mav.mission_ack_encode(*self._to(m), result, mission_type))
