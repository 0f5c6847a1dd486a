"""Where the kernel's compiled code lives between processes, and how it gets there.

numba compiles the kernel in 7-11 s of CPU; its on-disk cache (an index `.nbi` and one
object file `.nbc` per function and signature) makes that a load of a few hundred ms. A
freshly extracted FMU misses numba's default cache (it sits next to the source, keyed by
its path), so the FMU ships its own, built with the FMU:

    build_cache(resources / "numba_cache")     # at build time (build_fmu.py)
    load()                                     # at run time, before the first step

The shipped entries are for the generic CPU model (target.py), so they load on any
machine of the architecture. At run time the cache folder is, in this order:
$CATHETER_VESSEL_KERNEL_CACHE; the shipped folder (resources/numba_cache, next to this
package in the FMU) if it is writable; else a copy of it in the user's cache folder
($XDG_CACHE_HOME or ~/.cache, /catheter-vessel/); with no shipped cache, the user's cache
folder. A miss (another numba or Python version, a changed source, a folder that cannot
be read) still works: the kernel compiles (seconds) and the log says why; the entries are
written where the folder is writable, and a folder that is not only costs the compile
again next time.
"""
import hashlib
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import llvmlite
import numba
from numba.core import caching, sigutils

from . import banded, implicit, target  # noqa: F401  (their functions register in target.FUNCTIONS)

log = logging.getLogger("catheter_physics.kernel")

MANIFEST = "catheter_kernel_cache.json"
# resources/numba_cache in the FMU, where build_fmu's renaming of the resources' top-level
# names (modules unique per build) gives it the package's suffix: numba_cache_<tag> beside
# catheter_physics_<tag>
SHIPPED = (Path(__file__).resolve().parents[2]
           / ("numba_cache" + __name__.split(".")[0].removeprefix("catheter_physics")))

_folder = None     # the folder the kernel's caches point at (set by _attach)
_loaded = None     # load()'s report, once per process


def _versions():
    return {"numba": numba.__version__, "llvmlite": llvmlite.__version__,
            "python": "%d.%d" % sys.version_info[:2], "cpu": "generic" if target.GENERIC else "host"}


# the kernel's modules, and those it takes laws and constants from (implicit.LAW_MODULES:
# their functions compiled in, their constants as literals)
_KERNEL_STAMP = hashlib.sha256(b"".join(f.read_bytes() for f in (
    *sorted(Path(__file__).parent.glob("*.py")),
    *sorted({Path(m.__file__) for m in implicit.LAW_MODULES})))).hexdigest()


class _Locator(caching._CacheLocator):
    """The chosen folder; freshness by the content of the kernel's source files (not
    their paths or mtimes, which extraction changes)."""

    def __init__(self, py_func, py_file):
        self._lineno = py_func.__code__.co_firstlineno

    def get_cache_path(self):
        return str(_folder)

    def get_source_stamp(self):
        # all of _KERNEL_STAMP's files: functions inline callees from other modules
        # (banded.py into implicit.py), target.py holds the compile options and codegen,
        # and numba's own key (signature, CPU, bytecode) covers none of them
        return _KERNEL_STAMP

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        return cls(py_func, py_file)

    def ensure_cache_path(self):
        os.makedirs(_folder, exist_ok=True)


class _Impl(caching.CompileResultCacheImpl):
    _locator_classes = [_Locator]


class _Cache(caching.FunctionCache):
    _impl_class = _Impl

    def load_overload(self, sig, target_context):
        try:
            return super().load_overload(sig, target_context)
        except OSError as e:   # a folder that cannot be read: a miss, compiled
            log.warning("numba kernel: cannot read the cache in %s (%s)", _folder, e)
            return None

    def save_overload(self, sig, data):
        try:
            super().save_overload(sig, data)
        except OSError as e:   # a read-only folder: this process still runs, compiled
            log.warning("numba kernel: cannot write the cache in %s (%s); the next process "
                        "compiles again", _folder, e)


def _attach(folder):
    global _folder
    _folder = Path(folder)
    for d in target.FUNCTIONS:
        d._cache = _Cache(d.py_func)


def _compile(d, sig) -> bool:
    """d compiled for sig: loaded from the folder or compiled (False), or already in this
    process (True). A function compiled before (build_cache, load, or a parent process
    this one was forked from: the paper's worker pools) is not compiled again: numba
    refuses it after disable_compile ("compilation disabled"), and it needs nothing."""
    args, _ = sigutils.normalize_signature(sig)
    if tuple(args) in d.overloads:
        return True
    d.compile(sig)
    return False


def _compile_all():
    """Compile (or load) every kernel function's signatures. Returns (hits, misses,
    present) as lists of function names: loaded from the cache, compiled, already
    compiled in this process."""
    hits, misses, present = [], [], []
    for d in target.FUNCTIONS:
        for sig in d.kernel_signatures:
            before = sum(d.stats.cache_hits.values())
            if _compile(d, sig):
                present.append(d.py_func.__name__)
            else:
                (hits if sum(d.stats.cache_hits.values()) > before else misses).append(d.py_func.__name__)
        if d.kernel_signatures:     # helpers (no signature) compile with their callers
            d.disable_compile()
    return hits, misses, present


