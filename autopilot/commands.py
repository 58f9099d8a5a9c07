"""COMMAND_LONG / COMMAND_INT and SET_MODE: what a ground station can tell the boat to do.

Every command is answered by one COMMAND_ACK (the table in docs/ground-station.md):

- MAV_CMD_COMPONENT_ARM_DISARM (400): param1 1 arms -> ACCEPTED when the pre-arm checks pass
  (``autopilot.arming``), else FAILED and a STATUSTEXT "PreArm: ..." (param2 21196 forces it);
  0 disarms -> ACCEPTED;
- MAV_CMD_DO_SET_MODE (176), as the MAVLink spec reads it: param1 = base mode with
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = ArduPilot Rover custom mode
  (``autopilot.vehicle``) -> ACCEPTED, an unknown mode UNSUPPORTED; a base mode without the
  custom-mode flag -> DENIED (the boat has only custom modes; nothing changes);
- MAV_CMD_NAV_RETURN_TO_LAUNCH (20): RTL -> ACCEPTED;
- MAV_CMD_MISSION_START (300): param1 first item -> AUTO from there, ACCEPTED; no mission FAILED;
- MAV_CMD_DO_SET_MISSION_CURRENT (224): param1 item -> fly to it, ACCEPTED; no such item DENIED;
- MAV_CMD_DO_CHANGE_SPEED (178): param2 m/s (0 < speed <= 2; -1 no change) -> ACCEPTED;
- MAV_CMD_DO_FENCE_ENABLE (207): param1 0/1 -> FENCE_ENABLE, ACCEPTED;
- MAV_CMD_PREFLIGHT_STORAGE (245): param1 1 writes the parameters to the ``--params`` file,
  0 reads them back -> ACCEPTED; without a file FAILED;
- MAV_CMD_REQUEST_MESSAGE (512): param1 = message id -> ACCEPTED and the message, or
  UNSUPPORTED for a message the boat does not produce;
- MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520): ACCEPTED and AUTOPILOT_VERSION;
- MAV_CMD_GET_HOME_POSITION (410, the older request): ACCEPTED and HOME_POSITION;
- MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2 interval (us; -1 off,
  0 default) -> ACCEPTED, or UNSUPPORTED if that message is not a stream;
- MAV_CMD_GET_MESSAGE_INTERVAL (510): ACCEPTED and MESSAGE_INTERVAL;
- MAV_CMD_DO_REPOSITION (192): go to latitude/longitude (COMMAND_INT x, y in 1e-7 deg;
  COMMAND_LONG param5, param6 in deg) in GUIDED -> ACCEPTED; with flag CHANGE_MODE it
  enters GUIDED first, otherwise outside GUIDED it is DENIED;
- anything else: UNSUPPORTED.

SET_MODE (11) changes the mode when its base mode has MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
(no acknowledgement in that protocol: the HEARTBEAT shows it).
"""
from __future__ import annotations

import math
from typing import Callable

