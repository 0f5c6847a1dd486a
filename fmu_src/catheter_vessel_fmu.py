"""CatheterVessel: the FMI 2.0 co-simulation face of catheter_physics (docs/model.md §7).

Thin: the variable table (the one place that defines the interface), the mapping of FMI
values to catheter_physics.Params/Inputs, and the state's layout check. Everything generic
(units, modelDescription, error handling, FMU state and its codec) is in fmi_face.py and the
modules it imports (fmi_variables, fmi_state; fmi_build at build time); all physics is in
catheter_physics. Built by `python build_fmu.py` (which writes the build settings,
n_links, to resources/catheter_vessel_build.json; read per instance).
`python build_fmu.py --vessel models/vessels/NAME.csv` builds it with a polyline vessel
instead of the bend: the CSV ships in resources/ (its name in the build settings).
"""
import dataclasses
import math
from pathlib import Path

import catheter_physics as cp
import fmi_bootstrap
import numpy as np
from pythonfmu.default_experiment import DefaultExperiment


_face = globals().get("_face") or fmi_bootstrap.load_face(__file__)   # fmi_bootstrap.py
FmiFace, Var = _face.FmiFace, _face.Var

_P, _I = cp.Params(), cp.Inputs()
# |vessel.alpha| < pi/2 (catheter_physics.check_params): the largest double below it
_ALPHA_MAX = math.nextafter(math.pi / 2, 0.0)
# m/s: |v_proximal|. The quasi-static contact model holds at the paper's mm/s to a robot's
# cm/s (docs/model.md §7); at 0.1 m/s the base moves one default link length (0.1 mm)
# per 1 ms communication step
V_PROXIMAL_MAX = 0.1
# the geometric parameters' ranges are the physics' (catheter_physics.params.RANGES)
_RANGES = {fmi: {"min": lo, "max": hi} for fmi, lo, hi in cp.params.RANGES.values()}


