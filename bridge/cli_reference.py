"""docs/cli.md: every program's options, as its own argument parser gives them.

`python -m bridge.cli_reference > docs/cli.md` regenerates the page; a test checks that the
committed page is what the parsers say.
"""
from __future__ import annotations

import argparse
import importlib
import os

# (title, module with a parser() function)
PROGRAMS = (("msv-hil", "bridge.cli"), ("msv-plant", "plant_sim.process"), ("msv-autopilot", "autopilot.process"),
            ("msv-bridge", "bridge.telemetry.publisher"), ("msv-log", "bridge.telemetry.logger"),
            ("python -m bridge.link.faultproxy", "bridge.link.faultproxy"))
WIDTH = "100"
EXIT_STATUS = [
    "## Exit status", "",
    "| status | `msv-hil` | `msv-plant` | the services (`msv-autopilot`, `msv-bridge`, `msv-log`, fault proxy) |",
    "|---|---|---|---|",
    "| 0 | the run completed, and its logs were written | every sample ran, records written | "
    "stopped by SIGTERM (their normal end), records written |",
    "| 1 | the run failed: a process ended or was stopped (SIGSTOP) before its plant was done, or a record, "
    "`.tlog` or telemetry write failed (the run itself then completed and is saved) | its records could "
    "not be written | the same |",
    "| 2 | bad input: scenario file, option (a malformed one too: argparse's error, in one line), zenoh "
    "endpoint or output path (one line naming the file, key or option and "
    "what is accepted); nothing ran and nothing is left behind | bad input | bad input |",
    "| 128 + N | ended by signal N: 130 SIGINT (Ctrl-C), 143 SIGTERM, 129 SIGHUP; every process it "
    "started is stopped; during start-up, before it starts any (its imports take about a second), one line "
    "`msv-hil: interrupted by SIGINT while starting; nothing was started` "
    "| stopped by signal N before the last sample (`plant.json`: `\"complete\": false`) "
    "| msv-autopilot and the fault proxy: SIGINT (130) or SIGHUP (129); msv-bridge and msv-log end "
    "with 0 on any of SIGTERM, SIGINT, SIGHUP |",
    "",
    "A run that did not complete (status 1 or 128 + N) leaves `metrics.json` holding only "
    "`\"complete\": false` and the `reason` (the same line as on stderr), and no figures or time series; "
    "a completed one says `\"complete\": true`. Records, `metrics.json` and `timeseries.csv` are written "
    "to a temporary name and renamed: whole or not at all (a full disk leaves no 0-byte `plant.npz`). "
    "docs/reliability.md says what each fault does.",
]  # argparse wraps to $COLUMNS: fixed, so that the page does not depend on the terminal


def _subcommands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _block(text: str) -> list[str]:
    return ["```text", text.rstrip(), "```", ""]


def markdown() -> str:
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        lines = ["# Command-line reference", "",
                 "Generated from the programs' own argument parsers by `python -m bridge.cli_reference`; "
                 "a test keeps it equal to them.", "", *EXIT_STATUS, ""]
        for title, module in PROGRAMS:
            p = importlib.import_module(module).parser()
            lines += [f"## `{title}`", "", *_block(p.format_help())]
            for name, sub in _subcommands(p).items():
                lines += [f"### `{title} {name}`", "", *_block(sub.format_help())]
        return "\n".join(lines)
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved


if __name__ == "__main__":
    print(markdown(), end="")
