"""Boat-steps/s of the campaign's batch engine (`paper` controller) at 1, 100, 1,000 and
10,000 boats, in one process and on two Dask worker processes, beside the single
in-process run (`msv-hil run --transport inprocess`, the median of three) measured in the
same run, each boat flying the single run's 60 s where the budget allows, and each of the
three single runs paired with a two-worker batch timed just after it (their ratio); the
memory a boat takes in the batch (tracemalloc's peak over a 1,000-boat batch); and the
batch engine on the boat with thrusters and ground-truth sensing (cs2-hil-truth under
`paper-aw`, 1,000 boats in one process); and the realistic boat a realistic campaign flies
(cs2-hil with sensors, estimator and thrusters under `noise-aware-aw`): on the batch engine,
1,000 boats (each its own sensor seed) in one process, and on the single-run core
(`bridge.campaign.single`, the path of boats whose sensors differ in schedule) beside it.

    python -m bridge.benchmarks.campaign [--quick]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
import tracemalloc
from statistics import median
from typing import Callable

from bridge import inprocess
from bridge.campaign.engine import simulate
from bridge.campaign.runner import client_for
from bridge.campaign.single import simulate as simulate_single
from bridge.scenario import load

BOATS = (1, 100, 1000, 10000)
BUDGET = 6e6  # boat-steps per measurement: a few seconds each
PAIRS = 3  # single in-process runs, each timed just before a two-worker batch of 1,000 boats
PAIRED_BOATS = 1000


def _scenario(samples: int):
    sc = load("paper")
    duration = samples * sc.sensor_period
    return dataclasses.replace(sc, duration=duration, settle_time=0.0)


def _samples(n: int, quick: bool, longest: int) -> int:
    """Samples per boat: the single run's ``longest`` where the budget allows (each boat flies
    what the single run flies, its setup spread over as many steps), fewer for many boats."""
    return int(max(50, min(longest, (BUDGET / (12 if quick else 1)) / n)))


def _split(scs, parts: int):
    k = -(-len(scs) // parts)
    return [scs[i:i + k] for i in range(0, len(scs), k)]


def _warm() -> None:
    """Import the engine and load its compiled kernels (numba starts on the first call)."""
    simulate([_scenario(2)] * 2, "paper")


def _two_workers(client, scs) -> float:
    """Boat-steps/s of ``scs`` split into two tasks on the cluster's two workers."""
    t0 = time.perf_counter()
    client.gather([client.submit(simulate, p, "paper", pure=False) for p in _split(scs, 2)])
    return len(scs) * scs[0].samples / (time.perf_counter() - t0)


def batch_rates(single: Callable[[], float], quick: bool = False, longest: int = 6000) -> dict:
    """The table's rates, then PAIRS pairs of a single run (``single()``: its steps/s) and the
    two-worker batch of PAIRED_BOATS just after it: their ratio, taken within seconds, does not
    ride on the machine's swings between the table's rows."""
    out = {"one_process": {}, "two_workers": {}, "pairs": []}
    client, cluster = client_for(2, None)  # the campaign's own local cluster
    try:
        client.run(_warm)  # imports done and the kernels loaded before timing
        for n in BOATS:
            samples = _samples(n, quick, longest)
            scs = [_scenario(samples)] * n
            t0 = time.perf_counter()
            simulate(scs, "paper")
            wall = time.perf_counter() - t0
            out["one_process"][str(n)] = {"samples": samples, "boat_steps_per_s": n * samples / wall}
            out["two_workers"][str(n)] = {"samples": samples, "tasks": len(_split(scs, 2)),
                                          "boat_steps_per_s": _two_workers(client, scs)}
        scs = [_scenario(_samples(PAIRED_BOATS, quick, longest))] * PAIRED_BOATS
        for _ in range(PAIRS):
            one = single()
            batch = _two_workers(client, scs)
            out["pairs"].append({"single_steps_per_s": one, "batch_boat_steps_per_s": batch, "ratio": batch / one})
    finally:
        client.close()
        cluster.close()
    return out


def memory_per_boat(n: int = 1000) -> float:
    sc = _scenario(20)
    tracemalloc.start()
    simulate([sc] * n, "paper")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / n


