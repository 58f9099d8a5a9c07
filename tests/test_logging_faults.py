"""Logging never kills control: a full disk or a removed folder ends the log, counted and
said once; the loop runs on; what was written before stays readable. The disks are real:
small tmpfs mounts (the tests run as root), unmounted at teardown."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from bridge.link.transport import free_udp_ports
from bridge.record import load
from bridge.telemetry.logger import TelemetryLog, read_jsonl, read_mcap
from tests.disks import tmpfs
from tests.procs import Procs


@pytest.fixture
def small_disk(tmp_path):
    """A 64 KiB file system of its own (tmpfs)."""
    with tmpfs(tmp_path / "disk", "size=64k") as where:
        yield where


def _messages(tlog) -> int:
    """The frames pymavlink reads from a .tlog, to its end or to a record cut short."""
    log = mavutil.mavlink_connection(str(tlog))
    n = 0
    try:
        while log.recv_match() is not None:
            n += 1
    finally:
        log.close()
    return n


def test_a_full_disk_ends_the_tlog_not_the_loop(tmp_path, small_disk):
    """The plant's .tlog on a 64 KiB disk, its records elsewhere: every sample runs, the
    plant exits 0, plant.json says where the log ended and how much it lost."""
    plant_port, ap_port = free_udp_ports(2)
    common = ("--scenario", "paper", "--duration", "10", "--clock", "lockstep")
    with Procs() as procs:
        ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(plant_port),
                         "--no-gcs", "--out", str(tmp_path / "ap"))
        ap.wait_for("READY")
        plant = procs.start("plant_sim.process", *common, "--port", str(plant_port), "--autopilot-port",
                            str(ap_port), "--out", str(tmp_path / "plant"), "--tlog", str(small_disk / "hil.tlog"))
        assert plant.p.wait(timeout=120) == 0
        err = plant.output("err")
    info = json.loads((tmp_path / "plant" / "plant.json").read_text())
    assert info["complete"] and info["samples_run"] == 1000
    tlog = info["tlog"]
    assert tlog["error"] == "No space left on device" and tlog["lost"] > 0, tlog
    said = [line for line in err if "hil.tlog" in line]
    assert len(said) == 1 and "this .tlog ends here" in said[0] and not any("Traceback" in e for e in err)
    assert 0 < _messages(small_disk / "hil.tlog") <= tlog["records"]  # what was written stays readable


def test_msv_hil_on_a_full_disk_ends_cleanly_with_a_clear_error(small_disk):
    out = small_disk / "run"
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "paper", "--duration", "60", "--settle-time", "1",
                        "--no-gcs", "--no-telemetry", "--compare", "none", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-3000:]
    mine = [line for line in r.stderr.splitlines() if line.startswith("msv-hil:")]
    assert len(mine) == 1 and "msv-plant" in mine[0] and "writing its records" in mine[0], r.stderr
    assert "No space left on device" in r.stderr
    assert not (out / "figures").exists() and not (out / "timeseries.csv").exists()  # nothing passes as a result
    if (out / "metrics.json").exists():  # if the disk had room left for it
        assert json.loads((out / "metrics.json").read_text())["complete"] is False
    assert _messages(out / "hil.tlog") > 0
    for record in (out / "records").iterdir():  # each record whole or absent: no 0-byte plant.npz
        assert not record.name.endswith(".tmp"), record
        if record.suffix == ".npz":
            assert load(record), record  # before: a 0-byte plant.npz and autopilot.npz were left
        elif record.suffix == ".json":
            json.loads(record.read_text())


def test_removing_the_out_folder_mid_run_is_reported_and_the_run_saved(tmp_path):
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start("bridge.cli", "run", "paper", "--clock", "realtime", "--duration", "3",
                               "--settle-time", "1", "--no-gcs", "--no-telemetry", "--compare", "none",
                               "--out", str(out))
        deadline = time.monotonic() + 60
        while not ((out / "hil.tlog").exists() and (out / "hil.tlog").stat().st_size):  # no event to wait on
            assert time.monotonic() < deadline and launcher.p.poll() is None, launcher.output("err")
            time.sleep(0.02)
        shutil.rmtree(out)
        assert launcher.p.wait(timeout=120) == 1
        err = launcher.output("err")
    mine = [line for line in err if line.startswith("msv-hil:")]
    assert len(mine) == 1 and "logging failed, the run did not" in mine[0], err
    assert "hil.tlog: removed from disk while it was written" in mine[0]
    m = json.loads((out / "metrics.json").read_text())  # the records were written again, the run is whole
    assert m["complete"] is True and m["samples"] == 300 and m["counts"]["logging_errors"]


def test_the_telemetry_log_on_a_full_disk_counts_what_it_could_not_write(small_disk):
    log = TelemetryLog(small_disk / "telemetry")
    payload = json.dumps({"seq": 0, "x": 1.0, "pad": "p" * 200}).encode()
    for seq in range(2000):  # about 600 kB of records for a 64 KiB disk
        log.write("msv/1/state", "application/json", payload.replace(b'"seq": 0', b'"seq": %d' % seq), seq)
        if seq % 100 == 0:
            log.flush()
    summary = log.close()
    assert "No space left on device" in summary["error"] and summary["unwritten"] > 0
    assert summary["keys"]["msv/1/state"]["samples"] == 2000  # still tallied
    kept = read_jsonl(small_disk / "telemetry" / "telemetry.jsonl")
    assert 0 < len(kept) < 2000 and [r["sample"]["seq"] for r in kept] == list(range(len(kept)))
    read_mcap(small_disk / "telemetry" / "telemetry.mcap")  # cut short, still read to its last whole record
