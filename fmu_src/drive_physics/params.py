"""Parameters of the catheter insertion drive, by their FMI names. No FMI here.

All values SI. `Params` is fixed for a run (FMI parameters). `FIELDS` maps each FMI
variable name to (field, unit, description) so the FMU face, the harness and `.ssv`
files share one vocabulary.

The drive (docs/cosim/report.md, "The drive"):

    DC motor      L di/dt = u - R i - k_t omega          (k_e = k_t in SI units)
    transmission  x' = v = ratio * omega                 (lead/(2 pi), or roller radius)
    stage         M v' = K i - b v - F_coulomb - F_load,  K = k_t/ratio,
                  M = stage.mass + motor.J/ratio^2       (rotor and screw reflected)
    controller    u = sat(Kp (r - v) + Ki z), z' = r - v (frozen while saturated),
                  r = clamp(v_command, +-v_max)

The defaults are those of a small catheter robot: 12 V DC motor with a 1 mm-lead screw
(20 mm/s at 1200 rpm), 0.2 kg carriage on a linear guide, velocity loop designed for a
2 ms closed-loop time constant (design.design_pi).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


class DriveError(ValueError):
    """Bad parameter or input: names the variable and the offending value (the FMI face
    logs .name/.value)."""

    def __init__(self, name: str, value, reason: str):
        self.name, self.value, self.reason = name, value, reason
        super().__init__(f"{name} = {value!r}: {reason}")


LEAD = 1e-3  # m per revolution of the default lead screw


@dataclass(frozen=True)
class Params:
    R: float = 4.0                       # motor.R, armature resistance, Ohm
    L: float = 2e-4                      # motor.L, armature inductance, H
    k_t: float = 1e-2                    # motor.k_t, torque (= back-emf) constant, N.m/A
    J: float = 1e-7                      # motor.J, rotor + coupling + screw inertia, kg.m2
    ratio: float = LEAD / (2 * math.pi)  # drive.ratio, dx/dtheta, m/rad
    mass: float = 0.2                    # stage.mass (carriage + catheter clamp), kg
    b: float = 0.5                       # stage.b, viscous friction, N.s/m
    F_c: float = 0.05                    # stage.F_c, Coulomb (sliding) friction, N
    F_s: float = 0.06                    # stage.F_s, static friction (breakaway), N
    U_max: float = 12.0                  # supply.U_max, supply voltage limit, V
    v_max: float = 0.02                  # drive.v_max, speed command limit, m/s
    Kp: float = float("nan")             # controller.Kp, V.s/m (nan: design_pi at tau_cl)
    Ki: float = float("nan")             # controller.Ki, V/m  (nan: design_pi at tau_cl)
    tau_cl: float = 2e-3                 # design target of design_pi (not an FMI variable)
    max_substep: float = 1e-4            # internal step, s (exact within; events bisected)

    def replace(self, **kw) -> "Params":
        return dataclasses.replace(self, **kw)

    @property
    def K(self) -> float:
        """Force constant at the stage, N/A (= back-emf constant at the stage, V.s/m)."""
        return self.k_t / self.ratio

    @property
    def M(self) -> float:
        """Inertia at the stage, kg: carriage plus reflected rotor/screw inertia."""
        return self.mass + self.J / self.ratio ** 2


# FMI name -> (field, unit, description); order = the FMU's parameter order
FIELDS = {
    "motor.R": ("R", "Ohm", "Armature resistance of the DC motor"),
    "motor.L": ("L", "H", "Armature inductance of the DC motor"),
    "motor.k_t": ("k_t", "N.m/A", "Torque constant of the motor (= back-emf constant, V.s/rad)"),
    "motor.J": ("J", "kg.m2", "Inertia of rotor, coupling and lead screw (reflected to the "
                "stage as J/ratio^2)"),
    "drive.ratio": ("ratio", "m/rad", "Transmission ratio dx/dtheta: lead/(2 pi) of a lead "
                    "screw, or the radius of a friction roller"),
    "stage.mass": ("mass", "kg", "Moving mass of the stage (carriage and catheter clamp)"),
    "stage.b": ("b", "N.s/m", "Viscous friction of guide and screw, at the stage"),
    "stage.F_c": ("F_c", "N", "Coulomb (sliding) friction of guide and screw, at the stage"),
    "stage.F_s": ("F_s", "N", "Static (breakaway) friction, >= stage.F_c"),
    "supply.U_max": ("U_max", "V", "Supply voltage: the controller output is limited to "
                     "+-U_max (integrator frozen while limited)"),
    "drive.v_max": ("v_max", "m/s", "Speed limit: v_command is clamped to +-v_max"),
    "controller.Kp": ("Kp", "V.s/m", "Proportional gain of the velocity PI controller"),
    "controller.Ki": ("Ki", "V/m", "Integral gain of the velocity PI controller"),
}
NAMES = {name: f[0] for name, f in FIELDS.items()}


def apply(p: Params, values: dict) -> Params:
    """Params with the FMI-named `values` applied (unknown names raise DriveError)."""
    kw = {}
    for name, value in values.items():
        if name not in NAMES:
            raise DriveError(name, value, "unknown variable")
        kw[NAMES[name]] = value
    return p.replace(**kw)


def _finite(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DriveError(name, v, "must be a finite number")


# FMI name -> (min, max), inclusive: what the drive accepts (check_params, check_inputs)
# and what the FMU declares. Finite everywhere; a minimum > 0 where 0 has no meaning
# (R, L, k_t, ratio, mass, U_max, v_max divide or scale the dynamics). Wide enough for
# any catheter robot's stage (the defaults sit 2-4 decades inside), narrow enough that
# every step stays finite: F_load up to 5x the default stall force, speeds to 1 m/s.
RANGES = {
    "v_command": (-1.0, 1.0),           # m/s, clamped to +-drive.v_max
    "F_load": (-1e3, 1e3),              # N
    "motor.R": (1e-3, 1e3),             # Ohm
    "motor.L": (1e-7, 1.0),             # H
    "motor.k_t": (1e-4, 10.0),          # N.m/A
    "motor.J": (0.0, 1e-2),             # kg.m2
    "drive.ratio": (1e-6, 0.1),         # m/rad: a 6 um-lead screw to a 10 cm roller
    "stage.mass": (1e-3, 100.0),        # kg
    "stage.b": (0.0, 1e4),              # N.s/m
    "stage.F_c": (0.0, 1e3),            # N
    "stage.F_s": (0.0, 1e3),            # N
    "supply.U_max": (1e-3, 1e3),        # V
    "drive.v_max": (1e-6, 1.0),         # m/s
    "controller.Kp": (0.0, 1e6),        # V.s/m (designed default 127)
    "controller.Ki": (0.0, 1e9),        # V/m (designed default 3.1e4)
}


def _in_range(name, v):
    _finite(name, v)
    lo, hi = RANGES[name]
    if not lo <= v <= hi:
        raise DriveError(name, v, f"must be in [{lo!r}, {hi!r}]")


def check_params(p: Params) -> None:
    """Raise DriveError for a parameter outside its range (RANGES)."""
    for name, fld in NAMES.items():
        v = getattr(p, fld)
        if fld in ("Kp", "Ki") and isinstance(v, float) and math.isnan(v):
            continue  # resolved by design_pi
        _in_range(name, v)
    if p.F_s < p.F_c:
        raise DriveError("stage.F_s", p.F_s, f"must be >= stage.F_c = {p.F_c!r}")
    _finite("max_substep", p.max_substep)
    if p.max_substep <= 0:
        raise DriveError("max_substep", p.max_substep, "must be > 0")
    _finite("tau_cl", p.tau_cl)


def check_inputs(v_command, F_load) -> None:
    _in_range("v_command", v_command)
    _in_range("F_load", F_load)
