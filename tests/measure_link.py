"""Measure the signed link under a poisoned frame and under line noise (docs/reliability.md).

    python -m tests.measure_link poison [--open-proxy]      one run, one bad frame at 8 s
    python -m tests.measure_link ber 0 1e-6 1e-5 1e-4 3e-4   one run per rate, signed and unsigned

Each run: `paper` started on its circle (settled after 3 s), SECONDS of real time, plant
and autopilot as processes with the fault proxy between them (`--ber` for the noise),
signed with a fresh run key or unsigned. `poison` sends, 8 s in, one set-point signed
with a wrong key and a timestamp 2^47 (about 44 years ahead) into the proxy's autopilot
side, from an admitted port (`--open-proxy`: the proxy of before this work took any
sender's), so that it reaches the plant as the autopilot's. Prints one JSON line per run.
"""
from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
from pathlib import Path

import numpy as np

from bridge.link.transport import LOOPBACK, free_udp_ports
from bridge.link.wire import AUTOPILOT_COMPONENT, Codec, run_key
from bridge.scenario import load
from tests.procs import Procs

PAPER = Path(__file__).resolve().parent.parent / "bridge" / "scenarios" / "paper.toml"
SECONDS = 20.0
SETTLE_S = 3.0
POISON_AT_S = 8.0


def on_circle(folder: Path) -> str:
    text = PAPER.read_text().replace("initial_state = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
                                     "initial_state = [10.0, 0.0, 1.5708, 0.3, 0.0, 0.06]")
    path = folder / "on_circle.toml"
    path.write_text(text.replace("settle_time = 60.0", f"settle_time = {SETTLE_S}"))
    return str(path)


def poisoned_setpoint(t_us: int) -> bytes:
    """A set-point as the autopilot's (system 1, component 1), signed with another key and
    a timestamp 2^47 (10 us units: about 44 years ahead)."""
    sender = Codec(1, AUTOPILOT_COMPONENT)
    sender.mav.signing.secret_key = bytes(range(7, 39))  # not the run's key
    sender.mav.signing.sign_outgoing = True
    sender.mav.signing.timestamp = 2**47
    return sender.setpoint(t_us, 100.0, 0.0, 1000.0, 100.0, False)


def run(out: Path, scenario: str, key: Path | None, ber: float = 0.0, poison: bool = False,
        open_proxy: bool = False) -> dict:
    plant_port, ap_port, plant_side, ap_side, inj_port = free_udp_ports(5)
    common = ("--scenario", scenario, "--duration", repr(SECONDS), "--clock", "realtime")
    inj = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    inj.bind((LOOPBACK, inj_port))
    with Procs() as procs:
        proxy = procs.start("bridge.link.faultproxy", "--plant-port", str(plant_port), "--autopilot-port", str(ap_port),
                            "--plant-side-port", str(plant_side), "--autopilot-side-port", str(ap_side),
                            "--stats", str(out / "faults.json"), "--seed", "1",
                            *(("--ber", repr(ber)) if ber else ()), *(() if open_proxy else ("--admit", str(inj_port))))
        proxy.wait_for("READY")
        ap = procs.start("autopilot.process", *common, "--port", str(ap_port), "--plant-port", str(ap_side),
                         "--out", str(out / "ap"), "--no-gcs", *(("--link-key", str(key)) if key else ()))
        ap.wait_for("READY")
        plant = procs.start("plant_sim.process", *common, "--port", str(plant_port), "--autopilot-port",
                            str(plant_side), "--out", str(out / "plant"), *(("--signing-key", str(key)) if key else ()))
        plant.wait_for("READY")
        if poison:
            plant.wait_for(f"PROGRESS {int(POISON_AT_S * 100)} ", timeout=60)
            inj.sendto(poisoned_setpoint(int(POISON_AT_S * 1e6)), (LOOPBACK, ap_side))
        plant.wait_for("DONE", timeout=SECONDS + 60)
        proxy.stop()
        ap.stop()
    inj.close()
    return summary(out, ber, key is not None, poison)


def summary(out: Path, ber: float, signed: bool, poison: bool) -> dict:
    p = json.loads((out / "plant" / "plant.json").read_text())
    a = json.loads((out / "ap" / "autopilot.json").read_text())
    f = json.loads((out / "faults.json").read_text())
    s = np.load(out / "plant" / "plant.npz")
    sc = load(PAPER)
    (cx, cy), radius = sc.reference["center"], sc.reference["radius"]
    err = np.abs(np.hypot(s["x"] - cx, s["y"] - cy) - radius)[s["t"] >= SETTLE_S]
    t_applied = np.load(out / "plant" / "plant_setpoints.npz")["t"]  # plant time of each set-point applied
    return {"ber": ber, "signed": signed, "poison": poison,
            "received": {k: v["received"] for k, v in f.items() if isinstance(v, dict) and "received" in v},
            "corrupted": {k: v.get("corrupted", 0) for k, v in f.items() if isinstance(v, dict) and "received" in v},
            "plant_rejected": p["plant"]["rejected"], "autopilot_rejected": a["autopilot"]["rejected"],
            "setpoints_applied": p["plant"]["setpoints_applied"],
            "applied_after_poison": int(np.sum(t_applied > POISON_AT_S)) if poison else None,
            "watchdog_trips": p["watchdog_trips"], "failsafe_entries": a["failsafe_entries"],
            "rms_mm": round(1000 * float(np.sqrt(np.mean(err ** 2))), 2), "max_mm": round(1000 * float(err.max()), 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.measure_link", description=__doc__.split("\n")[0])
    p.add_argument("what", choices=("poison", "ber"))
    p.add_argument("rates", nargs="*", type=float, default=[0.0, 1e-6, 1e-5, 1e-4, 3e-4])
    p.add_argument("--open-proxy", action="store_true", help="the proxy takes any sender (before this work)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="msv-measure-") as tmp:
        folder = Path(tmp)
        scenario = on_circle(folder)
        cases = [(0.0, True, True)] if args.what == "poison" else \
            [(ber, signed, False) for ber in args.rates for signed in (True, False)]
        for i, (ber, signed, poison) in enumerate(cases):
            out = folder / f"run{i}"
            with run_key() as key:
                r = run(out, scenario, key if signed else None, ber, poison, args.open_proxy)
            print(json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
