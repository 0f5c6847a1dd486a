"""CatheterVessel beside its insertion drive: the co-simulation system.

Modules by job, imports one way (ssp <- engines, analysis <- report):
- `ssp`: the system's sources (models/cosim) and the SSP package (build_ssp);
- `engines`: running an .ssp variant in libcosim or fmpy (child processes);
- `analysis`: engine differences, force balance, step study, the command's table;
- `report`: figures and the `cosim --report` text.
The command line is harness/cli.py (`cosim`).
"""
