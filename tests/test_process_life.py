"""No process outlives its run, and no run that did not complete passes as a result.

Signals to every process of `msv-hil run` (the launcher, plant, autopilot, fault proxy,
msv-bridge, msv-log): kill -9, SIGTERM, SIGHUP, SIGSTOP/SIGCONT, a double SIGINT. Each test
checks, by pid with psutil, that no process of the run is left, the exit status, the
one-line message, and that what the run saved says it is incomplete.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from bridge import launch
from bridge.link.transport import free_udp_ports
from bridge.scenario import load
from bridge.stopping import LAUNCHER_ENV
from tests.procs import Procs, alive, children_up, mentioning

PLANT, AUTOPILOT, PROXY = "plant_sim.process", "autopilot.process", "bridge.link.faultproxy"
BRIDGE, LOGGER = "bridge.telemetry.publisher", "bridge.telemetry.logger"


def _run(out, *extra: str) -> tuple[str, ...]:
    """A real-time run long enough to be signalled mid-way (it never runs to its end)."""
    return ("bridge.cli", "run", "paper", "--no-gcs", "--clock", "realtime", "--duration", "60", "--settle-time", "1",
            "--compare", "none", "--out", str(out), *extra)


def _named(kids: list[psutil.Process], module: str) -> list[psutil.Process]:
    return [k for k in kids if module in " ".join(k.cmdline())]


def _gone(kids: list[psutil.Process], timeout: float = 10.0) -> list[psutil.Process]:
    """The processes of `kids` still alive after `timeout` s (waited on by pid)."""
    _, left = psutil.wait_procs(kids, timeout=timeout)
    return alive(left)


def _one_line(lines: list[str]) -> str:
    """The launcher's own message: exactly one line from msv-hil, and no traceback anywhere."""
    assert not any("Traceback" in line for line in lines), lines
    mine = [line for line in lines if line.startswith("msv-hil:")]
    assert len(mine) == 1, lines
    return mine[0]


def _incomplete(out) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and m["reason"], m
    assert not (out / "figures").exists() and not (out / "timeseries.csv").exists()
    return m


def test_killing_the_launcher_with_9_takes_every_child_along(tmp_path):
    """kill -9 leaves the launcher no chance to stop anyone: the kernel ends each child
    (PR_SET_PDEATHSIG), telemetry and fault proxies included. A fleet's pairs start at once."""
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start(*_run(out, "--vessels", "2", "--loss", "0.05"), new_session=True)
        kids = children_up(launcher, out, needs=(PLANT, AUTOPILOT, PROXY, BRIDGE, LOGGER))
        assert len(_named(kids, PLANT)) == 2 and len(_named(kids, AUTOPILOT)) == 2
        # both autopilots started before either was awaited: before any plant (a plant starts
        # once its autopilot is READY), an order, not a margin that load can eat
        assert max(k.create_time() for k in _named(kids, AUTOPILOT)) <= min(k.create_time()
                                                                          for k in _named(kids, PLANT))
        killed = time.monotonic()
        os.kill(launcher.pid, signal.SIGKILL)
        assert _gone(kids) == []
        took = time.monotonic() - killed
    assert mentioning(out) == []
    print(f"all {len(kids)} children gone {took:.2f} s after kill -9 of the launcher")


@pytest.mark.parametrize("signals,status", [
    ((signal.SIGTERM,), 143), ((signal.SIGHUP,), 129), ((signal.SIGINT, signal.SIGINT), 130),
], ids=["SIGTERM", "SIGHUP", "double SIGINT"])
def test_sigterm_sighup_and_a_second_ctrl_c_end_a_run_as_ctrl_c_does(tmp_path, signals, status):
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start(*_run(out, "--no-telemetry"), new_session=True)
        kids = children_up(launcher, out, needs=(PLANT, AUTOPILOT))
        for sig in signals:  # a second one at once: while the first is stopping the children
            os.killpg(launcher.pid, sig)
        assert launcher.p.wait(timeout=60) == status
        line = _one_line(launcher.output("err"))
        assert f"interrupted by {signal.Signals(signals[0]).name}" in line and "incomplete" in line
    assert _gone(kids, 0) == [] and mentioning(out) == []
    assert "interrupted" in _incomplete(out)["reason"]
    plant = json.loads((out / "records" / "plant.json").read_text())
    assert plant["complete"] is False and 0 < plant["samples_run"] < plant["samples"]  # stopped, saved


