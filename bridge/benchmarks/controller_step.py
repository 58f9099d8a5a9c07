"""Benchmark: one controller step (`Autopilot.step`) per variant, on states from a real run."""
from __future__ import annotations

import time

from autopilot.node import build_autopilot
from autopilot.variants import VARIANTS
from bridge import inprocess
from bridge.results import spread
from bridge.scenario import load


def measure(repeats: int = 5, scenario: str = "paper", duration: float = 20.0) -> dict:
    sc = load(scenario).with_duration(duration)
    s = inprocess.run(sc, "paper").states
    samples = list(zip(s["t"], zip(s["x"], s["y"], s["psi"], s["u"], s["v"], s["r"])))
    out = {}
    for variant in VARIANTS:
        per_step = []
        for _ in range(repeats):
            ap = build_autopilot(sc, variant)
            step = ap.step
            t0 = time.perf_counter()
            for t, state in samples:
                step(t, state)
            per_step.append((time.perf_counter() - t0) / len(samples) * 1e6)
        out[variant] = spread(per_step, "_us")
    return out


if __name__ == "__main__":
    for name, r in measure().items():
        print(f"{name:<16} {r['median_us']:7.2f} us/step (min {r['min_us']:.2f}, max {r['max_us']:.2f})")
