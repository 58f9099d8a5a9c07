"""How the project's processes stop.

Children of the launcher: `die_with_launcher` (each program's first call) asks the kernel
to SIGKILL the process when the launcher ends, however it ends (kill -9 included:
PR_SET_PDEATHSIG), and exits at once if the launcher is already gone.

A program's loop: the first SIGTERM, SIGINT or SIGHUP raises SystemExit, so the `finally`
blocks write the records; any later one is ignored, so that a second signal cannot cut
the writing short; a signal inside a `WHOLE` block stops the process at the block's end
(a datagram the link has sent is counted before the process stops). The exit status is
128 + the signal's number (130 for SIGINT), or 0
for a signal that is the program's normal end (`normal_end`: SIGTERM for the services
the launcher stops). `finishing()` ignores them all from then on (work done, records
being written). Processes whose work runs in threads (zenoh callbacks) wait on an Event
the signals set instead.

A command's start-up (`quiet_start_up`, the first thing `msv-hil` does, before its
imports take their second or so): a stop signal ends it with one line and 128 + the
signal's number; nothing has been started yet.

The launcher: `interrupt_on_signals` turns the first SIGINT, SIGTERM or SIGHUP into
`Interrupted` (a KeyboardInterrupt) and ignores later ones, so that stopping the
children is never cut short. The records a process writes at its end include its peak
memory.
"""
from __future__ import annotations

import ctypes
import gc
import os
import resource
import signal
import sys
import threading
from typing import Callable

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
LAUNCHER_ENV = "MSV_HIL_LAUNCHER_PID"  # set by bridge.launch.Children: the pid its children die with
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_launcher() -> None:
    """If the launcher started this process: have the kernel SIGKILL it when the launcher
    ends (PR_SET_PDEATHSIG, kept across exec); exit now if the launcher ended before."""
    launcher = os.environ.get(LAUNCHER_ENV)
    if launcher is None or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != int(launcher):  # the launcher died between our fork and the prctl
        os._exit(1)


def _ignore(*_) -> None:
    """A later signal. (Not SIG_IGN: one already delivered but not yet handled would then
    raise OSError "ignored due to race condition" in the middle of the writing.)"""


def finishing() -> None:
    """From now on every stop signal is ignored: the work is done, the records are being written."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _ignore)


class _Whole:
    """``with WHOLE:`` a block that a stop signal must not cut in two (a datagram sent and
    its count): a stop that arrives inside it is held, and the block's end stops the
    process. Cheap (no system call): the signal handler itself looks at ``depth``. Only the
    main thread's blocks count: Python runs signal handlers in the main thread, so only it
    can be cut, and only its SystemExit ends the process (another thread's block does nothing)."""

    __slots__ = ("depth", "held")

    def __init__(self):
        self.depth = 0
        self.held: int | None = None  # the exit status of a stop held for the block's end

    def __enter__(self) -> None:
        if threading.get_ident() == _MAIN_THREAD:
            self.depth += 1

    def __exit__(self, *_) -> None:
        if threading.get_ident() != _MAIN_THREAD:
            return
        self.depth -= 1
        if self.depth == 0 and self.held is not None:
            status, self.held = self.held, None
            sys.exit(status)


_MAIN_THREAD = threading.main_thread().ident


WHOLE = _Whole()


def exit_on_signals(normal_end: tuple[int, ...] = ()) -> None:
    """Stop this process cleanly on its first SIGTERM, SIGINT or SIGHUP: SystemExit with
    status 0 for a signal in `normal_end`, else 128 + its number; inside a ``WHOLE`` block,
    at the block's end."""
    def stop(signum, _frame):
        finishing()
        status = 0 if signum in normal_end else 128 + signum
        if WHOLE.depth:
            WHOLE.held = status
            return
        sys.exit(status)

    for sig in STOP_SIGNALS:
        signal.signal(sig, stop)


def event_on_signals() -> threading.Event:
    """An Event that SIGTERM, SIGINT and SIGHUP set, for a process that stops by waiting on it."""
    stop = threading.Event()
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: stop.set())
    return stop


class Interrupted(KeyboardInterrupt):
    """The launcher was asked to stop by signal `signum`; it exits with `status` (128 + signum)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.status = 128 + signum


def interrupt_on_signals() -> dict:
    """The launcher's handlers: the first stop signal raises Interrupted, later ones are
    ignored. Returns the handlers replaced (for `restore`). Main thread only."""
    def first(signum, _frame):
        finishing()
        raise Interrupted(signum)

    return {sig: signal.signal(sig, first) for sig in STOP_SIGNALS}


def quiet_start_up(program: str) -> None:
    """Until `interrupt_on_signals` takes over: SIGINT, SIGTERM or SIGHUP ends the program
    with one line (`PROGRAM: interrupted by SIGINT while starting; nothing was started`) and
    status 128 + the signal's number, instead of a traceback from whatever import it cut.
    A signal the caller ignores (nohup) stays ignored."""
    def early(signum, _frame):
        os.write(2, f"{program}: interrupted by {signal.Signals(signum).name} while starting; "
                    "nothing was started\n".encode())
        os._exit(128 + signum)

    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, early)


def restore(handlers: dict) -> None:
    for sig, handler in handlers.items():
        signal.signal(sig, handler)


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


def leaving(status: int) -> int:
    """A program's last step, its work done and written: `status`, once every object is in the
    collector's permanent generation (gc.freeze), so that the interpreter's collections at exit
    do not walk them. In a process that has loaded numba's kernels (an autopilot; a launcher
    that computed its metrics) they took 0.5-1.5 s of every exit, which whatever stops the
    process waits out. Objects are still freed by their reference counts, files flushed and
    closed, atexit handlers run; only cyclic garbage is left to the end of the process."""
    gc.freeze()
    return status


def saved(program: str, what: str, write: Callable[[], None], status: int) -> int:
    """Write a process's records on its way out (its last step: `leaving`): its `status`, or
    1 where it was 0 and the write failed (one line on stderr, `PROGRAM: cannot write WHAT: reason`)."""
    try:
        write()
    except OSError as exc:
        print(f"{program}: cannot write {what}: {exc.strerror or exc}", file=sys.stderr)
        return leaving(status or 1)
    return leaving(status)
