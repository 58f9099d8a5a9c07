"""A campaign on Dask distributed: one task per chunk of runs, each chunk's rows written
to DIR/chunks/<id>.parquet as it finishes, so that ``--resume`` skips what is done.

By default a LocalCluster on loopback (``host="127.0.0.1"``, no dashboard, worker
processes with one thread each: the work is numpy- or Python-bound); ``scheduler`` names a
running one (``dask scheduler`` / ``dask worker``), whose workers must import this project.
A task runs its chunk on the controller's path (``Campaign.paths``): the batch engine, or
the single-run core one run after another.

Nothing is lost or done twice: a chunk file appears only complete (written to a
temporary name, then renamed); a chunk whose file exists is not submitted again; a task
on a worker that dies is rerun by the scheduler on another; a campaign stopped by Ctrl-C
or killed leaves the finished chunks on disk and nothing else.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from bridge import scenario as scenarios
from bridge.campaign import single, spec as specs
from bridge.campaign.engine import simulate
from bridge.config import ConfigError

PATHS = {"batch": "batch engine (many boats at once)",
         "single": "single-run core (sensors, thrusters or a variant without batch form; one run at a time)"}
LOST_FINAL_ERROR_M = 1.0  # a run that ends farther than this from its reference lost the track


def run_chunk(base: dict, draws: list[dict], first: int, controller: str, name: str, file: str,
              path: str = "batch") -> dict:
    """One task: the runs ``first .. first + len(draws)`` under ``controller``, on ``path``
    ("batch": the batch engine; "single": the single-run core); returns the rows (column name
    -> list), one per run: the inputs drawn and every metric."""
    scs = [scenarios.from_document(specs.apply(base, d, f"{name}-run{first + i:05d}"), f"{file} (run {first + i})")
           for i, d in enumerate(draws)]
    m = (simulate if path == "batch" else single.simulate)(scs, controller)
    rows: dict[str, list] = {"run": list(range(first, first + len(draws))), "controller": [controller] * len(draws),
                             "path": [path] * len(draws)}
    inputs = [specs.flatten(d) for d in draws]
    for key in sorted({k for x in inputs for k in x}):
        rows["in." + key] = [x.get(key) for x in inputs]
    for key, col in m.items():
        rows[key] = col.tolist() if isinstance(col, np.ndarray) else list(col)
    rows["lost_track"] = [bool(d) or not (f is not None and f <= LOST_FINAL_ERROR_M)
                          for d, f in zip(rows["diverged"], rows["final_position_error_m"])]
    rows["coefficients"] = [s.coefficients.name for s in scs]
    rows["reference_kind"] = [s.reference["kind"] for s in scs]
    return rows


def write_rows(rows: dict, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.table(rows), tmp)
    os.replace(tmp, path)


def read_rows(paths) -> "pa.Table":  # noqa: F821
    import pyarrow as pa
    import pyarrow.parquet as pq
    return pa.concat_tables([pq.read_table(p) for p in paths], promote_options="default")


class CampaignProgress:
    """Runs done, boat-steps per second and the time left, on one line of stderr."""

    def __init__(self, label: str, total_runs: int, steps_per_run: int, done_runs: int):
        self.label, self.total, self.per_run = label, total_runs, steps_per_run
        self.done = done_runs
        self.start_done = done_runs
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, runs: int) -> None:
        self.done += runs
        wall = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) * self.per_run / wall if wall > 0 else 0.0
        left = (self.total - self.done) * self.per_run / rate if rate > 0 else float("nan")
        line = (f"{self.label}: {self.done}/{self.total} runs, {rate:,.0f} boat-steps/s, "
                f"{_duration(left)} left")
        sys.stderr.write(("\r" + line + "   ") if self.tty else line + "\n")
        sys.stderr.flush()

    def finish(self) -> None:
        wall = time.perf_counter() - self.t0
        if self.tty:
            sys.stderr.write("\n")
        sys.stderr.write(f"{self.label}: done in {_duration(wall)}\n")


def _duration(s: float) -> str:
    if not s == s:
        return "?"
    s = int(round(s))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def prepare(camp: specs.Campaign, out: Path, resume: bool) -> list[tuple]:
    """The chunks still to run; writes DIR/campaign.json (refuses a different campaign in DIR)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "chunks").mkdir(exist_ok=True)
    meta = out / "campaign.json"
    info = {"name": camp.name, "file": camp.file, "fingerprint": camp.fingerprint(), "runs": camp.runs,
            "controllers": list(camp.controllers), "paths": camp.paths, "chunk_runs": camp.chunk_sizes}
    if meta.exists():
        old = json.loads(meta.read_text())
        if not resume:
            raise ConfigError("command line", "--out", f"{out} already holds campaign {old.get('name')!r}: "
                              "add --resume to continue it, or choose another directory")
        if old.get("fingerprint") != info["fingerprint"]:
            raise ConfigError("command line", "--resume", f"{out} holds a different campaign (the file changed); "
                              "choose another directory")
    else:
        meta.write_text(json.dumps(info, indent=2) + "\n")
    for stale in (out / "chunks").glob("*.tmp"):
        stale.unlink()
    return [c for c in camp.chunks() if not (out / "chunks" / f"{c[0]}.parquet").exists()]


def client_for(workers: int, scheduler: str | None):
    """(client, cluster or None): a loopback LocalCluster unless a scheduler address is given."""
    from distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def run(camp: specs.Campaign, out: Path, workers: int = 2, scheduler: str | None = None,
        resume: bool = False) -> list[Path]:
    """Run the chunks not yet on disk; return every chunk file of the campaign."""
    todo = prepare(camp, out, resume)
    steps = camp.scenario(0).samples * camp.scenario(0).sensor_every
    done_runs = camp.runs * len(camp.controllers) - sum(c[3] - c[2] for c in todo)
    progress = CampaignProgress(camp.name, camp.runs * len(camp.controllers), steps, done_runs)
    for path, how in PATHS.items():
        names = [c for c in camp.controllers if camp.paths[c] == path]
        if names:
            sys.stderr.write(f"{camp.name}: {how}: {', '.join(names)}\n")
    if todo:
        from distributed import as_completed
        client, cluster = client_for(workers, scheduler)
        try:
            futures = {client.submit(run_chunk, camp.base, list(camp.draws[a:b]), a, ctrl, camp.name, camp.file,
                                     camp.paths[ctrl], key=f"{camp.fingerprint()}-{cid}", pure=False): (cid, a, b)
                       for cid, ctrl, a, b in todo}
            for fut in as_completed(futures):
                cid, a, b = futures[fut]
                write_rows(fut.result(), out / "chunks" / f"{cid}.parquet")
                progress.update(b - a)
                fut.release()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    progress.finish()
    return [out / "chunks" / f"{c[0]}.parquet" for c in camp.chunks()]
