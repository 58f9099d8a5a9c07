"""The operator's modes measured: square missions from eight start headings, guided targets
streamed at 2, 20 and 50 Hz against one sent once, HOLD entered at speed and LOITER, on a
scenario's plant (``paper``, ``cs2-hil``).

A ``Rig`` is the plant and autopilot nodes joined by a MemoryLink (the frames UDP would
carry; the autopilot sees the boat only through them, estimated on cs2-hil) plus the
autopilot's ground station, fed real MAVLink frames: lockstep, in process.
``square_across`` flies the same square as msv-autopilot and msv-plant processes on their
UDP link (as ``msv-hil run`` starts them), on the wall clock or in lockstep, from a
pymavlink ground station; in lockstep its figures equal ``square``'s bit for bit (both come
from the run's records through ``square_figures``).

``python -m bridge.missions [--out DIR] [--scenarios ...] [--controller NAME]`` runs every
case in process and writes ``metrics.json`` (``metrics-NAME.json`` for another controller
than ``paper``; per run: the mode's figures and the per-mode metrics of ``bridge.results``)
and ``missions.png`` (path flown against the legs); ``--across realtime|lockstep`` flies
the eight squares across processes instead and writes ``across-CLOCK[-NAME].json``.
docs/ground-station.md has the numbers (``docs/figures/missions/``).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from autopilot.ground_station import GroundStation
from autopilot.guidance import Target, _Line
from autopilot.node import AutopilotNode
from autopilot.vehicle import COMPLETE, GUIDED, HOLD, LOITER
from bridge.link.transport import MemoryLink
from bridge.link.wire import Codec, mavlink
from bridge.results import RunResult, mode_metrics
from bridge.scenario import Scenario, load
from plant_sim.node import PlantNode

ORIGIN = (63.4515, 10.3835)
SQUARE_LEG_M = 3.0
HEADINGS_DEG = tuple(range(0, 360, 45))
CAPTURE_M = 0.1  # the first leg is captured when the boat is this close to the path on it
REACHED_M = 0.2  # a guided target is reached within this
STREAM_HZ = (2.0, 20.0, 50.0)


class Rig:
    """Plant, autopilot and its ground station in one process, stepped sample by sample."""

    def __init__(self, scenario: Scenario, heading: float = 0.0, variant: str = "paper", mode: int = HOLD):
        self.scenario = dataclasses.replace(scenario, initial_state=(0.0, 0.0, heading, 0.0, 0.0, 0.0))
        self.plant = PlantNode(self.scenario)
        self.node = AutopilotNode(self.scenario, variant, lockstep=False, mode=mode)
        self.vehicle = self.node.vehicle
        self.ground = GroundStation(self.node, ORIGIN, {})
        self.gcs = Codec(255, 190)
        self.plant_end, self.ap_end = MemoryLink.pair()

    @property
    def t(self) -> float:
        return self.plant.plant.t

    @property
    def position(self) -> tuple[float, float]:
        return tuple(self.plant.plant.state[:2])

    def step(self) -> None:
        self.plant_end.send(self.plant.telemetry())
        replies = self.node.handle(self.ap_end.recv())
        if replies:
            self.ap_end.send(b"".join(replies))
        while (d := self.plant_end.recv()) is not None:
            self.plant.handle(d)
        self.plant.advance()

    def run(self, until, t_max: float, every=None) -> bool:
        """Step until ``until()`` holds (True) or ``t_max`` s of simulated time pass (False);
        ``every()`` after each step."""
        end = self.t + t_max
        while self.t < end:
            self.step()
            if every is not None:
                every()
            if until():
                return True
        return False

    def ready(self) -> None:
        """Until the autopilot steers (the estimate is up on a sensing scenario)."""
        assert self.run(lambda: self.vehicle.state is not None and self.node.estimate_ok, 10.0)

    def send(self, msg) -> list:
        frames = self.ground.handle(self.gcs.pack(msg))
        return [m for f in frames for m in self.gcs.decode(f)]

    def position_target(self, x: float, y: float) -> None:
        self.send(self.gcs.mav.set_position_target_local_ned_encode(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, x, y, 0, 0, 0, 0, 0, 0, 0, 0, 0))

    def result(self) -> RunResult:
        return RunResult(self.scenario, self.node.variant, "inprocess", "lockstep", self.plant.states.arrays(),
                         self.plant.setpoints.arrays(), self.node.log.arrays())

    def modes(self) -> dict:
        r = self.result()
        return mode_metrics(r, r.aligned_log())


def _legs_distance(points, x: float, y: float) -> float:
    return min(_Line(a, b).distance(x, y) for a, b in zip(points, points[1:]))


def square_figures(states: dict, log: dict, corners, variant_speed: float | None = None) -> tuple[dict, np.ndarray]:
    """A square mission's figures from a run's records: the plant's truth (``states``) and the
    autopilot's log (``log``), the mission set and started before its first sample. A Vehicle
    replays the samples the autopilot observed (its estimate), so it flies the same path and
    virtual target sample by sample and finds the same end of the mission; the cross-track
    error is the truth's distance to that path from the first leg's capture (the target past
    the start turn and the boat within CAPTURE_M of the path) to the last waypoint."""
    from autopilot.params import VehicleParams
    from autopilot.vehicle import Vehicle
    v = Vehicle(lambda t: (0.0,) * 6, VehicleParams(), armed=True, mode=HOLD)
    v.set_mission(list(enumerate(corners, 1)), speed=variant_speed)
    assert v.start_mission(1)  # engaged at the first sample, as the autopilot's vehicle
    est = np.column_stack([log[k] for k in ("x_hat", "y_hat", "psi_hat", "u_hat", "v_hat", "r_hat")])
    truth = {round(t * 1e6): (x, y) for t, x, y in zip(states["t"], states["x"], states["y"])}
    track, cross, legs_err, captured = [], [], [], []
    closest = [math.inf] * len(corners)
    target = path = start = t0 = t_end = on_leg = None
    for t, sample in zip(log["t"], est):
        v.observe(float(t), tuple(sample))
        if target is None:
            target, t0 = v.reference, float(t)
            path, start = target.path, tuple(v.state[:2])
            on_leg = path.starts[next(i for i, seg in enumerate(path.segments) if isinstance(seg, _Line))]
        x, y = truth[round(t * 1e6)]  # the boat where the sample was taken
        track.append((x, y))
        for i, c in enumerate(corners):
            closest[i] = min(closest[i], math.hypot(x - c[0], y - c[1]))
        d = path.distance(x, y)
        if not captured and target.s >= on_leg and d < CAPTURE_M:
            captured.append(float(t))
        if captured:
            cross.append(d)
            legs_err.append(_legs_distance((start, *corners), x, y))
        if v.mission_state == COMPLETE:
            t_end = float(t)
            break
    t_mission = (t_end if t_end is not None else float(log["t"][-1])) - t0
    drawn = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip((start, *corners), corners))
    cross_a = np.array(cross) if cross else np.array([math.nan])
    return {
        "complete": t_end is not None, "mission_time_s": t_mission,
        "legs_length_m": drawn, "path_length_m": path.length, "speed_m_s": v.speed,
        "time_over_legs_time": t_mission / (drawn / v.speed),
        "time_over_path_time": t_mission / (path.length / v.speed),
        "capture_time_s": captured[0] - t0 if captured else None,
        "rms_cross_track_m": float(np.sqrt(np.mean(cross_a ** 2))), "max_cross_track_m": float(np.max(cross_a)),
        "max_distance_to_legs_m": float(np.max(legs_err)) if legs_err else None,
        "corner_closest_m": closest, "wp_radius_m": v.settings.wp_radius,
        "corners_within_radius": all(c <= v.settings.wp_radius for c in closest),
    }, np.array(track)


def _corners(leg: float) -> list[tuple[float, float]]:
    return [(leg, 0.0), (leg, leg), (0.0, leg), (0.0, 0.0)]


def square(scenario: Scenario, heading_deg: float, leg: float = SQUARE_LEG_M,
           variant: str = "paper") -> tuple[dict, np.ndarray, tuple]:
    """A square mission of ``leg`` m legs from the boat at rest at the origin facing
    ``heading_deg``, set and started before the first sample (as ``square_across`` starts it):
    its figures (``square_figures``), the track flown (x, y) and the mission's legs."""
    rig = Rig(scenario, math.radians(heading_deg), variant)
    v = rig.vehicle
    corners = _corners(leg)
    v.set_mission(list(enumerate(corners, 1)))
    assert v.start_mission(1)
    done = rig.run(lambda: v.mission_state == COMPLETE, 400.0 + 10.0)
    fig, track = square_figures(rig.plant.states.arrays(), rig.node.log.arrays(), corners)
    fig = {"heading_deg": heading_deg, **fig, "modes": rig.modes()}
    assert done == fig["complete"]
    return fig, track, ((0.0, 0.0), *corners)


