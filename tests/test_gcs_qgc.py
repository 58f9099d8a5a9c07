"""QGroundControl's ArduPilot Rover plugin, replayed against the real boat (msv-autopilot and
msv-plant on loopback, lockstep): the messages below are what QGC's source sends, each
step citing where (src/FirmwarePlugin/APM/APMFirmwarePlugin.cc, src/Vehicle/Vehicle.cc,
src/Vehicle/InitialConnectStateMachine.cc, src/MissionManager/MissionManager.cc and
PlanManager.cc). QGC itself needs a display; this client is QGC's side of the wire.

The operator's day: connect, load parameters and the three plan lists, switch modes, arm,
Go-to (click on the map), RTL, upload a mission and start it (QGC's Start Mission on a
disarmed boat: GUIDED, arm, MISSION_START), follow its progress to the end, upload a
geofence and breach it."""
from __future__ import annotations

import math

from autopilot.gcs_service import DEFAULT_ORIGIN
from autopilot.geodesy import to_global
from autopilot.parameters import PARAMS
from tests.gcs_helpers import Station, connect, mavutil, start_boat
from tests.procs import Procs

mavlink = mavutil.mavlink
ROVER_MODES = {"Manual": 0, "Hold": 4, "Auto": 10, "RTL": 11, "Guided": 15}  # APMRoverMode, as QGC names them
MSG_COMPONENT_METADATA, MSG_AVAILABLE_MODES = 397, 435  # newer than this pymavlink's dialect
HELD_M = 1.0  # holding a point, the boat circles it at about 0.4 m
SQUARE = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]  # local North, East (m) from home at the origin
_INT8, _INT16, _INT32, _REAL32 = (mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16,
                                  mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32)
# What QGC's ArduPilot plugin reads unguarded when the parameters are ready (each missing one:
# "Parameters are missing from firmware"), with the type ArduPilot declares it (an ArduPilot
# vehicle sends that type): src/AutoPilotPlugins/APM/ APMAirframeComponent.cc (FRAME_CLASS,
# Rover/Parameters.h AP_Int8), APMRadioComponent.cc (RCMAP_*, AP_RCMapper AP_Int8; RCn_MIN/MAX/TRIM
# of the mapped channels, RC_Channel AP_Int16), APMSensorsComponent.cc (COMPASS_DEV_ID* AP_Int32,
# COMPASS_USE* AP_Int8, COMPASS_OFS*_X/Y/Z and INS_ACCOFFS_* AP_Vector3f), APMPowerComponent.cc
# (BATT_CAPACITY AP_Int32), APMFlightModesComponentController.cc (MODE1 decides Rover; MODE_CH,
# MODE1..6 AP_Int8), and the Sensors, Power and Safety pages and summaries (AHRS_ORIENTATION,
# BATT_MONITOR AP_Int8, ARMING_CHECK AP_Int32, ARMING_REQUIRE AP_Int8; FS_* of Rover/Parameters.h,
# BATT_* of AP_BattMonitor_Params, FENCE_* of AC_Fence; what MAVSDK users set: WP_SPEED, FENCE_ACTION)
QGC_ROVER_READS = {
    "FRAME_CLASS": _INT8, **{f"RCMAP_{a}": _INT8 for a in ("ROLL", "PITCH", "YAW", "THROTTLE")},
    **{f"RC{n}_{k}": _INT16 for n in (1, 2, 3, 4) for k in ("MIN", "MAX", "TRIM")},
    **{f"COMPASS_DEV_ID{s}": _INT32 for s in ("", "2", "3")}, **{f"COMPASS_USE{s}": _INT8 for s in ("", "2", "3")},
    **{f"COMPASS_OFS{s}_{a}": _REAL32 for s in ("", "2", "3") for a in "XYZ"},
    **{f"INS_ACCOFFS_{a}": _REAL32 for a in "XYZ"}, "AHRS_ORIENTATION": _INT8,
    "BATT_CAPACITY": _INT32, "BATT_MONITOR": _INT8, "MODE_CH": _INT8, **{f"MODE{n}": _INT8 for n in range(1, 7)},
    "ARMING_CHECK": _INT32, "ARMING_REQUIRE": _INT8,
    "FS_ACTION": _INT8, "FS_TIMEOUT": _REAL32, "FS_THR_ENABLE": _INT8, "FS_THR_VALUE": _INT16, "FS_GCS_ENABLE": _INT8,
    "FS_GCS_TIMEOUT": _REAL32, "FS_CRASH_CHECK": _INT8, "FS_OPTIONS": _INT32,
    "BATT_LOW_VOLT": _REAL32, "BATT_LOW_MAH": _REAL32, "BATT_CRT_VOLT": _REAL32, "BATT_CRT_MAH": _REAL32,
    "BATT_FS_LOW_ACT": _INT8, "BATT_FS_CRT_ACT": _INT8, "FENCE_ENABLE": _INT8, "FENCE_ACTION": _INT8,
    "WP_SPEED": _REAL32, "WP_RADIUS": _REAL32,
}


