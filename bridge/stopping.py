"""How the project's processes stop: the first SIGTERM or SIGINT raises SystemExit(0), so
the `finally` blocks write the records; any later one is ignored, so that a launcher's
SIGTERM arriving after a terminal's Ctrl-C cannot cut the writing short."""
from __future__ import annotations

import signal
import sys


def _stop(*_) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(0)


def exit_on_signals() -> None:
    """Stop this process cleanly on its first SIGTERM or SIGINT."""
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
