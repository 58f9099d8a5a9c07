"""Whether the boat can arm: ArduPilot's pre-arm checks, cut to what this boat has.

``sensors_healthy(node)``: the plant's telemetry (the boat's gyro, accelerometer, heading and
GNSS: one ODOMETRY in ``truth`` sensing, the separate sensor messages through the
estimator in ``sensors`` sensing) is arriving and gives a usable estimate: a first sample
came, the telemetry failsafe is off, and the estimate is healthy. SYS_STATUS reports the
sensors and the AHRS healthy exactly then.

``prearm_failure(node)``: None when the boat can arm, else the STATUSTEXT saying why, in
ArduPilot's words ("PreArm: ..."). The checks, with ARMING_CHECK 1 (the default): the
sensors are healthy, the battery failsafe has not fired, and the boat is not outside an
enabled geofence. ARMING_CHECK 0 skips them all, as ArduPilot does. SYS_STATUS sets
MAV_SYS_STATUS_PREARM_CHECK healthy exactly when this is None, armed or not (MAVSDK's
``health.is_armable``, QGC's ready-to-drive state); MAV_CMD_COMPONENT_ARM_DISARM refuses
to arm otherwise (COMMAND_ACK FAILED and this STATUSTEXT), unless forced (param2 21196,
ArduPilot's magic number).
"""
from __future__ import annotations

FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm without the checks (ArduPilot, PX4)


def sensors_healthy(node) -> bool:
    v = node.vehicle
    return v.state is not None and not v.failsafe and node.estimate_ok


def prearm_failure(node) -> str | None:
    if not node.parameters.get("ARMING_CHECK"):
        return None
    v = node.vehicle
    if v.state is None:
        return "PreArm: waiting for telemetry"
    if v.failsafe:
        return "PreArm: telemetry lost"
    if not node.estimate_ok:
        return "PreArm: estimate unhealthy"
    if v.battery_failsafe:
        return "PreArm: battery failsafe"
    if v.fence_breached:
        return "PreArm: vehicle outside fence"
    return None
