"""Docs stay true to the code: generated pages match, and the cheap commands in them run."""
from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.scenario import markdown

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
    assert "python3 -m pytest -q" in (ROOT / ".ci" / "run").read_text()


CHEAP = [p for p in sorted((ROOT / "docs").glob("*.md")) if _shell_blocks(p)]


@pytest.mark.parametrize("page", CHEAP, ids=[p.name for p in CHEAP])
def test_cheap_doc_commands_run(page, tmp_path):
    """Every `msv-hil` command in a ```sh block of docs/ runs as written (with --duration
    and --settle-time shortened to 3 s and 1 s, a `run` without its comparison run unless the
    page asks for one: the README's main job flies that; --out in a temporary directory);
    other commands are left to the reader."""
    for cmd in _shell_blocks(page):
        if not cmd.startswith("msv-hil ") or " bench" in cmd:
            continue
        args = shlex.split(cmd)[1:]
        if "--out" in args:
            args[args.index("--out") + 1] = str(tmp_path / "out")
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
        r = subprocess.run([sys.executable, "-m", "bridge.cli", *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"{page.name}: {cmd}\n{r.stderr[-2000:]}"


def test_readme_main_job_runs_as_written(tmp_path):
    """The README's main job (its msv-hil part; the install is what CI just did), in a fresh directory."""
    main_job = _shell_blocks(ROOT / "README.md")[0].split("&&", 1)[1].strip()
    args = shlex.split(main_job)
    assert args[0] == "msv-hil"
    r = subprocess.run([sys.executable, "-m", "bridge.cli", *args[1:]], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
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
