"""How the project's processes stop: the first SIGTERM or SIGINT raises SystemExit(0), so
the `finally` blocks write the records; any later one is ignored, so that a launcher's
SIGTERM arriving after a terminal's Ctrl-C cannot cut the writing short. Processes whose
work runs in threads (zenoh callbacks) wait on an Event the signals set instead. The
records a process writes at its end include its peak memory."""
from __future__ import annotations

import resource
import signal
import sys
import threading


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


def event_on_signals() -> threading.Event:
    """An Event that SIGTERM and SIGINT set, for a process that stops by waiting on it."""
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def peak_rss_kib() -> int:
    """This program's peak resident memory so far (KiB): VmHWM of its own address space.
    (getrusage's ru_maxrss survives exec, so a child started by a bigger launcher would
    report the launcher's peak.)"""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # no procfs: the best there is
