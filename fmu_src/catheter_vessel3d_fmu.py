"""CatheterVessel3D: the FMI 2.0 co-simulation face of catheter_physics.spatial, the 3D rod
with torsion (docs/model.md §10.8).

Thin, as the planar slave (catheter_vessel_fmu.py) it extends: its variable table first,
unchanged in names, value references and meaning (the planar slave's variable_table is
the one definition), then the 3D variables appended; the mapping of FMI values to
spatial.Params/Inputs; the state's check. Everything generic is the face's (fmi_face.py);
all physics is catheter_physics.spatial. No native step: the C layer's native function
is the planar kernel's, so this slave declares none (FmiFace.native_entry) and every step
is Python's. Built by `python build_fmu.py --dim 3 [--links N]` (build settings, n_links,
in resources/catheter_vessel3d_build.json).

Wall contact is not in the 3D physics yet: this FMU is the free rod, driven at its base
and loaded at its tip. The planar wall variables stay (same value references) and say
so: `vessel.K_v` accepts only 0 (no wall), the contact outputs are 0 because there is no
wall, and the other wall parameters have no effect.
"""
import dataclasses
import math
from dataclasses import dataclass

import catheter_physics as cp
import catheter_vessel_fmu as planar
import fmi_bootstrap
import numpy as np
from catheter_physics import spatial

_face = globals().get("_face") or fmi_bootstrap.load_face(__file__)   # fmi_bootstrap.py
FmiFace, Var = _face.FmiFace, _face.Var

_P, _U = spatial.Params(), spatial.Inputs()
# rad/s: |omega_proximal|. A rotation drive turns a catheter hub at up to a few rev/s; at
# 100 rad/s a 1 ms communication step turns the base by 0.1 rad (the predictor turns the
# whole chain with it; Newton solves only the deformation)
OMEGA_PROXIMAL_MAX = 100.0
NO_WALL = "3D FMU: wall contact is not in the 3D physics yet"
# the planar variables the missing wall makes constant (outputs) or ineffective (the rest)
WALL_OUTPUTS = ("contact.F_n", "contact.F_t", "contact.count", "contact.max_penetration",
                "contact.jammed", "contact.f_n", "contact.f_t", "vessel.beyond_end")
WALL_VALUES = ("vessel.mu_s0", "vessel.mu_d0", "vessel.mu_s_slope", "vessel.mu_d_slope",
               "vessel.R_v", "vessel.alpha", "vessel.x_bend", "vessel.fillet_radius",
               "catheter.R_c", "friction.law", "friction.k_t", "contact.model", "contact.l_ref")
# planar variables whose 3D meaning needs saying
MEANING = {
    "tip.angle": " (3D: atan2(d3_y, d3_x), the tip direction's angle in the x-y plane)",
    "joint.q": " (3D: the bend about d2, the joint's in-plane component; docs/model.md §10.2)",
    "catheter.K_c": " (3D, catheter.EI = 0: about both bending axes)",
    "catheter.EI": " (3D: about d2; catheter.EI2 about d1, catheter.GJ in torsion)",
    "catheter.damping": " (3D: on every strain component: both bends and the twist)",
    "catheter.density": " (no effect: the step is quasi-static)",
}
# FMI parameter -> spatial.Params field
PARAMS = {"catheter.K_c": "K_c", "catheter.link_length": "link_length", "catheter.EI": "EI",
          "catheter.damping": "damping", "catheter.EI2": "EI2", "catheter.GJ": "GJ",
          "catheter.poisson": "poisson", "catheter.K_t": "K_t",
          "catheter.tip_curvature": "tip_curvature", "catheter.tip_length": "tip_length",
          "catheter.tip_plane": "tip_plane"}
INPUTS = ("v_proximal", "omega_proximal", "tip.F_ext[1]", "tip.F_ext[2]", "tip.F_ext[3]",
          "tip.M_ext[1]", "tip.M_ext[2]", "tip.M_ext[3]")   # spatial.Inputs.vector's order


def _planar_rows(n: int) -> list:
    """The planar table of an n-link bend build, each row saying what it is in 3D."""
    rows = []
    for r in planar.variable_table(n):
        if r.name == "vessel.K_v":
            r = dataclasses.replace(r, start=0.0, min=0.0, max=0.0, description=(
                f"{r.description} ({NO_WALL}: only 0, no wall)"))
        elif r.name in WALL_OUTPUTS:
            r = dataclasses.replace(r, description=f"{r.description} ({NO_WALL}: 0, no wall)")
        elif r.name in WALL_VALUES:
            r = dataclasses.replace(r, description=f"{r.description} ({NO_WALL}: no effect)")
        elif r.name in MEANING:
            r = dataclasses.replace(r, description=r.description + MEANING[r.name])
        rows.append(r)
    return rows


