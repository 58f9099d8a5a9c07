"""The reference trajectories of many boats at once: each boat's `autopilot.reference` object
(validated by the core, one parameter set per boat, kinds mixed) evaluated by the core's own
kernel, ``reference_at``, in a compiled loop over boats.
``BatchReference(specs)(t)`` -> rows x_r, y_r, xd, yd (a (4, boats) array), bit-equal to each object's ``ref(t)``.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from autopilot.jit import kernel
from autopilot.reference import N_PARAMS, reference_at, reference_from


@kernel
def _evaluate(codes, params, t, out):
    for i in range(codes.shape[0]):
        xr, yr, xd, yd, _, _ = reference_at(codes[i], params[i], t)
        out[0, i] = xr
        out[1, i] = yr
        out[2, i] = xd
        out[3, i] = yd


class BatchReference:
    def __init__(self, specs: Sequence[Mapping[str, Any]]):
        objs = [reference_from(s) for s in specs]
        self.codes = np.array([o.code for o in objs], dtype=np.int64)
        self.params = np.zeros((len(objs), N_PARAMS))
        for row, o in zip(self.params, objs):
            row[:len(o.params)] = o.params

    def __call__(self, t: float) -> np.ndarray:
        out = np.empty((4, len(self.codes)))
        _evaluate(self.codes, self.params, float(t), out)
        return out
