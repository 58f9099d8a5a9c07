"""The wire format of the plant-autopilot link: the one place that knows MAVLink fields.

Every byte that crosses the HIL link, over UDP or through the in-process channel, is
made and read here, with pymavlink's MAVLink 2 framing (common dialect):

- telemetry, plant -> autopilot, one datagram per sample, either ground truth: ODOMETRY
  (331), pose in MAV_FRAME_LOCAL_NED, velocity in MAV_FRAME_BODY_FRD, float32,
  `time_usec` = simulated time; or what sensors measure, as PX4's HIL carries it: the
  GNSS fixes delivered at this sample as HIL_GPS (113; `time_usec` = the time the fix is
  valid, lat/lon about the scenario's origin, NED velocity, dual-antenna heading in `yaw`),
  then HIL_SENSOR (107; `time_usec` = the sample's time, the IMU's yaw rate in `zgyro` and
  body accelerations in `xacc`, `yacc`, a
  compass as the horizontal field in `xmag`, `ymag`; `fields_updated` says which are new);
- set-point, autopilot -> plant: HIL_ACTUATOR_CONTROLS (93), `controls[0]` = phi_u /
  PHI_SCALE_u, `controls[1]` = phi_r / PHI_SCALE_r, `time_usec` = the telemetry sample
  it answers, flag bit 0 = lockstep;
- lockstep acknowledgement, autopilot -> plant: TIMESYNC (111) with `tc1` = the
  `time_usec` of the telemetry processed and `ts1` = the `time_usec` of the newest
  set-point sent so far (-1: none yet), so the plant knows which set-point to wait for;
- HEARTBEAT from both ends (the plant as a non-vehicle component).

docs/interfaces.md is the contract this module implements.
"""
from __future__ import annotations

import contextlib
import hashlib
import math
import os
import secrets
import shutil
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402  (dialect after MAVLINK20)

from autopilot.geodesy import to_global, to_local  # noqa: E402
from autopilot.modes import MODE_NAMES  # noqa: E402
from bridge.link.frames import SIGNED, Frames, sign_frame, split  # noqa: E402
from bridge.link import signing as _signing  # noqa: E402

VESSEL_SYSTEM_ID = 1
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
PLANT_COMPONENT = mavlink.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197: the component that publishes ODOMETRY
PHI_SCALE_FACTOR = 5.0  # controls[i] = phi_i / (5 max(|tau_minus|, tau_plus)); the erf saturation is flat to 1e-9 there
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
_ZERO_COV = [0.0] * 21  # simulated ground truth: zero covariance
_ZERO_CONTROLS = [0.0] * 14
_SETPOINT_MODE = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_HIL_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
# telemetry beyond these is refused as absurd: |x|, |y| m; |psi| rad; |u|, |v| m/s; |r| rad/s
TELEMETRY_LIMITS = (1e5, 1e5, 2 * math.pi, 50.0, 50.0, 50.0)  # x, y, psi, u, v, r
ACCEL_LIMIT = 100.0  # m/s^2, about 10 g
MAX_TIME_USEC = 10**12  # 1e6 s, the longest scenario
_HOT = (mavlink.MAVLink_odometry_message, mavlink.MAVLink_hil_actuator_controls_message,
        mavlink.MAVLink_timesync_message, mavlink.MAVLink_system_time_message, mavlink.MAVLink_hil_sensor_message,
        mavlink.MAVLink_hil_gps_message)

MSG_ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY
MSG_SETPOINT = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
MSG_STEP_ACK = mavlink.MAVLINK_MSG_ID_TIMESYNC
MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_SENSORS = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_GNSS = mavlink.MAVLINK_MSG_ID_HIL_GPS
IMU_UPDATED = mavlink.HIL_SENSOR_UPDATED_ZGYRO | mavlink.HIL_SENSOR_UPDATED_XACC | mavlink.HIL_SENSOR_UPDATED_YACC
MAG_UPDATED = mavlink.HIL_SENSOR_UPDATED_XMAG | mavlink.HIL_SENSOR_UPDATED_YMAG
MAG_HORIZONTAL_GAUSS = 0.15  # horizontal earth field about Trondheim (WMM: about 14 uT); the compass's scale
GNSS_FIX_TYPES = {"rtk": mavlink.GPS_FIX_TYPE_RTK_FIXED, "standard": mavlink.GPS_FIX_TYPE_3D_FIX}
_NO_FIX = mavlink.GPS_FIX_TYPE_NO_FIX
MSG_STATUSTEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT
# signing link ids, one stream per (link id, system, component): each signer its own
LINK_ID = 0  # the plant-autopilot link
TAP_LINK_ID = 1  # the plant's tap to msv-bridge (its stamps, and what it signs of its copies)
FEED_LINK_ID = 2  # the autopilot's send-only stream to msv-bridge
STATUSTEXT_LEN = 50  # characters in one STATUSTEXT frame


