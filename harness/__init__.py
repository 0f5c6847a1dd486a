"""fmpy-driven harness: reference scenarios, paper reproduction, experiment data reduction,
sweeps and benchmarks for CatheterVessel.fmu. Entry point: `python -m harness --help`."""
