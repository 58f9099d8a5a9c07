"""`msv-plant`: the simulated boat as a process on a UDP link (or `--link`: TCP, serial, UDP
to another host; bridge.link.endpoints).

Two clocks:
- lockstep: send telemetry for sample k, wait for the autopilot's acknowledgement of
  k (and the set-point it names), then integrate to k+1. Lost frames are recovered by
  resending the telemetry; the autopilot answers a repeat with the same frames.
- realtime: integrate on the wall clock at the scenario's rate, never wait; apply
  each set-point at the next step boundary.

Only the peer gets in: the link's socket is connected to the autopilot's port (the kernel
drops every other sender's datagrams) and, with a signing key (`msv-hil run` makes one per
run), frames not signed with it are refused and counted.

Actuator watchdog: no set-point applied and no acknowledgement of a recent sample from
the autopilot for `link.watchdog_timeout` seconds zeroes the actuators and says so on
stderr (with what did arrive meanwhile); the next set-point applied re-engages them.
Heartbeats feed nothing: they say a process runs, not that it controls.

Lockstep has no dead end: a sample whose acknowledgement names a set-point the plant
refused is done (the plant holds its last command, counts it and says so once); a sample
not done within STALL_WATCHDOGS watchdog timeouts (10 s) of wall time ends the run with exit
status 3 and one line saying what the plant holds and what arrived.

Telemetry tap (`--tap PORT`, for msv-bridge): a copy of every telemetry frame sent, of
every set-point frame applied (that frame alone, not the rest of its datagram) and a
STATUSTEXT at each watchdog change go to 127.0.0.1:PORT without ever waiting (failed
copies are counted in plant.json); signed with `--tap-key` (default: `--signing-key`), so
that msv-bridge with that key takes the run's frames only.

On exit it writes its records (`plant.npz`, `plant_setpoints.npz`, `plant.json`) to --out;
`plant.json` says whether the run completed. Exit status: 0 when every sample ran, 128 +
the signal's number when SIGTERM, SIGINT or SIGHUP ended it before (130 for Ctrl-C; the
records then say `"complete": false`), 1 when its records could not be written, 2 on bad
input. A failed `.tlog` write ends the log, not the run (`tlog` in plant.json).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from bridge.link.endpoints import open_link, resend_after
from bridge.link.transport import Tap, Tlog, frames_of
from bridge.process_common import add_link, add_signing_key, add_system_id, go_live, inputs, refuse, seconds
from bridge.record import write_text_whole, write_whole
from bridge.stopping import die_with_launcher, finishing, peak_rss_kib, saved
from bridge.link.wire import load_signing_key, mavlink, usec
from plant_sim.node import PlantNode

RESEND_S = 0.05  # lockstep: resend telemetry when no acknowledgement came for this long (longer on a slow line)
STALL_WATCHDOGS = 10  # lockstep: a sample not done for this many watchdog timeouts (10 s) ends the run
STALLED = 3  # exit status of a lockstep run that stalled
SENT_AT_KEPT = 1000  # send times kept for the latency of set-points still to come (10 s at 100 Hz)


class Stalled(RuntimeError):
    """Lockstep cannot go on: the message says what the plant holds and what arrived."""


class PlantProcess:
    def __init__(self, node: PlantNode, link, samples: int, period: float,
                 watchdog_timeout: float, heartbeat_period: float, tap: Tap | None = None):
        self.node = node
        self.link = link
        self.tap = tap
        self.samples = samples
        self.period = period
        self.watchdog_timeout = watchdog_timeout
        self.stall_s = STALL_WATCHDOGS * watchdog_timeout
        self.heartbeat_period = heartbeat_period
        self.sent_at: dict[int, int] = {}  # time_usec -> perf_counter_ns of telemetry sent
        self.latency_ns: list[int] = []
        self.last_peer = time.monotonic()
        self.unused: Counter[str] = Counter()  # datagrams by kind since the autopilot last showed it was at work
        self.named_refused = 0  # lockstep samples whose acknowledgement named a refused set-point
        self.watchdog_trips = 0
        self.watchdog_tripped = False
        self.overruns = 0  # realtime: steps started late by more than one period
        self.resends = 0
        self.next_heartbeat = 0.0
        self.resend_s = RESEND_S
        self.loop_seconds = float("nan")  # wall time of the simulation loop, without process start-up
        self.complete = False  # every sample ran

    # -- shared -------------------------------------------------------------------
    def _send_telemetry(self) -> int:
        frame = self.node.telemetry()
        t_us = usec(self.node.plant.t)
        if len(self.sent_at) > SENT_AT_KEPT:  # set-points never answer most samples: keep the map small
            for key in list(self.sent_at)[:SENT_AT_KEPT // 2]:
                del self.sent_at[key]
        self.sent_at[t_us] = time.perf_counter_ns()
        self.link.send(frame)
        if self.tap:
            self.tap.send(self.node.tap_copy(frame))
        return t_us

    def _receive(self, timeout: float) -> None:
        data = self.link.recv(timeout)
        if data is None:
            return
        node = self.node
        if node.handle(data):
            self.last_peer = time.monotonic()
            if self.unused:
                self.unused.clear()
        else:
            self.unused.update(kind for kind, _ in frames_of(data))
        if node.applied_frames:
            if self.tap:
                for frame in node.applied_frames:
                    self.tap.send(frame)
            sent = self.sent_at.pop(node.last_setpoint_usec, None)
            if sent is not None:
                self.latency_ns.append(time.perf_counter_ns() - sent)
            if self.watchdog_tripped:
                self.watchdog_tripped = False
                print(f"msv-plant: set-points resumed at t={node.plant.t:.3f} s", file=sys.stderr, flush=True)
                self._tap_status("set-points resumed", mavlink.MAV_SEVERITY_NOTICE)

    def _watchdog(self, now: float) -> None:
        if not self.watchdog_tripped and now - self.last_peer > self.watchdog_timeout:
            self.node.zero_actuators()
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            print(f"msv-plant: WATCHDOG: no set-point applied and no acknowledgement from the autopilot for "
                  f"{now - self.last_peer:.2f} s ({self._arrived()}): actuators zeroed at t={self.node.plant.t:.3f} s",
                  file=sys.stderr, flush=True)
            self._tap_status("WATCHDOG: actuators zeroed", mavlink.MAV_SEVERITY_CRITICAL)

    def _arrived(self) -> str:
        """What came from the autopilot's address since it last showed it was at work."""
        if not self.unused:
            return "nothing arrived"
        frames = ", ".join(f"{kind} {n}" for kind, n in self.unused.most_common())
        c = self.node.counts()
        return f"frames arrived: {frames}; refused so far: {c['refused'] or 'none'}, rejected: {c['rejected'] or 'none'}"

    def _tap_status(self, text: str, severity: int) -> None:
        if self.tap:
            self.tap.send(self.node.codec.statustext(text, severity))

    def _heartbeat(self, now: float) -> None:
        if now >= self.next_heartbeat:
            self.link.send(self.node.codec.component_heartbeat())
            self.next_heartbeat = now + self.heartbeat_period

    def _progress(self, k: int) -> None:
        if k % max(1, self.samples // 100) == 0:
            print(f"PROGRESS {k} {self.samples}", flush=True)

    # -- clocks -------------------------------------------------------------------
    def lockstep(self) -> None:
        node = self.node
        for k in range(self.samples):
            t_us = self._send_telemetry()
            self._progress(k)
            started = waited_since = time.monotonic()
            while not node.step_done(t_us):
                self._receive(self.resend_s)
                now = time.monotonic()
                if now - waited_since > self.resend_s:
                    if now - started > self.stall_s:
                        raise Stalled(self._stall(t_us))
                    self._watchdog(now)
                    self.link.send(node.repeat())
                    self.resends += 1
                    waited_since = now
            if node.last_ack.last_setpoint_usec > node.last_setpoint_usec:
                self._named_refused(t_us)
            node.advance()
            self._heartbeat(time.monotonic())

    def _named_refused(self, t_us: int) -> None:
        self.named_refused += 1
        if self.named_refused == 1:
            print(f"msv-plant: the acknowledgement of t={t_us * 1e-6:.3f} s names a set-point the plant refused "
                  f"(refused: {self.node.refused}): holding the last command, going on (said once)",
                  file=sys.stderr, flush=True)

    def _stall(self, t_us: int) -> str:
        ack, node = self.node.last_ack, self.node
        if ack is None or ack.time_usec != t_us:
            holds = "no acknowledgement of it"
        else:
            holds = (f"its acknowledgement names set-point time_usec {ack.last_setpoint_usec}, which never arrived "
                     f"(last applied: {node.last_setpoint_usec})")
        return (f"lockstep stalled at t={t_us * 1e-6:.3f} s: {holds} after {self.stall_s:g} s "
                f"and {self.resends} resends; from the autopilot: {self._arrived()}")

    def realtime(self) -> None:
        node = self.node
        start = time.monotonic()
        k = 0
        while k < self.samples:
            now = time.monotonic()
            due = start + k * self.period
            if now >= due:
                if now - due > self.period:
                    self.overruns += 1
                self._send_telemetry()
                self._progress(k)
                node.advance()
                k += 1
            else:
                self._receive(due - now)
            now = time.monotonic()
            self._watchdog(now)
            self._heartbeat(now)

    def save(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.node.states.save(out / "plant.npz")
        self.node.setpoints.save(out / "plant_setpoints.npz")
        latency = np.asarray(self.latency_ns, dtype=np.int64)
        write_whole(out / "latency_ns.npy", lambda fh: np.save(fh, latency))
        info = {"plant": self.node.counts(), "link": self.link.as_dict(),
                "peak_rss_kib": peak_rss_kib(),
                "watchdog_trips": self.watchdog_trips, "overruns": self.overruns, "resends": self.resends,
                "named_refused": self.named_refused,
                "loop_seconds": self.loop_seconds, "tap": self.tap.as_dict() if self.tap else None,
                "tlog": self.link.tlog.as_dict() if self.link.tlog else None,
                "complete": self.complete, "samples_run": len(self.node.states.rows), "samples": self.samples}
        write_text_whole(out / "plant.json", json.dumps(info, indent=2))


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msv-plant", description="CyberShip II plant on a MAVLink UDP link")
    p.add_argument("--scenario", required=True)
    p.add_argument("--duration", type=float)
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--port", type=int, default=0, help="UDP port to bind on 127.0.0.1 (0: any)")
    p.add_argument("--autopilot-port", type=int, help="the autopilot's UDP port on 127.0.0.1 (unless --link)")
    add_link(p)
    p.add_argument("--out", required=True, help="directory for the records")
    p.add_argument("--cpu", type=int, help="pin this process to one CPU (benchmarks say when they do)")
    p.add_argument("--tlog", help="write every datagram of the link to this .tlog")
    p.add_argument("--watchdog-timeout", type=seconds, help="override link.watchdog_timeout (s)")
    p.add_argument("--tap", type=int, metavar="PORT", help="copy telemetry, set-points and watchdog changes to "
                   "UDP 127.0.0.1:PORT (msv-bridge), never waiting")
    p.add_argument("--tap-key", metavar="FILE", help="sign every copy to the tap with this key file (msv-bridge's "
                   "--signing-key), whatever the link; default: the --signing-key")
    add_system_id(p)
    add_signing_key(p, "(as msv-autopilot's): sign what is sent, refuse what is not signed with it")
    return p


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()
    args = parser().parse_args(argv)
    try:
        sc, key = inputs(args)
        if args.tap is not None and not 1 <= args.tap <= 65535:
            raise ValueError(f"--tap {args.tap}: must be a UDP port 1..65535")
        tap_key = load_signing_key(args.tap_key) if args.tap_key else key
        link = open_link(args.link, args.port, args.autopilot_port, Tlog(args.tlog) if args.tlog else None)
    except (OSError, ValueError) as exc:
        return refuse("msv-plant", exc)
    tap = Tap(args.tap, args.system_id, tap_key) if args.tap else None
    node = PlantNode(sc, args.system_id)
    if key is not None:
        node.codec.sign(key)
    timeout = args.watchdog_timeout if args.watchdog_timeout is not None else sc.link.watchdog_timeout
    proc = PlantProcess(node, link, sc.samples, sc.sensor_period, timeout, 1.0 / sc.link.heartbeat_rate, tap)
    proc.resend_s = max(RESEND_S, resend_after(link))
    status = 0
    try:  # from the moment the handlers are set, a signal must find the records saved below
        go_live(args.cpu, str(link.port))
        t0 = time.perf_counter()
        proc.lockstep() if args.clock == "lockstep" else proc.realtime()
        proc.loop_seconds = time.perf_counter() - t0
        finishing()
        proc.complete = True
        print("DONE", flush=True)
    except Stalled as exc:  # the run did not complete: the records say so
        print(f"msv-plant: {exc}", file=sys.stderr, flush=True)
        status = STALLED
    except SystemExit as stop:  # the first stop signal: the run did not complete
        status = stop.code
        print(f"msv-plant: stopped by a signal after {len(node.states.rows)} of {sc.samples} samples: "
              "the run is incomplete", file=sys.stderr, flush=True)
    link.close()  # the .tlog first: its last write may fail, and the records say so
    if tap:
        tap.close()
    return saved("msv-plant", f"its records to {args.out}", lambda: proc.save(Path(args.out)), status)


if __name__ == "__main__":
    sys.exit(main())
