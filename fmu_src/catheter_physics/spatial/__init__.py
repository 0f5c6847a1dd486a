"""The 3D catheter (issue 21), beside the planar model; no FMI here (docs/model.md §10).

Stages, plain float64 arrays between them, each function compiled once by numba
(spatial.jit) or run as the same Python source where numba does not run:
  rotation (quaternions, exp/log, J_r^-1) -> chain (frames, points)
  -> joints (strain, stiffness, elastic moments and their tangent)
  -> wall (Eq. 10 at the points) -> friction (Appendix A's cone in the tangent plane)
  -> solver (quasi-static implicit Newton, tip-to-base block elimination)
  -> model (Params, Inputs, Rod stepped in place) -> outputs.
Imports run one way, down this list; from the planar package only its laws, constants
and errors.
"""
from .model import Inputs, Params, Rod
from .outputs import outputs
