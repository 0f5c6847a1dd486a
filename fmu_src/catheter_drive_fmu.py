"""CatheterDrive: the FMI 2.0 co-simulation face of drive_physics (issue 7).

A linear insertion stage for a catheter robot: DC motor, lead screw, stage with viscous
and Coulomb friction, velocity PI controller tracking `v_command`, loaded by `F_load`
(connect CatheterVessel.proximal.F_x). Thin: the variable table, the mapping of FMI
values to drive_physics.Params, the state hooks. Everything generic is in fmi_face.py,
all physics in drive_physics. Built by `python build_fmu.py --drive`.
"""

import fmi_bootstrap

# drive_physics imports numpy and scipy (expm): refused at instantiation with the pip line
fmi_bootstrap.require("numpy", "scipy", needed_by="the drive model (drive_physics)")
import drive_physics as dp  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402


_face = globals().get("_face") or fmi_bootstrap.load_face(__file__)   # fmi_bootstrap.py
FmiFace, Var, Unit = _face.FmiFace, _face.Var, _face.Unit

_P = dp.resolve(dp.Params())   # defaults, with the designed PI gains

# display units: name -> display unit
_DISPLAY = {"motor.L": "mH", "drive.ratio": "mm/rev", "stage.F_c": "mN", "stage.F_s": "mN",
            "drive.v_max": "mm/s", "controller.Kp": "V/(mm/s)", "motor.J": "g.cm2"}


def variable_table() -> list:
    """The interface (order = value references)."""
    R, I = "Real", "Integer"
    table = [
        Var("v_command", R, "input", "continuous", "Commanded stage (insertion) speed; "
            "clamped to +-drive.v_max", "m/s", 0.0, *dp.RANGES["v_command"],
            display_unit="mm/s"),
        Var("F_load", R, "input", "continuous", "Load force the stage pushes against "
            "(positive: resists forward motion); connect CatheterVessel.proximal.F_x", "N",
            0.0, *dp.RANGES["F_load"], display_unit="mN"),
    ]
    for name, (fld, unit, desc) in dp.FIELDS.items():
        # the ranges are the physics' (drive_physics.RANGES): declared = enforced
        table.append(Var(name, R, "parameter", "fixed", desc, unit, getattr(_P, fld),
                         *dp.RANGES[name], initial="exact", display_unit=_DISPLAY.get(name)))
    out = lambda name, desc, unit, dunit=None, **kw: Var(
        name, R, "output", "continuous", desc, unit, initial="calculated",
        display_unit=dunit, **kw)
    table += [
        out("v_stage", "Stage speed (connect to CatheterVessel.v_proximal)", "m/s", "mm/s"),
        out("x_stage", "Stage position from the start", "m", "mm"),
        out("v_reference", "Speed reference of the last step: v_command clamped to "
            "+-drive.v_max", "m/s", "mm/s"),
        out("motor.i", "Motor current", "A"),
        out("motor.u", "Motor voltage (controller output, limited to +-supply.U_max; "
            "with the last step's v_command)", "V"),
        out("motor.w", "Motor speed", "rad/s", "rpm"),
        out("F_motor", "Motor force at the stage, k_t i / ratio", "N", "mN"),
        out("F_friction", "Friction force of the stage (viscous + Coulomb while sliding; "
            "the static reaction while stuck)", "N", "mN"),
        Var("stage.stuck", I, "output", "discrete", "1 while the stage is held by static "
            "friction", min=0, max=1, initial="calculated"),
        out("controller.integral", "Integral of the speed error (PI state)", "m", "mm"),
        out("mean.F_motor", "Mean of F_motor over the last step (exact: k_t/ratio times "
            "the charge over the step)", "N", "mN"),
        out("mean.F_friction", "Mean of F_friction over the last step", "N", "mN"),
        out("mean.F_load", "F_load held over the last step", "N", "mN"),
        Var("solver.events", I, "output", "discrete", "Friction/saturation mode switches in "
            "the last step", min=0, initial="calculated"),
    ]
    return table


class CatheterDrive(FmiFace):
    """Linear insertion stage of a catheter robot (motor, screw, stage, velocity PI):
    input v_command and the load F_load; output the stage speed and the forces."""

    description = ("Catheter robot insertion stage: DC motor, lead screw, stage with "
                   "viscous and Coulomb friction, velocity PI controller")
    author = "CatheterVessel team"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=0.1, step_size=1e-3)
    CONFIG_FILE = "catheter_drive_build.json"
    DEFAULT_CONFIG = {}
    STATE_TYPE = dp.State   # serialized by the face's codec
    UNITS = {
        "m/rad": Unit({"m": 1, "rad": -1}, (("mm/rev", 2e3 * 3.141592653589793, 0.0),)),
        "N.s/m": Unit({"kg": 1, "s": -1}),
        "V.s/m": Unit({"kg": 1, "m": 1, "s": -2, "A": -1}, (("V/(mm/s)", 1e-3, 0.0),)),
        "V/m": Unit({"kg": 1, "m": 1, "s": -3, "A": -1}),
        "H": Unit({"kg": 1, "m": 2, "s": -2, "A": -2}, (("mH", 1e3, 0.0),)),
        "kg.m2": Unit({"kg": 1, "m": 2}, (("g.cm2", 1e7, 0.0),)),
    }

    def __init__(self, **kwargs):
        self.drive = None
        self.state = None
        self._key = None
        super().__init__(**kwargs)

    def variables(self):
        return variable_table()

    # ---- FMI values -> physics ---------------------------------------------------------
    def _drive(self):
        named = {k: v for k, v in self.values.items() if k in dp.NAMES}
        p = dp.apply(dp.Params(), named)
        key = repr(p)
        if key != self._key:
            self.drive = dp.build(p)   # validates (dp.DriveError)
            self._key = key
        return self.drive

    # ---- hooks -------------------------------------------------------------------------
    def start_model(self):
        drive = self._drive()
        v, F = self.values["v_command"], self.values["F_load"]
        dp.check_inputs(v, F)
        self.state = dp.initial_state(drive, v, F, self.time)
        return dp.outputs(drive, self.state)

    def step_model(self, t, dt):
        drive = self._drive()
        state, out = dp.step(drive, self.state, self.values["v_command"],
                             self.values["F_load"], dt)
        self.state = state
        return out

    def set_model_state(self, state):
        self._drive()
        self.state = state