def odometry_fields(time_usec: int, x: float, y: float, q, u: float, v: float, r: float) -> tuple:
    """ODOMETRY's fields in declared order for a pose, heading quaternion `q` and body rates
    (`bridge.link.fuzz` builds out-of-contract frames from it too)."""
    return (time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, x, y, 0.0, q, u, v, 0.0,
            0.0, 0.0, r, _ZERO_COV, _ZERO_COV, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def setpoint_fields(time_usec: int, c_u: float, c_r: float, lockstep: bool) -> tuple:
    """HIL_ACTUATOR_CONTROLS's fields in declared order for channel values c_u, c_r (-1..1)."""
    return (time_usec, [c_u, c_r] + _ZERO_CONTROLS, _SETPOINT_MODE, LOCKSTEP_FLAG if lockstep else 0)


def sensor_fields(time_usec: int, gyro: float | None, accel: tuple[float, float] | None, compass: float | None,
                  last: tuple) -> tuple:
    """HIL_SENSOR's fields in declared order: the yaw rate (rad/s), the horizontal body
    accelerations (m/s^2) and the compass heading (rad) as the horizontal field in the body
    frame, each flagged in `fields_updated` when new (otherwise `last` = (zgyro, xacc,
    yacc, heading) repeated, unflagged). The IMU's gyro and accelerometer come together."""
    updated = 0
    z, ax, ay, heading = last
    if gyro is not None:
        updated |= IMU_UPDATED
        z, (ax, ay) = gyro, accel
    if compass is not None:
        updated |= MAG_UPDATED
        heading = compass
    bx, by = magnetic_field(heading)
    return (time_usec, ax, ay, 0.0, 0.0, 0.0, z, bx, by, 0.0, 0.0, 0.0, 0.0, 0.0, updated, 0)


# The conversions of the sensors' messages, plain functions of numbers: the codec's frames
# use them, and a campaign's batch compiles them into its loop over boats
# (bridge.campaign.sensing; the float32 of HIL_SENSOR's fields is pymavlink's packing there).
def magnetic_field(heading: float) -> tuple[float, float]:
    """The horizontal field (xmag, ymag, gauss) in the body frame of a compass heading."""
    return MAG_HORIZONTAL_GAUSS * math.cos(heading), -MAG_HORIZONTAL_GAUSS * math.sin(heading)


def compass_heading(bx: float, by: float) -> float:
    """The heading (rad) of a horizontal field (xmag, ymag) in the body frame."""
    return math.atan2(-by, bx)


def imu_readable(gyro: float, ax: float, ay: float) -> bool:
    """An IMU reading the autopilot takes: the yaw rate within TELEMETRY_LIMITS, the
    accelerations within ACCEL_LIMIT (NaN is not)."""
    lim = ACCEL_LIMIT
    return -TELEMETRY_LIMITS[5] <= gyro <= TELEMETRY_LIMITS[5] and -lim <= ax <= lim and -lim <= ay <= lim


def field_readable(bx: float, by: float) -> bool:
    """A compass field the autopilot takes: finite, and not too weak to give a heading."""
    return math.isfinite(bx) and math.isfinite(by) and bx * bx + by * by >= 1e-6


def position_readable(x: float, y: float) -> bool:
    """A fix's local position the autopilot takes: within TELEMETRY_LIMITS (NaN is not)."""
    lim = TELEMETRY_LIMITS[0]
    return -lim <= x <= lim and -lim <= y <= lim


def gnss_integers(lat: float, lon: float, vn: float, ve: float, heading: float) -> tuple:
    """HIL_GPS's lat, lon (1e-7 deg), vn, ve (cm/s) and yaw (cdeg, 1..36000; 0: none, for a
    heading of NaN) of a fix."""
    yaw = 0
    if heading == heading:
        yaw = int(round(math.degrees(heading) * 100)) % 36000
        if yaw == 0:
            yaw = 36000
    return int(round(lat * 1e7)), int(round(lon * 1e7)), _cms(vn), _cms(ve), yaw


def gnss_local(lat_e7: int, lon_e7: int, vn_cms: int, ve_cms: int, yaw: int, lat0: float, lon0: float) -> tuple:
    """A 3-D fix's HIL_GPS fields -> (x, y) NED about (lat0, lon0), (vn, ve) m/s and the heading
    in (-pi, pi] (NaN: yaw 0, none)."""
    x, y = to_local(lat_e7 * 1e-7, lon_e7 * 1e-7, (lat0, lon0))
    heading = math.nan
    if yaw != 0:
        h = math.radians(yaw * 0.01)
        heading = math.atan2(math.sin(h), math.cos(h))
    return x, y, vn_cms * 0.01, ve_cms * 0.01, heading


def gnss_fields(time_usec: int, fix_type: int, lat: float, lon: float, vn: float, ve: float,
                heading: float | None) -> tuple:
    """HIL_GPS's fields in declared order: lat/lon (deg), NED velocity (m/s), heading (rad or None)."""
    vel = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000
    lat_e7, lon_e7, vn_cms, ve_cms, yaw = gnss_integers(lat, lon, vn, ve, math.nan if heading is None else heading)
    sats = 0 if fix_type == _NO_FIX else 20
    return (time_usec, fix_type, lat_e7, lon_e7, 0, 80, 120, min(65535, int(round(vel * 100))), vn_cms, ve_cms, 0,
            cog, sats, 0, yaw)


def _cms(v: float) -> int:
    return max(-32768, min(32767, int(round(v * 100))))


def phi_scale(bounds: tuple[float, float]) -> float:
    """Full scale of a set-point channel for actuator bounds (tau_minus, tau_plus)."""
    tau_minus, tau_plus = bounds
    return PHI_SCALE_FACTOR * max(-tau_minus, tau_plus)


def usec(t: float) -> int:
    """Simulated time in integer microseconds (the wire's clock)."""
    return int(round(t * 1e6))


@dataclass(frozen=True)
class Telemetry:
    time_usec: int
    state: tuple[float, float, float, float, float, float]  # x, y, psi, u, v, r


@dataclass(frozen=True)
class SensorSample:
    time_usec: int
    gyro: float | None  # rad/s, None: not updated (nor the accelerometer)
    accel: tuple[float, float] | None  # body x, y, m/s^2
    compass: float | None  # rad, None: not updated


@dataclass(frozen=True)
class GnssFix:
    time_usec: int  # when the fix is valid
    valid: bool  # False: no fix
    x: float  # North, m (about the origin)
    y: float  # East, m
    vn: float  # m/s
    ve: float  # m/s
    heading: float | None  # rad, dual-antenna heading; None: not available
    fix_type: int = mavlink.GPS_FIX_TYPE_3D_FIX  # the receiver's report, as HIL_GPS gives it ...
    eph: int = 65535  # ... its HDOP x 100 (65535: unknown) ...
    satellites: int = 255  # ... and its satellites in view (255: unknown)


@dataclass(frozen=True)
class Setpoint:
    time_usec: int
    phi_u: float
    phi_r: float
    lockstep: bool


@dataclass(frozen=True)
class StepAck:
    time_usec: int
    last_setpoint_usec: int  # -1: no set-point sent yet


class _MAVLink(mavlink.MAVLink):
    """pymavlink's parser with the signing rules' check (`bridge.link.signing.verify`)
    instead of its own, which records a frame's timestamp before the signature verifies."""

    def check_signature(self, msgbuf, srcSystem: int, srcComponent: int) -> bool:
        return _signing.verify(self.signing, msgbuf, srcSystem, srcComponent)


class Codec:
    """Encoder and per-datagram decoder for one end of a link.

    `decode(datagram)` returns the messages a datagram holds; anything that is not a
    valid frame is dropped and counted in `rejected` by cause (bad CRC, bad prefix,
    truncated, unknown message id, bad signature, ...). `v2_only` (the plant-autopilot
    link): MAVLink 1 frames are refused too (`MAVLink 1`), since they cannot be signed.
    """

    def __init__(self, system_id: int, component_id: int, fast: bool = True, v2_only: bool = False):
        self.mav = _MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.v2_only = v2_only
        self.mav.robust_parsing = True
        # the per-step frames packed and parsed in one pass; fast=False: all through pymavlink
        self.frames = Frames(self.mav, _HOT if fast else ())
        self.rejected: Counter[str] = Counter()
        self._last_sensors = (0.0, 0.0, 0.0, 0.0)  # (zgyro, xacc, yacc, compass heading) last sent

    # -- encoding -------------------------------------------------------------------
    def odometry(self, time_usec: int, state) -> bytes:
        x, y, psi, u, v, r = state
        half = 0.5 * psi
        q = [math.cos(half), 0.0, 0.0, math.sin(half)]  # yaw-only attitude, NED
        return self.frames.pack(mavlink.MAVLink_odometry_message, *odometry_fields(time_usec, x, y, q, u, v, r))

    def sensors(self, time_usec: int, gyro: float | None, accel, compass: float | None) -> bytes:
        """HIL_SENSOR of one sample (a sensor not due repeats its last value, unflagged)."""
        fields = sensor_fields(time_usec, gyro, accel, compass, self._last_sensors)
        self._last_sensors = (fields[6], fields[1], fields[2], self._last_sensors[3] if compass is None else compass)
        return self.frames.pack(mavlink.MAVLink_hil_sensor_message, *fields)

    def gnss(self, time_usec: int, fix_type: int, x: float, y: float, vn: float, ve: float,
             heading: float | None, origin: tuple[float, float]) -> bytes:
        """HIL_GPS of one fix (local NED about `origin`, as lat/lon); fix_type NO_FIX: an outage."""
        lat, lon = to_global(x, y, origin)
        return self.frames.pack(mavlink.MAVLink_hil_gps_message,
                                *gnss_fields(time_usec, fix_type, lat, lon, vn, ve, heading))

    def no_fix(self, time_usec: int, origin: tuple[float, float]) -> bytes:
        return self.gnss(time_usec, _NO_FIX, 0.0, 0.0, 0.0, 0.0, None, origin)

    def setpoint(self, time_usec: int, phi_u: float, phi_r: float,
                 scale_u: float, scale_r: float, lockstep: bool) -> bytes:
        c_u = min(1.0, max(-1.0, phi_u / scale_u))
        c_r = min(1.0, max(-1.0, phi_r / scale_r))
        return self.frames.pack(mavlink.MAVLink_hil_actuator_controls_message,
                                *setpoint_fields(time_usec, c_u, c_r, lockstep))

    def step_ack(self, time_usec: int, last_setpoint_usec: int) -> bytes:
        return self.frames.pack(mavlink.MAVLink_timesync_message, time_usec, last_setpoint_usec)

    def wall_clock(self, t_unix: float) -> bytes:
        """SYSTEM_TIME with `time_unix_usec` = `t_unix` (the tap's stamp on each copy it sends)."""
        return self.frames.pack(mavlink.MAVLink_system_time_message, int(t_unix * 1e6), 0)

    def heartbeat(self, mav_type: int, autopilot: int, base_mode: int = 0,
                  custom_mode: int = 0, system_status: int = mavlink.MAV_STATE_ACTIVE) -> bytes:
        return self.pack(self.mav.heartbeat_encode(mav_type, autopilot, base_mode, custom_mode, system_status))

    def component_heartbeat(self) -> bytes:
        """HEARTBEAT of a non-vehicle component (the plant): no ground station takes it for the boat."""
        return self.heartbeat(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID)

    def pack(self, msg) -> bytes:
        """Any other pymavlink message, framed with this end's ids and the next sequence number."""
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return frame

    def sign(self, key: bytes, allow_unsigned: frozenset[int] = frozenset(), link_id: int = LINK_ID) -> None:
        """MAVLink 2 signing: sign every frame sent (on `link_id`); accept only frames signed
        with `key`, except unsigned ones whose message id is in `allow_unsigned`. Refused
        frames are counted in `rejected` as "bad signature" (unsigned or wrongly signed)."""
        signing = self.mav.signing
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.link_id = link_id
        signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 1e5)  # 10 us units, as mavutil does
        signing.allow_unsigned_callback = (lambda mav, msg_id: msg_id in allow_unsigned) if allow_unsigned else None

    def signed_copy(self, datagram: bytes, again: bool = False) -> bytes:
        """`datagram` with each of its unsigned frames signed by this end (its key, link id
        and timestamp), its signed ones as they are (with `again`, signed by this end too):
        a copy for a listener that takes only signed frames (the tap's and the autopilot's
        streams to msv-bridge). A datagram that is not a run of whole frames is returned as
        it is (the listener refuses it)."""
        frames = split(datagram)
        if frames is None:
            return datagram
        try:
            return b"".join(sign_frame(self.mav.signing, f, again) for f in frames)
        except KeyError:  # a message id pymavlink does not know: not ours to sign
            return datagram

    def statustext(self, text: str, severity: int) -> bytes:
        """STATUSTEXT (a state change said in words), cut to the frame's 50 characters."""
        return self.pack(self.mav.statustext_encode(severity, text[:STATUSTEXT_LEN].encode()))

    # -- decoding -------------------------------------------------------------------
    def _refused_at_once(self, datagram: bytes) -> str | None:
        """The cause, if the first frame is MAVLink 1, or unsigned where every frame must be signed."""
        if datagram[0] == mavlink.PROTOCOL_MARKER_V1:
            return "MAVLink 1"
        if (datagram[0] == mavlink.PROTOCOL_MARKER_V2 and len(datagram) > 2 and not datagram[2] & SIGNED
                and self.mav.signing.secret_key is not None and self.mav.signing.allow_unsigned_callback is None):
            return "bad signature"
        return None

    def decode(self, datagram: bytes) -> list:
        """The valid messages of one datagram. A datagram with any part that is not a valid
        frame is counted once in `rejected`, under the cause of its first bad part."""
        if not datagram:
            self.rejected["empty datagram"] += 1
            return []
        if self.v2_only and (early := self._refused_at_once(datagram)):
            self.rejected[early] += 1  # a flood of these costs a byte test each, not a parse
            return []
        fast = self.frames.parse(datagram)
        if fast is not None:
            return fast
        mav = self.mav
        causes = []
        try:
            msgs = mav.parse_buffer(datagram) or []
        except Exception as exc:  # pymavlink raises on a few malformed headers even when robust
            causes.append(f"parse error: {type(exc).__name__}")
            msgs = []
        good = []
        for m in msgs:
            mid = m.get_msgId()
            if self.v2_only and (m.data if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA else m.get_msgbuf())[:1] == _V1:
                causes.append("MAVLink 1")
            elif mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
                causes.append(_cause(m.reason))
            elif mid == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                causes.append("unknown message id")
            else:
                good.append(m)
        if mav.buf_len() > 0:  # a frame cut off at the end of the datagram
            causes.append("truncated")
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        if causes:
            self.rejected[causes[0]] += 1
        return good


