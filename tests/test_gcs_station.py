"""The boat's ground-station service across processes: a parameter file loaded at start (the
battery failsafe it sets up fires and the boat holds), PREFLIGHT_STORAGE writing it back;
replies reaching only the station that asked; a 50 Hz stream kept at 50 Hz."""
from __future__ import annotations

import statistics
import time

import numpy as np

from tests.gcs_helpers import ROOT, SCENARIO, Station, connect, mavutil, start_boat
from tests.procs import Procs

mavlink = mavutil.mavlink


def test_a_parameter_file_sets_up_the_battery_failsafe_and_storage_writes_it_back(tmp_path):
    params = tmp_path / "boat.parm"
    params.write_text("# a tiny battery\nBATT_CAPACITY    1\nBATT_LOW_MAH     0.5\nBATT_FS_LOW_ACT  2\n")
    with Procs() as procs:
        gcs_port, ap, _, plant_port = start_boat(procs, tmp_path, "--params", str(params), plant=False)
        conn, _ = connect(gcs_port)
        gcs = Station(conn)
        gcs.wait("HEARTBEAT")  # the station hears the boat: now the plant (and the drain) may start
        ap_port = ap.wait_for("READY").split()[1]
        plant = procs.start("plant_sim.process", "--scenario", SCENARIO, "--clock", "lockstep", "--duration", "5000",
                            "--port", str(plant_port), "--autopilot-port", ap_port, "--out", str(tmp_path / "plant"),
                            cwd=ROOT)
        text = gcs.wait("STATUSTEXT", lambda m: m.text.startswith("Battery failsafe"), timeout=60).text
        assert text.endswith("HOLD")
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 4)
        gcs.mark()
        battery = gcs.wait("BATTERY_STATUS")
        assert battery.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_LOW and battery.current_consumed >= 1
        assert battery.battery_remaining < 50
        gcs.mark()
        gcs.mav.param_set_send(1, 1, b"WP_SPEED", 0.3, mavlink.MAV_PARAM_TYPE_REAL32)
        gcs.wait("PARAM_VALUE", lambda m: m.param_id == "WP_SPEED")
        assert gcs.command(mavlink.MAV_CMD_PREFLIGHT_STORAGE, 1).result == mavlink.MAV_RESULT_ACCEPTED
        ap.stop()
        plant.stop()
    saved = dict(line.split() for line in params.read_text().splitlines() if not line.startswith("#"))
    assert float(saved["WP_SPEED"]) == 0.3 and float(saved["BATT_CAPACITY"]) == 1.0


def test_replies_reach_only_the_asking_station_and_a_50_hz_stream_is_kept(tmp_path):
    with Procs() as procs:
        gcs_port, ap, _, _ = start_boat(procs, tmp_path, plant=False, clock="realtime", duration=60)
        boat_port = int(ap.wait_for("READY").split()[-1])
        a, _ = connect(gcs_port)  # the configured endpoint
        b = mavutil.mavlink_connection(f"udpout:127.0.0.1:{boat_port}", source_system=254, source_component=190)
        b.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        station_a, station_b = Station(a), Station(b)
        assert station_b.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                 mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == mavlink.MAV_RESULT_ACCEPTED
        station_b.wait("AUTOPILOT_VERSION")
        station_a.mark()
        station_a.wait("HEARTBEAT")  # sent after B's answer: had it gone to every station, A had it first
        assert not any(m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION") for m in station_a.log)

        assert station_a.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                                 20_000).result == mavlink.MAV_RESULT_ACCEPTED
        arrivals = []
        while len(arrivals) < 201:  # 4 s at 50 Hz
            m = a.recv_match(type="ATTITUDE", blocking=True, timeout=5)
            assert m is not None
            arrivals.append(time.monotonic())
        # the interval the boat keeps: the median gap (a stall of the machine, which load makes,
        # stretches a gap or bunches a few, and moves the median little; the mean rate read
        # 45.8 Hz at a load average of 8-15)
        gap_ms = 1e3 * statistics.median(np.diff(arrivals))
        print(f"ATTITUDE asked every 20 ms, median gap {gap_ms:.1f} ms, mean rate "
              f"{(len(arrivals) - 1) / (arrivals[-1] - arrivals[0]):.1f} Hz")
        assert 17.0 <= gap_ms <= 23.0, gap_ms
        ap.stop()
