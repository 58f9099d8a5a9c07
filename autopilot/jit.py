"""Compiled kernels: the autopilot core's equations are plain scalar functions compiled by
numba, so that one implementation runs both a single boat (called once per sample) and a
campaign's batch (a compiled loop over boats, `bridge.campaign.control`).

``kernel`` is ``numba.njit`` with the on-disk cache (a process loads the compiled code
instead of compiling it again) and without fast-math: the arithmetic is IEEE, in the
order written, with libm's exp/tanh/atan2, so a kernel's result equals the same
expressions evaluated in CPython bit for bit.
"""
from __future__ import annotations

import numba

kernel = numba.njit(cache=True, nogil=True)


@kernel
def store(out, values):
    """``out[j] = values[j]`` for a tuple of floats (a kernel's signals)."""
    for j in range(len(values)):
        out[j] = values[j]