def guided(scenario: Scenario, rate_hz: float | None, goal=(3.0, 2.0), t_max: float = 120.0,
           variant: str = "paper") -> dict:
    """GUIDED from rest to ``goal``: the target sent once (``rate_hz`` None) or streamed at
    ``rate_hz``; the time until the boat is within REACHED_M of it."""
    rig = Rig(scenario, 0.0, variant, mode=GUIDED)
    rig.ready()
    t0 = rig.t
    rig.position_target(*goal)
    next_send = [t0 + (1.0 / rate_hz if rate_hz else math.inf)]

    def stream():
        if rig.t >= next_send[0]:
            rig.position_target(*goal)
            next_send[0] += 1.0 / rate_hz

    def near():
        x, y = rig.position
        return math.hypot(x - goal[0], y - goal[1]) < REACHED_M

    reached = rig.run(near, t_max, stream)
    return {"rate_hz": rate_hz, "reached": reached, "time_s": rig.t - t0 if reached else None,
            "modes": rig.modes()}


def hold_at_speed(scenario: Scenario, speed: float = 0.3, hold_s: float = 60.0, variant: str = "paper") -> dict:
    """Along a long straight mission at ``speed``, HOLD after 40 s: how far the boat runs on,
    how far past the hold point it goes, and how close it stays once the target has stopped."""
    rig = Rig(scenario, 0.0, variant)
    rig.ready()
    v = rig.vehicle
    v.set_mission([(1, (50.0, 0.0))], speed=speed)
    v.start_mission(1)
    rig.run(lambda: False, 40.0)
    x0, y0 = rig.position
    u0 = rig.plant.plant.state[3]
    v.set_mode(HOLD)
    target: Target = v.reference
    hold = target.path.end
    past: list[float] = []
    held: list[float] = []

    def watch():
        x, y = rig.position
        past.append(x - hold[0])  # the course is North
        if target.done:
            held.append(math.hypot(x - hold[0], y - hold[1]))

    rig.run(lambda: False, hold_s, watch)
    return {"entry_speed_m_s": u0, "hold_point_run_on_m": math.hypot(hold[0] - x0, hold[1] - y0),
            "max_past_hold_point_m": max(0.0, max(past)), "rms_from_hold_point_m": float(np.sqrt(np.mean(
                np.square(held)))), "max_from_hold_point_stopped_m": float(max(held)), "modes": rig.modes()}


