"""The command line of the CatheterVessel project: every command's arguments, in one place.

    catheter-vessel COMMAND ...      (console script; also `harness COMMAND ...`)
    python -m harness COMMAND ...    (the same)

Each command is two functions here, `_args_<name>(parser)` adding its arguments and
`cmd_<name>(args)` calling the library (harness.* modules, which hold no command-line
code) and printing; the COMMANDS table lists them. Adding a command: write the two
functions and add a row.

Messages: results go to stdout; errors go to stderr as one line `error: ...` (warnings
`warning: ...`), never as a traceback for a mistake of the user's.

Exit codes:
  0  done; every check the command makes passed
  1  the command ran but something failed: a scenario outside its tolerances, a run the
     FMU refused or that crashed, a cross-check problem
  2  bad input: a usage error, a bad scenario/sweep/trial file, an unknown name, a missing
     file or FMU
  3  an optional dependency is missing (the message names the extra to install)
  130 interrupted (Ctrl-C)
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from . import paths

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_MISSING = 0, 1, 2, 3

# optional packages -> the extra that installs them (pyproject.toml)
EXTRA_OF_MODULE = {"matplotlib": "plots", "PIL": "plots", "libcosimpy": "cosim",
                   "dask": "sweep", "distributed": "sweep", "pyarrow": "sweep"}
# exception classes meaning "bad input" (exit 2) and "a run failed" (exit 1), by module:
# looked up only in modules that the command imported, so that this one imports nothing
USER_ERRORS = {"harness.scenario": ["ScenarioError"], "harness.sweep.spec": ["SweepError"],
               "harness.simulate": ["SimulationError"], "harness.trials": ["TrialDataError"],
               "harness.vessels": ["VesselImportError"]}
RUN_ERRORS = {"harness.cosim.engines": ["EngineFailed"], "harness.child": ["ChildFailed"]}


class UsageError(ValueError):
    """A command-line mistake found after parsing (exit 2)."""


def _error(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr)


def _fmu_arg(value) -> Path:
    """--fmu: must name an existing file (checked before any work starts)."""
    p = Path(value)
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"{value}: no such FMU file")
    return p


def _add_fmu(p, what="FMU to run") -> None:
    p.add_argument("--fmu", type=_fmu_arg, metavar="FILE",
                   help=f"{what} (default: {paths.shown(paths.DEFAULT_FMU)}, rebuilt unless it "
                        "records the default build of the present sources)")


def _add_jobs(p) -> None:
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: one per core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _need(*modules: str) -> None:
    """Fail early (exit 3, naming the extra) if an optional module that the command will
    import, maybe only in a child process, is not installed."""
    import importlib.util

    from .plotstyle import MissingExtra

    for m in modules:
        try:
            found = importlib.util.find_spec(m) is not None
        except ValueError:  # in sys.modules as None: imports of it fail
            found = False
        if not found:
            raise MissingExtra(m, EXTRA_OF_MODULE[m])


def _default_in_checkout(rel: str):
    """A default output path inside the checkout, or None (then the option is required)."""
    return None if paths.ROOT is None else paths.ROOT / rel


# ---- build ---------------------------------------------------------------------------
def _args_build(p) -> None:
    p.add_argument("build_args", nargs="*", metavar="OPTION",
                   help="build_fmu.py's options, passed on: --links N, --out PATH, --vessel "
                        "CSV, --drive, --profile, --doc (`build --help` lists them); without "
                        f"--out, into {paths.shown(paths.BUILD)}/ under a name of the options "
                        "(CatheterVessel_n50.fmu)")


def cmd_build(a) -> int:
    import build_fmu

    argv = [*a.build_args, "--dir", str(paths.BUILD)]   # the default file names, there
    sys.argv[0] = "catheter-vessel build"  # build_fmu's usage line
    return int(build_fmu.main(argv) or 0)


# ---- run -------------------------------------------------------------------------------
def _args_run(p) -> None:
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario file (docs/scenarios.md), folder of them, or the name of "
                        "one of the project's (e.g. paper_TT_a05; models/scenarios also "
                        "names the shipped folder in an install)")
    p.add_argument("--all", action="store_true",
                   help="every shipped scenario (models/scenarios), with any named")
    p.add_argument("--list", action="store_true",
                   help="list the shipped scenarios and sweeps by name, and stop")
    _add_fmu(p)
    p.add_argument("--out", type=Path, default=paths.BUILD / "results",
                   help=f"folder for the result CSVs and summary.json "
                        f"(default {paths.shown(paths.BUILD / 'results')})")
    _add_jobs(p)
    p.add_argument("--update-reference", action="store_true",
                   help="write each result as the scenario's regression golden instead of "
                        "comparing (models/reference/README.md)")


def cmd_run(a) -> int:
    from . import compare, run

    if a.list:
        for kind, folder in (("scenarios", paths.SCENARIOS), ("sweeps", paths.SWEEPS)):
            names = sorted(f.stem for f in folder.glob("*.json"))
            print(f"{kind} ({paths.shown(folder)}): {' '.join(names)}")
        return EXIT_OK
    scenarios = [*a.scenarios, *([paths.SCENARIOS] if a.all else [])]
    if not scenarios:
        raise UsageError("run: name a scenario, a file or a folder, or give --all")
    summary = run.run(scenarios, a.fmu, a.out, a.jobs, not a.no_progress,
                      a.update_reference)
    rows = summary["scenarios"]
    print(compare.format_table(rows, summary["units"]))
    for s in rows:
        if s["status"] == "ERROR":
            print(f"\n{s['scenario']}: {s['error']}")
    print("\n" + run.count_line(rows) + f"; results in {a.out}")
    return EXIT_FAILED if any(s["status"] in ("FAIL", "ERROR") for s in rows) else EXIT_OK


# ---- paper -----------------------------------------------------------------------------
def _args_paper(p) -> None:
    from . import paper

    p.add_argument("--out", type=Path, required=True, help="report folder")
    p.add_argument("--alphas", type=int, nargs="+", default=list(paper.ALPHAS), metavar="DEG",
                   help=f"bend angles to run (default {' '.join(map(str, paper.ALPHAS))})")
    variants = [v for v in paper.VARIANTS if v != "baseline"]
    p.add_argument("--variants", nargs="*", default=variants, choices=variants,
                   help="variants besides the baseline (default: all)")
    p.add_argument("--inertia-window", type=float, default=paper.INERTIA["window"],
                   metavar="S", help="time window of the density variant's inertia runs "
                   f"(explicit solver, library; default {paper.INERTIA['window']:g} s, "
                   "0.4 s costs ~20 CPU minutes)")
    _add_fmu(p)
    _add_jobs(p)


def cmd_paper(a) -> int:
    _need("matplotlib", "PIL")
    from . import paper

    return paper.main(a)


# ---- validation ----------------------------------------------------------------------------
def _args_validation(p) -> None:
    p.add_argument("--out", type=Path, required=True,
                   help="report file (e.g. docs/validation.md); its figures go to the folder "
                        "of the same name without .md")
    p.add_argument("--build-dir", type=Path, default=Path("build"), metavar="DIR",
                   help="where the per-n FMUs are built (default build/)")


def cmd_validation(a) -> int:
    from . import validation

    validation.report(a.out, a.build_dir)
    print(f"wrote {a.out}")
    return EXIT_OK


# ---- identify / apparatus ----------------------------------------------------------------
def _args_identify(p) -> None:
    from .identify import BALL_RADIUS_MM, D_WINDOW_MM

    p.add_argument("trials_dir", help="folder with trials.csv and one CSV per trial "
                                      "(models/trials/README.md)")
    p.add_argument("--out", required=True, type=Path,
                   help="output folder (tables, fit.json, .ssv, plots, report.md)")
    p.add_argument("--E", type=float, default=0.4, metavar="MPA",
                   help="Young's modulus for the Eq. 11 comparison, MPa (default 0.4)")
    p.add_argument("--R-c", type=float, default=BALL_RADIUS_MM, metavar="MM",
                   help="contact radius R_c for Eq. 11, mm (default 0.5, the ball)")
    p.add_argument("--d-window", type=float, default=D_WINDOW_MM, metavar="MM",
                   help="max d_n, d_t also up to this descent y, mm (Figs. 10-11: 0.2)")
    p.add_argument("--method", choices=("eiv", "ls"), default="eiv",
                   help="eiv: errors-in-variables reduction (default); ls: the earlier "
                        "least-squares one")


def cmd_identify(a) -> int:
    _need("matplotlib")  # before the reduction, not after it
    from . import identify, identify_report

    result = identify.identify(a.trials_dir, a.d_window, a.method)
    paths_ = identify.write_outputs(result, a.out, a.E, a.R_c)
    paths_["report"] = identify_report.write_report(result, a.out, a.E, a.R_c)
    k, s, d = result["K_v"], result["mu_s"], result["mu_d"]
    print(f"K_v = {k['K_v']:.4g} N/mm^1.5 (95% CI {k['ci'][0]:.4g}..{k['ci'][1]:.4g}; "
          f"rms residual {k['rms_N']:.3g} N); Eq. 11: "
          f"{identify.hertz_K_v(a.E, a.R_c):.4g} N/mm^1.5")
    for name, f in (("mu_s", s), ("mu_d", d)):
        if "error" in f:
            print(f"{name}: not identified: {f['error']}")
            continue
        print(f"{name} = {f['a']:.4g} + ({f['b_per_deg']:.4g})*alpha_deg  ({f['n']} trials; "
              f"intercept 95% CI {f['ci_a'][0]:.4g}..{f['ci_a'][1]:.4g})")
    for r in result["table"][~result["table"]["slides"]]:
        print(f"never slides: {r['file']} (alpha {r['alpha_deg']:g}): mu_s >= {r['mu_max']:.4g}")
    for p in paths_.values():
        print(f"wrote {p}")
    return EXIT_OK


def _args_identify_coverage(p) -> None:
    from .coverage import DEFAULT_SEED

    p.add_argument("--datasets", type=int, required=True, help="datasets per noise model (>= 2)")
    p.add_argument("--out", required=True, type=Path,
                   help="output folder (report.md, summary.json, datasets.csv, plots)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help=f"base noise seed (default {DEFAULT_SEED})")
    p.add_argument("--boot", type=int, default=499,
                   help="bootstrap resamples per K_v interval (default 499)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--models", default=None,
                   help="comma-separated indices into coverage.MODELS to run (default: all)")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite report.md and the plots from OUT/datasets.csv (no new runs)")


def cmd_identify_coverage(a) -> int:
    from . import coverage

    if a.report_only:
        path, _ = coverage.rerender(a.out)
        print(f"wrote {path}")
        return EXIT_OK
    if a.datasets < 2 or a.boot < 2 or a.workers < 1:
        raise UsageError("--datasets and --boot must be >= 2, --workers >= 1")
    command = (f"python -m harness identify-coverage --datasets {a.datasets} --out {a.out}"
               + (f" --seed {a.seed}" if a.seed != coverage.DEFAULT_SEED else "")
               + (f" --boot {a.boot}" if a.boot != 499 else "")
               + (f" --workers {a.workers}" if a.workers != 1 else "")
               + (f" --models {a.models}" if a.models else ""))
    try:
        models = None if a.models is None else [int(x) for x in a.models.split(",")]
    except ValueError:
        raise UsageError(f"--models {a.models!r}: comma-separated integers") from None
    if models is not None and not all(0 <= m < len(coverage.MODELS) for m in models):
        raise UsageError(f"--models {a.models!r}: indices 0..{len(coverage.MODELS) - 1}")
    path, summary = coverage.study(a.datasets, a.out, command, a.seed, a.boot, a.workers, models)
    for r in summary:
        if r["param"] in ("K_v", "mu_d_a"):
            print(f"{r['model']:>20} {r['method']:>4} {r['param']:>7}: bias "
                  f"{100 * r['bias_rel']:+.3f} %, coverage {100 * r['coverage']:.1f} ± "
                  f"{100 * r['coverage_mc']:.1f} %")
    print(f"wrote {path}")
    return EXIT_OK


def _args_apparatus(p) -> None:
    from .apparatus import KT_RATIO, PAPER_ALPHAS

    p.add_argument("--kv", type=float, required=True, metavar="N_PER_MM1.5",
                   help="contact stiffness K_v of F_n = K_v d_n^1.5, N/mm^1.5 "
                        "(1 N/mm^1.5 = 31622.78 N/m^1.5)")
    p.add_argument("--mu-s", required=True, metavar="A[,B]",
                   help="static friction: constant A or line A + B*alpha_deg")
    p.add_argument("--mu-d", required=True, metavar="A[,B]",
                   help="kinetic friction: constant A or line A + B*alpha_deg (<= mu_s)")
    p.add_argument("--alphas", default=",".join(f"{x:g}" for x in PAPER_ALPHAS),
                   metavar="DEG,...", help="specimen slopes, deg (default the paper's "
                                           "5,8,12,15,20,25)")
    p.add_argument("--specimens", type=int, default=3, help="trials per alpha (default 3)")
    p.add_argument("--noise", type=float, default=0.0, metavar="REL",
                   help="relative measurement noise (std/reading) on F_a, F_v, and on y, theta "
                        "unless --noise-y-mm / --noise-theta-deg are given (default 0)")
    p.add_argument("--noise-y-mm", type=float, default=None, metavar="MM",
                   help="absolute sensor noise (std) on y, mm, instead of the relative one")
    p.add_argument("--noise-theta-deg", type=float, default=None, metavar="DEG",
                   help="absolute sensor noise (std) on theta, deg, instead of the relative one")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--kt-ratio", type=float, default=KT_RATIO, metavar="C_T",
                   help=f"tangential specimen stiffness c_t*K_v*sqrt(d_n) (1 = Mindlin "
                        f"half-space; default {KT_RATIO:g})")
    p.add_argument("--depth", type=float, default=1.0, metavar="MM", help="descent, mm (default 1)")
    p.add_argument("--speed", type=float, default=1.0, metavar="MM_PER_S",
                   help="descent speed, mm/s (default 1)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="sampling rate (default 1000)")
    p.add_argument("--out", required=True, help="trial folder to write")


def cmd_apparatus(a) -> int:
    from . import apparatus

    try:
        mu_s, mu_d = apparatus.parse_mu(a.mu_s), apparatus.parse_mu(a.mu_d)
        alphas = [float(x) for x in a.alphas.split(",")]
    except ValueError as e:
        raise UsageError(str(e)) from None
    command = shlex.join(["python", "-m", "harness", "apparatus", "--kv", f"{a.kv:g}",
                          "--mu-s", a.mu_s, "--mu-d", a.mu_d, "--alphas", a.alphas,
                          "--specimens", str(a.specimens), "--noise", f"{a.noise:g}",
                          *(["--noise-y-mm", f"{a.noise_y_mm:g}"] if a.noise_y_mm is not None
                            else []),
                          *(["--noise-theta-deg", f"{a.noise_theta_deg:g}"]
                            if a.noise_theta_deg is not None else []),
                          "--seed", str(a.seed), "--kt-ratio", f"{a.kt_ratio:g}",
                          "--depth", f"{a.depth:g}", "--speed", f"{a.speed:g}",
                          "--rate", f"{a.rate:g}", "--out", str(a.out)])
    try:
        apparatus.generate(a.out, a.kv, mu_s, mu_d, alphas, a.specimens, a.noise, a.seed,
                           a.kt_ratio, a.depth, a.speed, a.rate, command, a.noise_y_mm,
                           a.noise_theta_deg)
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {len(alphas) * a.specimens} trials to {a.out}")
    return EXIT_OK


# ---- crosscheck ----------------------------------------------------------------------------
def _args_crosscheck(p) -> None:
    p.add_argument("--out", type=Path, required=True, help="cross-check repository root")
    p.add_argument("--scenario", default="paper_EE_a05",
                   help="scenario with a regression golden (default paper_EE_a05)")
    _add_fmu(p, "FMU to export")


def cmd_crosscheck(a) -> int:
    from . import crosscheck

    problems = crosscheck.export(a.out, a.scenario, a.fmu)
    return EXIT_FAILED if problems else EXIT_OK


# ---- cosim ---------------------------------------------------------------------------------
def _args_cosim(p) -> None:
    from .cosim import ssp

    p.add_argument("--build-ssp", action="store_true",
                   help="(re)build the three FMUs and the .ssp (also done when it is missing)")
    p.add_argument("--ssp", type=Path, default=ssp.SSP,
                   help=f"the SSP file (default {paths.shown(ssp.SSP)})")
    p.add_argument("--set", default="TT", choices=ssp.SETS, help="Table 2 set (default TT)")
    p.add_argument("--engine", default="libcosim", choices=["libcosim", "fmpy", "both"],
                   help="co-simulation master (default libcosim)")
    p.add_argument("--dt", type=float, default=1e-3, help="communication step, s (default 1e-3)")
    p.add_argument("--t-end", type=float, default=ssp.T_END,
                   help=f"stop time, s (default {ssp.T_END:g})")
    p.add_argument("--out", type=Path, default=paths.BUILD / "cosim",
                   help="folder for the results (CSV per engine, table.csv, the figure; "
                        f"default {paths.shown(paths.BUILD / 'cosim')}); with --report: the "
                        "report folder")
    p.add_argument("--run", action="store_true", help="with --build-ssp: also run")
    p.add_argument("--report", action="store_true",
                   help="sets TT/ET in both engines, the force balance, the drive alone and "
                        "the communication-step study -> OUT/report.md with its figures "
                        "(the committed one is docs/cosim/: --out docs/cosim)")


def cmd_cosim(a) -> int:
    from .cosim import analysis, engines, report, ssp

    _need("matplotlib", *(["libcosimpy"] if a.report or a.engine != "fmpy" else []))
    if a.build_ssp or not Path(a.ssp).is_file():
        print(f"building {a.ssp} (FMUs via build_fmu.py)", file=sys.stderr)
        ssp.build_ssp(a.ssp)
        print(f"wrote {a.ssp}")
        if a.build_ssp and not (a.report or a.run):
            return EXIT_OK
    if a.report:
        path = report.make_report(a.ssp, a.out)
        print(f"wrote {path}")
        return EXIT_OK
    runs = {e: engines.run(e, a.ssp, a.set, a.dt, a.t_end)
            for e in (["libcosim", "fmpy"] if a.engine == "both" else [a.engine])}
    table = analysis.summary_table(runs, a.dt, full=a.t_end >= ssp.T_END)
    print(analysis.format_table(table))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    written = [analysis.write_csv(out / "table.csv", table)]
    for e, res in runs.items():
        written.append(analysis.write_run_csv(out / f"cosim_{a.set}_{e}.csv", res))
    written += report.plot_runs({f"{a.set} {e}": r for e, r in runs.items()},
                                out / f"cosim_{a.set}", f"set {a.set}, dt = {a.dt:g} s")
    for p in written:
        print(f"wrote {p}")
    return EXIT_OK


# ---- reliability ---------------------------------------------------------------------------
def _args_reliability(p) -> None:
    src = _default_in_checkout("docs/reliability.json")
    p.add_argument("--json", type=Path, default=src, required=src is None,
                   help="robustness figures written by tests/test_robustness.py "
                        f"(default {paths.shown(src) if src else 'required'})")
    p.add_argument("--out", type=Path, default=_default_in_checkout("docs/reliability.md"),
                   required=src is None,
                   help="markdown to write (default docs/reliability.md)")
    p.add_argument("--run-tests", action="store_true",
                   help="first run the reliability tests (hosts, adversarial calls, robustness), "
                        "which write --json; without it, only render an existing --json")


def cmd_reliability(a) -> int:
    import json

    from . import reliability

    if a.run_tests:
        rc = reliability.run_tests(a.json)
        if rc != 0:
            print(f"error: the reliability tests failed (pytest exit status {rc}); {a.out} not "
                  "written", file=sys.stderr)
            return EXIT_FAILED
    if not a.json.is_file():
        raise UsageError(f"{a.json}: no such file (written by --run-tests)")
    previous = a.out.read_text() if a.out.is_file() else ""   # its hand-written sections
    a.out.write_text(reliability.render(json.loads(a.json.read_text()), previous))
    print(f"wrote {a.out}")
    return EXIT_OK


# ---- sweep ---------------------------------------------------------------------------------
def _args_sweep(p) -> None:
    p.add_argument("sweep_file", nargs="?", help="sweep JSON file (docs/sweep/README_section."
                                                 "md), or the name of one of the project's "
                                                 "(e.g. fig14; `run --list` names them)")
    p.add_argument("--all", action="store_true",
                   help="every shipped sweep (models/sweeps), each into OUT/NAME")
    p.add_argument("--out", required=True, type=Path, help="output folder (results.csv, report)")
    p.add_argument("--scheduler", help="address of a running dask scheduler "
                                       "(default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: cores)")
    _add_fmu(p)
    p.add_argument("--retry-failed", action="store_true", help="rerun the failed points")
    p.add_argument("--no-report", action="store_true", help="skip the sensitivity report")


def cmd_sweep(a) -> int:
    _need("dask", "distributed", *([] if a.no_report else ["matplotlib"]))
    from . import sensitivity
    from .sweep import driver, spec

    if bool(a.sweep_file) == a.all:
        raise UsageError("sweep: name one sweep (a file or a shipped name), or give --all")
    runs = ([(spec.resolve(f.stem), a.out / f.stem) for f in sorted(paths.SWEEPS.glob("*.json"))]
            if a.all else [(spec.resolve(a.sweep_file), a.out)])
    failed = 0
    for path, out in runs:
        sw = spec.load(path)
        summary = driver.run(sw, out, scheduler=a.scheduler, workers=a.workers,
                             retry_failed=a.retry_failed, fmu=a.fmu)
        print(f"{sw.name}: {summary['ran']} runs in {summary['seconds']:.1f} s "
              f"({summary['failed']} failed, {summary['skipped']} skipped) -> {summary['table']}")
        if not a.no_report:
            print(f"report: {sensitivity.report(sw, summary['table'], out)}")
        failed += summary["failed"]
    return EXIT_FAILED if failed else EXIT_OK


# ---- vessel --------------------------------------------------------------------------------
def _args_vessel(p) -> None:
    from .vessels import DEFAULT_SPACING, R_C_DEFAULT, SYNTHETIC, UNITS

    p.add_argument("action", choices=["import", "synthetic"],
                   help="import FILE (.vtp, .dat, .pth, or an x, y, z[, r] table) as a vessel CSV; "
                        f"synthetic: write the synthetic vessels ({', '.join(SYNTHETIC)}) into --out")
    p.add_argument("file", nargs="?", type=Path, help="the centerline file (import)")
    p.add_argument("--out", type=Path, required=True,
                   help="the CSV to write (import; a JSON and a PNG/SVG picture beside it), or the "
                        "folder (synthetic)")
    p.add_argument("--unit", choices=sorted(UNITS), help="the file's length unit (default: the "
                   "format's: .vtp/.dat mm, .pth cm, a table m or its header's _mm/_cm)")
    p.add_argument("--spacing", type=float, default=DEFAULT_SPACING, metavar="M",
                   help=f"resampling step along the centerline, m (default {DEFAULT_SPACING})")
    p.add_argument("--reverse", action="store_true", help="enter from the file's last point")
    p.add_argument("--lead-in", type=float, default=0.0, metavar="M",
                   help="a straight entry of this length (m) before the first point")
    p.add_argument("--centerline", type=int, default=0, metavar="I",
                   help="which centerline of a VMTK file with several (default 0)")
    p.add_argument("--radius", type=float, metavar="R",
                   help="a constant radius in the file's unit (a .pth has none)")
    p.add_argument("--ctgr", type=Path, metavar="FILE", help="SimVascular contours (.ctgr) "
                   "giving a .pth path its radius")
    p.add_argument("--catheter-radius", type=float, default=R_C_DEFAULT, metavar="M",
                   help=f"refuse radii below this, m (default {R_C_DEFAULT}, catheter.R_c)")
    p.add_argument("--force", action="store_true", help="write even if a check fails")
    p.add_argument("--no-picture", action="store_true", help="no picture (no matplotlib needed)")


def cmd_vessel(a) -> int:
    from . import vessels

    if not a.no_picture:
        _need("matplotlib")
    if a.action == "synthetic":
        for name in vessels.SYNTHETIC:
            files, warns = vessels.synthetic(name, a.out, a.spacing, not a.no_picture)
            print(f"wrote {', '.join(map(str, files))}")
            for w in warns:
                print(f"warning: {name}: {w}", file=sys.stderr)
        return EXIT_OK
    if a.file is None:
        raise UsageError("vessel import: give the FILE to import")
    files, warns = vessels.import_file(a.file, a.out, a.unit, a.spacing, a.reverse, a.lead_in,
                                       a.centerline, a.radius, a.ctgr, a.catheter_radius,
                                       a.force, not a.no_picture)
    for w in warns:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {', '.join(map(str, files))}")
    return EXIT_OK


# ---- the table -----------------------------------------------------------------------------
# name: (help, extra needed beyond the base install or None, add arguments, run)
COMMANDS = {
    "build": ("build an FMU (CatheterVessel, or --drive / --profile) like python build_fmu.py",
              None, _args_build, cmd_build),
    "run": ("simulate scenarios through the FMU and compare them with their regression "
            "goldens", None, _args_run, cmd_run),
    "paper": ("reproduce the paper's simulation results (Fig. 14, shapes, variants) through "
              "the FMU: OUT/report.md", "plots", _args_paper, cmd_paper),
    "validation": ("the model against the elastica, beam theory, energy and friction-work "
                   "balances and the friction cone; convergence in n and in the step size: "
                   "OUT (markdown)", "plots", _args_validation, cmd_validation),
    "identify": ("reduce friction-apparatus trials to K_v, mu_s, mu_d with plots and a report",
                 "plots", _args_identify, cmd_identify),
    "apparatus": ("virtual friction apparatus: write synthetic trials for identify", None,
                  _args_apparatus, cmd_apparatus),
    "identify-coverage": ("coverage study of identify's estimates and confidence intervals on "
                          "virtual-apparatus datasets (bias, RMSE, coverage; both methods)",
                          "plots", _args_identify_coverage, cmd_identify_coverage),
    "crosscheck": ("write the FMI cross-check layout for the FMU and validate it with fmpy",
                   None, _args_crosscheck, cmd_crosscheck),
    "cosim": ("co-simulate CatheterVessel with its insertion drive (SSP; libcosim and fmpy): "
              "a table, CSVs and a figure", "cosim", _args_cosim, cmd_cosim),
    "reliability": ("render the robustness figures (docs/reliability.json) as markdown", None,
                    _args_reliability, cmd_reliability),
    "sweep": ("parameter sweep / sensitivity study of the FMU on dask", "sweep", _args_sweep,
              cmd_sweep),
    "vessel": ("import a vessel centerline (VMTK .vtp/.dat, SimVascular .pth, a table) as the "
               "vessel CSV of the 3D FMU, or write the synthetic 3D vessels", None, _args_vessel,
               cmd_vessel),
}

DESCRIPTION = ("CatheterVessel: a catheter-vessel contact and friction FMU (FMI 2.0 "
               "co-simulation) and its validation harness. Builds the FMU, runs scenarios and "
               "the paper's simulations through it, reduces friction-apparatus trials, "
               "co-simulates it with an insertion drive and runs parameter sweeps.")
EPILOG = ("exit codes: 0 done, every check passed; 1 something the command checked failed; "
          "2 bad input (usage, files, names); 3 an optional dependency is missing. "
          "`COMMAND --help` describes a command.")


def build_parser(prog: str = "catheter-vessel", only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command; with `only`, only that command's arguments are added
    (the others' defaults import their modules, which takes seconds)."""
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION, epilog=EPILOG)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_, extra, add, run) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_[0].upper() + help_[1:] + ".",
                           epilog=None if extra is None else
                           f"needs the '{extra}' extra: pip install 'catheter-vessel[{extra}]'")
        p.set_defaults(func=run, extra=extra)
        if only is None or only == name:
            add(p)
    return parser


