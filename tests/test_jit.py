"""autopilot.jit's cache stamp: numba checks a cached kernel against its own file only, so the
stamp of every kernel's cache covers all the files whose code a kernel may compile in (every
kernel's and every jitable function's), and changes with any of them."""
from __future__ import annotations

import inspect
import os

import bridge.campaign.engine  # noqa: F401  (imports every kernel and jitable function of the batch engine)
from autopilot import jit


def _file(fn) -> str:
    return os.path.abspath(inspect.getsourcefile(fn))


def test_every_kernel_and_jitable_function_is_in_the_stamp():
    files = jit._kernel_files()
    kernels = {_file(k.fn) for k in jit._KERNELS}
    jitables = {_file(fn) for fn, _ in jit._JITABLE}
    assert jitables and any("plant_sim" in f for f in jitables)  # the plant core's RK4 is compiled in
    assert kernels <= set(files) and jitables <= set(files)


def test_the_stamp_changes_with_any_of_its_files():
    files = jit._kernel_files()
    stamp = jit._stamp(files)
    assert jit._stamp(dict(files)) == stamp
    for path in sorted(files)[:3] + [_file(jit._JITABLE[0][0])]:
        edited = dict(files)
        edited[path] = files[path] + b"\n# an edit\n"
        assert jit._stamp(edited) != stamp, path


def test_kernels_run_without_reference_counting():
    """Every kernel is compiled with numba's reference counting off (the module docstring):
    the batch engine's loop and the single run's law both run in that form."""
    import numpy as np

    from autopilot.rbf import gaussians
    out = np.zeros(3)
    gaussians(np.array([0.0, 1.0, 2.0]), 1.0, 1.0, out, 0)  # any call compiles them all
    assert out[1] == 1.0 and out[0] == out[2] == float(np.exp(-1.0))
    assert jit._KERNELS and all(k.compiled is not None for k in jit._KERNELS)
    for k in jit._KERNELS:
        assert k.compiled.targetoptions.get("_nrt") is False, k.__name__