def loiter(scenario: Scenario, duration: float = 120.0, variant: str = "paper") -> tuple[dict, np.ndarray]:
    """LOITER entered at rest: the share of time within LOIT_RADIUS of the loiter point."""
    rig = Rig(scenario, 0.0, variant)
    rig.ready()
    v = rig.vehicle
    v.set_mode(LOITER)
    centre, radius = v.loiter_point, v.settings.loit_radius
    dist: list[float] = []
    track: list = []

    def watch():
        track.append(rig.position)
        dist.append(math.hypot(rig.position[0] - centre[0], rig.position[1] - centre[1]))

    rig.run(lambda: False, duration, watch)
    d = np.array(dist)
    return {"loit_radius_m": radius, "share_within": float(np.mean(d <= radius)), "max_distance_m": float(d.max()),
            "circle_radius_m": 0.5 * radius, "rms_off_circle_m": float(np.sqrt(np.mean((d - 0.5 * radius) ** 2))),
            "modes": rig.modes()}, np.array(track)


# -- across processes: msv-autopilot and msv-plant as `msv-hil run` starts them -------------------
ACROSS_TIMEOUT_S = 240.0  # wall seconds a mission across processes may take


def _start(module: str, args: list[str], cwd: Path):
    """A child process (python -m module args) once it says READY; its stdout read on."""
    import subprocess
    import sys
    import threading
    p = subprocess.Popen([sys.executable, "-m", module, *args], cwd=cwd, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    ready = threading.Event()

    def pump():
        for line in p.stdout:
            if line.startswith("READY"):
                ready.set()
        ready.set()

    threading.Thread(target=pump, daemon=True).start()
    if not ready.wait(60.0) or p.poll() is not None:
        p.kill()
        raise RuntimeError(f"{module} did not start")
    return p


def square_across(scenario: str, heading_deg: float, clock: str, work: Path, variant: str = "paper",
                  leg: float = SQUARE_LEG_M) -> dict:
    """The square mission of ``square`` flown by msv-autopilot and msv-plant as two processes
    on their UDP link (``clock`` "realtime": on the wall clock, or "lockstep"), uploaded and
    started by a pymavlink ground station (MISSION_COUNT / MISSION_ITEM_INT in LOCAL_NED with
    item 0 home, MAV_CMD_MISSION_START), from rest at the origin facing ``heading_deg``. The
    figures are those of ``square``, from the processes' records: the plant's truth and the
    autopilot's log, replayed through a Vehicle (the same path and virtual target, sample by
    sample, as the autopilot's own) for the path, the capture and the end of the mission."""
    import os
    import re
    import signal
    import time
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    from bridge.link.transport import free_udp_ports
    from bridge.record import load as load_records
    sc = load(scenario)
    work.mkdir(parents=True, exist_ok=True)
    text = Path(sc.file).read_text()
    text, n = re.subn(r"(?m)^initial_state\s*=.*$", f"initial_state = [0.0, 0.0, {math.radians(heading_deg)!r}, "
                      "0.0, 0.0, 0.0]", text)
    assert n == 1, "the scenario file has no initial_state line"
    toml = work / "scenario.toml"
    toml.write_text(text)
    gcs_port, ap_port, plant_port = free_udp_ports(3)
    common = ["--scenario", str(toml), "--clock", clock, "--duration", "600"]
    root = Path(__file__).resolve().parents[1]
    ap = _start("autopilot.process", [*common, "--controller", variant, "--port", str(ap_port), "--plant-port",
                                      str(plant_port), "--out", str(work / "ap"), "--gcs", f"127.0.0.1:{gcs_port}",
                                      "--mode", "HOLD"], root)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    plant = None
    try:
        mav = mavutil.mavlink
        assert conn.wait_heartbeat(timeout=20) is not None
        deadline = time.monotonic() + ACROSS_TIMEOUT_S

        def wait(kind, cond=lambda m: True):
            while time.monotonic() < deadline:
                m = conn.recv_match(type=kind, blocking=True, timeout=1.0)
                if m is not None and cond(m):
                    return m
            raise TimeoutError(f"no {kind}")

        # uploaded and started before the plant runs: the autopilot flies it from its first
        # sample with a position (on a sensing scenario, the first with a good estimate), as
        # ``square`` starts it in process
        corners = _corners(leg)
        items = [(0.0, 0.0), *corners]
        conn.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
        for _ in items:
            req = wait("MISSION_REQUEST_INT")
            x, y = items[req.seq]
            conn.mav.mission_item_int_send(1, 1, req.seq, mav.MAV_FRAME_LOCAL_NED, mav.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                           0, 0, 0, 0, int(round(x * 1e4)), int(round(y * 1e4)), 0.0,
                                           mav.MAV_MISSION_TYPE_MISSION)
        assert wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_MISSION_START, 0, 1, 0, 0, 0, 0, 0, 0)
        assert wait("COMMAND_ACK", lambda m: m.command == mav.MAV_CMD_MISSION_START).result == mav.MAV_RESULT_ACCEPTED
        plant = _start("plant_sim.process", [*common, "--port", str(plant_port), "--autopilot-port", str(ap_port),
                                             "--out", str(work / "plant")], root)
        wait("MISSION_ITEM_REACHED", lambda m: m.seq == len(corners))
    finally:
        for p in (plant, ap):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in (plant, ap):
            if p is not None:
                p.wait(60)
        conn.close()
    fig, _ = square_figures(load_records(work / "plant" / "plant.npz"), load_records(work / "ap" / "autopilot.npz"),
                            corners)
    return {"heading_deg": heading_deg, "clock": clock, "variant": variant, **fig}

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/missions"))
    ap.add_argument("--scenarios", nargs="+", default=["paper", "cs2-hil"])
    ap.add_argument("--controller", default="paper", help="the variant flown (default: paper, on every scenario)")
    ap.add_argument("--across", choices=("realtime", "lockstep"),
                    help="instead: fly the 8 squares as msv-autopilot + msv-plant processes on this clock, from a "
                         "pymavlink ground station, and write DIR/across-CLOCK[-CONTROLLER].json")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.across:
        return _across(args)
    report: dict = {}
    tracks: dict = {}
    for name in args.scenarios:
        sc = load(name)
        runs = []
        for h in HEADINGS_DEG:
            fig, track, legs = square(sc, h, variant=args.controller)
            runs.append(fig)
            tracks[(name, h)] = (track, legs)
            print(name, h, {k: fig[k] for k in ("rms_cross_track_m", "max_cross_track_m", "time_over_legs_time",
                                                "corners_within_radius")}, flush=True)
        c = args.controller
        once = guided(sc, None, variant=c)
        streams = [guided(sc, hz, variant=c) for hz in STREAM_HZ]
        hold = hold_at_speed(sc, variant=c)
        loit, _ = loiter(sc, variant=c)
        summary = {**_summary(runs), "streamed_over_once_time": [
            s["time_s"] / once["time_s"] if s["reached"] and once["reached"] else None for s in streams]}
        report[name] = {"summary": summary, "square": runs, "guided_once": once, "guided_streamed": streams,
                        "hold": hold, "loiter": loit}
        print(name, summary, "hold", {k: v for k, v in hold.items() if k != "modes"},
              "loiter", {k: v for k, v in loit.items() if k != "modes"}, flush=True)
    tail = "" if args.controller == "paper" else f"-{args.controller}"
    (args.out / f"metrics{tail}.json").write_text(json.dumps({"controller": args.controller, **report}, indent=1)
                                                 + "\n")
    _figure(tracks, args.out / f"missions{tail}.png", args.controller)
    return 0


