"""Docs stay true to the code: generated pages match, and the cheap commands in them run."""
from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.scenario import markdown
from tests.runs import what_runs

ROOT = Path(__file__).resolve().parent.parent


def test_scenarios_page_is_generated_from_the_schema():
    assert (ROOT / "docs" / "scenarios.md").read_text() == markdown()


def _shell_blocks(path: Path) -> list[str]:
    text = path.read_text()
    return [line.strip() for block in re.findall(r"```sh\n(.*?)```", text, re.S) for line in block.splitlines()
            if line.strip() and not line.startswith("#")]


def test_readme_gives_exactly_two_setup_commands():
    cmds = _shell_blocks(ROOT / "README.md")
    assert len(cmds) == 2
    assert "pip install" in cmds[0] and "msv-hil run" in cmds[0]
    assert "pip install" in cmds[1] and "pytest" in cmds[1]
    test_command = cmds[1].split("&&", 1)[1].strip()
    assert test_command.startswith("python3 -m pytest")
    assert test_command in (ROOT / ".ci" / "run").read_text().splitlines()  # CI runs the README's command


CHEAP = [p for p in sorted((ROOT / "docs").glob("*.md")) if _shell_blocks(p)]
AT_ONCE = 3  # runs at a time: the main job (lockstep, CPU) beside the real-time ones (mostly waiting on the clock)


def _cheap_args(cmd: str) -> list[str] | None:
    """The `msv-hil` arguments a command of a ```sh block runs as (with --duration and
    --settle-time shortened to 3 s and 1 s, a `run` without its comparison run unless the page
    asks for one: the README's main job flies that; no --out: tests/runs.py gives a fresh one);
    None: left to the reader."""
    if not cmd.startswith("msv-hil ") or " bench" in cmd:
        return None
    args = shlex.split(cmd)[1:]
    if "--out" in args:
        i = args.index("--out")
        del args[i:i + 2]
    for option, short in (("--duration", "3"), ("--settle-time", "1")):  # a shortened run still settles
        if args[0] in ("run", "compare"):
            if option in args:
                i = args.index(option) + 1
                args[i] = str(min(float(args[i]), float(short)))
            else:
                args += [option, short]
    if args[0] == "run" and "--compare" not in args:
        args += ["--compare", "none"]
    if args[0] in ("run", "compare") and "inprocess" not in args and "--gcs" not in args:
        args += ["--no-gcs"]  # no test vessel in a ground station the developer has open
    return args


def _readme_main_job() -> list[str]:
    main_job = _shell_blocks(ROOT / "README.md")[0].split("&&", 1)[1].strip()
    return shlex.split(main_job)


@pytest.fixture(scope="module")
def doc_runs(tmp_path_factory, msv_hil_runs):
    """The README's main job as written and every docs page's `msv-hil` commands, AT_ONCE at a
    time (the main job first, the longest): {"readme": (its directory, its result), page name:
    [(command, result), ...]}. A page's command that runs what the README's main job runs
    (equal arguments, --out aside) is that run, un-shortened; the others are the session's
    runs (`msv_hil_runs`): two commands that run the same, or a command and a test, are one run."""
    from concurrent.futures import ThreadPoolExecutor

    readme_dir = tmp_path_factory.mktemp("readme")
    readme = _readme_main_job()
    assert readme[0] == "msv-hil"
    with ThreadPoolExecutor(AT_ONCE) as pool:  # each run stopped by subprocess.run's timeout at worst
        main_job = pool.submit(subprocess.run, [sys.executable, "-m", "bridge.cli", *readme[1:]], cwd=readme_dir,
                               capture_output=True, text=True, timeout=600)
        pages: dict[str, list] = {}
        for page in CHEAP:
            for cmd in _shell_blocks(page):
                args = _cheap_args(cmd)
                if args is None:
                    continue
                as_written = shlex.split(cmd)[1:]
                if as_written[0] == "run" and what_runs(as_written) == what_runs(readme[1:]):
                    pages.setdefault(page.name, []).append((cmd, main_job))  # the main job, as written
                else:
                    pages.setdefault(page.name, []).append((cmd, pool.submit(msv_hil_runs.run, args)))
        readme_result = main_job.result()
        done = {page: [(cmd, f.result()) for cmd, f in runs] for page, runs in pages.items()}
    return {"readme": (readme_dir, readme_result),
            **{page: [(cmd, r if isinstance(r, subprocess.CompletedProcess) else r[0]) for cmd, r in runs]
               for page, runs in done.items()}}


@pytest.mark.parametrize("page", CHEAP, ids=[p.name for p in CHEAP])
def test_cheap_doc_commands_run(page, doc_runs):
    """Every `msv-hil` command in a ```sh block of docs/ runs as written (with --duration
    and --settle-time shortened to 3 s and 1 s, a `run` without its comparison run unless the
    page asks for one: the README's main job flies that; --out in a temporary directory;
    one that runs what the main job runs is the main job's run); other commands are left to
    the reader."""
    for cmd, r in doc_runs.get(page.name, []):
        assert r.returncode == 0, f"{page.name}: {cmd}\n{r.stderr[-2000:]}"


def test_readme_main_job_runs_as_written(doc_runs):
    """The README's main job (its msv-hil part; the install is what CI just did), in a fresh directory."""
    args = _readme_main_job()
    tmp_path, r = doc_runs["readme"]
    assert r.returncode == 0, r.stderr[-2000:]
    out = tmp_path / args[args.index("--out") + 1]
    for name in ("metrics.json", "timeseries.csv", "hil.tlog"):
        assert (out / name).exists() and str(out / name).split(str(tmp_path) + "/")[1] in r.stdout
    assert len(list((out / "figures").glob("*.png"))) == 7


def test_benchmarks_page_is_the_bench_output():
    """docs/benchmarks.md is what `msv-hil bench` renders from the committed benchmarks.json,
    and the figures it shows are committed beside it."""
    import json

    from bridge.benchmarks.suite import report
    results = json.loads((ROOT / "docs" / "benchmarks.json").read_text())
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    assert page == report(results)
    for fig in re.findall(r"\]\((figures/[^)]+\.png)\)", page):
        assert (ROOT / "docs" / fig).exists(), fig


def test_cli_page_is_generated_from_the_parsers():
    from bridge.cli_reference import markdown
    assert (ROOT / "docs" / "cli.md").read_text() == markdown()