def _error_types(table: dict, *extra) -> tuple:
    types = list(extra)
    for mod, names in table.items():
        m = sys.modules.get(mod)
        types += [getattr(m, n) for n in names if m is not None and hasattr(m, n)]
    return tuple(types)


def _missing_module(e: ImportError) -> str | None:
    """The optional top-level module an ImportError is about, if it is one of the extras'."""
    from .plotstyle import MissingExtra

    name = e.module if isinstance(e, MissingExtra) else (getattr(e, "name", None) or "")
    top = name.split(".")[0]
    return top if top in EXTRA_OF_MODULE else None


def main(argv=None, prog: str | None = None) -> int:
    prog = prog or Path(sys.argv[0]).name
    if prog in ("__main__.py", "-c", ""):
        prog = "python -m harness"
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(prog, only=argv[0] if argv and argv[0] in COMMANDS else "")
    if argv[:1] == ["build"]:  # build_fmu.py parses its own options (and its --help)
        args = argparse.Namespace(command="build", func=cmd_build, extra=None,
                                  build_args=argv[1:])
    else:
        args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ImportError as e:
        top = _missing_module(e)
        if top is None:
            raise
        extra = args.extra or EXTRA_OF_MODULE[top]
        _error(f"{top} is not installed; `{args.command}` needs the '{extra}' extra: "
               f"pip install 'catheter-vessel[{extra}]'")
        return EXIT_MISSING
    except SystemExit as e:  # build_fmu and argparse-style exits with a message
        if isinstance(e.code, str):
            _error(e.code)
            return EXIT_USAGE
        raise
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except Exception as e:
        if isinstance(e, _error_types(USER_ERRORS, UsageError)):
            _error(str(e))
            return EXIT_USAGE
        if isinstance(e, _error_types(RUN_ERRORS)):
            _error(str(e))
            return EXIT_FAILED
        raise


if __name__ == "__main__":
    sys.exit(main())