def _summary(runs: list[dict]) -> dict:
    return {"worst_rms_cross_track_m": max(r["rms_cross_track_m"] for r in runs),
            "worst_max_cross_track_m": max(r["max_cross_track_m"] for r in runs),
            "worst_time_over_legs_time": max(r["time_over_legs_time"] for r in runs),
            "worst_time_over_path_time": max(r["time_over_path_time"] for r in runs),
            "worst_corner_m": max(max(r["corner_closest_m"]) for r in runs),
            "all_complete": all(r["complete"] for r in runs)}


def _across(args) -> int:
    import tempfile
    report = {}
    for name in args.scenarios:
        runs = []
        for h in HEADINGS_DEG:
            with tempfile.TemporaryDirectory() as work:
                runs.append(square_across(name, h, args.across, Path(work), args.controller))
            print(name, h, {k: runs[-1][k] for k in ("rms_cross_track_m", "max_cross_track_m", "time_over_legs_time",
                                                    "corners_within_radius")}, flush=True)
        report[name] = {"summary": _summary(runs), "square": runs}
        print(name, report[name]["summary"], flush=True)
    tail = "" if args.controller == "paper" else f"-{args.controller}"
    (args.out / f"across-{args.across}{tail}.json").write_text(json.dumps(report, indent=1) + "\n")
    return 0


def _figure(tracks: dict, path: Path, controller: str = "paper") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = sorted({n for n, _ in tracks})
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 6), squeeze=False)
    for ax, name in zip(axes[0], names):
        for (n, h), (track, legs) in sorted(tracks.items()):
            if n != name:
                continue
            ax.plot(track[:, 1], track[:, 0], lw=0.8, label=f"start {h} deg")
        lx, ly = zip(*legs)
        ax.plot(ly, lx, "k--", lw=1.2, label="legs")
        ax.set_title(f"{name} ({controller}): square of {SQUARE_LEG_M:g} m legs, 8 start headings")
        ax.set_xlabel("East (m)")
        ax.set_ylabel("North (m)")
        ax.set_aspect("equal")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