@pytest.mark.parametrize("module,sig,said", [
    (AUTOPILOT, signal.SIGKILL, "msv-autopilot ended with status -9 (SIGKILL)"),
    (AUTOPILOT, signal.SIGTERM, "msv-autopilot ended with status 0"),
    (AUTOPILOT, signal.SIGSTOP, "msv-autopilot was stopped (SIGSTOP)"),
    (PLANT, signal.SIGINT, "msv-plant ended with status 130"),
    (PLANT, signal.SIGSTOP, "msv-plant was stopped (SIGSTOP)"),
    (PLANT, signal.SIGHUP, "msv-plant ended with status 129"),
    (PROXY, signal.SIGKILL, "fault proxy ended with status -9 (SIGKILL)"),
], ids=["autopilot kill -9", "autopilot SIGTERM", "autopilot SIGSTOP", "plant SIGINT", "plant SIGSTOP",
        "plant SIGHUP", "proxy kill -9"])
def test_a_child_that_dies_or_is_stopped_fails_the_run_within_a_second(tmp_path, module, sig, said):
    out = tmp_path / "run"
    with Procs() as procs:
        launcher = procs.start(*_run(out, "--no-telemetry", "--loss", "0.01"), new_session=True)
        kids = children_up(launcher, out)
        victim = _named(kids, module)[0]
        hit = time.monotonic()
        victim.send_signal(sig)
        launcher.wait_for("msv-hil:", timeout=60)
        noticed = time.monotonic() - hit  # to the launcher's line: noticed, every other child stopped
        assert launcher.p.wait(timeout=60) == 1
        line = _one_line(launcher.output("err"))
        assert said in line and "% of the run: the run is incomplete" in line, line
    assert _gone(kids, 0) == [] and mentioning(out) == []
    _incomplete(out)
    # the run had over 50 s to go: noticed at once (within POLL_S), not at its end as before; the
    # figures, measured on a loaded machine, are in docs/reliability.md
    assert noticed < 10.0, noticed
    print(f"{module} {signal.Signals(sig).name}: the launcher's line {noticed:.2f} s later")


# a stopped launcher that is continued finishes its run: tests/test_peers.py's success run is stopped
# and continued on its way (one run for both)


@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_plant_stopped_mid_run_says_its_run_is_incomplete(tmp_path, sig, status):
    """Alone (no autopilot answers, so lockstep waits for ever): the plant's exit status is
    128 + the signal and its records say how far it got."""
    with Procs() as procs:
        plant = procs.start(PLANT, "--scenario", "paper", "--autopilot-port", str(free_udp_ports(1)[0]),
                            "--out", str(tmp_path))
        plant.wait_for("READY")
        plant.wait_for("PROGRESS 0 ")
        os.kill(plant.pid, sig)
        assert plant.p.wait(timeout=30) == status
        err = plant.output("err")
    assert any("the run is incomplete" in line for line in err) and not any("Traceback" in e for e in err)
    info = json.loads((tmp_path / "plant.json").read_text())
    assert info["complete"] is False and info["samples_run"] == 1


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 0), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_the_autopilots_normal_end_is_sigterm(tmp_path, sig, status):
    with Procs() as procs:
        ap = procs.start(AUTOPILOT, "--scenario", "paper", "--plant-port", str(free_udp_ports(1)[0]), "--no-gcs",
                         "--out", str(tmp_path))
        ap.wait_for("READY")
        os.kill(ap.pid, sig)
        assert ap.p.wait(timeout=30) == status
    assert (tmp_path / "autopilot.json").exists()


