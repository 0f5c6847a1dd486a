#!/bin/sh
# The co-simulation system in its SSP form, run by the ecos command-line host (the ecospy
# wheel: pip install ecospy; Debian needs libtbb12: apt-get install libtbb12). From
# anywhere:
#     sh examples/run_ecos.sh          # -> build/CatheterCosim.csv
# `python -m harness cosim --build-ssp` builds the three FMUs and packs
# build/CatheterCosim.ssp (models/cosim/SystemStructure.ssd and its parameter sets).
set -eu
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PYTHON:-python}
(cd "$ROOT" && "$PY" -m harness cosim --build-ssp)
ECOS=$("$PY" -c "import ecospy, os; print(os.path.join(os.path.dirname(ecospy.__file__), 'binaries', 'ecos'))") || {
    echo "error: ecospy cannot be imported (pip install ecospy; on Debian it needs libtbb12: apt-get install libtbb12)" >&2
    exit 1
}
chmod +x "$ECOS" "$(dirname "$ECOS")/proxyfmu"   # the wheel installs them without it
"$ECOS" --version >/dev/null 2>&1 || {
    echo "error: $ECOS does not start (Debian: apt-get install libtbb12)" >&2
    exit 1
}
cd "$ROOT/build"    # ecos writes its CSV into the current folder: build/ is git-ignored
"$ECOS" simulate --path CatheterCosim.ssp --stopTime 0.4 --stepSize 0.001 --noParallel
