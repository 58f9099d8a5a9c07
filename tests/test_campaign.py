"""`msv-hil campaign`: bad campaign files are refused (file and key named, exit 2); a campaign
runs through a real Dask scheduler and two worker processes on loopback; it resumes after its
launcher is killed and survives a killed worker, without losing or redoing any chunk."""
from __future__ import annotations

import json
import re
import resource
import shutil
import subprocess
import sys

import numpy as np
import psutil
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bridge.campaign import spec
from bridge.config import ConfigError
from tests.procs import Procs

SMALL = """
[campaign]
name = "small"
scenario = "paper"
controllers = ["paper", "los-pid"]
runs = 8
seed = 4
chunk_runs = 2

[set]
"scenario.duration" = {duration}
"scenario.settle_time" = 1.0

[vary."plant.overrides.m"]
uniform = [0.7, 1.3]
relative = true

[vary."disturbance.scale"]
uniform = [0.0, 2.0]

[vary."reference"]
choice = [{{kind = "circle", radius = 5.0, speed = 0.3, center = [5.0, 0.0]}},
          {{kind = "figure_eight", size = 6.0, period = 150.0}}]
"""


def _write(tmp_path, text: str, name: str = "c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("edit, key", [
    (lambda s: s.replace("[set]", "[sett]"), "sett"),
    (lambda s: s.replace('runs = 8', 'runs = 0'), "campaign.runs"),
    (lambda s: s.replace('"paper", "los-pid"', '"paper", "pid"'), "campaign.controllers"),
    (lambda s: s.replace('scenario = "paper"', 'scenario = "nowhere"'), "campaign.scenario"),
    (lambda s: s.replace("uniform = [0.0, 2.0]", "uniform = [2.0, 0.0]"), "vary.disturbance.scale.uniform"),
    (lambda s: s.replace("uniform = [0.0, 2.0]", "uniform = [0.0, 2.0]\nchoice = [1.0]"), "vary.disturbance.scale"),
    (lambda s: s.replace("relative = true", "relative = 1"), "vary.plant.overrides.m.relative"),
    (lambda s: s.replace('[vary."disturbance.scale"]', '[vary."scenario.dt"]'), "vary.scenario.dt"),
    (lambda s: s.replace("relative = true", "relative = true\nspread = 1.0"), "vary.plant.overrides.m.spread"),
    (lambda s: s.replace('[vary."disturbance.scale"]', '[vary."plant.nothing[3]"]'), "run 0: value"),
    (lambda s: s.replace("uniform = [0.7, 1.3]\nrelative = true", "uniform = [-1.3, -0.7]\nrelative = true"),
     "run 0: plant.overrides.m"),
    (lambda s: s.replace("radius = 5.0", "radius = -5.0"), "run"),
    (lambda s: s.replace("uniform = [0.0, 2.0]", "log_uniform = [0.0, 2.0]"), "vary.disturbance.scale.log_uniform"),
    (lambda s: s.replace("relative = true", "relative = true\nalso = \"plant.overrides.I_z\""),
     "vary.plant.overrides.m.also"),
    (lambda s: s.replace("relative = true", "relative = true\nalso = [\"disturbance.scale\"]"),
     "vary.plant.overrides.m.also"),
    (lambda s: s.replace("relative = true", "relative = true\nalso = [\"scenario.dt\"]"), "vary.plant.overrides.m.also"),
    (lambda s: s.replace("relative = true", "relative = true\nwith = {\"plant.overrides.I_z\" = [1.0, 2.0]}"),
     "vary.plant.overrides.m.with"),  # with needs a choice or a grid
    (lambda s: s.replace("period = 150.0}]", "period = 150.0}]\nwith = {\"scenario.duration\" = [1.0]}"),
     "vary.reference.with.scenario.duration"),  # one value for two choices (and a fixed key)
    (lambda s: s.replace("period = 150.0}]", "period = 150.0}]\nwith = {\"estimator.sd_pos\" = [0.01]}"),
     "vary.reference.with.estimator.sd_pos"),
    (lambda s: s.replace("period = 150.0}]", "period = 150.0}]\nwith = {\"disturbance.scale\" = [0.0, 1.0]}"),
     "vary.reference.with"),  # drawn by its own [vary] table
    (lambda s: s.replace("period = 150.0}]", "period = 150.0}]\nwith = [1.0, 2.0]"), "vary.reference.with"),
])
def test_bad_campaign_files_name_file_and_key(tmp_path, edit, key):
    path = _write(tmp_path, edit(SMALL.format(duration=2.0)))
    with pytest.raises(ConfigError) as err:
        spec.load(path)
    assert err.value.file == str(path)
    assert err.value.key.startswith(key), err.value.key


