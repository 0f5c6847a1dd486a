"""Catheter insertion drive: DC motor, lead screw / roller, stage with viscous and Coulomb
friction, velocity PI controller (params.py, design.py, model.py); the commanded speed
profile (profile.py). No FMI here.

    drive = build(Params())                 # gains from design_pi unless given
    state = initial_state(drive)
    state, out = step(drive, state, v_command, F_load, dt)
"""
from .params import DriveError, Params, FIELDS, NAMES, RANGES, apply, check_params, check_inputs
from .design import (plant, plant_poles, design_pi, resolve, closed_loop_poles,
                     step_response, closed_loop_tf)
from .model import Drive, State, build, initial_state, step, outputs, state_to_bytes, state_from_bytes
from . import profile
