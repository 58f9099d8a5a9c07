"""A program started ahead and held: `python -m tests.warm MODULE ARGS...` imports MODULE,
prints WARM, and runs its `main(ARGS)` when a line arrives on stdin. A test restarts a
process at an instant of its choosing this way without the interpreter's and the imports'
start-up in between (a second on a quiet machine, several under load, where a real-time
run may be over first); what the program does from `main` on is its own."""
from __future__ import annotations

import importlib
import sys


def run() -> int:
    module = importlib.import_module(sys.argv[1])
    print("WARM", flush=True)
    if not sys.stdin.readline():
        return 1  # the test ended without starting it
    return module.main(sys.argv[2:])


if __name__ == "__main__":
    sys.exit(run())