def variable_table(n: int) -> list:
    """The interface of an n-link 3D build (docs/model.md §10.8): the planar table's rows
    and value references, then the 3D variables. Order = value references."""
    R, O, out = "Real", "parameter", "output"
    c, calc = "continuous", "calculated"
    return _planar_rows(n) + [
        Var("omega_proximal", R, "input", c, "Proximal spin dpsi_b/dt about the base axis +x "
            f"(|omega_proximal| <= {OMEGA_PROXIMAL_MAX!r} rad/s)", "rad/s", _U.omega_proximal,
            -OMEGA_PROXIMAL_MAX, OMEGA_PROXIMAL_MAX, display_unit="rpm"),
        Var("tip.F_ext", R, "input", c, "Dead force on the tip p_n, world axes (x, y, z); "
            "a large load is best ramped over several steps", "N", 0.0, display_unit="mN",
            size=3),
        Var("tip.M_ext", R, "input", c, "Dead moment on link n, world axes (x, y, z)", "N.m",
            0.0, display_unit="N.mm", size=3),
        Var("catheter.EI2", R, O, "fixed", "Bending stiffness about d1 (catheter.EI > 0); "
            "0 = catheter.EI (a round section)", "N.m2", _P.EI2, min=0.0, initial="exact"),
        Var("catheter.GJ", R, O, "fixed", "Torsional stiffness (catheter.EI > 0): joint "
            "stiffness GJ/l, 2 GJ/l at the base; 0 = EI/(1 + catheter.poisson)", "N.m2",
            _P.GJ, min=0.0, initial="exact"),
        Var("catheter.poisson", R, O, "fixed", "Poisson's ratio nu of GJ = EI/(1 + nu) and "
            "K_t = K_c/(1 + nu)", "1", _P.poisson, min=0.0,
            max=math.nextafter(0.5, 0.0), initial="exact"),
        Var("catheter.K_t", R, O, "fixed", "Torsional coefficient of each joint (catheter.EI "
            "= 0); 0 = catheter.K_c/(1 + catheter.poisson)", "N.m/rad", _P.K_t, min=0.0,
            initial="exact", display_unit="N.mm/rad"),
        Var("catheter.tip_curvature", R, O, "fixed", "Rest curvature kappa0 of the pre-curved "
            "tip (0 = straight)", "1/m", _P.tip_curvature, initial="exact"),
        Var("catheter.tip_length", R, O, "fixed", "Length L_c of the pre-curved tip (the "
            "distal end; the turn is kappa0 L_c)", "m", _P.tip_length, min=0.0,
            max=cp.params.LENGTH_MAX, initial="exact", display_unit="mm"),
        Var("catheter.tip_plane", R, O, "fixed", "Direction the pre-curved tip curls towards, "
            "from d1 towards d2 (0 = +y for the straight catheter, the planar q0 > 0)", "rad",
            _P.tip_plane, min=-math.pi, max=math.pi, initial="exact", display_unit="deg"),
        Var("tip.z", R, out, c, "Tip position p_n, z", "m", initial=calc, display_unit="mm"),
        Var("tip.dir", R, out, c, "Tip direction d3_n (unit vector, x, y, z)", "1",
            min=-1.0, max=1.0, initial=calc, size=3),
        Var("tip.quat", R, out, c, "Orientation of link n, unit quaternion (w, x, y, z)", "1",
            min=-1.0, max=1.0, initial=calc, size=4),
        Var("tip.roll", R, out, c, "Roll of the tip: proximal.roll plus the joints' twist "
            "(unwrapped; docs/model.md §10.4)", "rad", initial=calc, display_unit="deg"),
        Var("proximal.roll", R, out, c, "Roll psi_b of the base about +x (unwrapped: the "
            "integral of omega_proximal)", "rad", initial=calc, display_unit="deg"),
        Var("proximal.M_x", R, out, c, "Torque the base applies to the catheter about the "
            "base axis +x over the last step (the rotation drive's load)", "N.m",
            initial=calc, display_unit="N.mm"),
        Var("proximal.F_y", R, out, c, "Force the base exerts on the catheter over the last "
            "step, y", "N", initial=calc, display_unit="mN"),
        Var("proximal.F_z", R, out, c, "Force the base exerts on the catheter over the last "
            "step, z", "N", initial=calc, display_unit="mN"),
        Var("proximal.M_y", R, out, c, "Moment the base clamp applies to the catheter over "
            "the last step, y", "N.m", initial=calc, display_unit="N.mm"),
        Var("proximal.M_z", R, out, c, "Moment the base clamp applies to the catheter over "
            "the last step, z", "N.m", initial=calc, display_unit="N.mm"),
        Var("joint.q_out", R, out, c, "Bend of joint i about d1 (out of the plane for a "
            "planar rod)", "rad", initial=calc, display_unit="deg", size=n),
        Var("joint.twist", R, out, c, "Twist of joint i about d3_i through parallel "
            "transport, in (-pi, pi]", "rad", min=-math.pi, max=math.pi, initial=calc,
            display_unit="deg", size=n),
        Var("energy.joints", R, out, c, "Elastic energy of the joints", "J", min=0.0,
            initial=calc),
    ]


