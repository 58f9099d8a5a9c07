"""Column recorder for time series: cheap appends on the hot path, numpy arrays after."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np


def write_whole(path: str | Path, write: Callable) -> None:
    """``write(file)`` into a temporary file beside ``path``, then renamed to it: the file is
    there whole or not at all (a full disk leaves no 0-byte or cut-off record that could pass
    for a result). An error removes the temporary file and is raised."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_whole(path: str | Path, text: str) -> None:
    write_whole(path, lambda fh: fh.write(text.encode()))


class Recorder:
    def __init__(self, columns: tuple[str, ...]):
        self.columns = columns
        self.rows: list[tuple] = []
        self.add = self.rows.append  # add(row_tuple): one append per sample

    def arrays(self) -> dict[str, np.ndarray]:
        if not self.rows:
            return {c: np.empty(0) for c in self.columns}
        table = np.asarray(self.rows, dtype=float)
        return {c: table[:, i] for i, c in enumerate(self.columns)}

    def save(self, path: str | Path) -> None:
        arrays = self.arrays()
        write_whole(path, lambda fh: np.savez(fh, **arrays))


def load(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