def _setup_incomplete(p: dict) -> list[str]:
    """The Vehicle Setup components whose setupComplete() is false, as QGC computes them from the
    parameters (QGC then says "One or more vehicle components require setup prior to flight")."""
    out = []
    if p["FRAME_CLASS"] == 0:  # APMAirframeComponent
        out.append("Frame")
    maps = [int(p[f"RCMAP_{a}"]) for a in ("ROLL", "PITCH", "YAW", "THROTTLE")]  # APMRadioComponent
    if min(maps) <= 0 or all((p[f"RC{c}_MIN"], p[f"RC{c}_MAX"], p[f"RC{c}_TRIM"]) == (1100, 1900, 1500) for c in maps):
        out.append("Radio")
    compass = any(p[f"COMPASS_DEV_ID{s}"] and p[f"COMPASS_USE{s}"] and 0.0 in (p[f"COMPASS_OFS{s}_{a}"] for a in "XYZ")
                  for s in ("", "2", "3"))  # APMSensorsComponent::compassSetupNeeded
    if compass or all(p[f"INS_ACCOFFS_{a}"] == 0.0 for a in "XYZ"):  # ... accelSetupNeeded
        out.append("Sensors")
    if int(p["BATT_CAPACITY"]) == 0:  # APMPowerComponent
        out.append("Power")
    return out


def _lat_lon_e7(x: float, y: float) -> tuple[int, int]:
    lat, lon = to_global(x, y, DEFAULT_ORIGIN)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def _set_flight_mode(gcs: Station, name: str, base_mode: int) -> None:
    """Vehicle::setFlightMode with MAV_CMD_DO_SET_MODE unsupported by the plugin: SET_MODE,
    base mode = the vehicle's base mode with the custom-mode flag, custom mode from the table."""
    gcs.mark()
    gcs.mav.set_mode_send(1, base_mode | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ROVER_MODES[name])
    # QGC validates on the HEARTBEAT; in lockstep a mode can be over before the next one (RTL
    # reaching home in 0.2 s of wall time), so the boat's STATUSTEXT is the witness here
    gcs.wait("STATUSTEXT", lambda m: m.text == f"Mode {name.upper()}")


def _upload(gcs: Station, mission_type: int, items) -> int:
    """PlanManager's write: MISSION_COUNT, then each MISSION_REQUEST_INT answered with
    MISSION_ITEM_INT; the MISSION_ACK's result. ``items``: (frame, command, param1, x, y)."""
    gcs.mark()
    gcs.mav.mission_count_send(1, 1, len(items), mission_type)
    for _ in items:
        req = gcs.wait("MISSION_REQUEST_INT", lambda m: m.mission_type == mission_type)
        gcs.mark()
        frame, cmd, p1, x, y = items[req.seq]
        gcs.mav.mission_item_int_send(1, 1, req.seq, frame, cmd, 0, 1, p1, 0, 0, 0, x, y, 0.0, mission_type)
    return gcs.wait("MISSION_ACK", lambda m: m.mission_type == mission_type).type


def _download(gcs: Station, mission_type: int) -> list:
    gcs.mark()
    gcs.mav.mission_request_list_send(1, 1, mission_type)
    n = gcs.wait("MISSION_COUNT", lambda m: m.mission_type == mission_type).count
    items = []
    for seq in range(n):
        gcs.mark()
        gcs.mav.mission_request_int_send(1, 1, seq, mission_type)
        items.append(gcs.wait("MISSION_ITEM_INT", lambda m: m.seq == seq and m.mission_type == mission_type))
    gcs.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return items


