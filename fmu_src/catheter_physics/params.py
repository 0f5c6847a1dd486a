"""Parameters and inputs of the catheter-vessel model, by their docs/model.md §7 names.

All values are SI (m, kg, s, N, rad). `Params` is fixed for a run (FMI parameters);
`Inputs` may change at every step (FMI inputs). `NAMES` maps each FMI variable name to
the field it sets, so the FMU face, the harness and `.ssv` files share one vocabulary.
"""
from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError

N_PER_MM15 = 1e3 ** 1.5  # 1 N/mm^1.5 in N/m^1.5 (31622.78)

# The geometric domain (m). The vessel queries work in absolute coordinates in float64,
# against penetrations of um and below: within 10 m of the insertion point one ulp is
# < 2e-15 m. Radii and links below 1 um are outside what the contact law describes.
LENGTH_MIN, LENGTH_MAX, RADIUS_MAX = 1e-6, 10.0, 0.1
# Params field -> (FMI name, min, max), inclusive: check_params enforces these, and the
# FMU declares them as the variables' min/max.
RANGES = {
    "link_length": ("catheter.link_length", LENGTH_MIN, 1.0),
    "R_c": ("catheter.R_c", LENGTH_MIN, RADIUS_MAX),
    "R_v": ("vessel.R_v", LENGTH_MIN, RADIUS_MAX),
    "x_bend": ("vessel.x_bend", -LENGTH_MAX, LENGTH_MAX),
    "fillet_radius": ("vessel.fillet_radius", 0.0, LENGTH_MAX),
    "l_ref": ("contact.l_ref", LENGTH_MIN, 1.0),
}


@dataclass(frozen=True)
class Params:
    """Fixed parameters (docs/model.md §2-4). Geometry: 'bend' (kink at x_bend, angle alpha),
    'arc' (the bend with a circular fillet of radius fillet_radius), 'polyline' (points)."""
    n_links: int = 20
    link_length: float = 1e-4          # l, m
    R_c: float = 5e-4                  # catheter radius, m
    density: float = 6.5e3             # rho, kg/m^3
    K_c: float = 8.9e-3                # joint stiffness, N m/rad
    damping: float = 1e-8              # joint damping c_j, N m s/rad
    q0: tuple = ()                     # rest angles, rad (empty: all zero)
    R_v: float = 5e-4                  # vessel radius, m (constant part)
    alpha: float = math.radians(5.0)   # bend angle, rad
    x_bend: float = float("nan")       # kink x, m (nan: default_x_bend, the docs/model.md §3 formula)
    geometry: str = "bend"
    fillet_radius: float = 0.0         # m, for geometry 'arc'
    polyline: tuple = ()               # ((x, y), ...) m, for geometry 'polyline'
    radius_table: tuple = ()           # ((s, R_v), ...) arclength m -> radius m; empty: R_v
    friction_law: str = "ikuta"        # 'ikuta' | 'coulomb'
    k_t: float = 1e5                   # coulomb stick stiffness, N/m
    solver: str = "implicit"           # 'implicit' (default) | 'paper' (explicit Eq. 12-14)
    max_substep: float = 1e-3          # implicit solver's largest internal step, s
    paper_substep: float = 1e-7        # explicit scheme's step, s (stable below ~1e-6 at Table 1)
    EI: float = 0.0                    # bending stiffness, N m^2 (0: K_c per joint; model.joint_stiffness)
    contact_model: int = 1             # 1: points at link ends (the paper's); 2: line contact
    l_ref: float = 1e-4                # line contact: K_v acts per l_ref of length, m

    def replace(self, **kw) -> "Params":
        return dataclasses.replace(self, **kw)


@dataclass(frozen=True)
class Inputs:
    """Inputs held constant over a communication step (docs/model.md §7)."""
    v_proximal: float = 1e-3           # m/s
    K_v: float = 0.5 * N_PER_MM15      # N/m^1.5
    mu_s0: float = 0.08
    mu_d0: float = 0.04
    mu_s_slope: float = 0.0            # 1/rad
    mu_d_slope: float = 0.0            # 1/rad

    def replace(self, **kw) -> "Inputs":
        return dataclasses.replace(self, **kw)


