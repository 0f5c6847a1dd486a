"""`jit`: the one way the 3D stages are compiled (numba), or run uncompiled.

The 3D step is written once, as plain functions on float64 arrays. Where the planar
kernel's process-wide choice (kernel.BACKEND: numba importable and not switched off with
CATHETER_VESSEL_KERNEL=numpy) says numba, each function is numba.njit'ed (nopython,
numpy's error model, cached on disk); otherwise the same source runs as Python, and the
fallback is logged once (logger catheter_physics.spatial: INFO where numpy was asked for,
WARNING where numba cannot be imported).
"""
import logging
from types import FunctionType

from .. import kernel

log = logging.getLogger("catheter_physics.spatial")
COMPILED = kernel.BACKEND == "numba"
if COMPILED:
    import numba
else:
    (log.info if kernel.REASON.startswith(kernel.ENV) else log.warning)(
        "3D physics runs uncompiled (Python): %s", kernel.REASON)


def jit(fn):
    """numba.njit(fn) (nopython, error_model numpy: x/0 is inf as in Python's numpy, not an
    exception; cache=True), or fn itself where numba does not run."""
    if not COMPILED:
        return fn
    return numba.njit(cache=True, error_model="numpy", nogil=True)(fn)


def laws(module, names):
    """The planar one-point laws `names` of a stage module, through `jit` from their one
    definition: each is a copy of the function whose globals are the module's with the
    named laws replaced by their compiled form, so a law that calls another (next_mode
    calls in_cone) calls the compiled one. A dict by name; where numba does not run, the
    module's own functions."""
    if not COMPILED:
        return {name: getattr(module, name) for name in names}
    scope = dict(vars(module))
    for name in names:
        fn = getattr(module, name)
        scope[name] = jit(FunctionType(fn.__code__, scope, name, fn.__defaults__))
    return {name: scope[name] for name in names}
