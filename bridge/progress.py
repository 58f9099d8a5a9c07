"""Progress display for long work: one line on stderr, redrawn on a terminal."""
from __future__ import annotations

import sys


class Progress:
    """A one-line progress display on stderr (silent when stderr is not a terminal, except at the end)."""

    def __init__(self, label: str):
        self.label = label
        self.tty = sys.stderr.isatty()

    def __call__(self, fraction: float) -> None:
        if self.tty:
            bar = "#" * int(30 * fraction)
            sys.stderr.write(f"\r{self.label:<28} [{bar:<30}] {100 * fraction:5.1f}%")
            sys.stderr.flush()

    def done(self, note: str = "") -> None:
        if self.tty:
            sys.stderr.write("\r" + " " * 70 + "\r")
        sys.stderr.write(f"{self.label:<28} done {note}\n")
