"""Zenoh peers dying mid-run: `kill -9` of msv-bridge or of an msv-log during a real-time
run (bridge, loggers, plant tapping to the bridge, the autopilot's ground-station stream into
it, as `msv-hil run` starts them). The control loop runs on; a restarted logger picks up; the
logs that survive hold every sample the bridge published (by sequence number) up to the fault;
the launcher saves the run. Every wait is for a line a process prints (or a record a logger
has written), never a sleep; no bound is on the wall clock, which load stretches (a restarted
logger's start-up took longer than the rest of the run at a load average of 8-15: it is now
started ahead and held, `tests.warm`, and run at the kill)."""
from __future__ import annotations

import json
import os
import signal
import time
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import psutil
import pytest

from bridge import launch
from bridge.link.transport import free_tcp_ports
from bridge.scenario import load
from bridge.telemetry.logger import read_jsonl
from bridge.telemetry.session import loopback
from tests.procs import Procs
from tests.test_telemetry import start_bridge, start_logger, start_vessel, summary_of

DURATIONS = [6.0, pytest.param(60.0, marks=pytest.mark.soak)]


def progress_at(fraction: float, n: int) -> int:
    """The plant's PROGRESS line nearest below `fraction` of its `n` samples (it prints every n // 100)."""
    step = max(1, n // 100)
    return int(fraction * n) // step * step


def seqs(records: list[dict], key: str) -> list[int]:
    return [r["sample"]["seq"] for r in records if r["key"] == key]


def check_loop_ran_on(plant, rec: Path, n: int, duration: float) -> dict:
    """Every step ran, in real time, every copy to the bridge sent or counted; the plant's numbers."""
    step = max(1, n // 100)
    assert [int(line.split()[1]) for line in plant.output("out") if line.startswith("PROGRESS")] \
        == list(range(0, n, step))
    info = json.loads((rec / "plant.json").read_text())
    ap = json.loads((rec / "autopilot.json").read_text())
    assert len(np.load(rec / "plant.npz")["t"]) == n and ap["autopilot"]["telemetry_received"] == n
    assert (info["watchdog_trips"], ap["failsafe_entries"]) == (0, 0)
    tap = info["tap"]
    assert tap["sent"] + sum(tap["errors"].values()) == n + info["plant"]["setpoints_applied"]
    assert info["loop_seconds"] < duration + 1.0  # it never waited for the bridge
    return {"loop_seconds": info["loop_seconds"], "overruns": info["overruns"], "tap": tap,
            "gcs_send_errors": ap["gcs"]["link"]["send_errors"]}


@contextmanager
def vessel_logged_by(tmp: Path, duration: float, loggers: tuple[str, ...], spares: tuple[str, ...] = ()):
    """A bridge, the named loggers (in tmp/<name>, all subscribed before the vessel starts)
    and a real-time vessel tapping to the bridge, as `msv-hil run` starts them; each of
    `spares` a logger started ahead and held (`tests.warm`: its `go()` runs it)."""
    endpoint = loopback(free_tcp_ports(1)[0])
    with Procs() as procs:
        bridge, tap_port = start_bridge(procs, endpoint, len(loggers))
        logs = {name: start_logger(procs, endpoint, tmp / name, name) for name in loggers}
        held = {name: procs.start("tests.warm", "bridge.telemetry.logger", "--connect", endpoint,
                                  "--out", str(tmp / name), "--name", name, stdin=True) for name in spares}
        for spare in held.values():
            spare.wait_for("WARM")
        bridge.wait_for(f"LOGGERS {len(loggers)}")
        ap, plant = start_vessel(procs, tmp / "rec", tap_port, "realtime", duration, gcs=True)
        yield SimpleNamespace(procs=procs, endpoint=endpoint, bridge=bridge, logs=logs, spares=held, ap=ap,
                              plant=plant)


def written(out: Path, key: str) -> list[int]:
    """The sequence numbers of `key` a logger has written to out/telemetry.jsonl so far."""
    path = out / "telemetry.jsonl"
    return seqs(read_jsonl(path), key) if path.exists() else []


def run_to_the_end(v, duration: float) -> float:
    """Wait for the plant's last sample and its clean exit, stop the autopilot; the time it ended."""
    v.plant.wait_for("DONE", timeout=duration + 30)
    done = time.time()
    assert v.plant.p.wait(30) == 0
    v.ap.stop()
    return done


# -- the bridge killed --------------------------------------------------------------------------
def bridge_killed_run(tmp: Path, duration: float) -> dict:
    n = load("paper").with_duration(duration).samples
    k_kill = progress_at(1 / 3, n)
    with vessel_logged_by(tmp, duration, ("log",)) as v:
        v.plant.wait_for(f"PROGRESS {k_kill} ", timeout=duration + 30)
        t_kill = time.time()
        v.bridge.kill9()
        ran_on_s = run_to_the_end(v, duration) - t_kill
        log = v.logs["log"]
        assert log.stop() == 0  # the logger outlives its bridge and still ends cleanly
        summary = summary_of(log)
    loop = check_loop_ran_on(v.plant, tmp / "rec", n, duration)
    return {"tmp": tmp, "n": n, "k_kill": k_kill, "t_kill": t_kill, "ran_on_s": ran_on_s, "loop": loop,
            "summary": summary, "records": read_jsonl(tmp / "log" / "telemetry.jsonl")}


@pytest.mark.parametrize("duration", DURATIONS)
def test_bridge_killed_the_loop_runs_on_and_the_logger_holds_all_it_published(tmp_path, duration):
    run = bridge_killed_run(tmp_path, duration)
    assert run["ran_on_s"] > 0.5 * duration  # the loop's last two thirds came after the kill
    keys = run["summary"]["keys"]
    states = seqs(run["records"], "msv/1/state")
    assert states == list(range(len(states)))  # from the first sample to the kill, no holes
    for key, k in keys.items():
        if key.startswith("msv/"):
            assert (k["first_seq"], k["gaps"], k["out_of_order"]) == (0, 0, 0), (key, k)
            # the bridge's last counters (1 s before the kill at most) name nothing the log lacks
            assert k.get("missing", 0) <= 0, (key, k)
    assert keys["msv/1/state"]["bridge_published"] > 0 and keys["msv/1/heartbeat"]["samples"] > 0
    last = [r["sample"]["t_wall"] for r in run["records"] if r["key"] == "msv/1/state"][-1]
    assert last > run["t_kill"] - 0.5  # and it has the samples up to the kill


# -- a logger killed and restarted, another kept ---------------------------------------------------
def logger_killed_run(tmp: Path, duration: float) -> dict:
    n = load("paper").with_duration(duration).samples
    with vessel_logged_by(tmp, duration, ("kept", "killed"), spares=("restarted",)) as v:
        v.plant.wait_for(f"PROGRESS {progress_at(1 / 4, n)} ", timeout=duration + 30)
        while not (on_disk := written(tmp / "killed", "msv/1/state")):  # it has written samples (read until so)
            assert v.plant.p.poll() is None, "the run ended before the logger to be killed wrote a sample"
            time.sleep(0.02)  # between two reads of the file, not a wait for an outcome
        v.logs["killed"].kill9()
        flushed = on_disk[-1]  # on disk before the kill: a kill -9 must not lose it
        restarted = v.spares["restarted"]
        restarted.go()  # a new logger, a new zenoh session, after the kill
        restarted.wait_for("READY")
        run_to_the_end(v, duration)
        v.bridge.stop()
        final = summary_of(v.bridge)
        summaries = {}
        for name, log in (("kept", v.logs["kept"]), ("restarted", restarted)):
            log.wait_for("BRIDGE FINAL")
            log.stop()
            summaries[name] = summary_of(log)
    loop = check_loop_ran_on(v.plant, tmp / "rec", n, duration)
    records = {name: read_jsonl(tmp / name / "telemetry.jsonl") for name in ("kept", "killed", "restarted")}
    return {"n": n, "flushed": flushed, "final": final, "summaries": summaries, "records": records, "loop": loop}


def hole(run: dict, key: str) -> list[int]:
    """Sequence numbers of `key` that neither the killed logger nor its restarted successor holds."""
    held = set(seqs(run["records"]["killed"], key)) | set(seqs(run["records"]["restarted"], key))
    return sorted(set(range(run["final"]["published"][key])) - held)


@pytest.mark.parametrize("duration", DURATIONS)
def test_logger_killed_a_restarted_one_picks_up_and_a_kept_one_misses_nothing(tmp_path, duration):
    run = logger_killed_run(tmp_path, duration)
    final, n = run["final"], run["n"]
    assert final["published"]["msv/1/state"] == n and final["dropped"] == 0
    for key, published in final["published"].items():  # the logger alive throughout holds everything
        k = run["summaries"]["kept"]["keys"][key]
        assert (k["samples"], k["first_seq"], k["last_seq"], k["gaps"], k["missing"]) \
            == (published, 0, published - 1, 0, 0), (key, k)
    restarted = seqs(run["records"]["restarted"], "msv/1/state")
    assert restarted and restarted == list(range(restarted[0], n))  # picked up, mid-run, no gaps to the end
    assert run["summaries"]["restarted"]["gaps"] == 0
    killed = seqs(run["records"]["killed"], "msv/1/state")
    assert killed == list(range(len(killed))) and killed[-1] >= run["flushed"]  # what it had written stays
    for key in final["published"]:  # the two hold all but one stretch: after the kill, before the restart
        missing = hole(run, key)
        if missing:
            assert missing == list(range(missing[0], missing[-1] + 1)), (key, missing)
            held = seqs(run["records"]["restarted"], key)
            assert not held or missing[-1] < held[0], (key, missing, held[:3])
    assert hole(run, "msv/1/state")  # there was a stretch with no logger (the check above did check something)


# -- the launcher: a telemetry process dying costs the telemetry, not the run --------------------
@pytest.mark.parametrize("module, said", [("bridge.telemetry.publisher", "msv-bridge ended with status -9"),
                                          ("bridge.telemetry.logger", "msv-log ended with status -9")],
                         ids=["bridge", "logger"])
def test_launcher_saves_the_run_when_its_telemetry_dies(tmp_path, module, said):
    sc = load("paper").with_duration(4.0)
    killed = []

    def progress(fraction: float) -> None:  # at each PROGRESS line of the plant: kill -9 a third of the way
        if fraction >= 1 / 3 and not killed:
            for child in psutil.Process().children():
                if module in child.cmdline() and any(str(tmp_path) in a for a in child.cmdline()):
                    os.kill(child.pid, signal.SIGKILL)
                    killed.append(child.pid)

    result = launch.run(sc, "paper", "realtime", tmp_path, progress, telemetry=True, gcs=())
    assert len(killed) == 1
    assert len(result.states["t"]) == sc.samples and result.counts["watchdog_trips"] == 0
    telemetry = result.counts["telemetry"]
    assert said in telemetry["error"], telemetry
    if module == "bridge.telemetry.publisher":  # the logger lived on: what it holds has no holes
        assert telemetry["keys"]["msv/1/state"]["samples"] > 0 and telemetry["gaps"] == 0
