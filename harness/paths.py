"""Where the project's files are, in a source checkout or in an installed package.

In a checkout (harness/ beside build_fmu.py, models/ and fmu_src/) everything is the
repository's: models/, build/ for built FMUs and results, docs/. Installed
(`pip install .`), the data are the package's copies (models/ as `harness/models/`, the
FMU sources as the top-level `fmu_src/` beside the `build_fmu` module) and what commands
build by default goes to a per-user cache folder ($CATHETER_VESSEL_BUILD, else
$XDG_CACHE_HOME/catheter-vessel, else ~/.cache/catheter-vessel), never into site-packages.
"""
from __future__ import annotations

import os
from pathlib import Path

HARNESS = Path(__file__).resolve().parent
_ROOT = HARNESS.parent
CHECKOUT = all((_ROOT / p).exists() for p in ("build_fmu.py", "models", "fmu_src", "pyproject.toml"))

if CHECKOUT:
    ROOT = _ROOT
    MODELS = ROOT / "models"
    FMU_SRC = ROOT / "fmu_src"
    BUILD = Path(os.environ.get("CATHETER_VESSEL_BUILD") or ROOT / "build")
else:
    ROOT = None  # no repository: nothing may be written beside the package
    MODELS = HARNESS / "models"
    FMU_SRC = _ROOT / "fmu_src"
    BUILD = Path(os.environ.get("CATHETER_VESSEL_BUILD")
                 or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
                 / "catheter-vessel")

SCENARIOS = MODELS / "scenarios"
SWEEPS = MODELS / "sweeps"
PARAMETERS = MODELS / "parameters"
COSIM = MODELS / "cosim"
DEFAULT_FMU = BUILD / "CatheterVessel.fmu"


def shown(path) -> str:
    """A path for messages: relative to the checkout when inside it."""
    p = Path(path)
    if ROOT is not None:
        try:
            return str(p.resolve().relative_to(ROOT))
        except ValueError:
            pass
    return str(p)


def data_path(arg) -> Path:
    """A path from the command line: as given if it exists, else, for `models/...`, the
    shipped data (the same path in a checkout; harness/models/... in an install)."""
    p = Path(arg)
    if not p.exists() and p.parts[:1] == ("models",):
        return MODELS.joinpath(*p.parts[1:])
    return p
