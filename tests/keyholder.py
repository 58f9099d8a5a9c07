"""A stand-in launcher for tests/test_run_key.py: holds a run key in DIR until it is killed.

    python -m tests.keyholder DIR        prints `KEY PATH` once the key file is written
"""
from __future__ import annotations

import signal
import sys

from bridge.link.wire import run_key

if __name__ == "__main__":
    with run_key(sys.argv[1]) as path:
        print("KEY", path, flush=True)
        signal.pause()
