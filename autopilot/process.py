"""`msv-autopilot`: the event-triggered controller as a process on a UDP link (or `--link`:
TCP, serial, UDP to another host; bridge.link.endpoints).

It answers each telemetry sample at once (a set-point only when the trigger fires; in
lockstep also a step acknowledgement). Telemetry timeout: no telemetry for
`link.telemetry_timeout` seconds enters the failsafe (a zero set-point is sent and the
state is reported on stderr); telemetry coming back leaves it. Silence after the run's
last sample (`run_over`) is the end of the run: zero is commanded the same, but it is not
counted as a failsafe. A plant that restarts (its clock goes backwards) gets a fresh
controller.

Ground-station link (autopilot.gcs_service, docs/ground-station.md): by default the boat
also speaks MAVLink to UDP 127.0.0.1:14550 as a vehicle; it is served between telemetry
samples when a stream is due and at least every 20 ms (the loop wakes for it). With
--signing-key both links are signed; --link-key signs the plant link alone (`msv-hil run`
gives it a fresh key per run); the --bridge stream is signed with --bridge-key, by default
the plant link's key, so msv-bridge with that key takes the run's frames only.

Only the peer gets in: the link's socket is connected to the plant's port (the kernel
drops every other sender's datagrams) and, signed, frames without the key are refused;
only the peer's telemetry clears the failsafe.

On SIGTERM, its normal end, it writes its records (`autopilot.npz`, `autopilot.json`) to
--out and exits 0; on SIGINT or SIGHUP the same, with status 128 + the signal's number. A
failed ground-station `.tlog` write ends that log, not the run (`gcs_tlog` in autopilot.json).
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

from autopilot import gcs_service
from autopilot.gcs_service import GcsService
from autopilot.node import AutopilotNode, warm_up
from autopilot.telemetry import heartbeat_fields
from autopilot.variants import VARIANTS
from bridge.link.endpoints import open_link
from bridge.process_common import add_link, add_signing_key, add_system_id, go_live, inputs, refuse, seconds
from bridge.record import write_text_whole
from bridge.stopping import die_with_launcher, finishing, peak_rss_kib, saved
from bridge.link.wire import load_signing_key, mavlink, usec


class AutopilotProcess:
    def __init__(self, node: AutopilotNode, link, telemetry_timeout: float, heartbeat_period: float,
                 gcs: GcsService | None = None, run_over_usec: int | None = None):
        self.node = node
        self.link = link
        self.gcs = gcs
        self.telemetry_timeout = telemetry_timeout
        self.heartbeat_period = heartbeat_period
        self.last_telemetry: float | None = None
        self.failsafe_entries = 0
        self.run_over_usec = run_over_usec  # silence after a sample this late is the run's end, not a fault
        self.next_heartbeat = 0.0

    def serve(self) -> None:
        node, link, gcs = self.node, self.link, self.gcs
        wait = min(self.heartbeat_period, self.telemetry_timeout / 4, gcs_service.SERVICE_PERIOD_S if gcs else 1.0)
        while True:
            data = link.recv(min(wait, max(0.0, gcs.next_service - time.monotonic())) if gcs else wait)
            now = time.monotonic()
            if data is not None:
                before = node.telemetry_received
                replies = node.handle(data)
                if replies:
                    link.send(b"".join(replies))  # set-point and acknowledgement in one datagram
                if node.telemetry_received > before:
                    self.last_telemetry = now
                    if node.vehicle.failsafe:
                        self._set_failsafe(False, "Failsafe cleared: telemetry back")
                        print(f"msv-autopilot: telemetry back at t={node.last_usec * 1e-6:.3f} s: "
                              f"failsafe cleared", file=sys.stderr, flush=True)
            if (not node.vehicle.failsafe and self.last_telemetry is not None
                    and now - self.last_telemetry > self.telemetry_timeout):
                over = self.run_over_usec is not None and node.last_usec >= self.run_over_usec
                self._set_failsafe(True, "Run over, commanding zero" if over else "FAILSAFE: no telemetry, commanding zero")
                link.send(node.failsafe_setpoint())
                if over:
                    print(f"msv-autopilot: the run is over (last sample t={node.last_usec * 1e-6:.3f} s): "
                          "commanding zero", file=sys.stderr, flush=True)
                else:
                    self.failsafe_entries += 1
                    print(f"msv-autopilot: FAILSAFE: no telemetry for {now - self.last_telemetry:.2f} s: "
                          f"commanding zero", file=sys.stderr, flush=True)
            if now >= self.next_heartbeat:
                link.send(node.codec.heartbeat(*heartbeat_fields(node.vehicle)))
                self.next_heartbeat = now + self.heartbeat_period
            if gcs and now >= gcs.next_service:
                gcs.service(now, loop_running=self.last_telemetry is not None and not node.vehicle.failsafe)

    def _set_failsafe(self, on: bool, text: str) -> None:
        self.node.vehicle.failsafe = on
        self.node.vehicle.notices.append((mavlink.MAV_SEVERITY_CRITICAL if on else mavlink.MAV_SEVERITY_NOTICE, text))

    def save(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.node.log.save(out / "autopilot.npz")
        info = {"autopilot": self.node.counts(), "link": self.link.as_dict(),
                "peak_rss_kib": peak_rss_kib(),
                "failsafe_entries": self.failsafe_entries, "failsafe": self.node.vehicle.failsafe,
                "gcs": self.gcs.as_dict() if self.gcs else None,
                "gcs_tlog": self.gcs.tlog.as_dict() if self.gcs and self.gcs.tlog else None}
        write_text_whole(out / "autopilot.json", json.dumps(info, indent=2))


def run_over(sc, clock: str, telemetry_timeout: float) -> int:
    """The time stamp after which silence is the end of the run: its last sample (lockstep),
    or the last the plant sends before a silence could be noticed (real time: the last
    samples may be lost on the way)."""
    last = usec((sc.samples - 1) * sc.sensor_period)
    return last - (usec(telemetry_timeout) if clock == "realtime" else 0)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msv-autopilot", description="event-triggered adaptive neural autopilot on a MAVLink UDP link")
    p.add_argument("--scenario", required=True)
    p.add_argument("--duration", type=float)
    p.add_argument("--controller", choices=VARIANTS, default="paper")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--port", type=int, default=0, help="UDP port to bind on 127.0.0.1 (0: any)")
    p.add_argument("--plant-port", type=int, help="the plant's UDP port on 127.0.0.1 (unless --link)")
    add_link(p)
    p.add_argument("--out", required=True, help="directory for the records")
    p.add_argument("--cpu", type=int, help="pin this process to one CPU (benchmarks say when they do)")
    p.add_argument("--telemetry-timeout", type=seconds, help="override link.telemetry_timeout (s)")
    add_system_id(p)
    add_signing_key(gcs_service.add_arguments(p), "(64 hex digits or a passphrase); the plant needs the same one")
    p.add_argument("--link-key", metavar="FILE", help="sign the plant link alone with this key file "
                   "(instead of --signing-key's; the plant's --signing-key must be the same)")
    p.add_argument("--bridge-key", metavar="FILE", help="sign the --bridge stream with this key file (msv-bridge's "
                   "--signing-key), whatever the link; default: the plant link's key")
    return p


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()
    args = parser().parse_args(argv)
    try:
        sc, key = inputs(args)
        link_key = load_signing_key(args.link_key) if args.link_key else key
        bridge_key = load_signing_key(args.bridge_key) if args.bridge_key else link_key
        link = open_link(args.link, args.port, args.plant_port)
    except (OSError, ValueError) as exc:
        return refuse("msv-autopilot", exc)
    node = AutopilotNode(sc, args.controller, lockstep=args.clock == "lockstep", system_id=args.system_id,
                         **gcs_service.start_state(args))
    try:
        gcs = gcs_service.build(args, node, key, bridge_key)
    except (OSError, ValueError) as exc:
        link.close()
        return refuse("msv-autopilot", exc)
    if link_key is not None:
        node.codec.sign(link_key)
    timeout = args.telemetry_timeout if args.telemetry_timeout is not None else sc.link.telemetry_timeout
    proc = AutopilotProcess(node, link, timeout, 1.0 / sc.link.heartbeat_rate, gcs, run_over(sc, args.clock, timeout))
    warm_up(sc, args.controller)
    try:  # from the moment the handlers are set, a signal must find the records saved below
        go_live(args.cpu, f"{link.port}" + (f" GCS {gcs.link.port}" if gcs and gcs.link else ""),
                normal_end=(signal.SIGTERM,))
        proc.serve()
    except SystemExit as stop:  # SIGTERM (0), SIGINT or SIGHUP
        status = stop.code
    finishing()
    link.close()
    if gcs:
        gcs.close()  # its .tlog first: its last write may fail, and the records say so
    return saved("msv-autopilot", f"its records to {args.out}", lambda: proc.save(Path(args.out)), status)


if __name__ == "__main__":
    sys.exit(main())