# FMI name -> (which struct, field). FRICTION_LAWS maps the FMI integer.
NAMES = {
    "v_proximal": ("inputs", "v_proximal"),
    "vessel.K_v": ("inputs", "K_v"),
    "vessel.mu_s0": ("inputs", "mu_s0"),
    "vessel.mu_d0": ("inputs", "mu_d0"),
    "vessel.mu_s_slope": ("inputs", "mu_s_slope"),
    "vessel.mu_d_slope": ("inputs", "mu_d_slope"),
    "vessel.R_v": ("params", "R_v"),
    "vessel.alpha": ("params", "alpha"),
    "vessel.x_bend": ("params", "x_bend"),
    "catheter.K_c": ("params", "K_c"),
    "catheter.R_c": ("params", "R_c"),
    "catheter.link_length": ("params", "link_length"),
    "catheter.density": ("params", "density"),
    "catheter.damping": ("params", "damping"),
    "friction.law": ("params", "friction_law"),
    "friction.k_t": ("params", "k_t"),
    "vessel.fillet_radius": ("params", "fillet_radius"),
    "contact.model": ("params", "contact_model"),
    "contact.l_ref": ("params", "l_ref"),
    "catheter.EI": ("params", "EI"),
}
FRICTION_LAWS = {1: "ikuta", 2: "coulomb"}
CONTACT_MODELS = {1: "points at link ends", 2: "line"}


def default_x_bend(p: Params) -> float:
    """docs/model.md §3: the straight catheter's tip touches the inclined wall at t = 0, i.e.
    n l - (R_v - R_c)/sin|alpha|; n l where that is undefined (alpha = 0, no bend) or the
    same (R_v = R_c). The FMU takes x_bend as given instead (docs/model.md §7)."""
    nl = p.n_links * p.link_length
    if p.alpha == 0 or p.R_v == p.R_c:
        return nl
    return nl - (p.R_v - p.R_c) / math.sin(abs(p.alpha))


def apply(params: Params, inputs: Inputs, values: dict) -> tuple[Params, Inputs]:
    """Return (params, inputs) with the FMI-named `values` applied."""
    pk, ik = {}, {}
    for name, value in values.items():
        if name not in NAMES:
            raise ModelError(name, value, "unknown variable")
        which, fld = NAMES[name]
        if fld == "friction_law":
            if value not in FRICTION_LAWS and value not in FRICTION_LAWS.values():
                raise ModelError(name, value, "must be 1 (ikuta) or 2 (coulomb)")
            value = FRICTION_LAWS.get(value, value)
        (pk if which == "params" else ik)[fld] = value
    return params.replace(**pk), inputs.replace(**ik)


def _finite(name, v):
    if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
        raise ModelError(name, v, "must be a finite number")


def check_inputs(u: Inputs) -> None:
    """Raise ModelError for an input outside its physical range."""
    for fmi, (which, fld) in NAMES.items():
        if which == "inputs":
            _finite(fmi, getattr(u, fld))
    if u.K_v < 0:
        raise ModelError("vessel.K_v", u.K_v, "must be >= 0")
    for fmi in ("vessel.mu_s0", "vessel.mu_d0"):
        if getattr(u, NAMES[fmi][1]) < 0:
            raise ModelError(fmi, getattr(u, NAMES[fmi][1]), "must be >= 0")
    if u.mu_d0 > u.mu_s0:
        raise ModelError("vessel.mu_d0", u.mu_d0, f"must be <= vessel.mu_s0 = {u.mu_s0!r}")


