"""The reference trajectories of many boats: each boat's `autopilot.reference` object (validated
by the core, one parameter set per boat, kinds mixed) as a row of ``codes`` and ``params``, which
the campaign engine's compiled loop evaluates with the core's own kernel,
``reference_at(codes[i], params[i], t)``, bit-equal to the object's ``ref(t)``.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from autopilot.reference import N_PARAMS, reference_from


class BatchReference:
    """``codes`` (boats,) and ``params`` (boats, N_PARAMS): each boat's reference."""

    def __init__(self, specs: Sequence[Mapping[str, Any]]):
        objs = [reference_from(s) for s in specs]
        self.codes = np.array([o.code for o in objs], dtype=np.int64)
        self.params = np.zeros((len(objs), N_PARAMS))
        for row, o in zip(self.params, objs):
            row[:len(o.params)] = o.params
