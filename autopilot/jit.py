"""Compiled kernels: the autopilot core's equations are plain scalar functions compiled by
numba, so that one implementation runs both a single boat (called once per sample) and a
campaign's batch (a compiled loop over boats, `bridge.campaign.engine._fly`).

``@kernel`` compiles with ``numba.njit`` with the on-disk cache (a process loads the compiled
code instead of compiling it again) and without fast-math: the arithmetic is IEEE, in the
order written, with libm's exp/tanh/atan2, so a kernel's result equals the same expressions
evaluated in CPython bit for bit.

numba is imported when a kernel is first called, not when a module is imported: a process
that never runs one (the plant, msv-bridge, msv-log, the launcher until it computes metrics)
does not pay numba's import (a few tenths of a second). On that first call every kernel
becomes a numba dispatcher and each module's global names of kernels are rebound to the
dispatchers, so that kernels calling kernels compile as one program.

Kernels are compiled without numba's reference counting of arrays (``_nrt=False``): a
kernel allocates no array and keeps none beyond its call (it reads and writes the arrays its
caller passes, which the caller holds), so counting the references of every array view a
kernel makes or passes on (an atomic increment and decrement each) did nothing but cost:
over 1,000 boats of a campaign's batch the controller took 1.29 us a boat-step with it
and 0.69 us without, the plant's RK4 0.57 and 0.36 us, and a single in-process run is
about 18 % faster (docs/architecture.md). A kernel that needs an array of its own fails to
compile, with numba's message.

``jitable(fn)`` lets kernels call a plain-Python function of a package that must not import
numba (the plant core's RK4, `bridge.campaign.plant`): numba compiles it into the kernels
that call it, and Python calls it as it is.

numba's cache checks only the source file of the kernel it loads; a kernel compiled with a
kernel or a jitable function of another file would outlive an edit of that file. So the
cache of every kernel here is stamped with the contents of all the files whose code a kernel
may hold together (every module of the two cores, the bridge's kernel modules, and the wire
module whose conversions the batch compiles in, ``_ALSO``): one edit
recompiles them all, once.
"""
from __future__ import annotations

import gc
import hashlib
import os

_KERNELS: list["Kernel"] = []
_JITABLE: list = []
_started = False


class Kernel:
    """A function compiled on first use; calling it calls the compiled form."""

    def __init__(self, fn, signature: str | None = None, inline: bool = False):
        self.fn = fn
        self.signature = signature
        self.inline = inline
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


_MARKS = (b"@kernel", b"jitable(")
_CORES = ("autopilot", "plant_sim")  # their plain functions may be compiled into kernels (jitable)
# other modules whose plain functions are compiled into kernels: the wire's conversions of the
# sensors' messages (bridge.campaign.sensing)
_ALSO = (os.path.join("bridge", "link", "wire.py"),)


def _kernel_files() -> dict[str, bytes]:
    """The source files whose code a kernel may hold, with their contents: every module of the
    pure cores, the other modules of the project that define kernels or jitable functions, and
    those of ``_ALSO``.
    Found by reading the packages, so the set does not depend on what is imported."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = {}
    for package in ("autopilot", "plant_sim", "bridge"):
        for folder, _, names in os.walk(os.path.join(root, package)):
            for name in names:
                if name.endswith(".py"):
                    path = os.path.join(folder, name)
                    with open(path, "rb") as f:
                        text = f.read()
                    if package in _CORES or any(m in text for m in _MARKS) or \
                            os.path.relpath(path, root) in _ALSO:
                        out[path] = text
    return out


def _stamp(files: dict[str, bytes]) -> str:
    digest = hashlib.sha256()
    for path in sorted(files):
        digest.update(path.encode() + b"\0" + files[path] + b"\0")
    return digest.hexdigest()


def _stamp_every_kernel_file() -> None:
    """Put a cache locator first that stamps a kernel's cache with all the kernel files."""
    from numba.core import caching

    files = _kernel_files()
    stamp = _stamp(files)

    class KernelFiles(caching.InTreeCacheLocator):
        @classmethod
        def from_function(cls, py_func, py_file):
            if os.path.abspath(py_file) not in files:
                return None
            return super().from_function(py_func, py_file)

        def get_source_stamp(self):
            return stamp

    caching.CacheImpl._locator_classes.insert(0, KernelFiles)


def _register(fn, inline: bool) -> None:
    from numba.extending import register_jitable
    register_jitable(inline="always" if inline else "never")(fn)


def jitable(fn, *, inline: bool = False):
    """Let kernels call ``fn`` (plain Python, of a module that never imports numba): compiled
    into them when they compile (``inline`` as for ``kernel``). Returns ``fn`` itself."""
    _JITABLE.append((fn, inline))
    if _started:
        _register(fn, inline)
    return fn


def _compile_all() -> None:
    global _started
    numba = _start_numba()
    if not _started:
        _started = True
        import warnings

        from numba.core.errors import NumbaIRAssumptionWarning
        # the inliner's SSA check is pedantic about the names it renames
        warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)
        _stamp_every_kernel_file()
        for fn, inline in _JITABLE:
            _register(fn, inline)

    for k in _KERNELS:
        if k.compiled is None:
            options = dict(cache=True, nogil=True, _nrt=False,  # no reference counting: module docstring
                           inline="always" if k.inline else "never")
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


def kernel(fn=None, *, signature: str | None = None, inline: bool = False):
    """``@kernel``, or ``@kernel(signature="float64(float64)")`` for a kernel that Python code
    calls with numbers of any type: its one signature is loaded with the others, and an int
    is converted to it rather than compiled for (a compile in the middle of a run).
    ``inline=True``: a small kernel that other kernels call is compiled into each caller (numba's
    IR inlining; a call costs about as much as the body), at some compile time per call site."""
    if fn is None:
        return lambda f: Kernel(f, signature, inline)
    return Kernel(fn)


@kernel(inline=True)
def store(out, values):
    """``out[j] = values[j]`` for a tuple of floats (a kernel's signals)."""
    for j in range(len(values)):
        out[j] = values[j]
