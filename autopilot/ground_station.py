"""The boat as a MAVLink vehicle to a ground station (QGroundControl, MAVProxy, pymavlink).

Transport-agnostic like the node: ``handle(datagram)`` returns the frames that answer it,
``periodic(now)`` the streams that are due, the STATUSTEXT of state changes and the events
(MISSION_ITEM_REACHED, a new fence breach's FENCE_STATUS). System id
= the vessel's, component 1 (MAV_COMP_ID_AUTOPILOT1), MAVLink 2.

Parameter protocol (``autopilot.parameters``): PARAM_REQUEST_LIST -> one PARAM_VALUE per
parameter, each with ArduPilot's type and encoding; PARAM_REQUEST_READ by id or index; PARAM_SET -> PARAM_VALUE with the new
value, or with the old one and a STATUSTEXT saying why when refused. A write takes effect
at the next control step. MAVLink FTP is not offered: FILE_TRANSFER_PROTOCOL requests are
answered with a NAK (so MAVProxy falls back to the parameter protocol).

Replies (``handle``) go to the station that asked; what every station should see (a
parameter's new value, STATUSTEXT, the streams) is in ``periodic`` or ``broadcast``.

SET_POSITION_TARGET_GLOBAL_INT and SET_POSITION_TARGET_LOCAL_NED (a position; frames
LOCAL_NED absolute, LOCAL_OFFSET_NED / BODY_NED offsets North-East, BODY_OFFSET_NED /
BODY_FRD offsets forward-right) set the guided target in GUIDED, as ArduPilot Rover does;
velocity-only targets and targets outside GUIDED are refused (counted; the protocol has no
acknowledgement). PING requests (target_system 0) are answered.

Parameters are saved to the ``param_file`` on MAV_CMD_PREFLIGHT_STORAGE (param1 1) and read
back from it (param1 0), in MAVProxy's ``param save`` format.

Signing (``key``): every frame sent is signed; unsigned or wrongly signed frames are
accepted only for reading (READ_ONLY ids); commands, parameter writes, mode changes and
missions must be signed, else they are refused and counted (``codec.rejected``).
"""
from __future__ import annotations

import math
import struct
from collections import Counter
from pathlib import Path

from autopilot.arming import prearm_failure
from autopilot.commands import Commands
from autopilot.geodesy import to_local
from autopilot.mission_protocol import GLOBAL_FRAMES, MissionProtocol
from autopilot.parameters import INDEX, PARAMS
from autopilot.telemetry import Reporter, Streams
from autopilot.vehicle import GUIDED
from bridge.link.wire import AUTOPILOT_COMPONENT, Codec, mavlink

READ_ONLY = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
                       mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
                       mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
                       mavlink.MAVLINK_MSG_ID_MISSION_ACK, mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
                       mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, mavlink.MAVLINK_MSG_ID_TIMESYNC,
                       mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL, mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
                       mavlink.MAVLINK_MSG_ID_PING})
_MISSION_MESSAGES = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_ACK",
                     "MISSION_SET_CURRENT"}
_POSITION_IGNORED = 0b111  # POSITION_TARGET_TYPEMASK X, Y, Z ignore bits
_OFFSET_NED = {mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED}
_OFFSET_BODY = {mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD}
# heard and deliberately not acted on: ground stations send these to every vehicle
_IGNORED = {"HEARTBEAT", "REQUEST_DATA_STREAM", "SYSTEM_TIME", "TIMESYNC", "RADIO_STATUS"}
_FTP_NAK, _FTP_ERR_UNKNOWN_COMMAND = 129, 7
_FTP_HEADER = struct.Struct("<HBBBBBBI")


