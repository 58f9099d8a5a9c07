"""msv-log's cost per sample, in process: `TelemetryLog.write` of n 100 Hz states (JSON Lines,
the chunked MCAP with its Foxglove channels, flushed every FLUSH_EVERY samples as half a second
of a lockstep run fills) without and with the ROS 2 bag (`--ros2`); best of `repeats`.
`python -m bridge.benchmarks.logger` prints the result; docs/telemetry.md, "Benchmarks", has it."""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bridge.scenario import load
from bridge.telemetry.logger import FOXGLOVE_EVERY_S, TelemetryLog
from bridge.telemetry.scene import Scene

FLUSH_EVERY = 2500  # samples between flushes: 0.5 s of a lockstep run at about 5000 samples/s


def _state(k: int) -> bytes:
    return json.dumps({"seq": k, "sysid": 1, "compid": 197, "msg": "ODOMETRY", "t_wall": time.time(),
                       "t_sim": k * 0.01, "t_plant_wall": None, "x": 0.1 * k, "y": 0.05 * k, "psi": 0.01 * k,
                       "u": 1.0, "v": 0.0, "r": 0.0}).encode()


def _per_state_us(payloads: list[bytes], ros2: bool) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        log = TelemetryLog(Path(tmp), sim_time=True, scene=Scene(load("paper"), every=FOXGLOVE_EVERY_S), ros2=ros2)
        t0 = time.perf_counter()
        for k, payload in enumerate(payloads):
            log.write("msv/1/state", "application/json", payload, time.time_ns())
            if k % FLUSH_EVERY == FLUSH_EVERY - 1:
                log.flush()
        log.close()
        return (time.perf_counter() - t0) / len(payloads) * 1e6


def logger_cost(n: int = 10000, repeats: int = 3) -> dict:
    payloads = [_state(k) for k in range(n)]
    plain = min(_per_state_us(payloads, False) for _ in range(repeats))
    ros2 = min(_per_state_us(payloads, True) for _ in range(repeats))
    return {"states": n, "us_per_state": round(plain, 1), "us_per_state_with_ros2": round(ros2, 1),
            "ros2_us_per_state": round(ros2 - plain, 1), "ros2_messages_per_state": 4}


if __name__ == "__main__":
    print(json.dumps(logger_cost(), indent=2))