def measure(quick: bool = False) -> dict:
    sc = load("paper").with_duration(20.0 if quick else 60.0)
    inprocess.run(sc.with_duration(1.0, settle_time=0.5), "paper")  # kernels loaded, as for the batch
    rates = batch_rates(lambda: sc.samples / inprocess.run(sc, "paper").wall_time_s, quick, sc.samples)
    singles = sorted(p["single_steps_per_s"] for p in rates["pairs"])
    single_rate = singles[len(singles) // 2]  # the median: one run's time swings by a quarter here
    best = max(v["boat_steps_per_s"] for group in ("one_process", "two_workers") for v in rates[group].values())
    return {"single_inprocess_steps_per_s": single_rate, "single_inprocess_runs_steps_per_s": singles,
            "single_duration_s": sc.duration, **rates, "paired_ratio": median(p["ratio"] for p in rates["pairs"]),
            "best_boat_steps_per_s": best, "best_to_single": best / single_rate,
            "memory_per_boat_bytes": memory_per_boat(), "thrusters": thrusters_rate(quick),
            "realistic": realistic_rate(quick)}


def thrusters_rate(quick: bool = False, n: int = 1000) -> dict:
    """Boat-steps/s of the batch engine on cs2-hil-truth (thrusters, its sea, ground truth)."""
    sc = load("cs2-hil-truth")
    sc = sc.with_duration(_samples(n, quick, 1000) * sc.sensor_period, settle_time=0.0)
    simulate([sc, sc], "paper-aw")  # loaded
    t0 = time.perf_counter()
    simulate([sc] * n, "paper-aw")
    return {"boats": n, "samples": sc.samples, "boat_steps_per_s": n * sc.samples / (time.perf_counter() - t0)}


def realistic_rate(quick: bool = False, n: int = 1000) -> dict:
    """Boat-steps/s on cs2-hil (what realistic.toml flies): the batch engine over ``n`` boats,
    each with its own sensor seed, and the single-run core over two runs."""
    sc = load("cs2-hil")
    sc = sc.with_duration(_samples(n, quick, 1000) * sc.sensor_period, settle_time=0.0)
    boats = [dataclasses.replace(sc, sensors={**sc.sensors, "seed": i}) for i in range(n)]
    simulate(boats[:2], "noise-aware-aw")  # loaded
    t0 = time.perf_counter()
    simulate(boats, "noise-aware-aw")
    batch = n * sc.samples / (time.perf_counter() - t0)
    one = load("cs2-hil").with_duration(20.0 if quick else 60.0, settle_time=10.0)
    t0 = time.perf_counter()
    simulate_single([one, one], "noise-aware-aw")
    return {"boats": n, "samples": sc.samples, "boat_steps_per_s": batch, "single_core_runs": 2,
            "single_core_duration_s": one.duration,
            "single_core_boat_steps_per_s": 2 * one.samples / (time.perf_counter() - t0)}


def report_lines(v: dict) -> list[str]:
    lines = ["", "## Campaign batch engine", "",
             f"`paper` controller, boat-steps per second of the batch engine beside the single in-process run "
             f"in the same run ({v['single_inprocess_steps_per_s']:.0f} steps/s, the median of "
             f"{', '.join(f'{x:,.0f}' for x in v['single_inprocess_runs_steps_per_s'])} over "
             f"{v['single_duration_s']:g} s `paper`). Each boat flies the single run's samples where {BUDGET:,.0f} boat-steps a measurement "
             f"allow (its setup spread over as many steps as the single run's loop), fewer when there are many "
             f"boats; the batch's time includes building the boats, the single run's does not. Two workers: the "
             f"campaign's local Dask cluster (`bridge.campaign.runner.client_for`), the boats split into two tasks.",
             "", "| boats | samples a boat | one process | two workers |", "|---|---|---|---|"]
    for n, one in v["one_process"].items():
        two = v["two_workers"][n]
        lines.append(f"| {int(n):,} | {one['samples']:,} | {one['boat_steps_per_s']:,.0f} | "
                     f"{two['boat_steps_per_s']:,.0f} |")
    lines += ["", f"Best: {v['best_boat_steps_per_s']:,.0f} boat-steps/s; memory per boat "
              f"{v['memory_per_boat_bytes'] / 1024:.1f} KiB (tracemalloc peak over 1,000 boats).",
              "", f"**The batch against the single run: {v['paired_ratio']:.0f}x**, the median of three pairs, each "
              f"single run timed just before a two-worker batch of {PAIRED_BOATS:,} boats (boat-steps/s over "
              f"steps/s): " + "; ".join(f"{p['batch_boat_steps_per_s']:,.0f} / {p['single_steps_per_s']:,.0f} = "
                                        f"{p['ratio']:.0f}x" for p in v["pairs"])
              + f". Within a pair the two are seconds apart; the best above over the median single run "
              f"({v['best_to_single']:.0f}x) mixes moments minutes apart, and this machine's speed swings by up "
              f"to a half between them."]
    if "thrusters" in v:
        t = v["thrusters"]
        lines += ["", f"The boat with thrusters and ground-truth sensing (cs2-hil-truth, `paper-aw`), batch engine, "
                  f"{t['boats']:,} boats in one process: {t['boat_steps_per_s']:,.0f} boat-steps/s."]
    if "realistic" in v:
        r = v["realistic"]
        lines += ["", f"The realistic boat (cs2-hil: sensors, estimator, thrusters; `noise-aware-aw`), batch engine, "
                  f"{r['boats']:,} boats (each its own sensor seed) in one process: {r['boat_steps_per_s']:,.0f} "
                  f"boat-steps/s, {r['boat_steps_per_s'] / v['best_boat_steps_per_s']:.3f} of the ideal boat's best "
                  f"batch figure; on the single-run core (`bridge.campaign.single`, {r['single_core_runs']} runs of "
                  f"{r['single_core_duration_s']:g} s): {r['single_core_boat_steps_per_s']:,.0f} boat-steps/s."]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    v = measure(ap.parse_args().quick)
    print(json.dumps(v, indent=2))
    print("\n".join(report_lines(v)))


if __name__ == "__main__":
    main()