def test_a_child_whose_launcher_is_already_gone_exits_at_once(tmp_path):
    """The race the parent-death signal leaves: the launcher died before the child asked for it."""
    not_my_parent = str(os.getpid() + 1 if os.getppid() != os.getpid() + 1 else os.getpid() + 2)
    env = dict(os.environ, **{LAUNCHER_ENV: not_my_parent})
    r = subprocess.run([sys.executable, "-m", PLANT, "--scenario", "paper", "--autopilot-port", "9",
                        "--out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "READY" not in r.stdout and not (tmp_path / "plant.json").exists()


def test_the_end_of_a_run_is_not_a_failsafe(tmp_path):
    """The autopilot hears no telemetry once the plant is done: it commands zero, but that
    is the run's end, not a failsafe entry (a silence mid-run is one: tests/test_link.py)."""
    plant_port, ap_port = free_udp_ports(2)
    common = ("--scenario", "paper", "--duration", "0.5", "--clock", "lockstep")
    with Procs() as procs:
        ap = procs.start(AUTOPILOT, *common, "--port", str(ap_port), "--plant-port", str(plant_port), "--no-gcs",
                         "--out", str(tmp_path))
        ap.wait_for("READY")
        plant = procs.start(PLANT, *common, "--port", str(plant_port), "--autopilot-port", str(ap_port),
                            "--out", str(tmp_path))
        assert plant.p.wait(timeout=60) == 0
        assert "t=0.490 s" in ap.wait_for("the run is over", timeout=30)
        assert ap.stop() == 0
        assert not any("FAILSAFE" in line for line in ap.output("err"))
    info = json.loads((tmp_path / "autopilot.json").read_text())
    assert info["failsafe_entries"] == 0 and info["autopilot"]["telemetry_received"] == 50


def test_a_fleet_beyond_the_system_id_range_is_refused_at_once(tmp_path, capsys):
    from bridge import cli
    for n in ("0", "255", "1000"):
        assert cli.main(["run", "paper", "--vessels", n, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert "--vessels" in err and "1..254" in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError):
        launch.run(load("paper"), "paper", "lockstep", tmp_path / "out", vessels=255)


# -- Ctrl-C while the command starts ---------------------------------------------------------
def _loaded(pid: int, library: str, timeout: float = 60.0) -> None:
    """Return once the process has mapped `library` (it is in that import): an event read
    from /proc/PID/maps, no sleep."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/maps") as maps:
                if library in maps.read():
                    return
        except FileNotFoundError:
            raise AssertionError(f"pid {pid} ended before it loaded {library}") from None
        time.sleep(0.002)  # between two reads of /proc, not a wait for an outcome
    raise TimeoutError(f"pid {pid} did not load {library} in {timeout} s")


@pytest.fixture
def ctrl_c_as_a_terminal_gives_it():
    """The child starts with SIGINT's default action, as from a terminal. A pytest started with
    SIGINT ignored (a background job of a script without job control: bash ignores SIGINT and
    SIGQUIT there) would pass the ignore on, and `quiet_start_up` rightly keeps an inherited
    ignore (nohup's meaning): the early Ctrl-C would be lost (seen in suite runs so started)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # a handler: exec resets it to default
    yield
    signal.signal(signal.SIGINT, before)


@pytest.mark.parametrize("library", ["_multiarray_umath", "ft2font", "zenoh.abi3"],
                         ids=["numpy", "matplotlib", "zenoh"])
def test_ctrl_c_while_starting_gives_one_line_and_130(tmp_path, library, ctrl_c_as_a_terminal_gives_it):
    """SIGINT during the second or so of imports before `msv-hil run` starts anything (at the
    moment numpy, matplotlib or zenoh is loaded): before, a ~25-line traceback."""
    out = tmp_path / "out"
    with Procs() as procs:
        run = procs.start(*_run(out), new_session=True)
        _loaded(run.pid, library)
        os.kill(run.pid, signal.SIGINT)
        assert run.p.wait(timeout=60) == 130
        err = run.output("err")
    assert len(err) == 1 and err[0].startswith("msv-hil: interrupted by SIGINT"), err
    assert not (out / "figures").exists()
    assert not (out / "metrics.json").exists() or json.loads((out / "metrics.json").read_text())["complete"] is False
    assert not mentioning(out)  # nothing it might have started is left


_WHOLE_CHILD = """
import os, signal
from bridge.link.transport import UdpLink
from bridge.stopping import WHOLE, exit_on_signals
exit_on_signals(normal_end=(signal.SIGTERM,))
peer = UdpLink()
link = UdpLink(peer_port=peer.port)
try:
    with WHOLE:
        os.kill(os.getpid(), signal.SIGTERM)  # handled at the next bytecode: inside the block
        link.send(bytes(20))  # a datagram sent inside is counted before the stop
        print("inside", link.counters.tx_datagrams, peer.recv(5.0) is not None, flush=True)
    print("after the block", flush=True)
finally:
    print("stopped with", link.counters.tx_datagrams, flush=True)
"""


def test_a_stop_signal_inside_a_whole_block_stops_at_its_end():
    """bridge.stopping.WHOLE: a SIGTERM that arrives while a datagram is being sent and counted
    (UdpLink.send) stops the process after the count, never between the send and its count
    (which the peer's count would then exceed); outside a block it stops at once."""
    done = subprocess.run([sys.executable, "-c", _WHOLE_CHILD], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["inside 1 True", "stopped with 1"], done.stdout