def _waypoint(x: float, y: float, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd=mavlink.MAV_CMD_NAV_WAYPOINT,
              p1: float = 0.0):
    return (frame, cmd, p1, *_lat_lon_e7(x, y))


def _go_to(gcs: Station, x: float, y: float):
    """APMFirmwarePlugin::guidedModeGotoLocation: COMMAND_INT DO_REPOSITION, frame GLOBAL,
    param1 -1, param2 CHANGE_MODE, param3 the loiter radius (0), param4 NaN, altitude AMSL."""
    lat, lon = _lat_lon_e7(x, y)
    gcs.mark()
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1.0,
                             mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, math.nan, lat, lon, 0.0)
    return gcs.wait("COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)


def test_qgroundcontrol_rover_plugin_flies_the_operators_day(tmp_path):
    with Procs() as procs:
        gcs_port, ap, plant, _ = start_boat(procs, tmp_path, "--disarmed", "--mode", "HOLD")
        conn, hb = connect(gcs_port)
        gcs = Station(conn)
        # the plugin QGC picks: ArduPilot (APMFirmwarePluginFactory) for a surface boat (Rover class)
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == ROVER_MODES["Hold"]
        assert mavutil.mode_string_v10(hb) == "HOLD"  # pymavlink's and MAVProxy's Rover table

        # APMFirmwarePlugin::initializeStreamRates: REQUEST_DATA_STREAM per group, then two intervals
        gcs.mark()
        for stream in (1, 2, 3, 6, 10, 11, 12):
            gcs.mav.request_data_stream_send(1, 1, stream, 2, 1)
        for msg_id in (mavlink.MAVLINK_MSG_ID_HOME_POSITION, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            assert gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1_000_000).result == 0
        gcs.wait("EXTENDED_SYS_STATE")
        gcs.wait("BATTERY_STATUS")  # the plugin re-requests its streams if this stops for 10 s

        # InitialConnectStateMachine: AUTOPILOT_VERSION, component information and standard modes
        # (refused, so QGC uses its own mode table), parameters, then mission, fence and rally lists
        assert gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
        version = gcs.wait("AUTOPILOT_VERSION")
        needed = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                  | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                  | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        assert version.capabilities & needed == needed and version.flight_sw_version != 0
        for msg_id in (MSG_COMPONENT_METADATA, MSG_AVAILABLE_MODES):
            assert gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id).result == mavlink.MAV_RESULT_UNSUPPORTED
        gcs.mark()
        gcs.mav.param_request_list_send(1, 1)
        seen, types, indices = {}, {}, []
        while len(indices) < len(PARAMS):
            m = gcs.wait("PARAM_VALUE")
            assert m.param_count == len(PARAMS)
            seen[m.param_id], types[m.param_id] = m.param_value, m.param_type
            indices.append(m.param_index)
        assert sorted(indices) == list(range(len(PARAMS))) and len(seen) == len(PARAMS)  # each once
        assert {name: types.get(name) for name in QGC_ROVER_READS} == QGC_ROVER_READS  # there, with its type
        assert _setup_incomplete(seen) == [] and seen["MODE1"] in ROVER_MODES.values()
        status = gcs.wait("SYS_STATUS")  # QGC's ready state, MAVSDK's is_armable: the pre-arm checks pass
        assert status.onboard_control_sensors_enabled & status.onboard_control_sensors_health \
            & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        for kind in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
            assert _download(gcs, kind) == []

        # arm (Vehicle::setArmed), and the flight-mode menu: Guided through MAV_CMD_DO_SET_MODE
        # (base mode with the custom flag, custom mode), Hold through SET_MODE
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                       ROVER_MODES["Guided"]).result == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == ROVER_MODES["Guided"])
        _set_flight_mode(gcs, "Hold", hb.base_mode | mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

        # Go-to: DO_REPOSITION with CHANGE_MODE enters Guided and goes there
        assert _go_to(gcs, 2.0, 2.0).result == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == ROVER_MODES["Guided"])
        gcs.wait("STATUSTEXT", lambda m: m.text == "Reached guided target", timeout=60)
        gcs.mark()
        pos = gcs.wait("LOCAL_POSITION_NED")
        assert math.hypot(pos.x - 2.0, pos.y - 2.0) < HELD_M

        # RTL (guidedModeRTL: the RTL mode): home, then Hold there
        _set_flight_mode(gcs, "RTL", hb.base_mode | mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        gcs.wait("STATUSTEXT", lambda m: m.text == "Reached home", timeout=60)
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == ROVER_MODES["Hold"])
        gcs.mark()
        pos = gcs.wait("LOCAL_POSITION_NED")
        assert math.hypot(pos.x, pos.y) < HELD_M

        # a plan: item 0 home (ArduPilot's convention, sendHomePositionToVehicle), then a square
        plan = [_waypoint(0.0, 0.0, frame=mavlink.MAV_FRAME_GLOBAL)] + [_waypoint(*p) for p in SQUARE]
        assert _upload(gcs, mavlink.MAV_MISSION_TYPE_MISSION, plan) == mavlink.MAV_MISSION_ACCEPTED
        back = _download(gcs, mavlink.MAV_MISSION_TYPE_MISSION)
        assert [(m.frame, m.command, m.x, m.y) for m in back] == [(f, c, x, y) for f, c, _, x, y in plan]

        # Start Mission on a disarmed boat (APMFirmwarePlugin::startMission): Guided, arm, MISSION_START
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait("HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        _set_flight_mode(gcs, "Guided", hb.base_mode)
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.command(mavlink.MAV_CMD_MISSION_START).result == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == ROVER_MODES["Auto"])

        # (each wait below finds what was heard since MISSION_START, in any order) progress on the plan view: MISSION_CURRENT and MISSION_ITEM_REACHED for items 1..3, then complete
        reached = [gcs.wait("MISSION_ITEM_REACHED", timeout=60).seq for _ in SQUARE]
        assert reached == [1, 2, 3]
        gcs.wait("STATUSTEXT", lambda m: m.text.startswith("Mission complete"))
        current = gcs.wait("MISSION_CURRENT", lambda m: m.mission_state == mavlink.MISSION_STATE_COMPLETE)
        assert current.seq == 3 and current.total == 3

        # a geofence: an inclusion circle of 4.5 m about home and a rally point; a Go-to outside breaches it
        rally = (0.0, 3.0)  # nearer than home where the boat breaches the fence, at about (0, 4.5)
        assert _upload(gcs, mavlink.MAV_MISSION_TYPE_RALLY, [_waypoint(*rally, cmd=mavlink.MAV_CMD_NAV_RALLY_POINT)]) \
            == mavlink.MAV_MISSION_ACCEPTED
        fence = [_waypoint(0.0, 0.0, frame=mavlink.MAV_FRAME_GLOBAL, cmd=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                           p1=4.5)]
        assert _upload(gcs, mavlink.MAV_MISSION_TYPE_FENCE, fence) == mavlink.MAV_MISSION_ACCEPTED
        sys_status = gcs.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_GEOFENCE)
        assert sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE  # inside: healthy
        assert _go_to(gcs, 0.0, 6.0).result == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait("STATUSTEXT", lambda m: m.text == "Fence breach: RTL", timeout=60)
        # the breach's own FENCE_STATUS, sent at once (it may be over before the 1 Hz stream's next,
        # and turning back the boat may breach again: the first one told is the first breach)
        status = gcs.wait("FENCE_STATUS", lambda m: m.breach_count > 0)
        assert status.breach_count == 1 and status.breach_status == 1 and status.breach_time > 0
        gcs.wait("STATUSTEXT", lambda m: m.text == "Mode RTL")  # (over before a HEARTBEAT, in lockstep)
        gcs.wait("STATUSTEXT", lambda m: m.text == "Reached rally point", timeout=60)
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == ROVER_MODES["Hold"])
        gcs.mark()
        pos = gcs.wait("LOCAL_POSITION_NED")
        assert math.hypot(pos.x - rally[0], pos.y - rally[1]) < HELD_M
        ap.stop()
        plant.stop()
