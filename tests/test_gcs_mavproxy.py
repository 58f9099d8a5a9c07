"""MAVProxy, a ground station nobody here wrote, driven through its console (pexpect, as
ArduPilot's autotests do) against the real boat: it connects, sees a surface boat,
fetches every parameter (falling back from MAVLink FTP, which the boat refuses), sets one
and reads it back, arms and switches mode."""
from __future__ import annotations

import json
import shutil

import pexpect

from autopilot.parameters import PARAMS
from tests.gcs_helpers import start_boat
from tests.procs import Procs


def test_mavproxy_connects_fetches_sets_arms_and_switches_mode(tmp_path):
    mavproxy = shutil.which("mavproxy.py")
    assert mavproxy, "mavproxy.py not installed: pip install -e '.[test]'"
    work = tmp_path / "mavproxy"  # MAVProxy writes mav.tlog and mav.parm where it runs
    work.mkdir()
    with Procs() as procs:
        gcs_port, ap, plant, _ = start_boat(procs, tmp_path, "--disarmed")
        child = pexpect.spawn(mavproxy, [f"--master=udpin:127.0.0.1:{gcs_port}", "--nowait"], cwd=str(work),
                              encoding="utf-8", timeout=30)
        console = child.logfile_read = open(work / "console.log", "w")  # what MAVProxy printed, for a failure
        try:
            child.expect("Detected vehicle 1:1")  # printed by its link thread: may come before the first prompt
            child.sendline("param fetch")
            child.expect(r"Received (\d+) parameters")
            assert int(child.match.group(1)) == len(PARAMS)
            child.sendline("")  # a fresh prompt: the mode's name, ArduRover's names for a surface boat
            child.expect("AUTO>")
            child.sendline("param set ET_DWELL 0.08")
            for _ in range(10):  # MAVProxy queues the set: a read may overtake it; each read waits for its reply
                child.sendline("param fetch ET_DWELL")
                child.expect(r"ET_DWELL = (\S+)")
                if abs(float(child.match.group(1)) - 0.08) < 1e-6:
                    break
            assert abs(float(child.match.group(1)) - 0.08) < 1e-6
            child.sendline("arm throttle")
            child.expect("COMPONENT_ARM_DISARM: ACCEPTED")
            child.expect(r"(?<!DIS)ARMED")
            child.sendline("mode HOLD")
            child.expect("DO_SET_MODE: ACCEPTED")
            child.expect("HOLD>")
            child.sendline("mode GUIDED")
            child.expect("GUIDED>")
        finally:
            child.terminate(force=True)
            console.close()
        ap.stop()
    assert (work / "mav.parm").read_text().count("\n") >= len(PARAMS)
    gcs = json.loads((tmp_path / "ap" / "autopilot.json").read_text())["gcs"]
    assert gcs["refused"]["MAVLink FTP (not offered)"] >= 1  # MAVProxy tried FTP first and fell back
    assert gcs["parameter_writes"] == 1 and gcs["armed"] and gcs["mode"] == "GUIDED"
