"""The kernel's shipped numba cache (kernel/cache.py, kernel/target.py): built once, it
loads in a fresh process from a freshly copied package (new paths, new mtimes), for the
generic CPU, without touching the host's numba configuration; a miss (another numba
version) and a read-only folder still work, and say so in the log."""
import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from catheter_physics.kernel import cache

PKG = Path(__file__).resolve().parents[1] / "fmu_src" / "catheter_physics"

CHILD = textwrap.dedent("""
    import json, logging, os, sys
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    sys.path.insert(0, sys.argv[1])
    import numpy as np
    import numba
    from catheter_physics.kernel import banded, cache
    rep = cache.load()
    lu = np.empty((30, 19)); piv = np.empty(30, np.int64)
    ab = np.zeros((13, 30)); ab[6] = 2.0; ab[7] = 1.0
    banded.load(lu, ab, 6, 6); info = banded.factor(lu, piv, 6, 6)
    x = np.ones(30); banded.solve(lu, piv, 6, 6, x)
    host = numba.njit(lambda v: v + 1)
    host(1)
    rep.update(info=int(info), x0=float(x[0]), x29=float(x[29]),
               host_cpu=host.overloads[next(iter(host.overloads))].library.codegen.magic_tuple()[1],
               config_cpu=numba.config.CPU_NAME, env_cpu=os.environ.get("NUMBA_CPU_NAME"))
    print(json.dumps(rep))
""")


def child(resources, env=None):
    r = subprocess.run([sys.executable, "-c", CHILD, str(resources)], capture_output=True, text=True,
                       env={**os.environ, **(env or {})}, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


@pytest.fixture(scope="module")
def fmu_resources(tmp_path_factory):
    """A package copy with a cache built from it, as build_fmu.py ships them."""
    res = tmp_path_factory.mktemp("resources")
    shutil.copytree(PKG, res / "catheter_physics", ignore=shutil.ignore_patterns("__pycache__"))
    build = textwrap.dedent("""
        import sys; sys.path.insert(0, sys.argv[1])
        from catheter_physics import kernel
        kernel.build_cache(sys.argv[2])
    """)
    subprocess.run([sys.executable, "-c", build, str(PKG.parent), str(res / "numba_cache")], check=True, timeout=600)
    return res


def copy_of(src, dst):
    shutil.copytree(src, dst)          # new path, new mtimes: what extracting an FMU does
    return dst


def test_fresh_copy_loads_everything_from_the_shipped_cache(fmu_resources, tmp_path):
    res = copy_of(fmu_resources, tmp_path / "fmu" / "resources")
    rep, log = child(res)
    assert rep["misses"] == [] and len(rep["hits"]) >= 3
    assert rep["folder"] == str(res / "numba_cache") and rep["why"] == "the shipped cache"
    assert rep["info"] == 0 and rep["x0"] == pytest.approx(x_expected(0)) and rep["x29"] == pytest.approx(x_expected(29))
    assert "functions loaded from" in log
    # the host's numba is left as it was: its own code is for the host CPU
    assert rep["config_cpu"] is None and rep["env_cpu"] is None and rep["host_cpu"] != "generic"
    manifest = json.loads((res / "numba_cache" / cache.MANIFEST).read_text())
    assert manifest["cpu"] == "generic"


def x_expected(i):
    import numpy as np
    A = 2.0 * np.eye(30) + np.eye(30, k=-1)
    return float(np.linalg.solve(A, np.ones(30))[i])


def test_other_numba_version_is_a_logged_miss_that_still_works(fmu_resources, tmp_path):
    res = copy_of(fmu_resources, tmp_path / "resources")
    folder = res / "numba_cache"
    for nbi in folder.glob("*.nbi"):            # what another numba version's index looks like
        data = nbi.read_bytes()
        version_len = len(pickle.dumps(pickle.loads(data), protocol=-1))
        nbi.write_bytes(pickle.dumps("0.0.0", protocol=-1) + data[version_len:])
    m = json.loads((folder / cache.MANIFEST).read_text())
    (folder / cache.MANIFEST).write_text(json.dumps({**m, "numba": "0.0.0"}))
    rep, log = child(res)
    assert rep["hits"] == [] and len(rep["misses"]) >= 3 and rep["info"] == 0
    assert rep["x0"] == pytest.approx(x_expected(0))
    assert "WARNING" in log and "numba 0.0.0 -> " in log and "compiled in" in log
    # the writable folder now holds this version's entries: the next process loads them
    rep2, _ = child(res)
    assert rep2["misses"] == []


def test_read_only_shipped_cache_is_copied_to_the_user_cache(fmu_resources, tmp_path, monkeypatch):
    shipped = copy_of(fmu_resources, tmp_path / "resources") / "numba_cache"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("CATHETER_VESSEL_KERNEL_CACHE", raising=False)
    real = cache._writable
    monkeypatch.setattr(cache, "_writable", lambda d: Path(d) != shipped and real(d))
    folder, why = cache.choose_folder(shipped)
    assert folder.parent == tmp_path / "xdg" / "catheter-vessel" and "read-only" in why
    assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in shipped.iterdir())
    # a second process finds the same copy
    assert cache.choose_folder(shipped)[0] == folder
    # and a fresh process pointed at it loads everything from it
    rep, _ = child(shipped.parent, {"CATHETER_VESSEL_KERNEL_CACHE": str(folder)})
    assert rep["misses"] == [] and rep["folder"] == str(folder)


