"""What the boat tells a ground station: HEARTBEAT and the telemetry streams, at rates.

Rates are wall-clock (a ground station expects them so, also when lockstep runs faster
than real time); the time stamps are the vehicle's clock, the simulated time of the last
telemetry sample (``time_boot_ms``). Positions are local NED about the origin, which is
also the home position; GLOBAL_POSITION_INT converts with ``autopilot.geodesy``.

The applied set-point goes out as ACTUATOR_CONTROL_TARGET group 0: ``controls[0]`` the
surge command and ``controls[1]`` the yaw command, each in -1..1 of its channel scale,
exactly as on the plant link (docs/interfaces.md). NAMED_VALUE_FLOAT carries ``TRK_ERR``
(distance to the reference, m), ``EVENTS_U``, ``EVENTS_R`` (trigger events per channel)
and ``SETPOINTS`` (set-points sent to the plant).

Identity: MAV_AUTOPILOT_ARDUPILOTMEGA with MAV_TYPE_SURFACE_BOAT, so QGroundControl picks its
ArduPilot Rover plugin and MAVProxy and pymavlink Rover's mode names (docs/ground-station.md
says what that commits the boat to). GPS_RAW_INT is the telemetry's position with the
receiver's last fix type, HDOP and satellites (HIL_GPS) where the boat is sensed, as a perfect
3-D fix (HDOP 1, satellites unknown) where it is not; BATTERY_STATUS the simulated battery
(``autopilot.battery``); MISSION_CURRENT the mission's progress; FENCE_STATUS is sent only while a fence is stored, and
at once on a new breach (``autopilot.ground_station``).
"""
from __future__ import annotations

import math

from autopilot.arming import prearm_failure, sensors_healthy
from autopilot.command_filter import wrap_angle
from autopilot.geodesy import to_global
from autopilot.vehicle import AUTO, GUIDED, RTL
from bridge.link.wire import Codec, GnssFix, mavlink

DEFAULT_RATES_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "ATTITUDE": 10.0, "LOCAL_POSITION_NED": 5.0,
                    "GLOBAL_POSITION_INT": 5.0, "VFR_HUD": 4.0, "ACTUATOR_CONTROL_TARGET": 4.0,
                    "NAMED_VALUE_FLOAT": 1.0, "HOME_POSITION": 0.2, "GPS_RAW_INT": 2.0, "BATTERY_STATUS": 1.0,
                    "EXTENDED_SYS_STATE": 1.0, "MISSION_CURRENT": 1.0, "FENCE_STATUS": 1.0}
CATCH_UP_S = 0.2  # a stream late by more than this (a stalled process) skips what it missed
STREAM_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_RATES_HZ}
_CONTROL = (mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS  # the plant's telemetry position, as GPS_RAW_INT gives it
_PERFECT_FIX = GnssFix(0, True, 0.0, 0.0, 0.0, 0.0, None, mavlink.GPS_FIX_TYPE_3D_FIX, 100, 255)  # HDOP 1, sats unknown
# the plant's telemetry as the boat's sensors (autopilot.arming.sensors_healthy) and the estimate
_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | _GPS | mavlink.MAV_SYS_STATUS_AHRS)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK  # healthy when the boat can arm (autopilot.arming)
_BATTERY = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
_FENCE = mavlink.MAV_SYS_STATUS_GEOFENCE  # present only while a fence is stored
_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV  # msv-hil 0.1.0
_GIT_NAME = list(b"msv-hil\0")  # flight_custom_version: ArduPilot puts 8 characters of its git hash here
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)


def parse_rate(text: str) -> tuple[str, float]:
    """'MESSAGE=HZ' -> (MESSAGE, Hz); ValueError with the reason."""
    name, _, hz = text.partition("=")
    name = name.strip().upper()
    if name not in DEFAULT_RATES_HZ:
        raise ValueError(f"--gcs-rate {text!r}: expected one of {', '.join(DEFAULT_RATES_HZ)} = Hz")
    try:
        rate = float(hz)
    except ValueError:
        raise ValueError(f"--gcs-rate {text!r}: rate must be a number of Hz") from None
    if not (math.isfinite(rate) and 0.0 <= rate <= 100.0):
        raise ValueError(f"--gcs-rate {text!r}: rate must be 0 (off) .. 100 Hz")
    return name, rate


class Streams:
    """Interval and next due time of each stream; SET_MESSAGE_INTERVAL changes them live."""

    def __init__(self, rates_hz: dict[str, float]):
        self.defaults = {STREAM_IDS[n]: (1.0 / hz if hz > 0 else None) for n, hz in rates_hz.items()}
        self.interval = dict(self.defaults)  # message id -> seconds, None: off
        self.next_due = {mid: 0.0 for mid in self.interval}

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default, else microseconds; False if not a stream."""
        if msg_id not in self.interval:
            return False
        self.interval[msg_id] = (None if interval_us < 0 else self.defaults[msg_id] if interval_us == 0
                                 else interval_us * 1e-6)
        self.next_due[msg_id] = 0.0
        return True

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: microseconds, -1 off, 0 not available."""
        if msg_id not in self.interval:
            return 0
        s = self.interval[msg_id]
        return -1 if s is None else int(round(s * 1e6))

    def next_time(self) -> float:
        """When the next stream is due (inf if every stream is off)."""
        return min((self.next_due[mid] for mid, s in self.interval.items() if s is not None), default=math.inf)

    def due(self, now: float) -> list[int]:
        """The streams due at ``now``; each next due one interval on from its last due time, so a
        late wake-up is caught up (the rate kept), unless it is later than CATCH_UP_S (a stalled
        process, or a stream just switched on): then one interval from now."""
        out = []
        for mid, s in self.interval.items():
            if s is not None and now >= self.next_due[mid]:
                out.append(mid)
                late = now - self.next_due[mid]
                self.next_due[mid] = self.next_due[mid] + s if late <= CATCH_UP_S else now + s
        return out