class GroundStation:
    def __init__(self, node, origin: tuple[float, float], rates_hz: dict[str, float], key: bytes | None = None,
                 param_file: Path | None = None):
        self.node = node
        self.vehicle = node.vehicle
        self.parameters = node.parameters
        self.codec = Codec(node.system_id, AUTOPILOT_COMPONENT)
        if key is not None:
            self.codec.sign(key, READ_ONLY)
        self.streams = Streams(rates_hz)
        self.reporter = Reporter(self.codec, node, origin)
        self.origin = origin
        self.param_file = param_file
        self.commands = Commands(self.codec, self.vehicle, self.streams, self.reporter, origin,
                                 self._write_parameter, self._storage, lambda: prearm_failure(node))
        self.missions = MissionProtocol(self.codec, self.vehicle, origin)
        self.broadcast: list[bytes] = []  # for every station: parameter changes
        self.refused: Counter[str] = Counter()  # valid frames not acted on, by cause
        self.ignored: Counter[str] = Counter()

    # -- incoming -------------------------------------------------------------------
    def handle(self, datagram: bytes) -> list[bytes]:
        out: list[bytes] = []
        for m in self.codec.decode(datagram):
            if not self._for_us(m):
                self.refused["for another system or component"] += 1
                continue
            out.extend(self._dispatch(m))
        return out

    def _for_us(self, m) -> bool:
        sysid = getattr(m, "target_system", 0)
        comp = getattr(m, "target_component", 0)
        return sysid in (0, self.node.system_id) and comp in (0, AUTOPILOT_COMPONENT)

    def _dispatch(self, m) -> list[bytes]:
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self.commands.command(m)
        if kind == "SET_MODE":
            return self.commands.set_mode_message(m)
        if kind in _MISSION_MESSAGES:
            return self.missions.handle(m)
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(i) for i in range(len(PARAMS))]
        if kind == "PARAM_REQUEST_READ":
            index = INDEX.get(m.param_id, -1) if m.param_index < 0 else m.param_index
            if not 0 <= index < len(PARAMS):
                self.refused["unknown parameter"] += 1
                return []
            return [self._param_value(index)]
        if kind == "PARAM_SET":
            return self._param_set(m)
        if kind in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
            self._position_target(m)
            return []
        if kind == "PING":
            if m.target_system != 0:  # an answer to someone's ping, not a request
                self.ignored[kind] += 1
                return []
            return [self.codec.pack(self.codec.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(),
                                                               m.get_srcComponent()))]
        if kind == "FILE_TRANSFER_PROTOCOL":
            self.refused["MAVLink FTP (not offered)"] += 1
            return [self._ftp_nak(m)]
        if kind in _IGNORED:
            self.ignored[kind] += 1
        else:
            self.refused[f"unhandled {kind}"] += 1
        return []

    def _param_value(self, index: int) -> bytes:
        p = PARAMS[index]  # ArduPilot's encoding: the value cast to float, with its type
        m = self.codec.mav.param_value_encode(p.param_id.encode(), self.parameters.value(index), p.param_type,
                                              len(PARAMS), index)
        return self.codec.pack(m)

    def _param_set(self, m) -> list[bytes]:
        reason = self._write_parameter(m.param_id, m.param_value)
        index = INDEX.get(m.param_id)
        if index is None:
            return [self.codec.statustext(reason, mavlink.MAV_SEVERITY_WARNING)]
        if reason is None:
            return []  # the new value went to every station (broadcast)
        return [self._param_value(index), self.codec.statustext(reason, mavlink.MAV_SEVERITY_WARNING)]

    def _write_parameter(self, param_id: str, value: float) -> str | None:
        """Set one parameter and apply it (every station hears the new value); else why not."""
        reason = self.parameters.set(param_id, value)
        if reason is None:
            index = INDEX[param_id]
            self.node.apply_parameters(rebuild_networks=PARAMS[index].group == "rbf")
            self.broadcast.append(self._param_value(index))
        return reason

    def _storage(self, write: bool) -> bool:
        """MAV_CMD_PREFLIGHT_STORAGE: parameters to (write) or from the parameter file."""
        if self.param_file is None:
            self.vehicle.notices.append((mavlink.MAV_SEVERITY_WARNING, "No parameter file: start with --params"))
            return False
        try:
            if write:
                self.parameters.save(self.param_file)
            else:
                self.parameters.load(self.param_file)
                self.node.apply_parameters(rebuild_networks=True)
        except (OSError, ValueError) as exc:
            self.vehicle.notices.append((mavlink.MAV_SEVERITY_WARNING, str(exc)[-50:]))
            return False
        self.vehicle.notices.append((mavlink.MAV_SEVERITY_INFO,
                                     f"Parameters {'saved to' if write else 'loaded from'} {self.param_file.name}"[:50]))
        return True

    def _position_target(self, m) -> None:
        """SET_POSITION_TARGET_*: the guided target, in GUIDED."""
        if m.type_mask & _POSITION_IGNORED == _POSITION_IGNORED:
            self.refused["position target without a position"] += 1
            return
        if self.vehicle.mode != GUIDED:
            self.refused["position target outside GUIDED"] += 1
            return
        frame = m.coordinate_frame
        state = self.vehicle.state
        if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            target = to_local(m.lat_int * 1e-7, m.lon_int * 1e-7, self.origin) if frame in GLOBAL_FRAMES else None
        elif frame == mavlink.MAV_FRAME_LOCAL_NED:
            target = (m.x, m.y)
        elif state is not None and frame in _OFFSET_NED:
            target = (state[0] + m.x, state[1] + m.y)
        elif state is not None and frame in _OFFSET_BODY:
            c, s = math.cos(state[2]), math.sin(state[2])
            target = (state[0] + c * m.x - s * m.y, state[1] + s * m.x + c * m.y)
        else:
            target = None
        if target is None or not all(map(math.isfinite, target)):
            self.refused["position target frame or value"] += 1
            return
        self.vehicle.set_guided_target(*target)

    def _ftp_nak(self, m) -> bytes:
        seq, session, opcode = _FTP_HEADER.unpack_from(bytes(m.payload))[:3]
        payload = _FTP_HEADER.pack((seq + 1) % 65536, session, _FTP_NAK, 1, opcode, 0, 0, 0) + bytes([_FTP_ERR_UNKNOWN_COMMAND])
        reply = self.codec.mav.file_transfer_protocol_encode(0, m.get_srcSystem(), m.get_srcComponent(),
                                                             list(payload.ljust(251, b"\0")))
        return self.codec.pack(reply)

    # -- outgoing -------------------------------------------------------------------
    def periodic(self, now: float) -> list[bytes]:
        """A new breach's FENCE_STATUS as it was at the breach (``Vehicle.breaches``), the
        streams due at wall-clock time `now`, MISSION_ITEM_REACHED, then the STATUSTEXT of
        state changes."""
        vehicle = self.vehicle
        out: list[bytes] = []
        while vehicle.breaches:  # before the stream's FENCE_STATUS, which may tell a later state
            out.append(self.reporter.fence_status(True, *vehicle.breaches.popleft()))
        for msg_id in self.streams.due(now):
            out.extend(self.reporter.frames(msg_id))
        while vehicle.reached:
            out.append(self.codec.pack(self.codec.mav.mission_item_reached_encode(vehicle.reached.popleft())))
        out.extend(self.broadcast)
        self.broadcast.clear()
        while vehicle.notices:
            severity, text = vehicle.notices.popleft()
            out.append(self.codec.statustext(text, severity))
        return out

    def counts(self) -> dict:
        return {"rejected": dict(self.codec.rejected), "refused": dict(self.refused), "ignored": dict(self.ignored),
                "commands": dict(self.commands.answered), "missions": dict(self.missions.results),
                "parameter_writes": self.parameters.writes, "parameter_writes_refused": self.parameters.refused,
                "armed": self.vehicle.armed, "mode": self.vehicle.mode_name}