def check_params(p: Params) -> None:
    """Raise ModelError for a parameter outside its physical range."""
    for fmi, (which, fld) in NAMES.items():
        if which == "params" and fld not in ("friction_law", "x_bend"):
            _finite(fmi, getattr(p, fld))
    if not (isinstance(p.n_links, (int, np.integer)) and p.n_links >= 1):
        raise ModelError("catheter.n_links", p.n_links, "must be an integer >= 1")
    for fmi in ("catheter.K_c", "catheter.density"):
        v = getattr(p, NAMES[fmi][1])
        if v <= 0:
            raise ModelError(fmi, v, "must be > 0")
    if p.EI < 0:
        raise ModelError("catheter.EI", p.EI, "must be >= 0 (0: catheter.K_c per joint)")
    if p.contact_model not in CONTACT_MODELS:
        raise ModelError("contact.model", p.contact_model, "must be 1 (points at link ends) or 2 (line)")
    if not math.isnan(p.x_bend):
        _finite("vessel.x_bend", p.x_bend)
    _finite("vessel.fillet_radius", p.fillet_radius)
    for fld, (fmi, lo, hi) in RANGES.items():
        v = getattr(p, fld)
        if not lo <= v <= hi and not (fld == "x_bend" and math.isnan(v)):
            raise ModelError(fmi, v, f"must be in [{lo!r}, {hi!r}] m")
    if p.n_links * p.link_length > LENGTH_MAX:
        raise ModelError("catheter.link_length", p.link_length,
                         f"the catheter (n l, n = {p.n_links}) must be at most {LENGTH_MAX!r} m long")
    if p.damping < 0:
        raise ModelError("catheter.damping", p.damping, "must be >= 0")
    if p.k_t <= 0:   # the coulomb law's spring elongation is -f_t/k_t
        raise ModelError("friction.k_t", p.k_t, "must be > 0")
    for name in ("max_substep", "paper_substep"):
        v = getattr(p, name)
        _finite(name, v)
        if v <= 0:
            raise ModelError(name, v, "must be > 0")
    for name, arr in (("catheter.q0", p.q0), ("vessel.polyline", p.polyline), ("vessel.radius_table", p.radius_table)):
        if len(arr) and not np.all(np.isfinite(np.asarray(arr, float))):
            raise ModelError(name, arr, "must be finite numbers")
    if p.R_v < p.R_c:
        raise ModelError("vessel.R_v", p.R_v, f"must be >= catheter.R_c = {p.R_c!r}")
    if not abs(p.alpha) < math.pi / 2:
        raise ModelError("vessel.alpha", p.alpha, "must be in (-pi/2, pi/2)")
    if p.friction_law not in FRICTION_LAWS.values():
        raise ModelError("friction.law", p.friction_law, "must be 'ikuta' or 'coulomb'")
    if p.solver not in ("implicit", "paper"):
        raise ModelError("solver", p.solver, "must be 'implicit' or 'paper'")
    if p.solver == "paper" and p.friction_law != "ikuta":
        raise ModelError("friction.law", p.friction_law, "the paper's explicit solver has "
                         "only Appendix A's law: use 'ikuta', or solver 'implicit'")
    if p.solver == "paper" and p.contact_model != 1:
        raise ModelError("contact.model", p.contact_model, "the paper's explicit solver has "
                         "only the paper's contact points: use 1, or solver 'implicit'")
    if p.q0 and len(p.q0) != p.n_links:
        raise ModelError("catheter.q0", len(p.q0), f"needs {p.n_links} rest angles")
    if len(p.polyline) and not np.all(np.abs(np.asarray(p.polyline, float)) <= LENGTH_MAX):
        raise ModelError("vessel.polyline", p.polyline, f"coordinates must be within +-{LENGTH_MAX!r} m")
    if len(p.radius_table):
        tab = np.asarray(p.radius_table, float)
        if tab.ndim != 2 or tab.shape[1] != 2 or not np.all(np.abs(tab[:, 0]) <= 10 * LENGTH_MAX) \
                or not np.all(tab[:, 1] <= RADIUS_MAX) or np.any(np.diff(tab[:, 0]) <= 0):
            raise ModelError("vessel.radius_table", p.radius_table, "must be (s, R_v) rows with "
                             f"increasing s (m) and R_v <= {RADIUS_MAX!r} m")


# ---- SSP parameter sets (.ssv) -------------------------------------------------------
_SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
_SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"


def read_ssv(path) -> dict:
    """FMI-named values of an SSP 1.0 parameter set: {name: float | int}."""
    root = ET.parse(path).getroot()
    out = {}
    for par in root.iter(f"{{{_SSV_NS}}}Parameter"):
        name = par.get("name")
        for child in par:
            tag = child.tag.split("}")[1]
            raw = child.get("value")
            out[name] = int(raw) if tag == "Integer" else float(raw)
    return out


def write_ssv(path, name: str, values: dict, units: dict | None = None) -> None:
    """Write `values` ({FMI name: number}) as an SSP 1.0 parameter set."""
    ET.register_namespace("ssv", _SSV_NS)
    ET.register_namespace("ssc", _SSC_NS)
    root = ET.Element(f"{{{_SSV_NS}}}ParameterSet", {"version": "1.0", "name": name})
    pars = ET.SubElement(root, f"{{{_SSV_NS}}}Parameters")
    for k, v in values.items():
        par = ET.SubElement(pars, f"{{{_SSV_NS}}}Parameter", {"name": k})
        if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            ET.SubElement(par, f"{{{_SSV_NS}}}Integer", {"value": str(int(v))})
        else:
            attrs = {"value": repr(float(v))}
            if units and k in units:
                attrs["unit"] = units[k]
            ET.SubElement(par, f"{{{_SSV_NS}}}Real", attrs)
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="UTF-8")