class Reporter:
    """Encodes the vehicle's messages from the node's last sample."""

    def __init__(self, codec: Codec, node, origin: tuple[float, float]):
        self.codec = codec
        self.node = node
        self.origin = origin
        self.encoders = {STREAM_IDS["HEARTBEAT"]: self.heartbeat, STREAM_IDS["SYS_STATUS"]: self._sys_status,
                         STREAM_IDS["ATTITUDE"]: self._attitude,
                         STREAM_IDS["LOCAL_POSITION_NED"]: self._local_position,
                         STREAM_IDS["GLOBAL_POSITION_INT"]: self._global_position,
                         STREAM_IDS["VFR_HUD"]: self._vfr_hud,
                         STREAM_IDS["ACTUATOR_CONTROL_TARGET"]: self._actuators,
                         STREAM_IDS["NAMED_VALUE_FLOAT"]: self._named_values,
                         STREAM_IDS["HOME_POSITION"]: self._home,
                         STREAM_IDS["GPS_RAW_INT"]: self._gps,
                         STREAM_IDS["BATTERY_STATUS"]: self._battery,
                         STREAM_IDS["EXTENDED_SYS_STATE"]: self._extended_state,
                         STREAM_IDS["MISSION_CURRENT"]: self._mission_current,
                         STREAM_IDS["FENCE_STATUS"]: self._fence_status,
                         mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._version}

    def frames(self, msg_id: int) -> list[bytes] | None:
        """The frames of message `msg_id` now; None if the boat does not produce it."""
        encode = self.encoders.get(msg_id)
        return None if encode is None else encode()

    # -- pieces of the last sample --------------------------------------------------
    def _sample(self):
        v = self.node.vehicle
        if v.state is None:
            return 0, (0.0,) * 6
        return int(v.t * 1000) & 0xFFFFFFFF, v.state

    def _velocity_ned(self, state) -> tuple[float, float]:
        _, _, psi, u, v, _ = state
        c, s = math.cos(psi), math.sin(psi)
        return u * c - v * s, u * s + v * c

    def _commands(self) -> tuple[float, float]:
        n = self.node
        hu, hr = n.autopilot.held
        return (max(-1.0, min(1.0, hu / n.scale_u)), max(-1.0, min(1.0, hr / n.scale_r)))

    # -- messages ---------------------------------------------------------------------
    def heartbeat(self) -> list[bytes]:
        return [self.codec.heartbeat(*heartbeat_fields(self.node.vehicle))]

    def _sys_status(self) -> list[bytes]:
        v = self.node.vehicle
        fence = 0 if v.fence.empty else _FENCE
        present = _CONTROL | _SENSORS | _BATTERY | _PREARM | fence
        enabled = ((_CONTROL if v.active else 0) | _SENSORS | _BATTERY | _PREARM
                   | (fence if v.settings.fence_enable else 0))
        health = ((_CONTROL | _SENSORS if sensors_healthy(self.node) else 0) | (0 if v.battery_failsafe else _BATTERY)
                  | (0 if v.fence_breached else fence) | (0 if prearm_failure(self.node) else _PREARM))
        errors = min(0xFFFF, sum(self.node.codec.rejected.values()) + sum(self.codec.rejected.values()))
        b = v.battery
        m = self.codec.mav.sys_status_encode(present, enabled, health, 0, int(round(b.voltage * 1000)),
                                             int(round(b.current * 100)), int(round(b.remaining * 100)),
                                             0, errors, 0, 0, 0, 0)
        return [self.codec.pack(m)]

    def _gps(self) -> list[bytes]:
        ms, st = self._sample()
        lat, lon = to_global(st[0], st[1], self.origin)
        vn, ve = self._velocity_ned(st)
        receiver = self.node.receiver or _PERFECT_FIX  # sensed: the receiver's last report
        fix = mavlink.GPS_FIX_TYPE_NO_FIX if self.node.vehicle.failsafe or self.node.vehicle.state is None \
            else receiver.fix_type
        cog = int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000
        m = self.codec.mav.gps_raw_int_encode(ms * 1000, fix, int(round(lat * 1e7)), int(round(lon * 1e7)), 0,
                                              receiver.eph, 100, int(round(math.hypot(vn, ve) * 100)), cog,
                                              receiver.satellites)
        return [self.codec.pack(m)]

    def _battery(self) -> list[bytes]:
        v = self.node.vehicle
        b = v.battery
        cells = [int(round(b.voltage * 1000))] + [0xFFFF] * 9
        left_s = int(3.6 * (b.capacity_mah - b.consumed_mah) / b.current) if b.current > 0 else 0
        state = mavlink.MAV_BATTERY_CHARGE_STATE_LOW if v.battery_failsafe else mavlink.MAV_BATTERY_CHARGE_STATE_OK
        m = self.codec.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LION,
                                                 0x7FFF, cells, int(round(b.current * 100)),
                                                 int(round(b.consumed_mah)), int(round(b.energy_j / 100)),
                                                 int(round(b.remaining * 100)), max(0, left_s), state)
        return [self.codec.pack(m)]

    def _extended_state(self) -> list[bytes]:
        m = self.codec.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_UNDEFINED)
        return [self.codec.pack(m)]

    def _mission_current(self) -> list[bytes]:
        v = self.node.vehicle
        m = self.codec.mav.mission_current_encode(v.current_seq, v.mission_total, v.mission_state,
                                                  1 if v.mode == AUTO else 2)
        return [self.codec.pack(m)]

    def _fence_status(self) -> list[bytes]:
        v = self.node.vehicle
        if v.fence.empty:
            return []
        return [self.fence_status(v.fence_breached, v.breach_count, v.breach_t)]

    def fence_status(self, breached: bool, count: int, breach_t: float) -> bytes:
        """FENCE_STATUS: now (the stream), or as it was at a new breach (told at once)."""
        kind = mavlink.FENCE_BREACH_BOUNDARY if breached else mavlink.FENCE_BREACH_NONE
        m = self.codec.mav.fence_status_encode(int(breached), count, kind, int(breach_t * 1000) & 0xFFFFFFFF)
        return self.codec.pack(m)

    def _attitude(self) -> list[bytes]:
        ms, st = self._sample()
        psi = wrap_angle(st[2])
        return [self.codec.pack(self.codec.mav.attitude_encode(ms, 0.0, 0.0, psi, 0.0, 0.0, st[5]))]

    def _local_position(self) -> list[bytes]:
        ms, st = self._sample()
        vn, ve = self._velocity_ned(st)
        return [self.codec.pack(self.codec.mav.local_position_ned_encode(ms, st[0], st[1], 0.0, vn, ve, 0.0))]

    def _global_position(self) -> list[bytes]:
        ms, st = self._sample()
        lat, lon = to_global(st[0], st[1], self.origin)
        vn, ve = self._velocity_ned(st)
        hdg = int(round(math.degrees(st[2]) * 100)) % 36000
        m = self.codec.mav.global_position_int_encode(ms, int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0,
                                                      int(round(vn * 100)), int(round(ve * 100)), 0, hdg)
        return [self.codec.pack(m)]

    def _vfr_hud(self) -> list[bytes]:
        _, st = self._sample()
        speed = math.hypot(st[3], st[4])
        heading = int(round(math.degrees(st[2]))) % 360
        throttle = int(round(100 * max(0.0, self._commands()[0])))
        return [self.codec.pack(self.codec.mav.vfr_hud_encode(speed, speed, heading, throttle, 0.0, 0.0))]

    def _actuators(self) -> list[bytes]:
        ms, _ = self._sample()
        c_u, c_r = self._commands()
        m = self.codec.mav.actuator_control_target_encode(ms * 1000, 0, [c_u, c_r, 0, 0, 0, 0, 0, 0])
        return [self.codec.pack(m)]

    def _named_values(self) -> list[bytes]:
        ms, _ = self._sample()
        n = self.node
        values = (("TRK_ERR", n.vehicle.tracking_error()), ("EVENTS_U", n.autopilot.events_u),
                  ("EVENTS_R", n.autopilot.events_r), ("SETPOINTS", n.setpoints_sent))
        return [self.codec.pack(self.codec.mav.named_value_float_encode(ms, name.encode(), float(value)))
                for name, value in values]

    def _home(self) -> list[bytes]:
        lat, lon = self.origin
        m = self.codec.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), 0,
                                                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        return [self.codec.pack(m)]

    def _version(self) -> list[bytes]:
        m = self.codec.mav.autopilot_version_encode(CAPABILITIES, _VERSION, 0, 0, 0, _GIT_NAME, [0] * 8, [0] * 8,
                                                    0, 0, 0, [0] * 18)
        return [self.codec.pack(m)]


def heartbeat_fields(vehicle) -> tuple[int, int, int, int, int]:
    """(type, autopilot, base_mode, custom_mode, system_status) of the boat's HEARTBEAT."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_HIL_ENABLED
    if vehicle.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if vehicle.mode in (AUTO, GUIDED, RTL):
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | (mavlink.MAV_MODE_FLAG_AUTO_ENABLED if vehicle.mode != GUIDED else 0)
    status = (mavlink.MAV_STATE_CRITICAL if vehicle.failsafe else mavlink.MAV_STATE_ACTIVE if vehicle.armed
              else mavlink.MAV_STATE_STANDBY)
    return mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, vehicle.mode, status
