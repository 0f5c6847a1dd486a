"""A private numba CPU target whose machine code is for the architecture's generic CPU
model (x86-64 baseline, no host-specific ISA extensions), so that a cache built on one
machine loads on any other of the same architecture.

numba's own switch for this, NUMBA_CPU_NAME=generic, is read once per process and
changes every numba function in it, the host's included. Here only the kernel's
functions are compiled by a codegen of their own (a JITCPUCodegen whose CPU name and
feature string are fixed); the process-wide numba configuration and the global CPU
target are left as they are. The CPU name is part of numba's cache key
(codegen.magic_tuple()), so the cache entries say "generic" and match on every machine.

`GENERIC` can be switched off (CATHETER_VESSEL_KERNEL_CPU=host) to compare speeds.
"""
import functools
import os

import numba
from numba.core import codegen, cpu, dispatcher, registry, target_extension, typing
from numba.core.compiler_lock import global_compiler_lock

GENERIC = os.environ.get("CATHETER_VESSEL_KERNEL_CPU", "generic") != "host"
NAME = "catheter_vessel_cpu"


class _GenericCodegen(codegen.JITCPUCodegen):
    def _get_host_cpu_name(self):
        return "generic"

    def _get_host_cpu_features(self):
        return ""


class _Context(cpu.CPUContext):
    @global_compiler_lock
    def init(self):
        super().init()
        if GENERIC:
            self._internal_codegen = _GenericCodegen("catheter_vessel.kernel")


class _Target(registry.CPUTarget):
    """The CPU target with its own typing and target contexts (numba's overload
    templates cache their implementations per typing context, and compile them for the
    target of the calling frame: both must be this one's)."""

    @functools.cached_property
    def _toplevel_target_context(self):
        return _Context(self.typing_context, NAME)

    @functools.cached_property
    def _toplevel_typing_context(self):
        return typing.Context()


if NAME in target_extension.target_registry:
    # a second copy of this package in the process (e.g. an FMU's resources/ next to the
    # installed one): numba's registries are process-wide, so share the first copy's target
    CPU = target_extension.target_registry[NAME]
    Dispatcher = target_extension.dispatcher_registry[CPU]
    _target = Dispatcher.targetdescr
else:
    class CPU(target_extension.CPU):
        """numba's CPU target, under its own name: every CPU overload applies to it."""

    _target = _Target(NAME)

    class Dispatcher(dispatcher.Dispatcher):
        targetdescr = _target

    target_extension.target_registry[NAME] = CPU
    target_extension.dispatcher_registry[CPU] = Dispatcher
    target_extension.jit_registry[CPU] = functools.partial(numba.jit, _target=NAME)


FUNCTIONS = []   # every kernel function, in definition order (cache.py compiles them)


def njit(*signatures, inline=False):
    """numba.njit for the kernel: nopython, on the private target, with explicit
    signatures, numpy's floating-point error model (x/0 is inf, as in the reference, not
    ZeroDivisionError), and the GIL released while compiled code runs (instances stepped
    from several threads run their kernels in parallel; the Python around them does not). Nothing is compiled here: cache.load attaches the cache folder (chosen
    at run time) and compiles (or loads) every signature, then forbids new ones, so a
    call with other argument types raises instead of compiling for seconds mid-run.
    inline: numba inlines the function into its callers (constant arguments fold)."""
    def wrap(fn):
        opts = {"nopython": True, "nogil": True, "error_model": "numpy"}
        if inline:
            opts["inline"] = "always"
        d = Dispatcher(py_func=fn, locals={}, targetoptions=opts)
        d.kernel_signatures = signatures
        FUNCTIONS.append(d)
        return d
    return wrap