from autopilot.arming import FORCE_MAGIC
from autopilot.geodesy import to_local
from autopilot.telemetry import Reporter, Streams
from autopilot.vehicle import GUIDED, RTL, Vehicle
from bridge.link.wire import Codec, mavlink

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
DENIED = mavlink.MAV_RESULT_DENIED
FAILED = mavlink.MAV_RESULT_FAILED
CUSTOM_MODE = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class Commands:
    def __init__(self, codec: Codec, vehicle: Vehicle, streams: Streams, reporter: Reporter,
                 origin: tuple[float, float], set_parameter: Callable[[str, float], str | None],
                 storage: Callable[[bool], bool], prearm: Callable[[], str | None] = lambda: None):
        self.codec = codec
        self.origin = origin
        self.vehicle = vehicle
        self.streams = streams
        self.reporter = reporter
        self.set_parameter = set_parameter  # (id, value) -> None, or why it was refused
        self.storage = storage  # write: True, read: False -> done
        self.prearm = prearm  # -> None when the boat can arm, else why not
        self.handlers = {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm,
                         mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
                         mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
                         mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
                         mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
                         mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
                         mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
                         mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._rtl,
                         mavlink.MAV_CMD_MISSION_START: self._mission_start,
                         mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._mission_current,
                         mavlink.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
                         mavlink.MAV_CMD_DO_FENCE_ENABLE: self._fence_enable,
                         mavlink.MAV_CMD_PREFLIGHT_STORAGE: self._storage,
                         mavlink.MAV_CMD_GET_HOME_POSITION: self._home}
        self.answered: dict[str, int] = {}  # result name -> count

    def command(self, m) -> list[bytes]:
        """COMMAND_LONG or COMMAND_INT -> COMMAND_ACK (+ what was asked for)."""
        handler = self.handlers.get(m.command)
        if handler is None:
            result, extra = UNSUPPORTED, []
        elif not (math.isfinite(m.param1) and math.isfinite(m.param2)):  # the parameters any handler reads
            result, extra = DENIED, []
        else:
            result, extra = handler(m)
        name = mavlink.enums["MAV_RESULT"][result].name
        self.answered[name] = self.answered.get(name, 0) + 1
        ack = self.codec.mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        return [self.codec.pack(ack), *extra]

    def set_mode_message(self, m) -> list[bytes]:
        """SET_MODE (11), the older way: no acknowledgement in the protocol; the HEARTBEAT shows it."""
        if m.base_mode & CUSTOM_MODE:
            self.vehicle.set_mode(m.custom_mode)
        return []

    def _arm(self, m):
        if m.param1 not in (0.0, 1.0):
            return DENIED, []
        arm = m.param1 == 1.0
        if arm and not self.vehicle.armed and m.param2 != FORCE_MAGIC and (why := self.prearm()) is not None:
            self.vehicle.notices.append((mavlink.MAV_SEVERITY_CRITICAL, why))
            return FAILED, []
        self.vehicle.arm(arm)
        return ACCEPTED, []

    def _set_mode(self, m):
        if not int(m.param1) & CUSTOM_MODE:
            return DENIED, []
        return (ACCEPTED if self.vehicle.set_mode(int(m.param2)) else UNSUPPORTED), []

    def _rtl(self, m):
        self.vehicle.set_mode(RTL)
        return ACCEPTED, []

    def _mission_start(self, m):
        return (ACCEPTED if self.vehicle.start_mission(int(m.param1)) else FAILED), []

    def _mission_current(self, m):
        return (ACCEPTED if self.vehicle.set_mission_current(int(m.param1)) else DENIED), []

    def _change_speed(self, m):
        if m.param2 == -1:
            return ACCEPTED, []
        if not 0 < m.param2 <= 2.0:
            return DENIED, []
        self.vehicle.set_speed(m.param2)
        return ACCEPTED, []

    def _fence_enable(self, m):
        return (ACCEPTED if self.set_parameter("FENCE_ENABLE", m.param1) is None else DENIED), []

    def _storage(self, m):
        if m.param1 not in (0.0, 1.0):
            return DENIED, []
        return (ACCEPTED if self.storage(m.param1 == 1.0) else FAILED), []

    def _request_message(self, m):
        frames = self.reporter.frames(int(m.param1))
        return (ACCEPTED, frames) if frames else (UNSUPPORTED, [])  # none: not produced (FENCE_STATUS without a fence)

    def _capabilities(self, m):
        return ACCEPTED, self.reporter.frames(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _home(self, m):
        return ACCEPTED, self.reporter.frames(mavlink.MAVLINK_MSG_ID_HOME_POSITION)

    def _set_interval(self, m):
        return (ACCEPTED if self.streams.set_interval(int(m.param1), m.param2) else UNSUPPORTED), []

    def _get_interval(self, m):
        reply = self.codec.mav.message_interval_encode(int(m.param1), self.streams.interval_us(int(m.param1)))
        return ACCEPTED, [self.codec.pack(reply)]

    def _reposition(self, m):
        lat, lon = (m.x * 1e-7, m.y * 1e-7) if m.get_type() == "COMMAND_INT" else (m.param5, m.param6)
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            return DENIED, []
        if int(m.param2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE and self.vehicle.mode != GUIDED:
            self.vehicle.set_mode(GUIDED)
        if self.vehicle.mode != GUIDED:
            return DENIED, []
        self.vehicle.set_guided_target(*to_local(lat, lon, self.origin))
        return ACCEPTED, []
