"""The launcher: run a scenario across a real MAVLink UDP link, plant and autopilot as
separate processes on 127.0.0.1 with free ports, and gather what they recorded.

Every process it starts is stopped by it, by process id, on success, on failure and on
Ctrl-C (`Children`).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from bridge.link import free_udp_ports
from bridge.record import load
from bridge.results import RunResult
from bridge.scenario import Scenario

START_TIMEOUT_S = 20.0


class LaunchError(RuntimeError):
    pass


class Children:
    """Processes started by the launcher; `stop_all` ends each by its pid (TERM, then KILL)."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], **kw) -> subprocess.Popen:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, text=True, env=env, **kw)
        self.procs.append(p)
        return p

    def stop(self, p: subprocess.Popen, timeout: float = 5.0) -> None:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait()

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            self.stop(p)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop_all()


def wait_ready(p: subprocess.Popen, name: str) -> int:
    """Read the child's stdout up to its `READY <port>` line."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            raise LaunchError(f"{name} exited before it was ready (status {p.wait()})")
        if line.startswith("READY"):
            return int(line.split()[1])
    raise LaunchError(f"{name} not ready after {START_TIMEOUT_S:g} s")


def process_args(sc: Scenario) -> list[str]:
    return ["--scenario", sc.file, "--duration", repr(sc.duration)]


def run(sc: Scenario, controller: str, clock: str, out: Path,
        progress: Callable[[float], None] | None = None, cpus: tuple[int, int] | None = None) -> RunResult:
    """Run `sc` with plant and autopilot as processes; `cpus` pins (plant, autopilot) to CPUs."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rec = out / "records"
    plant_port, autopilot_port = free_udp_ports(2)
    with Children() as kids:
        ap = kids.start(["autopilot.process", *process_args(sc), "--controller", controller, "--clock", clock,
                         "--port", str(autopilot_port), "--plant-port", str(plant_port), "--out", str(rec),
                         *(("--cpu", str(cpus[1])) if cpus else ())])
        wait_ready(ap, "msv-autopilot")
        t0 = time.perf_counter()
        plant = kids.start(["plant_sim.process", *process_args(sc), "--clock", clock, "--port", str(plant_port),
                            "--autopilot-port", str(autopilot_port), "--out", str(rec),
                            "--tlog", str(out / "hil.tlog"), *(("--cpu", str(cpus[0])) if cpus else ())])
        wait_ready(plant, "msv-plant")
        for line in plant.stdout:
            if line.startswith("PROGRESS") and progress is not None:
                k, n = map(int, line.split()[1:])
                progress(k / n)
        status = plant.wait()
        wall = time.perf_counter() - t0
        kids.stop(ap)
        if status != 0:
            raise LaunchError(f"msv-plant failed with status {status}")
        if ap.returncode not in (0, -signal.SIGTERM):
            raise LaunchError(f"msv-autopilot failed with status {ap.returncode}")
    plant_info = json.loads((rec / "plant.json").read_text())
    ap_info = json.loads((rec / "autopilot.json").read_text())
    latency = np.load(rec / "latency_ns.npy") / 1e3
    counts = {"plant": plant_info["plant"], "autopilot": ap_info["autopilot"],
              "link_plant_end": plant_info["link"], "link_autopilot_end": ap_info["link"],
              "watchdog_trips": plant_info["watchdog_trips"], "failsafe_entries": ap_info["failsafe_entries"],
              "overruns": plant_info["overruns"], "resends": plant_info["resends"],
              "peak_rss_kib": {"plant": plant_info["peak_rss_kib"], "autopilot": ap_info["peak_rss_kib"]},
              "launch_wall_time_s": wall}
    return RunResult(sc, controller, "mavlink", clock, load(rec / "plant.npz"), load(rec / "plant_setpoints.npz"),
                     load(rec / "autopilot.npz"), counts, wall_time_s=plant_info["loop_seconds"], latency_us=latency)