def test_unwritable_folder_still_runs(fmu_resources, tmp_path):
    """A miss in a folder that cannot be written: compiled, logged, no crash."""
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    rep, log = child(fmu_resources, {"CATHETER_VESSEL_KERNEL_CACHE": str(blocker / "cache")})
    assert rep["info"] == 0 and len(rep["misses"]) >= 3
    assert "cannot write the cache" in log and "compiled in" in log


def test_load_after_build_in_one_process_and_its_forks(fmu_resources, tmp_path):
    """What build_cache leaves in its process (every function compiled, compile()
    disabled; here made by loading a built cache, seconds instead of a compile), then
    the kernel's own load and a step, in that process and in a forked worker (the
    paper's inertia runs forked from a process that had built the FMU): no "compilation
    disabled" (numba refuses compile() after disable_compile, even for a signature it
    has), the step on numba."""
    code = textwrap.dedent("""
        import json, logging, multiprocessing, shutil, sys
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
        sys.path.insert(0, sys.argv[1])
        import catheter_physics as cp
        from catheter_physics import kernel
        from catheter_physics.kernel import cache
        shutil.copytree(sys.argv[1] + "/numba_cache", sys.argv[2] + "/built")
        cache._attach(sys.argv[2] + "/built")
        cache._compile_all()        # build_cache's end state, without writing a cache

        def run(_=None):
            model = cp.build_model(cp.Params())
            s = cp.initial_state(model)
            for _ in range(5):
                s, out = cp.step(model, s, cp.Inputs(), 1e-3)
            return kernel.compiled_for(model) is not None, out["proximal.x"]

        with multiprocessing.get_context("fork").Pool(1) as pool:
            forked = pool.map(run, [0])[0]
        here = run()
        print(json.dumps({"here": here, "forked": list(forked), "present": cache.load()["present"]}))
    """)
    r = subprocess.run([sys.executable, "-c", code, str(fmu_resources), str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert "numba failed" not in r.stderr and "compilation disabled" not in r.stderr, r.stderr
    assert rep["here"] == [True, pytest.approx(5e-6)] and rep["forked"] == rep["here"]
    assert len(rep["present"]) >= 3      # load() found them compiled, compiled nothing


def test_a_miss_says_what_happened(tmp_path):
    """The miss's reason (issue 25 item 7): no cache yet (a fresh clone's first run), a
    cache of other versions, one from another source of the kernel or its law modules, or
    entries not written yet beside a current manifest: not 'the source changed' for all."""
    from types import SimpleNamespace as NS
    fn = NS(py_func=NS(__name__="step"), _cache=NS(_cache_file=NS(_index_path=str(tmp_path / "step.nbi"))))
    assert "no cache in" in cache._miss_reason(tmp_path, [fn]) and "first run" in cache._miss_reason(tmp_path, [fn])
    cache._write_manifest(tmp_path)
    assert cache._miss_reason(tmp_path, [fn]) == "no entries yet for step (another process may be writing them)"
    (tmp_path / "step.nbi").write_bytes(b"")
    assert "not loadable" in cache._miss_reason(tmp_path, [fn])
    m = json.loads((tmp_path / cache.MANIFEST).read_text())
    (tmp_path / cache.MANIFEST).write_text(json.dumps({**m, "source": "0" * 64}))
    assert cache._miss_reason(tmp_path, [fn]) == "the kernel's source changed since the cache was built"
    (tmp_path / cache.MANIFEST).write_text(json.dumps({**m, "numba": "0.0.0"}))
    assert cache._miss_reason(tmp_path, [fn]).startswith("cache built with numba 0.0.0 -> ")
