"""A run's telemetry as a ROS 2 bag: rosbag2 in MCAP (profile `ros2`, `ros2msg`, CDR), standard messages.

`Ros2Bag(DIR)` writes `DIR/` as `ros2 bag record` would (`DIR/<name of DIR>.mcap` and,
once closed, `metadata.yaml`; `/tf_static` offered transient-local, as tf2 publishes it),
with the `rosbags` library (pure Python: the ROS 2 Jazzy message definitions, their CDR
serialisation and the rosbag2 writer; no ROS installation). msv-log
(`--ros2`) feeds it each JSON sample and each derived force record, stamped on the MCAP's
timeline (`log_time`: simulated time in lockstep runs, receipt time in real time):

| sample | topic | type |
|---|---|---|
| `state` (the plant's truth) | `/msv/<id>/odom/truth`, `/msv/<id>/pose`, `/msv/<id>/fix`, `/tf` | nav_msgs/Odometry, geometry_msgs/PoseStamped, sensor_msgs/NavSatFix, tf2_msgs/TFMessage |
| `local_position_ned` + latest `attitude` (the autopilot's estimate) | `/msv/<id>/odom/estimate` | nav_msgs/Odometry |
| `attitude` | `/msv/<id>/imu` | sensor_msgs/Imu (orientation and rates; no acceleration) |
| `hil_gps` (sensors mode) | `/msv/<id>/gps` | sensor_msgs/NavSatFix |
| `setpoint` (with the scenario's bounds: the force record) | `/msv/<id>/command`, `/msv/<id>/applied` | geometry_msgs/WrenchStamped: the held command, the saturated force |
| `setpoint` | `/msv/<id>/setpoint_event` | diagnostic_msgs/DiagnosticStatus: which trigger fired |
| `heartbeat`, `event` | `/diagnostics` | diagnostic_msgs/DiagnosticArray (mode and state; STATUSTEXT by severity) |

Frames: `ned` (North, East, Down, the project's), the boat `msv/<id>/base` (x forward,
y starboard, z down), and `map` -> `ned` on `/tf_static` (a half turn about North, z up)
once. Positions in m, angles in rad, as in the JSON samples.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from autopilot.geodesy import DEFAULT_ORIGIN, to_global

STORE = Stores.ROS2_JAZZY
TYPES = {
    "odom": "nav_msgs/msg/Odometry", "pose": "geometry_msgs/msg/PoseStamped", "fix": "sensor_msgs/msg/NavSatFix",
    "imu": "sensor_msgs/msg/Imu", "wrench": "geometry_msgs/msg/WrenchStamped", "tf": "tf2_msgs/msg/TFMessage",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray", "status": "diagnostic_msgs/msg/DiagnosticStatus",
}
_ERROR = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR")
_NEVER = QosTime(sec=0, nsec=0)
_LATCHED = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, _NEVER, _NEVER,
               QosLiveliness.AUTOMATIC, _NEVER, False)  # /tf_static as tf2's static broadcaster offers it


class Ros2Bag:
    def __init__(self, out: Path, origin: tuple[float, float] = DEFAULT_ORIGIN):
        self.ts = get_typestore(STORE)
        t = self.ts.types
        self.Header, self.Time, self.Quaternion = t["std_msgs/msg/Header"], t["builtin_interfaces/msg/Time"], \
            t["geometry_msgs/msg/Quaternion"]
        self.Point, self.Vector3, self.Pose = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Vector3"], \
            t["geometry_msgs/msg/Pose"]
        self.t = t
        self.origin = origin
        self.writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.attitude: dict[str, dict] = {}  # vessel -> its latest attitude sample
        self.static_sent = False

    # -- writing ------------------------------------------------------------------------
    def _write(self, topic: str, kind: str, message, t_ns: int) -> None:
        conn = self.connections.get(topic)
        if conn is None:
            qos = (_LATCHED,) if topic == "/tf_static" else ()
            conn = self.connections[topic] = self.writer.add_connection(topic, TYPES[kind], typestore=self.ts,
                                                                        offered_qos_profiles=qos)
        self.writer.write(conn, t_ns, self.ts.serialize_cdr(message, TYPES[kind]))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        self.writer.close()  # writes metadata.yaml

    # -- message pieces -------------------------------------------------------------------
    def header(self, t_ns: int, frame: str):
        return self.Header(stamp=self.Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame)

    def rpy(self, roll: float, pitch: float, yaw: float):
        cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        return self.Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                               z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)

    def odometry(self, t_ns: int, base: str, x: float, y: float, psi: float, u: float, v: float, r: float):
        t = self.t
        return t["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "ned"), child_frame_id=f"{base}/base",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.Pose(position=self.Point(x=x, y=y, z=0.0), orientation=self.rpy(0.0, 0.0, psi)),
                covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=self.Vector3(x=u, y=v, z=0.0),
                                                   angular=self.Vector3(x=0.0, y=0.0, z=r)),
                covariance=np.zeros(36)))

    def navsatfix(self, t_ns: int, frame: str, lat: float, lon: float, alt: float):
        t = self.t
        return t["sensor_msgs/msg/NavSatFix"](
            header=self.header(t_ns, frame), status=t["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
            latitude=lat, longitude=lon, altitude=alt, position_covariance=np.zeros(9), position_covariance_type=0)

    def status(self, level: int, name: str, message: str, values: dict):
        kv = self.t["diagnostic_msgs/msg/KeyValue"]
        return self.t["diagnostic_msgs/msg/DiagnosticStatus"](
            level=level, name=name, message=message, hardware_id=name,
            values=[kv(key=k, value=str(v)) for k, v in values.items()])

    def diagnostics(self, t_ns: int, status) -> None:
        self._write("/diagnostics", "diagnostics",
                    self.t["diagnostic_msgs/msg/DiagnosticArray"](header=self.header(t_ns, ""), status=[status]), t_ns)

    def transform(self, t_ns: int, parent: str, child: str, x: float, y: float, q):
        t = self.t
        return t["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](translation=self.Vector3(x=x, y=y, z=0.0), rotation=q))

    # -- samples ----------------------------------------------------------------------------
    def sample(self, key: str, s: dict, t_ns: int) -> None:
        """One JSON sample of `<p>/<id>/<kind>` at timeline time `t_ns`; kinds without a ROS 2
        message here are left out."""
        parts = key.split("/")
        if len(parts) < 3 or not parts[1].isdigit():
            return
        base, kind = "/".join(parts[:2]), "/".join(parts[2:])
        handler = getattr(self, "_" + kind, None) if "/" not in kind else None
        if handler is not None:
            handler(base, s, t_ns)

    def _state(self, base: str, s: dict, t_ns: int) -> None:
        x, y, psi = s["x"], s["y"], s["psi"]
        odom = self.odometry(t_ns, base, x, y, psi, s["u"], s["v"], s["r"])
        self._write(f"/{base}/odom/truth", "odom", odom, t_ns)
        self._write(f"/{base}/pose", "pose", self.t["geometry_msgs/msg/PoseStamped"](
            header=odom.header, pose=odom.pose.pose), t_ns)
        lat, lon = to_global(x, y, self.origin)
        self._write(f"/{base}/fix", "fix", self.navsatfix(t_ns, f"{base}/base", lat, lon, 0.0), t_ns)
        tf = self.t["tf2_msgs/msg/TFMessage"]
        if not self.static_sent:
            self.static_sent = True
            self._write("/tf_static", "tf", tf(transforms=[self.transform(
                t_ns, "map", "ned", 0.0, 0.0, self.Quaternion(x=1.0, y=0.0, z=0.0, w=0.0))]), t_ns)
        self._write("/tf", "tf", tf(transforms=[self.transform(t_ns, "ned", f"{base}/base", x, y,
                                                                odom.pose.pose.orientation)]), t_ns)

    def _attitude(self, base: str, s: dict, t_ns: int) -> None:
        self.attitude[base] = s
        t = self.t
        unknown = np.zeros(9)
        unknown[0] = -1.0  # REP 145: no linear acceleration in this message
        self._write(f"/{base}/imu", "imu", t["sensor_msgs/msg/Imu"](
            header=self.header(t_ns, f"{base}/base"), orientation=self.rpy(s["roll"], s["pitch"], s["yaw"]),
            orientation_covariance=np.zeros(9),
            angular_velocity=self.Vector3(x=s["rollspeed"], y=s["pitchspeed"], z=s["yawspeed"]),
            angular_velocity_covariance=np.zeros(9), linear_acceleration=self.Vector3(x=0.0, y=0.0, z=0.0),
            linear_acceleration_covariance=unknown), t_ns)

    def _local_position_ned(self, base: str, s: dict, t_ns: int) -> None:
        att = self.attitude.get(base)
        if att is None:
            return
        psi = att["yaw"]
        c, si = math.cos(psi), math.sin(psi)
        u, v = c * s["vx"] + si * s["vy"], -si * s["vx"] + c * s["vy"]  # earth -> body
        self._write(f"/{base}/odom/estimate", "odom",
                    self.odometry(t_ns, base, s["x"], s["y"], psi, u, v, att["yawspeed"]), t_ns)

    def _hil_gps(self, base: str, s: dict, t_ns: int) -> None:
        self._write(f"/{base}/gps", "fix", self.navsatfix(t_ns, f"{base}/base", s["lat"] * 1e-7, s["lon"] * 1e-7,
                                                           s["alt"] * 1e-3), t_ns)

    def _heartbeat(self, base: str, s: dict, t_ns: int) -> None:
        ok = s.get("system_status") in ("MAV_STATE_ACTIVE", "MAV_STATE_STANDBY")
        self.diagnostics(t_ns, self.status(0 if ok else 1, f"{base}/autopilot",
                                           f"{s.get('mode')}, {s.get('system_status')}",
                                           {"mode": s.get("mode"), "system_status": s.get("system_status")}))

    def _event(self, base: str, s: dict, t_ns: int) -> None:
        severity = str(s.get("severity", "")).removeprefix("MAV_SEVERITY_")
        level = 2 if severity in _ERROR else 1 if severity == "WARNING" else 0
        self.diagnostics(t_ns, self.status(level, f"{base}/event", s["text"], {"severity": severity}))

    def force(self, base: str, f: dict, t_ns: int) -> None:
        """The scene's force record of a set-point (`bridge.telemetry.scene.FORCE_FIELDS`): the held
        command and the applied force as WrenchStamped, and which trigger fired."""
        for topic, (fx, tz) in ((f"/{base}/command", (f["phi_u"], f["phi_r"])),
                                (f"/{base}/applied", (f["tau_u"], f["tau_r"]))):
            self._write(topic, "wrench", self.t["geometry_msgs/msg/WrenchStamped"](
                header=self.header(t_ns, f"{base}/base"), wrench=self.t["geometry_msgs/msg/Wrench"](
                    force=self.Vector3(x=fx, y=0.0, z=0.0), torque=self.Vector3(x=0.0, y=0.0, z=tz))), t_ns)
        self._write(f"/{base}/setpoint_event", "status", self.status(
            0, f"{base}/setpoint", "surge and yaw" if f["event_u"] and f["event_r"] else
            "surge" if f["event_u"] else "yaw" if f["event_r"] else "none",
            {"event_u": f["event_u"], "event_r": f["event_r"], "phi_u": f["phi_u"], "phi_r": f["phi_r"]}), t_ns)
