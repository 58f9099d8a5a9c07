"""Per-boat values as arrays: the batch engine keeps one entry per boat in each array, and
`column` gathers a value from every boat's scenario."""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np


def column(items: Sequence, get: Callable) -> np.ndarray:
    """``get(item)`` for every item, as a float array."""
    return np.array([float(get(it)) for it in items], dtype=float)