def test_bad_campaign_file_exits_2_with_one_line(tmp_path):
    path = _write(tmp_path, SMALL.format(duration=2.0).replace("seed = 4", "seed = -4"))
    p = subprocess.run([sys.executable, "-m", "bridge.cli", "campaign", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "campaign.seed" in lines[0], p.stderr
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A dask scheduler and two worker processes on loopback, free ports, stopped by pid."""
    d = tmp_path_factory.mktemp("dask")
    with Procs() as procs:
        sched = procs.start("dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                            "--scheduler-file", str(d / "scheduler.json"), cwd=d)
        line = sched.wait_for("Scheduler at:", timeout=120)
        address = re.search(r"tcp://127\.0\.0\.1:\d+", line).group(0)
        workers = [procs.start("dask", "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                               "--no-dashboard", "--name", f"w{i}", cwd=d) for i in range(2)]
        for w in workers:
            w.wait_for("Registered to", timeout=120)
        yield address, workers, procs


def _rows(out):
    return pq.read_table(out / "runs.parquet").to_pydict()


def _complete(out, runs=8, controllers=("los-pid", "paper")):
    rows = _rows(out)
    pairs = sorted(zip(rows["controller"], rows["run"]))
    assert pairs == sorted((c, r) for c in controllers for r in range(runs))  # each run once
    assert all(np.isfinite(rows["rms_position_error_m"]))
    return rows


@pytest.fixture(scope="module")
def finished(cluster, tmp_path_factory):
    """One small campaign run through the scheduler (its file, its out directory and its rows):
    the two-worker test looks at it, the resume tests damage copies of it."""
    address, _, procs = cluster
    d = tmp_path_factory.mktemp("finished")
    path = _write(d, SMALL.format(duration=2.0))
    camp = procs.start("bridge.cli", "campaign", str(path), "--out", str(d / "out"), "--scheduler", address)
    assert camp.p.wait(timeout=300) == 0, camp.output()
    return path, d / "out", _complete(d / "out")


def test_campaign_on_a_dask_scheduler_with_two_workers(finished):
    _, out, rows = finished
    assert len(list((out / "chunks").glob("*.parquet"))) == 8
    assert len(set(rows["in.plant.overrides.m"])) == 8  # every draw differs
    assert (out / "figures" / "rms_cdf.png").stat().st_size > 0
    commands = (out / "worst" / "commands.txt").read_text().splitlines()
    assert len(commands) == 6 and all(c.startswith("msv-hil run ") for c in commands)
    summary = (out / "summary.md").read_text()
    assert "| paper |" in summary and "| los-pid |" in summary
    # a worst run re-run as a single scenario gives the campaign's numbers
    worst = commands[0].split()
    single = subprocess.run([sys.executable, "-m", "bridge.cli", *worst[1:]], capture_output=True, text=True,
                            timeout=300)
    assert single.returncode == 0, single.stderr
    m = json.loads((out / "worst" / worst[-1].rsplit("/", 1)[-1] / "metrics.json").read_text())
    i = [k for k in range(len(rows["run"])) if f"run{rows['run'][k]:05d}" in worst[2]
         and rows["controller"][k] == worst[4]][0]
    assert abs(m["rms_position_error_m"] - rows["rms_position_error_m"][i]) <= 1e-9
    assert m["events_u"] == rows["events_u"][i] and m["events_r"] == rows["events_r"][i]


def test_resume_after_the_campaign_is_killed(cluster, tmp_path):
    address, workers, procs = cluster
    path = _write(tmp_path, SMALL.format(duration=5.0))
    out = tmp_path / "out"
    first = procs.start("bridge.cli", "campaign", str(path), "--out", str(out), "--scheduler", address)
    first.wait_for("small: 2/16 runs", timeout=300)
    first.kill9()
    done = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "chunks").glob("*.parquet")}
    assert 1 <= len(done) < 8
    again = subprocess.run([sys.executable, "-m", "bridge.cli", "campaign", str(path), "--out", str(out)],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "--resume" in again.stderr  # never silently over an old campaign
    second = procs.start("bridge.cli", "campaign", str(path), "--out", str(out), "--scheduler", address, "--resume")
    assert second.p.wait(timeout=300) == 0, second.output()
    assert any(f"small: {2 * len(done) + 2}/16 runs" in line for line in second.output())  # started past the done
    for name, stamp in done.items():  # finished chunks were not redone
        p = out / "chunks" / name
        assert (p.stat().st_ino, p.stat().st_mtime_ns) == stamp
    _complete(out)


def test_no_local_worker_outlives_a_killed_campaign(tmp_path):
    path = _write(tmp_path, SMALL.format(duration=5.0))
    with Procs() as procs:
        camp = procs.start("bridge.cli", "campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1")
        camp.wait_for("small: 2/16 runs", timeout=300)
        children = psutil.Process(camp.pid).children(recursive=True)
        assert children  # the local cluster's processes
        camp.kill9()
        _, alive = psutil.wait_procs(children, timeout=120)
        assert not alive, alive


def test_a_killed_worker_loses_no_chunk(cluster, tmp_path):
    address, workers, procs = cluster
    path = _write(tmp_path, SMALL.format(duration=5.0))
    out = tmp_path / "out"
    camp = procs.start("bridge.cli", "campaign", str(path), "--out", str(out), "--scheduler", address)
    camp.wait_for("small: 2/16 runs", timeout=300)
    workers[0].kill9()  # its running chunk is rerun on the other worker
    assert camp.p.wait(timeout=300) == 0, camp.output()
    _complete(out)


def _truncate(chunks):
    p = chunks / "paper-0000002.parquet"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return ["paper-0000002.parquet"]


def _swap(chunks):  # a whole, valid Parquet file, of the same campaign, under another chunk's name
    shutil.copyfile(chunks / "los-pid-0000004.parquet", chunks / "paper-0000004.parquet")
    return ["paper-0000004.parquet"]


def _flip(chunks):  # one byte of a data page changed: the file still parses, its page checksum fails
    p = chunks / "los-pid-0000000.parquet"
    data = bytearray(p.read_bytes())
    data[len(data) // 3] ^= 0x10
    p.write_bytes(bytes(data))
    return ["los-pid-0000000.parquet"]


def test_resume_reruns_each_chunk_file_that_does_not_verify(cluster, finished, tmp_path):
    """Three chunk files damaged three ways, one resume: before, a truncated file was kept and
    the resume died with a pyarrow traceback; a valid file under another chunk's name gave exit
    0 and a table with duplicated and missing rows; a flipped byte went unnoticed."""
    address, _, procs = cluster
    path, done, rows = finished
    out = tmp_path / "out"
    shutil.copytree(done, out, ignore=shutil.ignore_patterns("worst"))
    (out / "runs.parquet").unlink()
    damaged = {name: why for damage, why in ((_truncate, "unreadable"), (_swap, "holds chunk 'los-pid-0000004'"),
                                             (_flip, "unreadable")) for name in damage(out / "chunks")}
    kept = {p.name: p.stat().st_ino for p in (out / "chunks").glob("*.parquet") if p.name not in damaged}
    again = procs.start("bridge.cli", "campaign", str(path), "--out", str(out), "--scheduler", address, "--resume")
    assert again.p.wait(timeout=300) == 0, again.output()
    said = [line for line in again.output() if line.startswith("msv-hil:")]
    assert len(said) == 1 and "3 of 8 chunk files do not verify" in said[0], said
    for name, why in damaged.items():
        assert f"{name} {why}" in said[0], (name, said)
        assert (out / "chunks" / (name + ".rejected")).exists()  # set aside, not deleted
    assert {p.name: p.stat().st_ino for p in (out / "chunks").glob("*.parquet") if p.name not in damaged} == kept
    timing = ("wall_time_s", "steps_per_s")  # the chunk's own wall clock
    again_rows = _complete(out)  # each run once
    assert {k: v for k, v in again_rows.items() if k not in timing} == {k: v for k, v in rows.items() if k not in timing}


def test_verify_chunk_says_why(tmp_path):
    """The checks the damaged files above do not reach: no proof, another campaign's proof,
    the right proof over other runs or another controller's."""
    from bridge.campaign.runner import verify_chunk, write_rows
    want = {"campaign": "c0ffee", "name": "small", "chunk": "paper-0000002", "controller": "paper", "runs": [2, 4]}
    rows = {"run": [2, 3], "controller": ["paper", "paper"], "x": [1.0, 2.0]}
    cases = [(rows, want, None), (rows, None, "carries no proof"),
             (rows, {**want, "campaign": "beef"}, "holds campaign 'beef', not 'c0ffee'"),
             ({**rows, "run": [2, 2]}, want, "does not hold exactly runs 2..3"),
             ({**rows, "controller": ["paper", "periodic"]}, want, "does not hold paper runs only")]
    for i, (table, proof, said) in enumerate(cases):
        path = tmp_path / f"{i}.parquet"
        write_rows(table, path, proof)
        why = verify_chunk(path, want)
        assert why == said if said is None else said in why, (i, why)


def test_final_table_must_hold_exactly_the_campaigns_runs(tmp_path):
    from bridge.campaign import runner
    from bridge.launch import LaunchError
    camp = spec.load(_write(tmp_path, SMALL.format(duration=2.0)))
    pairs = [(c, r) for c in camp.controllers for r in range(camp.runs)]
    runner.check_rows(pa.table({"controller": [c for c, _ in pairs], "run": [r for _, r in pairs]}), camp)
    pairs[3] = pairs[2]  # one run twice, one missing
    with pytest.raises(LaunchError, match="1 duplicated .*1 missing"):
        runner.check_rows(pa.table({"controller": [c for c, _ in pairs], "run": [r for _, r in pairs]}), camp)


# -- a huge grid is walked, never built --------------------------------------------------------
HUGE = """
[campaign]
name = "huge"
scenario = "paper"
controllers = ["paper"]
runs = 100
seed = 1

[set]
"scenario.duration" = 2.0
"scenario.settle_time" = 1.0
""" + "".join(f'\n[vary."{key}"]\ngrid = [{", ".join(str(1 + i / 1000) for i in range(64))}]\nrelative = true\n'
              for key in ("plant.overrides.m", "plant.overrides.I_z", "controller.k11", "controller.k21",
                          "disturbance.scale"))


def test_a_with_key_takes_the_value_at_the_drawn_ones_place(tmp_path):
    """``with`` pairs a choice's (or a grid's) values with another key's: each run's
    estimator.sd_pos is the one written beside its reference, and adding it changes no other
    draw (it draws nothing)."""
    small = SMALL.format(duration=2.0)
    paired = small.replace("period = 150.0}]", "period = 150.0}]\nwith = {\"estimator.sd_pos\" = [0.01, 1.3]}")
    plain = spec.load(_write(tmp_path, small, "plain.toml"))
    camp = spec.load(_write(tmp_path, paired, "paired.toml"))
    kinds = {"circle": 0.01, "figure_eight": 1.3}
    assert {d["reference"]["kind"] for d in camp.draws} == set(kinds)
    for i, (d, p) in enumerate(zip(camp.draws, plain.draws)):
        assert d.pop("estimator.sd_pos") == kinds[d["reference"]["kind"]]
        assert d == p
        assert camp.scenario(i).estimator.sd_pos == kinds[d["reference"]["kind"]]
    grid = paired.replace('[vary."reference"]\nchoice', '[vary."reference"]\ngrid')
    camp = spec.load(_write(tmp_path, grid, "grid.toml"))
    assert [d["estimator.sd_pos"] for d in camp.draws][:4] == [0.01, 1.3, 0.01, 1.3]


def test_a_grid_of_a_billion_points_is_walked_in_bounded_memory(tmp_path):
    """Five grid keys of 64 values (1.07e9 points): before, the product was built in memory
    (a MemoryError traceback after 31.6 s under a 6 GB cap); now each run's point is its index
    in mixed radix, under a 1 GiB address-space cap."""
    path = _write(tmp_path, HUGE)
    probe = ("import itertools, json, resource, sys\n"
             "from bridge.campaign import spec\n"
             "c = spec.load(sys.argv[1])\n"
             "keys = [k for k, _ in c.draws.grid]\n"
             "want = next(itertools.islice(itertools.product(*(v for _, v in c.draws.grid)), 99, None))\n"
             "print(json.dumps({'size': c.draws.grid_size, 'last': [c.draws[99][k] for k in keys], "
             "'want': list(want), 'factors': [c.draws.factors[k] for k in keys], "
             "'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))\n")

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))

    p = subprocess.run([sys.executable, "-c", probe, str(path)], capture_output=True, text=True, timeout=120,
                       preexec_fn=cap)
    assert p.returncode == 0, p.stderr[-2000:]
    got = json.loads(p.stdout)
    assert got["size"] == 64 ** 5
    assert got["last"] == [w * f for w, f in zip(got["want"], got["factors"])]  # itertools.product's order
    assert got["maxrss_kb"] < 400_000, got
