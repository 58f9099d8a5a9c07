"""How the project's processes stop: the first SIGTERM or SIGINT raises SystemExit(0), so
the `finally` blocks write the records; any later one is ignored, so that a launcher's
SIGTERM arriving after a terminal's Ctrl-C cannot cut the writing short."""
from __future__ import annotations

import signal
import sys


def _ignore(*_) -> None:
    """A later signal. (Not SIG_IGN: one already delivered but not yet handled would then
    raise OSError "ignored due to race condition" in the middle of the writing.)"""


def _stop(*_) -> None:
    signal.signal(signal.SIGTERM, _ignore)
    signal.signal(signal.SIGINT, _ignore)
    sys.exit(0)


def exit_on_signals() -> None:
    """Stop this process cleanly on its first SIGTERM or SIGINT."""
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
