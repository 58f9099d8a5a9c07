"""A pymavlink ground station against the real boat (msv-autopilot and msv-plant on
loopback, lockstep): it sees a surface boat, reads and writes parameters, commands,
switches modes, uploads a mission that the boat then tracks, and streams a guided target."""
from __future__ import annotations

import json
import math
import time

from autopilot.geodesy import to_global
from autopilot.gcs_service import DEFAULT_ORIGIN
from autopilot.parameters import PARAMS
from tests.gcs_helpers import ROOT, SCENARIO, command, connect, mavutil, start_boat, wait_for
from tests.procs import Procs

mavlink = mavutil.mavlink
WAYPOINTS = [(4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]  # local North, East (m) from the start at the origin
TRACK_BOUND_M = 0.3  # tracking error (TRK_ERR) the boat must get below on the mission
ARRIVAL_BOUND_M = 0.3  # distance to the last waypoint at the end of the mission


def _upload(conn, points):
    """Item 0 is home (ArduPilot's convention: not flown), then the points."""
    points = [(0.0, 0.0), *points]
    conn.mav.mission_count_send(1, 1, len(points), mavlink.MAV_MISSION_TYPE_MISSION)
    for _ in points:
        req = wait_for(conn, "MISSION_REQUEST_INT")
        lat, lon = to_global(*points[req.seq], DEFAULT_ORIGIN)
        conn.mav.mission_item_int_send(1, 1, req.seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                       mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                       int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0,
                                       mavlink.MAV_MISSION_TYPE_MISSION)
    return wait_for(conn, "MISSION_ACK")


def test_pymavlink_ground_station_flies_a_mission(tmp_path):
    with Procs() as procs:
        gcs_port, ap, plant, _ = start_boat(procs, tmp_path, "--disarmed", "--mode", "HOLD",
                                            "--gcs-tlog", str(tmp_path / "gcs.tlog"))
        conn, hb = connect(gcs_port)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT and hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and mavutil.mode_string_v10(hb) == "HOLD"

        # every parameter, in order, with a stable count
        conn.mav.param_request_list_send(1, 1)
        seen = {}
        while len(seen) < len(PARAMS):
            m = wait_for(conn, "PARAM_VALUE")
            assert m.param_count == len(PARAMS)
            seen[m.param_index] = m.param_id
        assert [seen[i] for i in range(len(PARAMS))] == [p.param_id for p in PARAMS]

        # a write reads back; an out-of-range one is refused with the old value and a STATUSTEXT
        conn.mav.param_set_send(1, 1, b"ET_H2_U", 0.08, mavlink.MAV_PARAM_TYPE_REAL32)
        assert abs(wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "ET_H2_U").param_value - 0.08) < 1e-7
        conn.mav.param_request_read_send(1, 1, b"ET_H2_U", -1)
        assert abs(wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "ET_H2_U").param_value - 0.08) < 1e-7
        conn.mav.param_set_send(1, 1, b"BS_K11", 500.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert abs(wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "BS_K11").param_value - 0.1) < 1e-7
        assert "BS_K11=500 refused" in wait_for(conn, "STATUSTEXT", lambda m: "refused" in m.text).text

        # capabilities on request; unknown commands and modes are unsupported
        assert command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
        version = wait_for(conn, "AUTOPILOT_VERSION")
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert command(conn, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_UNSUPPORTED
        assert command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, 3).result == mavlink.MAV_RESULT_UNSUPPORTED
        # a stream's rate is set live
        assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
                       100_000).result == mavlink.MAV_RESULT_ACCEPTED
        assert command(conn, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT).result == mavlink.MAV_RESULT_ACCEPTED
        assert wait_for(conn, "MESSAGE_INTERVAL").interval_us == 100_000

        # arm, GUIDED, then the mission in AUTO
        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        wait_for(conn, "STATUSTEXT", lambda m: m.text == "Armed")
        wait_for(conn, "HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        conn.set_mode("GUIDED")
        wait_for(conn, "HEARTBEAT", lambda m: m.custom_mode == 15)
        assert _upload(conn, WAYPOINTS).type == mavlink.MAV_MISSION_ACCEPTED
        conn.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
        assert wait_for(conn, "MISSION_COUNT").count == len(WAYPOINTS) + 1
        here = wait_for(conn, "LOCAL_POSITION_NED")
        conn.set_mode("AUTO")
        wait_for(conn, "HEARTBEAT", lambda m: m.custom_mode == 10)

        # the boat tracks the path through the waypoints and ends at the last one
        wait_for(conn, "NAMED_VALUE_FLOAT", lambda m: m.name == "TRK_ERR" and m.value < TRACK_BOUND_M, timeout=60)
        end = WAYPOINTS[-1]
        pos = wait_for(conn, "LOCAL_POSITION_NED",
                       lambda m: math.hypot(m.x - end[0], m.y - end[1]) < ARRIVAL_BOUND_M, timeout=120)
        assert math.hypot(pos.x - here.x, pos.y - here.y) > 3.0  # it went somewhere

        # a GUIDED target streamed as a companion computer does (the same one at up to 20 Hz):
        # flown as one target sent once, reached
        conn.set_mode("GUIDED")
        wait_for(conn, "HEARTBEAT", lambda m: m.custom_mode == 15)
        goal = (end[0] + 1.5, end[1])
        deadline, reached = time.monotonic() + 60, None
        while reached is None and time.monotonic() < deadline:
            conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                        *goal, 0, 0, 0, 0, 0, 0, 0, 0, 0)
            reached = conn.recv_match(type="STATUSTEXT", condition="STATUSTEXT.text=='Reached guided target'",
                                      blocking=True, timeout=0.05)  # paces the stream at 20 Hz
        assert reached is not None
        wait_for(conn, "LOCAL_POSITION_NED", lambda m: math.hypot(m.x - goal[0], m.y - goal[1]) < ARRIVAL_BOUND_M,
                 timeout=60)
        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_ACCEPTED
        wait_for(conn, "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        ap.stop()
        plant.stop()
    info = json.loads((tmp_path / "ap" / "autopilot.json").read_text())["gcs"]
    assert info["parameter_writes"] == 1 and info["parameter_writes_refused"] == 1
    assert info["missions"]["MAV_MISSION_ACCEPTED"] == 1
    assert info["commands"]["MAV_RESULT_UNSUPPORTED"] == 2
    assert (tmp_path / "gcs.tlog").stat().st_size > 1000
    log = mavutil.mavlink_connection(str(tmp_path / "gcs.tlog"))
    kinds = {m.get_type() for m in iter(lambda: log.recv_match(), None)}
    assert {"HEARTBEAT", "PARAM_VALUE", "MISSION_ITEM_INT", "COMMAND_LONG", "GLOBAL_POSITION_INT"} <= kinds


def test_failsafe_is_said_to_the_ground_station_and_cleared(tmp_path):
    with Procs() as procs:
        gcs_port, ap, plant, plant_port = start_boat(procs, tmp_path, clock="realtime", duration=60)
        conn, _ = connect(gcs_port)
        wait_for(conn, "NAMED_VALUE_FLOAT", lambda m: m.name == "SETPOINTS" and m.value > 0)  # the loop runs
        plant.stop()
        wait_for(conn, "STATUSTEXT", lambda m: m.text.startswith("FAILSAFE"))
        hb = wait_for(conn, "HEARTBEAT")
        assert hb.system_status == mavlink.MAV_STATE_CRITICAL
        sys_status = wait_for(conn, "SYS_STATUS")
        position = mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_GPS
        assert sys_status.onboard_control_sensors_health & position == 0
        ap_port = ap.wait_for("READY").split()[1]
        again = procs.start("plant_sim.process", "--scenario", SCENARIO, "--clock", "realtime", "--duration", "60",
                            "--port", str(plant_port), "--autopilot-port", ap_port,
                            "--out", str(tmp_path / "plant2"), cwd=ROOT)
        again.wait_for("READY")
        wait_for(conn, "STATUSTEXT", lambda m: m.text.startswith("Failsafe cleared"))
        assert wait_for(conn, "HEARTBEAT").system_status == mavlink.MAV_STATE_ACTIVE