def variable_table(n: int, vessel: str = None, radius_table: bool = False) -> list:
    """The interface of an n-link build (docs/model.md §7). Order = value references. A polyline
    vessel build (`vessel`: the CSV's name) has no vessel.alpha / vessel.x_bend, and no
    vessel.R_v if the CSV gives the radius (R_v_m)."""
    l = _P.link_length
    R, I, O = "Real", "Integer", "parameter"
    rows = [
        # inputs: held over a communication step, may change at every communication point
        Var("v_proximal", R, "input", "continuous", "Proximal insertion speed dx_b/dt "
            "(|v_proximal| <= 0.1 m/s: the quasi-static contact model's range, mm/s to cm/s)",
            "m/s", _I.v_proximal, -V_PROXIMAL_MAX, V_PROXIMAL_MAX, display_unit="mm/s"),
        Var("vessel.K_v", R, "input", "continuous",
            "Wall stiffness of the normal contact law f_n = K_v delta^1.5 (Eq. 10)",
            "N/m1.5", _I.K_v, min=0.0, display_unit="N/mm1.5"),
        Var("vessel.mu_s0", R, "input", "continuous",
            "Static friction coefficient at contact angle 0: mu_s = mu_s0 + mu_s_slope theta",
            "1", _I.mu_s0, min=0.0),
        Var("vessel.mu_d0", R, "input", "continuous",
            "Kinetic friction coefficient at contact angle 0: mu_d = mu_d0 + mu_d_slope theta "
            "(<= vessel.mu_s0)", "1", _I.mu_d0, min=0.0),
        Var("vessel.mu_s_slope", R, "input", "continuous",
            "Slope of mu_s over the contact angle (clamped at 0)", "1/rad", _I.mu_s_slope),
        Var("vessel.mu_d_slope", R, "input", "continuous",
            "Slope of mu_d over the contact angle (clamped at 0, kept <= mu_s)", "1/rad",
            _I.mu_d_slope),
        # parameters: fixed, set before exitInitializationMode
        Var("vessel.R_v", R, O, "fixed", "Vessel radius (>= catheter.R_c)", "m", _P.R_v,
            **_RANGES["vessel.R_v"], initial="exact", display_unit="mm"),
        Var("vessel.alpha", R, O, "fixed", "Bend angle of the vessel centerline (kink at "
            "vessel.x_bend, counter-clockwise; |alpha| < pi/2)", "rad", _P.alpha,
            min=-_ALPHA_MAX, max=_ALPHA_MAX, initial="exact", display_unit="deg"),
        Var("vessel.x_bend", R, O, "fixed", "x of the centerline's kink; the paper scenario "
            "uses n l - (R_v - R_c)/sin(alpha)", "m", n * l, **_RANGES["vessel.x_bend"],
            initial="exact", display_unit="mm"),
        Var("catheter.K_c", R, O, "fixed", "Elastic coefficient of each joint", "N.m/rad",
            _P.K_c, min=0.0, initial="exact", display_unit="N.mm/rad"),
        Var("catheter.R_c", R, O, "fixed", "Catheter radius", "m", _P.R_c,
            **_RANGES["catheter.R_c"], initial="exact", display_unit="mm"),
        Var("catheter.link_length", R, O, "fixed", "Length l of each rigid link", "m", l,
            **_RANGES["catheter.link_length"], initial="exact", display_unit="mm"),
        Var("catheter.density", R, O, "fixed", "Density of the catheter material", "kg/m3",
            _P.density, min=0.0, initial="exact"),
        Var("catheter.damping", R, O, "fixed", "Joint damping c_j", "N.m.s/rad", _P.damping,
            min=0.0, initial="exact"),
        Var("catheter.n_links", I, "local", "constant",
            "Number of rigid links n (set at build time: build_fmu.py --links N)",
            start=n, min=1, initial="exact"),
        Var("friction.law", I, O, "fixed", "Friction law: 1 = ikuta (Appendix A), "
            "2 = coulomb (regularised stick-slip)", start=1, min=1, max=2, initial="exact"),
        Var("friction.k_t", R, O, "fixed", "Tangential stick stiffness of the coulomb law",
            "N/m", _P.k_t, min=0.0, initial="exact"),
        # outputs: of the state at the communication point (no direct feedthrough)
        Var("tip.x", R, "output", "continuous", "Tip position p_n, x", "m",
            initial="calculated", display_unit="mm"),
        Var("tip.y", R, "output", "continuous", "Tip position p_n, y", "m",
            initial="calculated", display_unit="mm"),
        Var("tip.angle", R, "output", "continuous", "Direction of link n (from +x)", "rad",
            initial="calculated", display_unit="deg"),
        Var("proximal.x", R, "output", "continuous", "Base position x_b", "m",
            initial="calculated", display_unit="mm"),
        Var("proximal.F_x", R, "output", "continuous", "Axial force the base exerts on the "
            "catheter over the last step (the actuator's load)", "N", initial="calculated",
            display_unit="mN"),
        Var("contact.F_n", R, "output", "continuous", "Sum of the normal force magnitudes",
            "N", min=0.0, initial="calculated", display_unit="mN"),
        Var("contact.F_t", R, "output", "continuous", "Sum of the friction force magnitudes",
            "N", min=0.0, initial="calculated", display_unit="mN"),
        Var("contact.count", I, "output", "discrete", "Number of points in contact",
            min=0, max=n, initial="calculated"),
        Var("contact.max_penetration", R, "output", "continuous",
            "Largest penetration delta_i (0 without contact)", "m", min=0.0,
            initial="calculated", display_unit="um"),
        Var("contact.jammed", I, "output", "discrete", "Points whose friction mode could not "
            "be made consistent in the last step (steep wall, docs/model.md §4.3)", min=0, max=n,
            initial="calculated"),
        Var("joint.q", R, "output", "continuous", "Joint angle q_i", "rad",
            initial="calculated", display_unit="deg", size=n),
        Var("contact.f_n", R, "output", "continuous", "Normal force magnitude at point i",
            "N", min=0.0, initial="calculated", display_unit="mN", size=n),
        Var("contact.f_t", R, "output", "continuous", "Friction force at point i, signed "
            "(+ along the centerline's forward tangent)", "N", initial="calculated",
            display_unit="mN", size=n),
        # appended by issue 11 part 3 / issue 13 (new value references after the above)
        Var("vessel.beyond_end", I, "output", "discrete", "Points past the end of the "
            "modelled centerline (a polyline's last or first point): there the wall is the "
            "end segment's straight extension (a warning is logged when this becomes > 0)",
            min=0, max=n, initial="calculated"),
        Var("contact.model", I, O, "fixed", "Contact model: 1 = points at the link ends with "
            "f_n = K_v delta^1.5 each (the paper's); 2 = line contact along each link, "
            "(K_v / contact.l_ref) delta(s)^1.5 per unit length", start=_P.contact_model,
            min=1, max=2, initial="exact"),
        Var("contact.l_ref", R, O, "fixed", "Line contact (contact.model = 2): the length "
            "over which the wall stiffness K_v acts (the paper's link length: line and point "
            "models carry the same stiffness at n = 20)", "m", _P.l_ref,
            **_RANGES["contact.l_ref"], initial="exact", display_unit="mm"),
        Var("catheter.EI", R, O, "fixed", "Bending stiffness: 0 = catheter.K_c at every "
            "joint (the paper's chain); > 0 = joint stiffnesses EI/l, 2 EI/l at the base "
            "(the chain converges to an Euler-Bernoulli beam)", "N.m2", _P.EI, min=0.0,
            initial="exact"),
        Var("vessel.fillet_radius", R, O, "fixed", "Radius of the circular arc that rounds "
            "the centerline's kink (a polyline vessel: each corner); 0 = the paper's kink",
            "m", _P.fillet_radius, **_RANGES["vessel.fillet_radius"], initial="exact",
            display_unit="mm"),
    ]
    if vessel is not None:
        drop = {"vessel.alpha", "vessel.x_bend"} | ({"vessel.R_v"} if radius_table else set())
        rows = [r for r in rows if r.name not in drop]
    return rows


