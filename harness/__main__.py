"""`python -m harness COMMAND ...`: each command lives in its own module, which provides
`register(subparsers)` adding its parser with `set_defaults(func=...)`; func(args) returns
the exit code."""
import argparse
import importlib
import sys

# one module per command family; each registers its own subcommands
COMMAND_MODULES = [
    "harness.identify",
    "harness.apparatus",
    "harness.run",
    "harness.paper",
    "harness.crosscheck",
    "harness.cosim",
    "harness.reliability",
    "harness.sweep",
    "harness.validation",
]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in COMMAND_MODULES:
        importlib.import_module(mod).register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