def _writable(folder):
    try:
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


def user_folder():
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "catheter-vessel"


def choose_folder(shipped=SHIPPED):
    """The run-time cache folder (module docstring) and a sentence on why it is that."""
    env = os.environ.get("CATHETER_VESSEL_KERNEL_CACHE")
    if env:
        return Path(env), "CATHETER_VESSEL_KERNEL_CACHE"
    if not (shipped / MANIFEST).is_file():
        # numba's cache entries name the module they were compiled in: one folder per
        # package name (an FMU's per-build catheter_physics_<tag>, or the plain package)
        return user_folder() / "kernel" / __name__.split(".")[0], f"no shipped cache in {shipped}"
    if _writable(shipped):
        return shipped, "the shipped cache"
    # a read-only FMU folder: the same files in the user's cache, keyed by their content
    digest = hashlib.sha256()
    for f in sorted(shipped.iterdir()):
        digest.update(f.name.encode() + f.read_bytes())
    copy = user_folder() / ("fmu-" + digest.hexdigest()[:16])
    try:
        if not (copy / MANIFEST).is_file():
            copy.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=copy.name, dir=copy.parent))
            for f in shipped.iterdir():
                shutil.copy2(f, tmp / f.name)
            tmp.chmod(0o755)
            try:
                os.replace(tmp, copy)       # atomic: another process may be doing the same
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
        return copy, f"{shipped} is read-only: a copy in the user cache folder"
    except OSError as e:
        return shipped, f"{shipped} is read-only and the user cache folder is not usable ({e})"


def _miss_reason(folder, misses=()):
    """Why the functions `misses` (dispatchers) were not loaded from folder: no cache
    there yet, one built with other versions or from another source of the kernel, or
    (the manifest matching) entries not written yet."""
    try:
        built = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return f"no cache in {folder} yet: the first run there"
    now = {**_versions(), "source": _KERNEL_STAMP}
    diff = [f"{k} {built.get(k)} -> {v}" for k, v in now.items() if k != "source" and built.get(k) != v]
    if diff:
        return "cache built with " + ", ".join(diff)
    if built.get("source") != _KERNEL_STAMP:
        return "the kernel's source changed since the cache was built"
    absent = [d.py_func.__name__ for d in misses if not os.path.exists(d._cache._cache_file._index_path)]
    if absent:
        return f"no entries yet for {', '.join(absent)} (another process may be writing them)"
    return "entries present but not loadable (a partly written or foreign cache)"


def load(folder=None):
    """Point the kernel at its cache folder and compile or load every function, once per
    process. Returns {folder, why, hits, misses, present, seconds}; a miss is logged
    (WARNING)."""
    global _loaded
    if _loaded is not None:
        return _loaded
    why = "given"
    if folder is None:
        folder, why = choose_folder()
    t0 = time.perf_counter()
    _attach(folder)
    hits, misses, present = _compile_all()
    dt = time.perf_counter() - t0
    missed = [d for d in target.FUNCTIONS if d.kernel_signatures and d.py_func.__name__ in misses]
    _loaded = dict(folder=str(folder), why=why, hits=hits, misses=misses, present=present, seconds=dt)
    if misses:
        log.warning("numba kernel: %d of %d functions were not in the cache %s (%s; %s): "
                    "compiled in %.1f s", len(misses), len(hits) + len(misses) + len(present),
                    folder, why, _miss_reason(folder, missed), dt)
        if _writable(folder):
            _write_manifest(folder)
    elif hits:
        log.info("numba kernel: %d functions loaded from %s (%s) in %.2f s%s", len(hits), folder, why,
                 dt, f", {len(present)} already compiled in this process" if present else "")
    else:
        log.info("numba kernel: %d functions already compiled in this process", len(present))
    return _loaded


def _write_manifest(folder):
    fns = sorted({f"{d.py_func.__module__}.{d.py_func.__qualname__}" for d in target.FUNCTIONS})
    (Path(folder) / MANIFEST).write_text(json.dumps({**_versions(), "source": _KERNEL_STAMP, "functions": fns},
                                                    indent=1) + "\n")


def build_cache(dest_dir):
    """Compile every kernel function for the generic CPU and write numba's cache (index
    and object files, and a manifest of the versions it was built with) into dest_dir,
    e.g. an FMU's resources/numba_cache. Returns the files written."""
    if not target.GENERIC:
        raise RuntimeError("build_cache needs the generic CPU model: unset CATHETER_VESSEL_KERNEL_CPU")
    dest = Path(dest_dir)
    dest.mkdir(parents=True, exist_ok=True)
    _attach(dest)
    for d in target.FUNCTIONS:
        for sig in d.kernel_signatures:
            _compile(d, sig)
            # (re)write the entry: one compiled earlier in this process, or loaded from
            # another folder, is not saved by compile()
            args, _ = sigutils.normalize_signature(sig)
            d._cache.save_overload(sig, d.overloads[tuple(args)])
        if d.kernel_signatures:
            d.disable_compile()
    _write_manifest(dest)
    return sorted(dest.iterdir())
