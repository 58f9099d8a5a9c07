"""Column recorder for time series: cheap appends on the hot path, numpy arrays after."""
from __future__ import annotations

from pathlib import Path

import numpy as np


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
        np.savez(path, **self.arrays())


def load(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
