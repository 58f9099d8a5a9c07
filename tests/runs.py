"""Completed `msv-hil` runs shared by the tests of a session that only read them (conftest's
`msv_hil_runs`): two tests whose arguments mean the same run (equal after msv-hil's own
parser, --out aside) get the one run, made by whichever asks first."""
from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path


def what_runs(args: list[str]) -> dict:
    """What msv-hil makes of `args`, but where it writes: two commands equal in this run the same."""
    from bridge.cli import parser
    return {k: v for k, v in vars(parser().parse_args(args)).items() if k != "out"}


class MsvHilRuns:
    def __init__(self, tmp_path_factory):
        self.factory = tmp_path_factory
        self.lock = threading.Lock()
        self.runs: dict[str, dict] = {}

    def run(self, args: list[str], timeout: float = 600) -> tuple[subprocess.CompletedProcess, Path]:
        """`msv-hil ARGS --out DIR` (DIR a fresh directory's `out`), or the same run made before:
        its result and DIR. Safe from several threads (one run per meaning, the others wait)."""
        assert "--out" not in args, args
        key = repr(what_runs([*args, "--out", "x"]))
        with self.lock:
            entry = self.runs.setdefault(key, {"lock": threading.Lock()})
        with entry["lock"]:
            if "result" not in entry:
                out = self.factory.mktemp("msv-hil") / "out"
                entry["result"] = subprocess.run([sys.executable, "-m", "bridge.cli", *args, "--out", str(out)],
                                                 capture_output=True, text=True, timeout=timeout)
                entry["out"] = out
            return entry["result"], entry["out"]
