"""Processes coming and going: the launcher (`msv-hil run`) leaves nothing behind, on success
(after a SIGSTOP and SIGCONT of the launcher mid-run), on a child's failure and on Ctrl-C; a port already in use is said clearly, exit status 2.

(Peers killed mid-run, the failsafe and the watchdog, are in tests/test_link.py.)
"""
from __future__ import annotations

import json
import os
import signal
import socket
import time

import pytest

from bridge import launch
from bridge.link.transport import LOOPBACK, free_udp_ports
from bridge.scenario import load
from tests.procs import Procs, alive, children_up, mentioning


def _run_args(out, duration: str) -> tuple[str, ...]:
    return ("bridge.cli", "run", "paper", "--no-gcs", "--clock", "realtime", "--duration", duration,
            "--settle-time", "1", "--loss", "0.1", "--compare", "none", "--no-telemetry", "--out", str(out))


def test_launcher_stops_every_child_on_success_after_a_stop_and_continue(tmp_path):
    """A run whose launcher is stopped (SIGSTOP) mid-run and continued: the children run on
    meanwhile, the run completes (exit 0, every sample, no failsafe), and no child is left."""
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start(*_run_args(out, "3"), new_session=True)
        kids = children_up(launcher, out)
        os.kill(launcher.pid, signal.SIGSTOP)
        deadline = time.monotonic() + 10.0
        while not launch.stopped(launcher.p) and time.monotonic() < deadline:  # the kernel has stopped it
            time.sleep(0.01)
        assert launch.stopped(launcher.p)
        os.kill(launcher.pid, signal.SIGCONT)
        assert launcher.p.wait(timeout=120) == 0, launcher.output("err")
    assert alive(kids) == [] and mentioning(out) == []
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["samples"] == 300 and m["counts"]["failsafe_entries"] == 0


def test_launcher_stops_every_child_when_one_fails(tmp_path):
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start(*_run_args(out, "60"))
        kids = children_up(launcher, out)
        plant = next(k for k in kids if "plant_sim.process" in " ".join(k.cmdline()))
        plant.send_signal(signal.SIGKILL)
        assert launcher.p.wait(timeout=60) == 1
        assert any("msv-plant ended with status -9" in line for line in launcher.output("err"))
    assert alive(kids) == [] and mentioning(out) == []


@pytest.mark.parametrize("whole_group", [False, True], ids=["kill -INT launcher", "Ctrl-C on a terminal"])
def test_launcher_stops_every_child_on_ctrl_c(tmp_path, whole_group):
    """SIGINT to `msv-hil run` alone, or to its whole process group as a terminal's Ctrl-C sends it."""
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start(*_run_args(out, "60"), new_session=whole_group)
        kids = children_up(launcher, out)
        if whole_group:
            os.killpg(launcher.pid, signal.SIGINT)
        else:
            os.kill(launcher.pid, signal.SIGINT)
        assert launcher.p.wait(timeout=60) == 130
        err = launcher.output("err")
        assert any("interrupted" in line for line in err) and not any("Traceback" in line for line in err), err
    assert alive(kids) == [] and mentioning(out) == []
    for record in ("plant.json", "autopilot.json", "faults.json"):  # stopped, not killed: each saved its record
        assert (out / "records" / record).exists(), record


@pytest.mark.parametrize("module,port_option,peer_option", [
    ("plant_sim.process", "--port", "--autopilot-port"),
    ("autopilot.process", "--port", "--plant-port"),
])
def test_port_in_use_is_said_clearly_with_exit_2(tmp_path, module, port_option, peer_option):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind((LOOPBACK, 0))
    port = taken.getsockname()[1]
    try:
        with Procs() as procs:
            p = procs.start(module, "--scenario", load("paper").file, port_option, str(port),
                            peer_option, str(free_udp_ports(1)[0]), "--out", str(tmp_path))
            assert p.p.wait(timeout=60) == 2
            err = " ".join(p.output("err"))
    finally:
        taken.close()
    assert f"cannot bind UDP 127.0.0.1:{port}" in err and "in use" in err


def test_fault_proxy_port_in_use_exits_2():
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind((LOOPBACK, 0))
    port = taken.getsockname()[1]
    a, b, c = free_udp_ports(3)
    try:
        with Procs() as procs:
            p = procs.start("bridge.link.faultproxy", "--plant-port", str(a), "--autopilot-port", str(b),
                            "--plant-side-port", str(port), "--autopilot-side-port", str(c))
            assert p.p.wait(timeout=60) == 2
            err = " ".join(p.output("err"))
    finally:
        taken.close()
    assert f"cannot bind UDP 127.0.0.1:{port}" in err and "in use" in err


def test_launcher_says_a_child_refused_its_port_with_status_2(tmp_path):
    """What `msv-hil run` does when a port it picked is taken before the child binds it."""
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind((LOOPBACK, 0))
    try:
        with launch.Children() as kids:
            p = kids.start(["autopilot.process", "--scenario", load("paper").file, "--port",
                            str(taken.getsockname()[1]), "--plant-port", str(free_udp_ports(1)[0]),
                            "--out", str(tmp_path)])
            with pytest.raises(launch.LaunchError) as err:
                launch.wait_ready(p, "msv-autopilot")
    finally:
        taken.close()
    assert err.value.exit_status == 2 and "msv-autopilot exited before it was ready (status 2)" in str(err.value)
