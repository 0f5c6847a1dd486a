"""The compiled implicit step behind the reference's interface: a per-model instance
holding the packed parameters, geometry and work arrays (allocated once), and
`advance`/`outputs` with the signatures of solvers/implicit.advance and model.outputs.

What it implements is checked when the instance is made (`unsupported`): a model it
does not cover runs on the numpy reference, with a log line saying why.
"""
import dataclasses
import logging
import math

import numpy as np

from .. import friction
from ..errors import SolverError
from ..params import Inputs, Params
from ..state import State
from . import cache, implicit as k

log = logging.getLogger("catheter_physics.kernel")

# Params fields the kernel implements, any value (the solver: "implicit" only)
IMPLEMENTED = {"n_links", "link_length", "K_c", "R_c", "R_v", "density", "damping", "alpha",
               "x_bend", "geometry", "fillet_radius", "polyline", "radius_table", "q0",
               "friction_law", "k_t", "max_substep", "paper_substep", "solver", "EI",
               "l_ref", "contact_model"}   # tapered tables: unsupported()
INPUTS = {"v_proximal", "K_v", "mu_s0", "mu_d0", "mu_s_slope", "mu_d_slope"}
OUTPUT_SCALARS = ("time", "tip.x", "tip.y", "tip.angle", "proximal.x", "proximal.F_x",
                  "contact.F_n", "contact.F_t", "contact.count", "contact.max_penetration",
                  "contact.jammed", "vessel.beyond_end")


def unsupported(p: Params):
    """Why the kernel cannot run these parameters, or None."""
    if p.solver != "implicit":
        return f"solver {p.solver!r} (the kernel is the implicit solver)"
    tab = np.asarray(p.radius_table, float).reshape(-1, 2)
    if tab.shape[0] > 1 and np.any(np.diff(tab[:, 1]) != 0):
        return "a tapered vessel.radius_table (the inclined wall's frame) is not ported to the kernel yet"
    extra = {f.name for f in dataclasses.fields(Inputs)} - INPUTS
    if extra:
        return f"inputs {sorted(extra)} are not implemented in the kernel"
    default = Params()
    for f in dataclasses.fields(Params):
        if f.name not in IMPLEMENTED and getattr(p, f.name) != getattr(default, f.name):
            return f"Params.{f.name} = {getattr(p, f.name)!r} is not implemented in the kernel"
    return None


def pack_geometry(model):
    cl = model.centerline
    seg = np.column_stack((cl.seg_a, cl.seg_d, cl.seg_s0)) if cl.seg_s0.size else np.zeros((0, 5))
    arc = (np.column_stack((cl.arc_c, cl.arc_r, cl.arc_a0, cl.arc_sweep, cl.arc_s0, cl.arc_sl))
           if cl.arc_r.size else np.zeros((0, 7)))
    return np.concatenate(([seg.shape[0], arc.shape[0], cl.radius_s.size, cl.s_lo, cl.s_hi, model.p.n_links],
                           seg.ravel(), arc.ravel(), cl.radius_s, cl.radius_R, model.q0, model.K,
                           [len(model.kinks[0])], np.column_stack(model.kinks).ravel())).astype(float)


class Compiled:
    """The kernel's buffers for one model."""

    def __init__(self, model):
        cache.load()
        p = model.p
        n = p.n_links
        self.n = n
        self.par = np.zeros(k.P_SIZE)
        self.par[[k.P_N, k.P_L, k.P_DAMP, k.P_RC, k.P_RV, k.P_KT, k.P_MAXSUB, k.P_LAW, k.P_LINE, k.P_LREF]] = (
            n, p.link_length, p.damping, p.R_c, p.R_v, p.k_t, p.max_substep,
            k.LAW_IKUTA if p.friction_law == "ikuta" else k.LAW_COULOMB, p.contact_model == 2, p.l_ref)
        self.geo = pack_geometry(model)
        self.st = np.zeros(k.S_HEAD + 6 * n)
        self.wk = np.zeros((k.W_ROWS, n))
        self.lu = np.zeros((6 * n, 2 * k.KL + k.KU + 1))
        self.rhs = np.zeros(6 * n)
        self.piv = np.zeros(6 * n, np.int64)
        self.out = np.zeros(k.O_HEAD + 3 * n)
        self._u = None        # the Inputs in par, and the State in st (skip re-packing them)
        self._s = None
        self._args = (self.par, self.geo, self.st, self.wk, self.lu, self.rhs, self.piv)

    def set_inputs(self, u):
        if u is self._u:      # Inputs are immutable: the same object, the same values
            return
        self._u = u
        par = self.par
        par[k.P_V] = u.v_proximal
        par[k.P_KV] = u.K_v
        par[k.P_MUS0] = u.mu_s0
        par[k.P_MUD0] = u.mu_d0
        par[k.P_MUS_SLOPE] = u.mu_s_slope
        par[k.P_MUD_SLOPE] = u.mu_d_slope

    def load_state(self, s: State):
        if s is self._s:      # States are immutable: st already holds this one
            return
        self._s = None
        st, n, h = self.st, self.n, k.S_HEAD
        st[k.S_T], st[k.S_XB], st[k.S_VB], st[k.S_FX], st[k.S_JAM] = s.t, s.x_b, s.v_b, s.F_x, s.jammed
        for b, a in ((k.S_Q, s.q), (k.S_QD, s.qd), (k.S_MODE, s.mode), (k.S_UT, s.u_t),
                     (k.S_LAM, s.lam), (k.S_G, s.g)):
            st[h + b * n:h + (b + 1) * n] = a
        self._s = s

    def state(self) -> State:
        """A State owning copies of st (a saved state never changes)."""
        st, n, h = self.st, self.n, k.S_HEAD
        head = st[:h].tolist()
        blk = st[h:].reshape(6, n).copy()
        s = State(head[k.S_T], head[k.S_XB], head[k.S_VB], blk[k.S_Q], blk[k.S_QD],
                  blk[k.S_MODE].astype(np.int8), blk[k.S_UT], blk[k.S_LAM], blk[k.S_G],
                  head[k.S_FX], int(head[k.S_JAM]))
        self._s = s
        return s

    def advance(self, s: State, u, dt: float) -> State:
        self.set_inputs(u)
        self.load_state(s)
        self._s = None        # st changes now
        if k.advance(*self._args, dt):
            h, t = self.wk[k.W_TMP, 0], self.wk[k.W_TMP, 1]
            raise SolverError(f"implicit step of {h:.3g} s at t = {t:.6g} s did not converge "
                              f"after {k.SPLIT_MAX} halvings")
        return self.state()

    def outputs(self, s: State, u) -> dict:
        self.set_inputs(u)
        self.load_state(s)
        k.outputs(self.par, self.geo, self.st, self.wk, self.out)
        o, n = self.out, self.n
        d = dict(zip(OUTPUT_SCALARS, o[:k.O_HEAD].tolist()))
        d["contact.count"] = int(d["contact.count"])
        d["contact.jammed"] = int(d["contact.jammed"])
        beyond = int(d.pop("vessel.beyond_end"))
        d["joint.q"] = o[k.O_HEAD:k.O_HEAD + n].copy()
        d["contact.f_n"] = o[k.O_HEAD + n:k.O_HEAD + 2 * n].copy()
        d["contact.f_t"] = o[k.O_HEAD + 2 * n:].copy()
        d["vessel.beyond_end"] = beyond
        return d
