"""Compiled kernels: the autopilot core's equations are plain scalar functions compiled by
numba, so that one implementation runs both a single boat (called once per sample) and a
campaign's batch (a compiled loop over boats, `bridge.campaign.control`).

``@kernel`` compiles with ``numba.njit`` with the on-disk cache (a process loads the compiled
code instead of compiling it again) and without fast-math: the arithmetic is IEEE, in the
order written, with libm's exp/tanh/atan2, so a kernel's result equals the same expressions
evaluated in CPython bit for bit.

numba is imported when a kernel is first called, not when a module is imported: a process
that never runs one (the plant, msv-bridge, msv-log, the launcher until it computes metrics)
does not pay numba's import (a few tenths of a second). On that first call every kernel
becomes a numba dispatcher and each module's global names of kernels are rebound to the
dispatchers, so that kernels calling kernels compile as one program.
"""
from __future__ import annotations

import gc

_KERNELS: list["Kernel"] = []


class Kernel:
    """A function compiled on first use; calling it calls the compiled form."""

    def __init__(self, fn, signature: str | None = None):
        self.fn = fn
        self.signature = signature
        self.compiled = None
        self.__name__ = fn.__name__
        self.__doc__ = fn.__doc__
        self.__wrapped__ = fn
        _KERNELS.append(self)

    def __call__(self, *args):
        compiled = self.compiled
        if compiled is None:
            _compile_all()
            compiled = self.compiled
        return compiled(*args)


def _no_blas() -> None:
    raise ImportError("the autopilot's kernels use no linear algebra")


def _start_numba():
    """numba, told that its kernels here need no BLAS: its start would otherwise import
    scipy.linalg (about 0.4 s of a process's start) only to look for one."""
    import numba
    try:
        import numba.np.linalg
        numba.np.linalg.ensure_blas = _no_blas
    except (ImportError, AttributeError):  # another numba: its own check runs
        pass
    return numba


def _compile_all() -> None:
    numba = _start_numba()

    for k in _KERNELS:
        if k.compiled is None:
            options = dict(cache=True, nogil=True)
            k.compiled = (numba.njit(k.signature, **options) if k.signature else numba.njit(**options))(k.fn)
    for k in _KERNELS:
        names = k.fn.__globals__
        for name, value in list(names.items()):
            if isinstance(value, Kernel):
                names[name] = value.compiled
    # numba's objects (typing contexts, dispatchers, loaded libraries: hundreds of thousands) live
    # as long as the process: out of the collector's way (gc.freeze), so that neither a full
    # collection during a run nor the interpreter's collections at exit walk them (those took
    # 0.5-1.5 s of every exit of a process that had loaded the kernels)
    gc.freeze()


def kernel(fn=None, *, signature: str | None = None):
    """``@kernel``, or ``@kernel(signature="float64(float64)")`` for a kernel that Python code
    calls with numbers of any type: its one signature is loaded with the others, and an int
    is converted to it rather than compiled for (a compile in the middle of a run)."""
    if fn is None:
        return lambda f: Kernel(f, signature)
    return Kernel(fn)


@kernel
def store(out, values):
    """``out[j] = values[j]`` for a tuple of floats (a kernel's signals)."""
    for j in range(len(values)):
        out[j] = values[j]
