"""Stage 4: the solvers that advance a State over a communication step (model.SOLVERS)."""
import math

POINT_LAWS = ("substeps",)   # compiled into the kernel (kernel/implicit.py: _laws)
SUBSTEP_TOL = 1e-9   # a step within this many sub-steps of a whole number takes that number


def substeps(dt, h_max):
    """The number of equal sub-steps no longer than h_max (s) that a step dt (s) takes.
    The kernel compiles it (kernel/implicit.py)."""
    return max(1, int(math.ceil(dt / h_max - SUBSTEP_TOL)))
