"""Start project processes for tests and stop each by its pid; read their output by lines, on events."""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time

import psutil

from bridge.launch import Children

CHILDREN = ("autopilot.process", "plant_sim.process", "bridge.link.faultproxy")


class Proc:
    """A child process whose stdout and stderr lines are collected by threads, so a test
    can wait for a given line (an event) instead of sleeping."""

    def __init__(self, module: str, *args: str, cwd=None, new_session: bool = False, stdin: bool = False):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen([sys.executable, "-m", module, *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, env=env, cwd=cwd,
                                  stdin=subprocess.PIPE if stdin else None,  # for tests.warm's go
                                  start_new_session=new_session)  # its own group, as a terminal gives
        self.pid = self.p.pid
        self.lines: queue.Queue[tuple[str, str]] = queue.Queue()
        self.seen: list[tuple[str, str]] = []
        for name, stream in (("out", self.p.stdout), ("err", self.p.stderr)):
            threading.Thread(target=self._pump, args=(name, stream), daemon=True).start()

    def _pump(self, name, stream):
        for line in stream:
            self.lines.put((name, line.rstrip("\n")))
        self.lines.put((name, None))

    def wait_for(self, text: str, timeout: float = 30.0) -> str:
        """Block until a line containing `text` appears on stdout or stderr; return it."""
        for _, line in self.seen:
            if line and text in line:
                return line
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no line with {text!r} from pid {self.pid} in {timeout} s; seen: {self.seen[-10:]}")
            try:
                name, line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            self.seen.append((name, line))
            if line is not None and text in line:
                return line

    def output(self, stream: str = "err") -> list[str]:
        """Every line of `stream` ("out" or "err") up to the process's end (call after it ended)."""
        ended = sum(1 for _, line in self.seen if line is None)
        while ended < 2:
            name, line = self.lines.get(timeout=10)
            self.seen.append((name, line))
            ended += line is None
        return [line for name, line in self.seen if name == stream and line is not None]

    def go(self) -> None:
        """A `tests.warm` process: run its program now."""
        self.p.stdin.write("go\n")
        self.p.stdin.flush()

    def kill9(self) -> None:
        if self.p.poll() is None:
            os.kill(self.pid, signal.SIGKILL)
        self.p.wait()

    def stop(self, timeout: float = 10.0) -> int:
        Children.stop(self.p, timeout)
        return self.p.returncode


class Procs:
    """Context manager: every Proc started through it is stopped at exit, by pid."""

    def __init__(self):
        self.all: list[Proc] = []

    def start(self, module: str, *args: str, **kw) -> Proc:
        p = Proc(module, *args, **kw)
        self.all.append(p)
        return p

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for p in reversed(self.all):
            p.stop()


def children_up(launcher, out, timeout: float = 60.0, needs: tuple[str, ...] = CHILDREN) -> list[psutil.Process]:
    """The launcher's children, once one of each of `needs` runs and the plant has logged link
    traffic to out/hil.tlog (neither has an event to wait on: both are read until so)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert launcher.p.poll() is None, launcher.output("err")
        try:
            kids = psutil.Process(launcher.pid).children(recursive=True)
            lines = [" ".join(k.cmdline()) for k in kids]
        except psutil.NoSuchProcess:
            continue
        tlog = out / "hil.tlog"
        if all(any(name in line for line in lines) for name in needs) and tlog.exists() and tlog.stat().st_size:
            return kids
        time.sleep(0.05)
    raise TimeoutError(f"children of {launcher.pid} not all up in {timeout} s")


def alive(kids: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for k in kids:
        try:
            if k.is_running() and k.status() != psutil.STATUS_ZOMBIE:
                out.append(k)
        except psutil.NoSuchProcess:
            pass
    return out


def mentioning(path) -> list[int]:
    """Processes whose command line names `path` (every child of a run names its output directory)."""
    found = []
    for p in psutil.process_iter(["pid", "cmdline"]):
        if any(str(path) in a for a in (p.info["cmdline"] or [])) and p.pid != os.getpid():
            found.append(p.pid)
    return found
