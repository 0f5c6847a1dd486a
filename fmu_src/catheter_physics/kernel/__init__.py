"""The compiled path of the physics (numba), beside the numpy reference.

Which one runs is decided once per process (`BACKEND`, with `REASON` saying why):
numba when it is importable and not switched off with CATHETER_VESSEL_KERNEL=numpy;
the numpy reference otherwise. Nothing falls back silently: the choice and its reason
are logged (logger "catheter_physics.kernel": INFO when numba runs or numpy was asked
for, WARNING when numba was wanted but cannot run).

    target.py   the private generic-CPU numba target (the host's numba is left alone)
    banded.py   banded LU factor and solve (LAPACK's dgbtf2/dgbtrs, no scipy)
    cache.py    the shipped on-disk cache: build_cache(dest_dir) at FMU build time,
                load() at run time
    implicit.py the implicit step (solvers/implicit.py) compiled, into per-model buffers
    compiled.py that step as a stepper (../stepper.py); compiled_for(model) below
"""
import logging
import os
import weakref

log = logging.getLogger("catheter_physics.kernel")

ENV = "CATHETER_VESSEL_KERNEL"     # "numpy": the reference; "numba" or unset: compiled


def _choose():
    want = os.environ.get(ENV, "").strip().lower()
    if want == "numpy":
        return "numpy", f"{ENV}=numpy"
    if want not in ("", "numba"):
        log.warning("%s=%r is not 'numba' or 'numpy'; taken as unset", ENV, want)
    try:
        import numba  # noqa: F401
    except ImportError as e:
        return "numpy", f"numba is not importable ({e})"
    return "numba", "numba is importable" + (f" and {ENV}=numba" if want == "numba" else "")


BACKEND, REASON = _choose()
(log.warning if BACKEND == "numpy" and not REASON.startswith(ENV) else log.info)(
    "physics kernel: %s (%s)", BACKEND, REASON)


def build_cache(dest_dir):
    """Compile the kernel for the generic CPU into dest_dir (cache.build_cache)."""
    from .cache import build_cache as build
    return build(dest_dir)


_why = {}   # id(model) -> (weakref to the model, None or why it runs numpy): logged once


def compiled_for(model):
    """A new compiled stepper for `model` (a kernel.compiled.Compiled, its own buffers),
    or None where the numpy reference runs: numba off or missing (BACKEND), parameters the
    kernel does not implement, or numba failing to compile or load (logged once per
    model, with the reason). A stepper's buffers are not for stepping from two threads
    at once: each FMU instance makes its own."""
    key = id(model)
    entry = _why.get(key)
    known = entry is not None and entry[0]() is model
    if known and entry[1] is not None:
        return None
    inst = None
    if BACKEND != "numba":   # said per model too: the import-time line reaches no FMI logger
        why, asked = REASON or "numba does not run here", REASON.startswith(ENV)
    else:
        from .compiled import Compiled, unsupported
        why = unsupported(model.p)
        asked = model.p.solver != "implicit"   # the explicit solver; else a gap of the kernel
    if why:
        if not known:
            (log.info if asked else log.warning)(
                "physics kernel: this model runs on the numpy reference: %s", why)
    else:
        try:
            inst = Compiled(model)
        except Exception as e:   # numba present but unusable here: say so, run numpy
            why = f"{type(e).__name__}: {e}"
            log.error("physics kernel: numba failed (%s); this model runs on the numpy "
                      "reference", why)
    if not known:
        _why[key] = (weakref.ref(model, lambda _, key=key, d=_why: d.pop(key, None)), why)
    return inst
