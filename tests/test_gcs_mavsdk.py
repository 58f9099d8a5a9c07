"""MAVSDK-Python, a ground-station library nobody here wrote, against two rigs side by side.

`msv-hil run --instance 0` and `--instance 1` (real time, each its own plant and autopilot
processes on loopback) are one MAVSDK session's two vehicles, system ids 1 and 2. On
vehicle 2 the client does what a MAVSDK script does: waits for health_all_ok and
is_armable, reads and writes int and float parameters, uploads a raw mission (item 0
home, as for ArduPilot; and the high-level Mission plugin's first waypoint, which lands on
item 0, said not flown), starts it and follows its progress to the end, goes to a point,
returns to launch (to a rally point: the nearest, as ArduPilot Rover's RTL), disarms and
arms. Vehicle 1 must feel none of it: its
parameters, armed state and mode stay as they were.

The `mavsdk` 4.x wheel is the native binding (mavsdk/lib/libcmavsdk.so, loaded with ctypes):
there is no mavsdk_server binary to fetch at run time.
"""
from __future__ import annotations

import asyncio
import math
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem as PlanItem, MissionPlan
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError, ParamResult
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from autopilot.gcs_service import DEFAULT_ORIGIN
from autopilot.geodesy import to_global
from bridge.launch import instance_ids
from bridge.link.transport import free_udp_ports
from tests.gcs_helpers import ROOT, mavutil
from tests.procs import Procs

mavlink = mavutil.mavlink
SPEED = 0.5  # m/s, WP_SPEED for the mission (default 0.2: a slower test)
AHEAD = (1.0, 2.0, 3.0, 4.0)  # m ahead of the boat: the mission's two waypoints, the go-to point, a rally point
NEAR_M = 0.7  # WP_RADIUS 0.5 plus what the boat carries past it


def _item(seq: int, x: float, y: float, current: int = 0) -> MissionItem:
    lat, lon = to_global(x, y, DEFAULT_ORIGIN)
    return MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, current, 1,
                       0.0, 0.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7), 0.0,
                       mavlink.MAV_MISSION_TYPE_MISSION)


async def _first(stream, condition=lambda x: x):
    """The first value of an async stream for which `condition` holds (an event, not a poll)."""
    async for value in stream:
        if condition(value):
            return value


async def _near(telemetry: TelemetryAsync, x: float, y: float) -> None:
    await _first(telemetry.subscribe_position_velocity_ned(),
                 lambda pv: math.hypot(pv.position.north_m - x, pv.position.east_m - y) < NEAR_M)


async def _systems(sdk: Mavsdk, ids: set[int]) -> dict:
    """The systems of these ids, once each has been heard (MAVSDK also calls a new subscription back)."""
    async for _ in sdk.on_new_system():
        found = {await system.get_system_id(): system for system in await sdk.get_systems()}
        if ids <= set(found):
            return found