@dataclass(frozen=True)
class RodState:
    """The model state: the rod's flat state array (spatial.Rod.state: the header, the link
    quaternions (w, x, y, z), the tracked arclengths, the friction state), with the
    arclengths not yet tracked (NaN in the rod: no wall point found yet) as 0 and marked
    False in `tracked`, since a serialized state holds finite numbers only."""
    rod: np.ndarray
    tracked: np.ndarray


def _arclengths(n: int) -> slice:
    """Where the tracked arclengths stand in spatial.Rod.state()."""
    h = spatial.solver.H_SIZE
    return slice(h + 4 * n, h + 5 * n)


def _rod_state(flat: np.ndarray, n: int) -> RodState:
    flat = flat.copy()
    tracked = np.isfinite(flat[_arclengths(n)])
    flat[_arclengths(n)][~tracked] = 0.0
    return RodState(flat, tracked)


class CatheterVessel3D(FmiFace):
    """The 3D catheter with torsion (docs/model.md §10): inputs v_proximal, omega_proximal
    and the dead tip load; outputs the tip pose and roll, the base's force and torque."""

    description = ("3D catheter with torsion: chain of rigid links with one orientation "
                   "each, bending about two axes and twisting, driven by insertion and "
                   "spin at the base, dead tip load; free rod (no wall contact yet)")
    # the planar FMU's author, version, experiment (0-0.4 s, 1 ms) and default build
    author, version = planar.CatheterVessel.author, planar.CatheterVessel.version
    default_experiment = planar.CatheterVessel.default_experiment
    DEFAULT_CONFIG = planar.CatheterVessel.DEFAULT_CONFIG
    CONFIG_FILE = "catheter_vessel3d_build.json"
    STATE_TYPE = RodState
    UNITS = {"1/m": _face.Unit({"m": -1}), "J": _face.Unit({"kg": 1, "m": 2, "s": -2})}
    # the outputs a model state determines alone (its pose), checked when a state is set
    POSE = ("tip.x", "tip.y", "tip.z", "tip.angle", "tip.dir", "tip.quat", "tip.roll",
            "proximal.x", "proximal.roll", "joint.q", "joint.q_out", "joint.twist",
            "energy.joints")

    def __init__(self, **kwargs):
        self.rod = None
        super().__init__(**kwargs)
        n = int(self.config["n_links"])
        self._wall = {name: (np.zeros(n) if name in ("contact.f_n", "contact.f_t") else 0)
                      for name in WALL_OUTPUTS}

    def variables(self):
        return variable_table(int(self.config["n_links"]))

    # ---- FMI values -> physics ---------------------------------------------------------
    def _params(self) -> spatial.Params:
        v = self.values
        return spatial.Params(n_links=int(self.config["n_links"]),
                              **{f: v[name] for name, f in PARAMS.items()})

    def _inputs(self) -> spatial.Inputs:
        u = [self.values[name] for name in INPUTS]
        return spatial.Inputs(u[0], u[1], tuple(u[2:5]), tuple(u[5:8]))

    def _rod_outputs(self) -> dict:
        out = spatial.outputs(self.rod)
        out.update(self._wall)
        return out

    # ---- hooks -------------------------------------------------------------------------
    def start_model(self):
        self.rod = spatial.Rod(self._params())   # validates them (cp.ModelError)
        self.rod.set_inputs(self._inputs())
        return self._rod_outputs()

    def values_set(self, names):
        self.rod.set_inputs(self._inputs())   # only inputs: a fixed parameter set while stepping is refused

    def step_model(self, t, dt):
        self.rod.step(dt)   # in place; raises with the state unchanged
        return self._rod_outputs()

    def get_model_state(self):
        return _rod_state(self.rod.state(), self.rod.n)

    def set_model_state(self, state):
        rod = spatial.Rod(self._params())
        _face.check_layout(state, _rod_state(rod.state(), rod.n))   # n links, dtypes
        h = spatial.solver.H_SIZE   # the header, then the n link quaternions
        q = state.rod[h:h + 4 * rod.n].reshape(rod.n, 4)
        norm = np.linalg.norm(q, axis=1)
        if not np.all(np.abs(norm - 1.0) <= 1e-12):
            k = int(np.argmax(np.abs(norm - 1.0)))
            raise ValueError(f"model state: the quaternion of link {k + 1} has norm "
                             f"{float(norm[k])!r}, not 1")
        flat = state.rod.copy()
        flat[_arclengths(rod.n)][~state.tracked] = np.nan
        rod.load(flat)
        rod.set_inputs(self._inputs())
        self.rod = rod

    def check_state_outputs(self, outputs):
        """A state's pose outputs must be those of its model state (check_pose)."""
        _face.check_pose(outputs, spatial.outputs(self.rod), self.POSE,
                         "the link orientations and base of the state")
