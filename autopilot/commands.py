"""COMMAND_LONG / COMMAND_INT and SET_MODE: what a ground station can tell the boat to do.

Every command is answered by one COMMAND_ACK:

- MAV_CMD_COMPONENT_ARM_DISARM (400): param1 1 arms, 0 disarms -> ACCEPTED;
- MAV_CMD_DO_SET_MODE (176): param2 = ArduRover custom mode (``autopilot.vehicle``) ->
  ACCEPTED, an unknown mode UNSUPPORTED;
- MAV_CMD_REQUEST_MESSAGE (512): param1 = message id -> ACCEPTED and the message, or
  UNSUPPORTED for a message the boat does not produce;
- MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520): ACCEPTED and AUTOPILOT_VERSION;
- MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2 interval (us; -1 off,
  0 default) -> ACCEPTED, or UNSUPPORTED if that message is not a stream;
- MAV_CMD_GET_MESSAGE_INTERVAL (510): ACCEPTED and MESSAGE_INTERVAL;
- anything else: UNSUPPORTED.
"""
from __future__ import annotations

import math

from autopilot.telemetry import Reporter, Streams
from autopilot.vehicle import Vehicle
from bridge.wire import Codec, mavlink

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
DENIED = mavlink.MAV_RESULT_DENIED


class Commands:
    def __init__(self, codec: Codec, vehicle: Vehicle, streams: Streams, reporter: Reporter):
        self.codec = codec
        self.vehicle = vehicle
        self.streams = streams
        self.reporter = reporter
        self.handlers = {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm,
                         mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
                         mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
                         mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
                         mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
                         mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval}
        self.answered: dict[str, int] = {}  # result name -> count

    def command(self, m) -> list[bytes]:
        """COMMAND_LONG or COMMAND_INT -> COMMAND_ACK (+ what was asked for)."""
        handler = self.handlers.get(m.command)
        if handler is None:
            result, extra = UNSUPPORTED, []
        elif not (math.isfinite(m.param1) and math.isfinite(m.param2)):  # the parameters any handler reads
            result, extra = DENIED, []
        else:
            result, extra = handler(m.param1, m.param2)
        name = mavlink.enums["MAV_RESULT"][result].name
        self.answered[name] = self.answered.get(name, 0) + 1
        ack = self.codec.mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        return [self.codec.pack(ack), *extra]

    def set_mode_message(self, m) -> list[bytes]:
        """SET_MODE (11), the older way: no acknowledgement in the protocol; the HEARTBEAT shows it."""
        self.vehicle.set_mode(m.custom_mode)
        return []

    def _arm(self, p1, p2):
        if p1 not in (0.0, 1.0):
            return DENIED, []
        self.vehicle.arm(p1 == 1.0)
        return ACCEPTED, []

    def _set_mode(self, p1, p2):
        return (ACCEPTED if self.vehicle.set_mode(int(p2)) else UNSUPPORTED), []

    def _request_message(self, p1, p2):
        frames = self.reporter.frames(int(p1))
        return (UNSUPPORTED, []) if frames is None else (ACCEPTED, frames)

    def _capabilities(self, p1, p2):
        return ACCEPTED, self.reporter.frames(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _set_interval(self, p1, p2):
        return (ACCEPTED if self.streams.set_interval(int(p1), p2) else UNSUPPORTED), []

    def _get_interval(self, p1, p2):
        m = self.codec.mav.message_interval_encode(int(p1), self.streams.interval_us(int(p1)))
        return ACCEPTED, [self.codec.pack(m)]