async def _fly(ports: tuple[int, int]) -> dict:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        for port in ports:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        systems = await _systems(sdk, {1, 2})
        one, two = systems[1], systems[2]
        tel1, tel2 = TelemetryAsync(one), TelemetryAsync(two)
        par1, par2 = ParamAsync(one), ParamAsync(two)
        action, mission = ActionAsync(two), MissionRawAsync(two)

        health = await _first(tel2.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
        assert health.is_gyrometer_calibration_ok and health.is_global_position_ok and await tel2.health_all_ok()

        # parameters of ArduPilot's types: FENCE_ACTION an INT8, WP_SPEED a REAL32
        assert await par2.get_param_int("FENCE_ACTION") == 1
        await par2.set_param_int("FENCE_ACTION", 2)
        assert await par2.get_param_int("FENCE_ACTION") == 2
        assert await par2.get_param_int("BATT_CAPACITY") == 5000
        try:
            await par2.get_param_float("FENCE_ACTION")
            raise AssertionError("an integer parameter read as a float")
        except ParamError as exc:
            assert exc.result == ParamResult.WRONG_TYPE
        await par2.set_param_float("WP_SPEED", SPEED)
        assert abs(await par2.get_param_float("WP_SPEED") - SPEED) < 1e-6

        # a raw mission, item 0 home, then points ahead of the boat (armed in AUTO, it has been
        # driving the scenario's circle since its start); its progress to the last item
        here, heading = await tel2.position_velocity_ned(), math.radians((await tel2.heading()).heading_deg)
        x, y = here.position.north_m, here.position.east_m
        points = [(x + d * math.cos(heading), y + d * math.sin(heading)) for d in AHEAD]
        # MAVSDK's high-level Mission plugin sends its first waypoint as item 0, which ArduPilot
        # takes as home: the boat says so, and the download shows home there
        lat, lon = to_global(*points[0], DEFAULT_ORIGIN)
        warned = asyncio.ensure_future(_first(tel2.subscribe_status_text(), lambda t: "Item 0 is home" in t.text))
        await MissionAsync(two).upload_mission(MissionPlan([PlanItem(latitude_deg=lat, longitude_deg=lon,
                                                                     relative_altitude_m=0.0, is_fly_through=True)]))
        assert "not flown" in (await warned).text
        home = (await mission.download_mission())[0]
        assert (home.x, home.y) == (_item(0, 0.0, 0.0).x, _item(0, 0.0, 0.0).y) != (round(lat * 1e7), round(lon * 1e7))

        items = [_item(0, 0.0, 0.0, current=1)] + [_item(k, *p) for k, p in enumerate(points[:2], 1)]
        await mission.upload_mission(items)
        downloaded = await mission.download_mission()
        assert [(i.seq, i.command, i.x, i.y) for i in downloaded] == [(i.seq, i.command, i.x, i.y) for i in items]
        await mission.start_mission()
        progress = await _first(mission.subscribe_mission_progress(), lambda p: p.total and p.current == p.total)
        assert progress.total == len(items)
        await _near(tel2, *points[1])

        # go to a point (GUIDED, DO_REPOSITION); return to launch: RTL goes to the nearest of home
        # and the rally points (ArduPilot Rover's), here a rally point ahead, and HOLDs there
        lat, lon = to_global(*points[2], DEFAULT_ORIGIN)
        await action.goto_location(lat, lon, 0.0, math.nan)
        await _near(tel2, *points[2])
        rally = _item(0, *points[3])
        rally.command, rally.mission_type = mavlink.MAV_CMD_NAV_RALLY_POINT, mavlink.MAV_MISSION_TYPE_RALLY
        await mission.upload_rally_points([rally])
        await action.return_to_launch()  # (RTL may be over before a HEARTBEAT shows it: HOLD says it arrived)
        await _first(tel2.subscribe_flight_mode(), lambda mode: mode == FlightMode.HOLD)
        await _near(tel2, *points[3])

        # disarm and arm again
        await action.disarm()
        await _first(tel2.subscribe_armed(), lambda armed: not armed)
        await action.arm()
        await _first(tel2.subscribe_armed())

        # vehicle 1 felt none of it
        return {"fence_action": await par1.get_param_int("FENCE_ACTION"),
                "wp_speed": await par1.get_param_float("WP_SPEED"),
                "armed": await _first(tel1.subscribe_armed(), lambda _: True),
                "mode": await _first(tel1.subscribe_flight_mode(), lambda _: True)}


def test_mavsdk_flies_one_of_two_rigs_and_the_other_feels_nothing(tmp_path):
    ports = tuple(free_udp_ports(2))
    with Procs() as procs:
        rigs = [procs.start("bridge.cli", "run", "paper", "--out", str(tmp_path / f"rig{instance}"),
                            "--clock", "realtime", "--duration", "120", "--settle-time", "1", "--no-telemetry",
                            "--instance", str(instance), "--gcs", f"127.0.0.1:{port}", cwd=ROOT)
                for instance, port in enumerate(ports)]
        for instance, (rig, port) in enumerate(zip(rigs, ports)):
            line = rig.wait_for(f"msv-hil: instance {instance}:")
            assert f"system id {instance_ids(instance)[0]}," in line and f"127.0.0.1:{port}" in line
        t0 = time.monotonic()
        one = asyncio.run(asyncio.wait_for(_fly(ports), 100))
        print(f"MAVSDK session: {time.monotonic() - t0:.1f} s")
    assert one == {"fence_action": 1, "wp_speed": 0.20000000298023224, "armed": True, "mode": FlightMode.MISSION}


def test_instances_follow_ardupilot_sitl():
    """sim_vehicle.py -I N --auto-sysid: system id 1 + N, MAVLink out on 14550 + 10 N."""
    assert [instance_ids(n) for n in (0, 1, 2)] == [(1, 14550), (2, 14560), (3, 14570)]
