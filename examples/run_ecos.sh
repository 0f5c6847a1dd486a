#!/bin/sh
# The co-simulation system in its SSP form, run by the ecos command-line host (the ecospy
# wheel: pip install ecospy; Debian needs libtbb12). From the repository root:
#     sh examples/run_ecos.sh          # -> CatheterCosim.csv in the current folder
# `python -m harness cosim --build-ssp` builds the three FMUs and packs
# build/CatheterCosim.ssp (models/cosim/SystemStructure.ssd and its parameter sets).
set -eu
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PYTHON:-python}
(cd "$ROOT" && "$PY" -m harness cosim --build-ssp)
ECOS=$("$PY" -c "import ecospy, os; print(os.path.join(os.path.dirname(ecospy.__file__), 'binaries', 'ecos'))")
chmod +x "$ECOS" "$(dirname "$ECOS")/proxyfmu"   # the wheel installs them without it
"$ECOS" simulate --path "$ROOT/build/CatheterCosim.ssp" --stopTime 0.4 --stepSize 0.001 --noParallel
