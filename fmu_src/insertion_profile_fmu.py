"""InsertionProfile: a piecewise-linear commanded-speed source (drive_physics.profile).

The signal generator of the co-simulation system (models/cosim): its output `v_command`
drives CatheterDrive.v_command, so that the scenario lives in the SSP (breakpoints as
parameters) and any SSP tool runs it without master-side inputs. Built by
`python build_fmu.py --profile`.
"""

import fmi_bootstrap

# drive_physics (its package) imports numpy and scipy: refused at instantiation with the pip line
fmi_bootstrap.require("numpy", "scipy", needed_by="drive_physics, the profile's package")
from drive_physics import profile as prof  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402


_face = globals().get("_face") or fmi_bootstrap.load_face(__file__)   # fmi_bootstrap.py
FmiFace, Var = _face.FmiFace, _face.Var


def variable_table() -> list:
    n = prof.N_POINTS
    rows = []
    for k in range(1, n + 1):
        t, v = prof.SCENARIO[k - 1]
        rows.append(Var(f"profile.t[{k}]", "Real", "parameter", "fixed",
                        "Breakpoint time (non-decreasing; a repeated time is a jump)", "s", t,
                        *prof.T_RANGE, initial="exact"))
    for k in range(1, n + 1):
        t, v = prof.SCENARIO[k - 1]
        rows.append(Var(f"profile.v[{k}]", "Real", "parameter", "fixed",
                        "Commanded speed at the breakpoint", "m/s", v, *prof.V_RANGE,
                        initial="exact", display_unit="mm/s"))
    rows.append(Var("v_command", "Real", "output", "continuous", "Commanded insertion speed "
                    "at the current time (linear between breakpoints)", "m/s",
                    initial="calculated", display_unit="mm/s"))
    return rows


class InsertionProfile(FmiFace):
    """Piecewise-linear commanded insertion speed v_command(t)."""

    description = "Piecewise-linear commanded insertion speed profile"
    author = "CatheterVessel team"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)
    CONFIG_FILE = "insertion_profile_build.json"
    DEFAULT_CONFIG = {}

    def variables(self):
        return variable_table()

    def _points(self):
        n = prof.N_POINTS
        pts = [(self.values[f"profile.t[{k}]"], self.values[f"profile.v[{k}]"])
               for k in range(1, n + 1)]
        prof.check(pts)
        return pts

    def start_model(self):
        return {"v_command": prof.value(self._points(), self.time)}

    def step_model(self, t, dt):
        return {"v_command": prof.value(self._points(), t + dt)}
