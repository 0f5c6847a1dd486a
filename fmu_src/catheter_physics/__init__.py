"""Catheter-vessel contact and friction physics (docs/model.md §2-4, 6). No FMI here.

The step is a pipeline of stages, each in its own module, plain arrays between them:
  kinematics (link angles -> points, Jacobians, mass matrix)
  -> vessel (nearest centerline point) -> contact (penetration, Eq. 10 normal force)
  -> friction (Appendix A "ikuta" law, regularised "coulomb" law)
  -> forces (the wall's forces on the chain, and their Jacobian)
  -> solvers (implicit quasi-static default; the paper's explicit Eq. 12-14)
  -> model (build_model, step dispatching to a solver, outputs).
Imports run one way, down this list; errors, params and state sit below everything.

    model = build_model(Params(...))
    state = initial_state(model)
    state, out = step(model, state, Inputs(...), dt)
    st = stepper_for(model)    # the same step in place (stepper.py), for many steps
"""
from .errors import ModelError, SolverError, ValidityError
from .params import (Params, Inputs, NAMES, FRICTION_LAWS, N_PER_MM15, apply,
                     check_inputs, check_params, read_ssv, write_ssv)
from .state import State, initial_state, state_to_bytes, state_from_bytes
from .stepper import Stepper, output_layout
from .model import Model, build_model, step, stepper_for, outputs