def check_vessel(points, length=0.0) -> None:
    """A polyline vessel of a build (x_m, y_m in the catheter's frame: the base starts at
    the origin, the catheter along +x): its first segment must lie on the x axis, point
    along +x and reach the tip's start x = n l = `length` (the straight catheter lies in
    it at t = 0; the base is driven along the x axis: keep that segment at least as long
    as the insertion). Before the first point the vessel continues as a ray."""
    (x0, y0), (x1, y1) = points[0], points[1]
    if not (y0 == 0.0 and y1 == 0.0 and x1 > x0 and x1 >= length):
        raise cp.ModelError("vessel.csv", [list(map(float, points[0])), list(map(float, points[1]))],
                            f"the first segment must lie on the x axis, point along +x and "
                            f"reach the tip's start x = n l = {length!r}")


class CatheterVessel(FmiFace):
    """Catheter-vessel contact and friction (docs/model.md §7): inputs v_proximal, K_v and the
    friction coefficients; outputs the tip pose, base force and contact forces."""

    description = ("Catheter-vessel contact and friction: planar chain of rigid links in a "
                   "bent vessel, Hertz-type wall (delta^1.5), Ikuta/Coulomb friction")
    author = "CatheterVessel team"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=0.4, step_size=1e-3)
    CONFIG_FILE = "catheter_vessel_build.json"
    DEFAULT_CONFIG = {"n_links": 20}
    STATE_TYPE = cp.State   # serialized by the face's codec

    def __init__(self, **kwargs):
        self.model = None
        self.stepper = None       # cp.stepper_for(model): the live state, inputs and outputs
        self._model_key = None
        self._pnames = [k for k, (which, _) in cp.NAMES.items() if which == "params"]
        self._pcache = (None, None)
        self._iv = self._u = None  # the input values (Inputs' field order) and their Inputs
        self._pending = False      # values set since the stepper got them (values_set)
        self._native_of = self._native_entry = None   # the stepper native_entry is for, its dict
        self._params_set = False   # ... among them a parameter
        super().__init__(**kwargs)
        self._pnames = [k for k in self._pnames if k in self.values]  # polyline: fewer
        fmi = {fld: name for name, (which, fld) in cp.NAMES.items() if which == "inputs"}
        self._input_names = frozenset(fmi.values())
        self._input_vrs = np.array([self._slots[fmi[f.name]][1] for f in dataclasses.fields(cp.Inputs)])
        self._real = self._fmi_buffers()["Real"]
        self._layout = cp.output_layout(int(self.config["n_links"]))
        # vessel.beyond_end: (its offset in the flat outputs, its buffer, its value reference)
        self._beyond = (next(off for name, off, _ in self._layout if name == "vessel.beyond_end"),
                        self._fmi_buffers()["Integer"], self._out_slots["vessel.beyond_end"][1])

    def variables(self):
        self.vessel = None  # polyline builds: (points (k, 2) in m, radius table or ())
        name = self.config.get("vessel")
        if name:
            points, table = cp.vessel.load_polyline_csv(Path(self.resources or ".") / name)
            check_vessel(points)
            self.vessel = (points, table)
        return variable_table(int(self.config["n_links"]), name,
                              bool(self.vessel and self.vessel[1]))

    def to_xml(self, model_options: dict = {}):
        root = _face.Fmi2Slave.to_xml(self, model_options)
        if self.vessel is not None:
            pts = self.vessel[0]
            root.set("description", type(self).description.replace(
                "in a bent vessel", f"in a polyline vessel ({self.config['vessel']} in "
                f"resources/: {len(pts)} centerline points in the catheter's frame, the base "
                "starting at the origin; the end segments continue as rays"
                + (", radius from its R_v_m column" if self.vessel[1] else "") + ")"))
        return self.finish_model_description(root)

    def output_layout(self):
        return self._layout

    # ---- FMI values -> physics ---------------------------------------------------------
    def _params(self):
        """Params of the current values, rebuilt only when they changed."""
        v = self.values
        pv = tuple(v[n] for n in self._pnames)
        if pv != self._pcache[0]:
            params = cp.apply(cp.Params(n_links=int(self.config["n_links"])), cp.Inputs(),
                              dict(zip(self._pnames, pv)))[0]
            if self.vessel is not None:  # polyline build
                pts, table = self.vessel
                check_vessel(pts, params.n_links * params.link_length)
                params = params.replace(
                    geometry="polyline", radius_table=table,
                    polyline=tuple((float(x), float(y)) for x, y in pts),
                    R_v=min(r for _, r in table) if table else params.R_v)
            self._pcache = (pv, params)
        return self._pcache[1]

    def _inputs(self):
        """Inputs of the current values: read from the buffer in one go, a new Inputs only
        when they changed."""
        iv = self._real[self._input_vrs].tolist()
        if iv != self._iv:
            self._u, self._iv = cp.Inputs(*iv), iv
        return self._u

    def _ensure_model(self, params):
        """The model and stepper of `params` (built when they changed; validates them,
        cp.ModelError); a running state carries over to a rebuilt model."""
        if params is self._model_key:
            return self.model
        key = repr(params)
        if key != repr(self._model_key):
            model = cp.build_model(params)
            # the kernel's warnings (numba missing, a cache miss) go to the FMU log
            with _face.forward_log("catheter_physics.kernel", self):
                stepper = cp.stepper_for(model)
            if self.stepper is not None:
                stepper.load(self.stepper.state())
            self.model, self.stepper = model, stepper
        self._model_key = params
        return self.model

    def _sync(self):
        """Give the stepper the values set since the last step (cp.ModelError: refused,
        and tried again at the next step)."""
        if self._params_set:
            self._ensure_model(self._params())
        self.stepper.set_inputs(self._inputs())
        self._pending = self._params_set = False

    # ---- hooks -------------------------------------------------------------------------
    def values_set(self, names):
        self._pending = True
        self._params_set = self._params_set or not names <= self._input_names

    def start_model(self):
        self._ensure_model(self._params())
        st = self.stepper
        st.set_inputs(self._inputs())
        st.load(cp.initial_state(self.model))
        st.update_outputs()
        self._pending = self._params_set = False
        return st.out

    def step_model(self, t, dt):
        if self._pending:
            self._sync()
        st = self.stepper
        st.step(dt)      # in place; raises with the state unchanged
        out = st.out
        i, ibuf, vr = self._beyond
        if out[i] > 0 and not ibuf[vr] > 0:   # the buffers still hold the last step's outputs
            self.log_msg(_face.Fmi2Status.warning,
                         f"doStep(t = {t!r}, h = {dt!r}): {int(out[i])} point(s) past the end of "
                         "the modelled vessel centerline: there the wall is the end segment's "
                         "straight extension (output vessel.beyond_end)")
        return out

    def native_entry(self):
        """The compiled stepper's C entry (kernel.compiled.Compiled.native), while nothing
        waits to reach the stepper; None on the numpy reference."""
        st = self.stepper
        if self._pending or not hasattr(st, "native"):
            return None
        if self._native_of is not st:
            names = {fld: name for name, (which, fld) in cp.NAMES.items() if which == "inputs"}
            self._native_of = st
            self._native_entry = {**st.native(),
                                  "input_names": [names[f.name] for f in dataclasses.fields(cp.Inputs)]}
        return self._native_entry

    def native_done(self):
        st = self.stepper
        st.native_done()     # its State, outputs and Inputs caches follow st and par
        # the inputs in force are the kernel's, not the buffer's: a value set since the last
        # native step (refused there, or not stepped yet) still has to reach the stepper
        self._u = st.inputs
        self._iv = list(dataclasses.astuple(self._u))

    def get_model_state(self):
        return self.stepper.state()   # a cp.State owning copies

    def set_model_state(self, state):
        model = self._ensure_model(self._params())
        _face.check_layout(state, cp.initial_state(model))   # n links, dtypes
        self.stepper.load(state)
        self._pending = True     # the restored inputs reach the stepper at the next step

    # the outputs a state's model state determines alone (its joint angles and base)
    POSE = ("tip.x", "tip.y", "tip.angle", "proximal.x", "joint.q")

    def check_state_outputs(self, outputs):
        """A state's pose outputs must be those of its model state (1e-9 relative,
        1e-12 absolute): a crafted tip.x is refused, not read with OK."""
        if not outputs:
            return
        pose = cp.outputs(self.model, self.stepper.state(), self._inputs())
        for name in (n for n in self.POSE if n in outputs):
            saved = np.atleast_1d(np.asarray(outputs[name], float))
            want = np.atleast_1d(np.asarray(pose[name], float))
            off = ~(np.abs(saved - want) <= 1e-12 + 1e-9 * np.abs(want))
            if off.any():
                i = int(np.argmax(off))
                at = name if saved.size == 1 else f"{name}[{i + 1}]"
                raise ValueError(f"state output {at} = {float(saved[i])!r}: its model state "
                                 f"gives {float(want[i])!r} (the joint angles and base of the "
                                 f"state)")