_V1 = bytes((mavlink.PROTOCOL_MARKER_V1,))
SIGNING_EPOCH_S = 1420070400  # 2015-01-01 UTC, the origin of MAVLink 2 signing timestamps


def load_signing_key(path: str | os.PathLike) -> bytes:
    """The 32-byte signing key of a key file: 64 hex digits, or else a passphrase whose
    SHA-256 is the key (MAVProxy's `signing key PASSPHRASE` convention)."""
    text = Path(path).read_text(encoding="utf-8").strip()
    if not text:
        raise ValueError(f"signing key file {path} is empty")
    try:
        if len(text) == 64:
            return bytes.fromhex(text)
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()


KEY_FOLDER_PREFIX = "msv-hil-key-"  # then the launcher's pid, a dash and mkdtemp's random part


@contextlib.contextmanager
def run_key(base: str | os.PathLike | None = None):
    """A fresh random signing key for one run, for as long as the `with` lasts (the
    launcher gives it to plant and autopilot): a key file 0600 in a folder 0700, whatever
    the umask, named after this process, in `base` (default: the temporary directory).
    Folders that a launcher killed before it could remove its own (kill -9) left behind
    are removed first (`remove_stale_keys`)."""
    base = Path(base if base is not None else tempfile.gettempdir())
    remove_stale_keys(base)
    folder = Path(tempfile.mkdtemp(prefix=f"{KEY_FOLDER_PREFIX}{os.getpid()}-", dir=base))
    try:
        os.chmod(folder, 0o700)  # mkdtemp asks 0700, which a umask can cut further
        fd = os.open(folder / "link.key", os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.fchmod(fd, 0o600)  # exactly: the umask applies to os.open's mode
            os.write(fd, secrets.token_hex(32).encode())
        finally:
            os.close(fd)
        yield folder / "link.key"
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def remove_stale_keys(base: str | os.PathLike) -> list[Path]:
    """Remove the key folders in `base` of this user whose launcher is no longer running;
    the folders removed. A folder whose process id is in use (by its launcher, or by a
    process that reused the id) is kept."""
    removed = []
    for folder in Path(base).glob(KEY_FOLDER_PREFIX + "*"):
        pid, dash, _ = folder.name[len(KEY_FOLDER_PREFIX):].partition("-")  # mkdtemp's part has no dash
        try:
            if not (dash and pid.isdigit()) or folder.lstat().st_uid != os.getuid() or _running(int(pid)):
                continue
        except OSError:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: running
        return True
    return True


def _cause(reason: str) -> str:
    reason = reason.lower()
    for key in ("crc", "prefix", "signature", "length", "incompat", "unpack", "instantiate"):
        if key in reason:
            return {"crc": "bad crc", "prefix": "bad prefix", "signature": "bad signature",
                    "length": "bad length", "incompat": "bad flags", "unpack": "bad payload",
                    "instantiate": "bad payload"}[key]
    return "malformed"


def read_telemetry(m) -> Telemetry | None:
    """ODOMETRY -> Telemetry; None if a field is not finite or out of TELEMETRY_LIMITS, the
    heading quaternion is not a unit one, or `time_usec` is beyond MAX_TIME_USEC (refused)."""
    q0, q3 = m.q[0], m.q[3]
    psi = 2.0 * math.atan2(q3, q0)
    x, y, u, v, r = m.x, m.y, m.vx, m.vy, m.yawspeed
    l_pos, _, l_psi, l_vel, _, l_rate = TELEMETRY_LIMITS
    if not (-l_pos <= x <= l_pos and -l_pos <= y <= l_pos and -l_psi <= psi <= l_psi and -l_vel <= u <= l_vel
            and -l_vel <= v <= l_vel and -l_rate <= r <= l_rate):  # NaN fails every comparison
        return None
    if abs(q0 * q0 + q3 * q3 - 1.0) > 1e-3 or m.time_usec > MAX_TIME_USEC:
        return None
    return Telemetry(m.time_usec, (x, y, psi, u, v, r))


def read_sensors(m) -> SensorSample | None:
    """HIL_SENSOR -> SensorSample (only the fields flagged as updated); None if a flagged
    value is not finite or absurd, or `time_usec` is beyond MAX_TIME_USEC (refused)."""
    updated = m.fields_updated
    gyro = accel = compass = None
    if updated & IMU_UPDATED == IMU_UPDATED:
        gyro, accel = m.zgyro, (m.xacc, m.yacc)
        if not imu_readable(gyro, *accel):
            return None
    if updated & MAG_UPDATED == MAG_UPDATED:
        bx, by = m.xmag, m.ymag
        if not field_readable(bx, by):
            return None
        compass = compass_heading(bx, by)
    if m.time_usec > MAX_TIME_USEC:
        return None
    return SensorSample(m.time_usec, gyro, accel, compass)


def read_gnss(m, origin: tuple[float, float]) -> GnssFix | None:
    """HIL_GPS -> GnssFix in local NED about `origin`; a fix type below 3D is a no-fix
    report; None if the position is beyond TELEMETRY_LIMITS or `time_usec` beyond
    MAX_TIME_USEC (refused)."""
    if m.time_usec > MAX_TIME_USEC:
        return None
    receiver = (m.fix_type, m.eph, m.satellites_visible)
    if m.fix_type < mavlink.GPS_FIX_TYPE_3D_FIX:
        return GnssFix(m.time_usec, False, 0.0, 0.0, 0.0, 0.0, None, *receiver)
    x, y, vn, ve, heading = gnss_local(m.lat, m.lon, m.vn, m.ve, m.yaw, *origin)
    if not position_readable(x, y):
        return None
    return GnssFix(m.time_usec, True, x, y, vn, ve, None if heading != heading else heading, *receiver)


def read_setpoint(m, scale_u: float, scale_r: float) -> Setpoint | None:
    """HIL_ACTUATOR_CONTROLS -> Setpoint in N and N·m; None if a channel is not finite or outside -1..1."""
    c_u, c_r = m.controls[0], m.controls[1]
    if not (math.isfinite(c_u) and math.isfinite(c_r)) or abs(c_u) > 1.0 or abs(c_r) > 1.0:
        return None
    return Setpoint(m.time_usec, c_u * scale_u, c_r * scale_r, bool(m.flags & LOCKSTEP_FLAG))


def read_step_ack(m) -> StepAck:
    return StepAck(m.tc1, m.ts1)


# -- telemetry for zenoh (bridge.telemetry.publisher) -------------------------------------
_NOT_TELEMETRY = {MSG_STEP_ACK}  # lockstep acknowledgements: a simulation artefact, not the boat's data
MSG_WALL_CLOCK = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME  # the plant's tap: its wall clock when it sent the datagram

# Every payload on <prefix>/<sysid>/<kind>: the envelope, then the fields of its kind.
# name: (JSON type, unit, meaning); bridge.telemetry.schemas turns these tables into JSON Schemas.
ENVELOPE_FIELDS = {
    "seq": ("integer", "", "sequence number of this key at this bridge: 0, 1, 2, ... with no gaps"),
    "sysid": ("integer", "", "MAVLink system id of the frame"),
    "compid": ("integer", "", "MAVLink component id of the frame (plant 197, autopilot 1)"),
    "msg": ("string", "", "MAVLink message name"),
    "t_wall": ("number", "s", "when the bridge received the datagram, Unix time"),
    "t_sim": (["number", "null"], "s", "simulated time of the sample (time_usec, or time_boot_ms: the "
                                       "autopilot's clock); null if the message carries none"),
    "t_plant_wall": (["number", "null"], "s", "the plant's wall clock when it sent the datagram, Unix time; "
                                              "null unless the plant's tap sent it"),
}
KIND_FIELDS = {
    "state": {"x": ("number", "m", "North"), "y": ("number", "m", "East"), "psi": ("number", "rad", "heading"),
              "u": ("number", "m/s", "surge speed"), "v": ("number", "m/s", "sway speed"),
              "r": ("number", "rad/s", "yaw rate")},
    "setpoint": {"u_cmd": ("number", "1", "surge command applied by the plant, -1..1 of the channel scale S"),
                 "r_cmd": ("number", "1", "yaw command applied by the plant, -1..1 of the channel scale S"),
                 "lockstep": ("boolean", "", "the set-point was sent in lockstep")},
    "event": {"text": ("string", "", "what changed, at most 50 characters"),
              "severity": ("string", "", "MAV_SEVERITY_* name")},
    "heartbeat": {"type": ("integer", "", "MAV_TYPE number"), "autopilot": ("integer", "", "MAV_AUTOPILOT number"),
                  "base_mode": ("integer", "", "MAV_MODE_FLAG bits"),
                  "custom_mode": ("integer", "", "the autopilot's mode number"),
                  "mode": ("string", "", "the autopilot's mode name (MANUAL, HOLD, AUTO, GUIDED) or the number"),
                  "system_status": ("string", "", "MAV_STATE_* name")},
    "tracking": {"value": ("number", "", "TRK_ERR in m; EVENTS_U, EVENTS_R, SETPOINTS as counts")},
}
TRACKING_VALUES = {  # the `value` of each tracking/<NAME> the autopilot sends (autopilot/telemetry.py)
    "TRK_ERR": ("number", "m", "distance from the boat to the reference point"),
    "EVENTS_U": ("number", "1", "surge trigger events so far"),
    "EVENTS_R": ("number", "1", "yaw trigger events so far"),
    "SETPOINTS": ("number", "1", "set-points sent so far"),
}
_MAVLINK_JSON_TYPE = {"char": "string", "float": "number", "double": "number"}


def payload_name(field: str) -> str:
    """A MAVLink field's name in a sample: as it is, but `msg_<name>` for one that the
    envelope uses too (MISSION_CURRENT.seq is the mission item, not the sample's seq)."""
    return f"msg_{field}" if field in ENVELOPE_FIELDS else field


def mavlink_fields(message: str) -> dict[str, tuple]:
    """(JSON type, unit, meaning) of each field of a MAVLink `common` message, for the kinds that
    keep their MAVLink fields (units as the dialect gives them; arrays as JSON arrays; names
    through `payload_name`)."""
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{message.upper()}")]
    out = {}
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # array_lengths is in wire order
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        base = _MAVLINK_JSON_TYPE.get(ctype, "integer")
        kind = base if n == 0 or base == "string" else {"type": "array", "items": base, "length": n}
        out[payload_name(name)] = (kind, cls.fieldunits_by_name.get(name, ""), f"MAVLink {cls.msgname}.{name} ({ctype})")
    return out


def sample_kind(key_kind: str) -> str:
    """The KIND_FIELDS entry of a key's kind: `tracking/<NAME>` -> `tracking`."""
    return key_kind.split("/", 1)[0]


def wall_clock(m) -> float | None:
    """The sender's wall clock (Unix s) if `m` is the plant tap's stamp, else None."""
    return m.time_unix_usec * 1e-6 if m.get_msgId() == MSG_WALL_CLOCK else None


def telemetry_sample(m) -> tuple[str, dict] | None:
    """A decoded frame as (kind, fields) for publishing under <prefix>/<sysid>/<kind>; None if
    it is not telemetry; ValueError (saying why) if it is telemetry the plant-autopilot
    link would refuse too. Units: m, rad, m/s, rad/s, s; set-point channels in -1..1
    (times the channel scale S gives N and N·m). Messages without a schema of their own
    keep their MAVLink fields under the kind `<message name in lower case>`. `t_sim` is
    set on every message that carries a time (`time_usec`, or `time_boot_ms`)."""
    mid = m.get_msgId()
    if mid in _NOT_TELEMETRY or mid == MSG_WALL_CLOCK:
        return None
    if mid == MSG_ODOMETRY:
        tel = read_telemetry(m)
        if tel is None:
            raise ValueError("invalid telemetry")
        x, y, psi, u, v, r = tel.state
        return "state", {"t_sim": m.time_usec * 1e-6, "x": x, "y": y, "psi": psi, "u": u, "v": v, "r": r}
    if mid == MSG_SETPOINT:
        return "setpoint", {"t_sim": m.time_usec * 1e-6, "u_cmd": m.controls[0], "r_cmd": m.controls[1],
                            "lockstep": bool(m.flags & LOCKSTEP_FLAG)}
    if mid == MSG_STATUSTEXT:
        return "event", {"text": m.text, "severity": _enum_name("MAV_SEVERITY", m.severity)}
    if mid == MSG_HEARTBEAT:
        return "heartbeat", {"type": m.type, "autopilot": m.autopilot, "base_mode": m.base_mode,
                             "custom_mode": m.custom_mode, "mode": MODE_NAMES.get(m.custom_mode, str(m.custom_mode)),
                             "system_status": _enum_name("MAV_STATE", m.system_status)}
    if mid in (mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT):
        return f"tracking/{m.name}", {"t_sim": m.time_boot_ms * 1e-3, "value": m.value}
    fields = {payload_name(k): v for k, v in m.to_dict().items() if k != "mavpackettype"}
    if "time_usec" in fields:
        fields["t_sim"] = fields["time_usec"] * 1e-6
    elif "time_boot_ms" in fields:
        fields["t_sim"] = fields["time_boot_ms"] * 1e-3
    return m.get_type().lower(), fields


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink.enums[enum].get(value)
    return entry.name if entry else str(value)
