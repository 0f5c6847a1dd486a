"""`python -m harness COMMAND ...`: the command line (harness/cli.py)."""
import sys

from .cli import main

sys.exit(main(prog="python -m harness"))
