"""A campaign on Dask distributed: one task per chunk of runs, each chunk's rows written
to DIR/chunks/<id>.parquet as it finishes, so that ``--resume`` skips what is done.

By default a LocalCluster on loopback (``host="127.0.0.1"``, no dashboard, worker
processes with one thread each: the work is numpy- or Python-bound; the workers' statistical
profiler off: it would wake every 10 ms to sample the task's stack for a dashboard there is
none of); ``scheduler`` names a
running one (``dask scheduler`` / ``dask worker``), whose workers must import this project.
A task runs its chunk on the controller's path (``Campaign.paths``): the batch engine, or
the single-run core one run after another.

Nothing is lost or done twice: a chunk file appears only complete (written to a
temporary name, synced, then renamed); a task on a worker that dies is rerun by the
scheduler on another; a campaign stopped by Ctrl-C or killed leaves the finished chunks on
disk and nothing else. A chunk file carries what proves it (`PROOF_KEY` in its Parquet
metadata: the campaign's fingerprint, the chunk id, its controller and runs; page checksums),
and a chunk is skipped only if its file verifies (`verify_chunk`: it reads, checksums and
all, and holds exactly that chunk's rows); one that does not is set aside as
``<id>.parquet.rejected`` and run again, said in one line. The final table is checked for
exactly the expected (controller, run) pairs before `runs.parquet` is written.
"""
from __future__ import annotations

import hashlib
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
         "single": "single-run core (sensors on differing schedules; one run at a time)"}
LOCAL_WORKERS = {"distributed.worker.profile.enabled": False}  # the local cluster's workers (module docstring)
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


PROOF_KEY = b"msv-hil.chunk"  # the Parquet key-value metadata that proves a chunk file


def proof(camp: specs.Campaign, cid: str, controller: str, first: int, end: int) -> dict:
    """What a chunk file must carry to be taken as chunk ``cid`` of this campaign."""
    return {"campaign": camp.fingerprint(), "name": camp.name, "chunk": cid, "controller": controller,
            "runs": [first, end]}


def write_rows(rows: dict, path: Path, chunk: dict | None = None) -> None:
    """The rows as Parquet with page checksums (and ``chunk``'s proof in its metadata, with the
    digest of the rows' values): written to a temporary name, synced, then renamed, so the file
    is there only complete."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    table = pa.table(rows)
    if chunk is not None:
        chunk = dict(chunk, digest=_digest(table))
        table = table.replace_schema_metadata({PROOF_KEY: json.dumps(chunk, sort_keys=True).encode()})
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        pq.write_table(table, fh, write_page_checksum=True)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _digest(table) -> str:
    """SHA-256 of every value of the table, column by column in name order: a changed byte the
    page checksums do not cover (statistics, a dictionary, the footer) still shows."""
    values = {name: table.column(name).to_pylist() for name in sorted(table.column_names)}
    return hashlib.sha256(json.dumps(values, sort_keys=True, default=repr).encode()).hexdigest()


def _read(path) -> "pa.Table":  # noqa: F821
    import pyarrow.parquet as pq
    return pq.read_table(path, page_checksum_verification=True)


def verify_chunk(path: Path, expected: dict) -> str | None:
    """None if ``path`` is chunk ``expected`` (see `proof`) whole; else why not, in a few words."""
    import pyarrow as pa
    try:
        table = _read(path)
    except FileNotFoundError:
        return "missing"
    except (OSError, ValueError, pa.ArrowException) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"unreadable ({text.split(chr(39) + ': ', 1)[-1]})"  # without pyarrow's "... source 'PATH': "
    raw = (table.schema.metadata or {}).get(PROOF_KEY)
    try:
        got = json.loads(raw) if raw is not None else None
    except ValueError:
        got = None
    if not isinstance(got, dict):
        return "carries no proof of its chunk"
    for key in ("campaign", "chunk"):
        if got.get(key) != expected[key]:
            return f"holds {key} {got.get(key)!r}, not {expected[key]!r}"
    if got.get("digest") != _digest(table):
        return "unreadable (its values do not match its digest)"
    first, end = expected["runs"]
    names = table.column_names
    if "run" not in names or table.column("run").to_pylist() != list(range(first, end)):
        return f"does not hold exactly runs {first}..{end - 1}"
    if "controller" not in names or set(table.column("controller").to_pylist()) != {expected["controller"]}:
        return f"does not hold {expected['controller']} runs only"
    return None


def read_rows(paths) -> "pa.Table":  # noqa: F821
    import pyarrow as pa
    return pa.concat_tables([_read(p) for p in paths], promote_options="default")


def check_rows(table, camp: specs.Campaign) -> None:
    """The final table holds each (controller, run) of the campaign exactly once, or LaunchError."""
    from collections import Counter
    from bridge.launch import LaunchError
    got = Counter(zip(table.column("controller").to_pylist(), table.column("run").to_pylist()))
    want = {(c, r) for c in camp.controllers for r in range(camp.runs)}
    doubled = sorted(k for k, n in got.items() if n > 1)
    missing = sorted(want - set(got))
    foreign = sorted(set(got) - want)
    if doubled or missing or foreign:
        parts = [f"{len(v)} {what} (first {v[0][0]} run {v[0][1]})" for what, v in
                 (("duplicated", doubled), ("missing", missing), ("not of this campaign", foreign)) if v]
        raise LaunchError(f"campaign {camp.name}: the chunks' rows are not the campaign's runs: {', '.join(parts)}; "
                          "runs.parquet not written (run it again with --resume)")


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
    todo, rejected = [], []
    for c in camp.chunks():
        path = out / "chunks" / f"{c[0]}.parquet"
        if not path.exists():
            todo.append(c)
            continue
        why = verify_chunk(path, proof(camp, *c))
        if why is not None:
            os.replace(path, path.with_name(path.name + ".rejected"))  # kept aside, never read again
            rejected.append(f"{path.name} {why}")
            todo.append(c)
    if rejected:
        shown = "; ".join(rejected[:5]) + (f"; and {len(rejected) - 5} more" if len(rejected) > 5 else "")
        print(f"msv-hil: campaign {camp.name}: {len(rejected)} of {len(camp.chunks())} chunk files do not verify, "
              f"running them again: {shown}", file=sys.stderr, flush=True)
    return todo


def client_for(workers: int, scheduler: str | None):
    """(client, cluster or None): a loopback LocalCluster unless a scheduler address is given."""
    import dask
    from distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    with dask.config.set(LOCAL_WORKERS):  # the nannies hand it to their workers
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def run(camp: specs.Campaign, out: Path, workers: int = 2, scheduler: str | None = None,
        resume: bool = False) -> list[Path]:
    """Run the chunks without a file on disk that verifies; return every chunk file of the campaign."""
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
                                     camp.paths[ctrl], key=f"{camp.fingerprint()}-{cid}", pure=False): (cid, ctrl, a, b)
                       for cid, ctrl, a, b in todo}
            for fut in as_completed(futures):
                cid, ctrl, a, b = futures[fut]
                write_rows(fut.result(), out / "chunks" / f"{cid}.parquet", proof(camp, cid, ctrl, a, b))
                progress.update(b - a)
                fut.release()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    progress.finish()
    return [out / "chunks" / f"{c[0]}.parquet" for c in camp.chunks()]
