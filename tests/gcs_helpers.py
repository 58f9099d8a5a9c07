"""Shared pieces of the ground-station tests: start the boat with a ground-station link,
connect pymavlink to it, and wait for messages (events, never sleeps)."""
from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from bridge.link.transport import UdpLink, free_udp_ports  # noqa: E402

SCENARIO = "bridge/scenarios/paper.toml"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def start_boat(procs, out, *autopilot_args, plant: bool = True, plant_args=(), clock="lockstep", duration=5000):
    """Autopilot (and plant) with the ground-station link sent to a fresh port; returns
    (gcs_port, autopilot Proc, plant Proc or None, plant port)."""
    gcs_port, ap_port, plant_port = free_udp_ports(3)
    common = ["--scenario", os.path.join(ROOT, SCENARIO), "--clock", clock, "--duration", str(duration)]
    ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(plant_port),
                     "--out", str(out / "ap"), "--gcs", f"127.0.0.1:{gcs_port}", *autopilot_args, cwd=ROOT)
    ap.wait_for("READY")
    pl = None
    if plant:
        pl = procs.start("plant_sim.process", *common, "--port", str(plant_port), "--autopilot-port", str(ap_port),
                         "--out", str(out / "plant"), *plant_args, cwd=ROOT)
        pl.wait_for("READY")
    return gcs_port, ap, pl, plant_port


def start_signed_plant(procs, out, key_file):
    """A real-time plant whose link is signed with ``key_file``, with the test standing where
    the autopilot would: returns (plant Proc, the test's UdpLink to it)."""
    ap_port, plant_port = free_udp_ports(2)
    link = UdpLink(ap_port, plant_port)
    plant = procs.start("plant_sim.process", "--scenario", os.path.join(ROOT, SCENARIO), "--clock", "realtime",
                        "--duration", "60", "--port", str(plant_port), "--autopilot-port", str(ap_port),
                        "--out", str(out / "plant"), "--signing-key", str(key_file),
                        "--watchdog-timeout", "30", cwd=ROOT)
    plant.wait_for("READY")
    return plant, link


def connect(gcs_port: int):
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    hb = conn.wait_heartbeat(timeout=20)
    assert hb is not None, "no HEARTBEAT from the boat"
    return conn, hb


def wait_for(conn, kind: str, condition=lambda m: True, timeout: float = 20.0):
    """The first message of `kind` for which `condition` holds (AssertionError after `timeout`)."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type=kind, blocking=True, timeout=left)
        if m is not None and condition(m):
            return m
    raise AssertionError(f"no {kind} matching the condition in {timeout} s")


def command(conn, cmd: int, *params: float):
    """COMMAND_LONG to the boat; its COMMAND_ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return wait_for(conn, "COMMAND_ACK", lambda m: m.command == cmd)


class Station:
    """A ground station that keeps every message it hears, so that a test can wait for several
    consequences of one action in any order (a fast lockstep boat may send them all at once).
    ``mark()`` before an action; ``wait`` then finds the first match heard after the mark that
    no earlier ``wait`` returned."""

    def __init__(self, conn):
        self.conn = conn
        self.mav = conn.mav
        self.log: list = []
        self.cursor = 0
        self.taken: set[int] = set()  # indices in log returned by wait

    def mark(self) -> None:
        self.cursor = len(self.log)

    def wait(self, kind: str, condition=lambda m: True, timeout: float = 20.0):
        start = self.cursor
        deadline = time.monotonic() + timeout
        while True:
            for i in range(start, len(self.log)):
                m = self.log[i]
                if i not in self.taken and m.get_type() == kind and condition(m):
                    self.taken.add(i)
                    return m
            start = len(self.log)
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {kind} matching the condition in {timeout} s")
            m = self.conn.recv_match(blocking=True, timeout=min(left, 1.0))
            if m is not None and m.get_type() != "BAD_DATA":
                self.log.append(m)

    def command(self, cmd: int, *params: float):
        """COMMAND_LONG to the boat; its COMMAND_ACK."""
        self.mark()
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)
