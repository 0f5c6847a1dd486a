"""The compiled implicit step as a stepper (stepper.py): a per-model instance holding the
packed parameters, geometry, live state and work arrays (allocated once), stepped in
place by the kernel; `advance`/`outputs` (State in, State out) come with the interface.

What it implements is checked when the instance is made (`unsupported`): a model it
does not cover runs on the numpy reference, with a log line saying why.
"""
import dataclasses

import numpy as np

from ..errors import SolverError
from ..params import Inputs, Params
from ..state import State, initial_state
from ..stepper import OUTPUT_SCALARS, Stepper, check_step, invalid_step
from . import cache, implicit as k

# Params fields the kernel implements, any value (the solver: "implicit" only)
IMPLEMENTED = {"n_links", "link_length", "K_c", "R_c", "R_v", "density", "damping", "alpha",
               "x_bend", "geometry", "fillet_radius", "polyline", "radius_table", "q0",
               "friction_law", "k_t", "max_substep", "paper_substep", "solver", "EI",
               "l_ref", "contact_model"}
# the Inputs the kernel implements, in the order of par's input slots P_V.. and of
# native()'s u (that of params.Inputs' fields)
INPUTS = ("v_proximal", "K_v", "mu_s0", "mu_d0", "mu_s_slope", "mu_d_slope")
if len(OUTPUT_SCALARS) != k.O_HEAD:   # the kernel's out layout is stepper.output_layout
    raise ImportError(f"kernel outputs {k.O_HEAD} scalars, stepper.OUTPUT_SCALARS has {len(OUTPUT_SCALARS)}")


def unsupported(p: Params):
    """Why the kernel cannot run these parameters, or None."""
    if p.solver != "implicit":
        return f"solver {p.solver!r} (the kernel is the implicit solver)"
    names = tuple(f.name for f in dataclasses.fields(Inputs))
    if names != INPUTS:
        return f"inputs {names} are not the kernel's {INPUTS}"
    default = Params()
    for f in dataclasses.fields(Params):
        if f.name not in IMPLEMENTED and getattr(p, f.name) != getattr(default, f.name):
            return f"Params.{f.name} = {getattr(p, f.name)!r} is not implemented in the kernel"
    return None


def pack_geometry(model):
    cl = model.centerline
    # each segment's |d|^2, |d| and unit tangent d / |d| (implicit._frame's constants),
    # with the operations the kernel would do per point: the same bits
    d = cl.seg_d
    L2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    L1 = np.sqrt(L2)
    seg = (np.column_stack((cl.seg_a, d, cl.seg_s0, L2, L1, d[:, 0] / L1, d[:, 1] / L1)) if cl.seg_s0.size
           else np.zeros((0, k.SEG_W)))
    arc = (np.column_stack((cl.arc_c, cl.arc_r, cl.arc_a0, cl.arc_sweep, cl.arc_s0, cl.arc_sl))
           if cl.arc_r.size else np.zeros((0, 7)))
    return np.concatenate(([seg.shape[0], arc.shape[0], cl.radius_s.size, cl.s_lo, cl.s_hi, model.p.n_links],
                           seg.ravel(), arc.ravel(), cl.radius_s, cl.radius_R, model.q0, model.K,
                           [len(model.kinks[0])], np.column_stack(model.kinks).ravel())).astype(float)


class Compiled(Stepper):
    """The kernel's buffers for one model, and its step in place on them (the
    stepper.Stepper interface): the live state is `st`, the outputs `out`.

    For a caller that steps without Python (the FMU's binary layer): native() gives the C
    address of implicit.native_step, its context array (the buffers' addresses and sizes)
    and the arrays it reads and writes (the inputs u, the outputs out), the same objects
    for the instance's life; after steps taken that way, native_done() before the next
    call from Python (state(), set_inputs, step, ...)."""

    def __init__(self, model):
        cache.load()
        p = model.p
        n = p.n_links
        super().__init__(n)
        self.model_params = p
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
        self._st0 = np.empty_like(self.st)   # st before the step in progress (a failed one is undone)
        self._s = None        # the State that st holds (load skips re-packing it), or None
        self._args = (self.par, self.geo, self.st, self._st0, self.wk, self.lu, self.rhs, self.piv, self.out)
        self._native = None   # native()'s dict, made on the first call
        self.set_inputs(Inputs())
        self.load(initial_state(model))

    def _put_inputs(self, u):
        par = self.par
        par[k.P_V] = u.v_proximal
        par[k.P_KV] = u.K_v
        par[k.P_MUS0] = u.mu_s0
        par[k.P_MUD0] = u.mu_d0
        par[k.P_MUS_SLOPE] = u.mu_s_slope
        par[k.P_MUD_SLOPE] = u.mu_d_slope

    def load(self, s: State) -> None:
        """The live state := s (copied in)."""
        if s is self._s:      # States are immutable: st already holds this one
            return
        self._s = None
        st, n, h = self.st, self.n, k.S_HEAD
        st[k.S_T], st[k.S_XB], st[k.S_VB], st[k.S_FX], st[k.S_JAM] = s.t, s.x_b, s.v_b, s.F_x, s.jammed
        for b, a in ((k.S_Q, s.q), (k.S_QD, s.qd), (k.S_MODE, s.mode), (k.S_UT, s.u_t),
                     (k.S_LAM, s.lam), (k.S_G, s.g)):
            st[h + b * n:h + (b + 1) * n] = a
        self._s = s
        self._fresh = False

    def state(self) -> State:
        """A State owning copies of st (a saved state never changes)."""
        if self._s is not None:
            return self._s
        st, n, h = self.st, self.n, k.S_HEAD
        head = st[:h].tolist()
        blk = st[h:].reshape(6, n).copy()
        s = State(head[k.S_T], head[k.S_XB], head[k.S_VB], blk[k.S_Q], blk[k.S_QD],
                  blk[k.S_MODE].astype(np.int8), blk[k.S_UT], blk[k.S_LAM], blk[k.S_G],
                  head[k.S_FX], int(head[k.S_JAM]))
        self._s = s
        return s

    def step(self, dt: float) -> None:
        """One communication step of dt (s) in place, its outputs into out (one kernel
        call: implicit.step). SolverError (ValidityError for a result the model cannot
        represent: stepper.check_valid), or the kernel's exception, with st and out as they
        were."""
        dt = check_step(dt)
        try:
            failed = k.step(*self._args, dt)
        except BaseException:   # only from inside the kernel, after its st0 := st
            np.copyto(self.st, self._st0)
            raise
        if failed == 2:
            cause, t, i, value = self.wk[k.W_ERR:k.W_ERR + 4, 0].tolist()
            raise invalid_step(int(cause), int(i), value, self.model_params, t)
        if failed:
            h, t = self.wk[k.W_ERR, 0], self.wk[k.W_ERR + 1, 0]
            raise SolverError(f"implicit step of {h:.3g} s at t = {t:.6g} s did not converge "
                              f"after {k.SPLIT_MAX} halvings")
        self._s = None
        self._fresh = True

    def update_outputs(self) -> None:
        """out := the outputs of the live state under the inputs in force."""
        k.outputs(self.par, self.geo, self.st, self.wk, self.out)
        self._fresh = True

    def native(self) -> dict:
        """The step as a C function, for a caller that steps without Python (the FMU's
        binary layer): {"fn": the address of int64_t native_step(int64_t *ctx, double dt,
        int64_t inputs_changed) (implicit.native_step: return codes, ctx layout),
        "context": ctx (int64, pass ctx.ctypes.data), "inputs": u (float64 (6,), the
        Inputs' fields in order, read when inputs_changed != 0), "outputs": out}. The
        arrays are the same objects for the stepper's life; after native steps, call
        native_done before using this object from Python again."""
        if self._native is None:
            d = k.native_step
            cres = d.overloads[d.signatures[0]]
            # numba's C-ABI wrapper of the compiled function (numba/experimental/function_type.py)
            fn = cres.library.get_pointer_to_function(cres.fndesc.llvm_cfunc_wrapper_name)
            u = np.zeros(len(INPUTS))
            ctx = np.zeros(k.C_SIZE, np.int64)
            for slot, a in ((k.C_PAR, self.par), (k.C_GEO, self.geo), (k.C_ST, self.st), (k.C_ST0, self._st0),
                            (k.C_WK, self.wk), (k.C_LU, self.lu), (k.C_RHS, self.rhs), (k.C_PIV, self.piv),
                            (k.C_OUT, self.out), (k.C_U, u)):
                ctx[slot], ctx[slot + 1] = a.ctypes.data, a.size
            self._native = {"fn": fn, "context": ctx, "inputs": u, "outputs": self.out}
        return self._native

    def native_done(self) -> None:
        """After native steps taken behind Python's back: st is the live state (no
        State of it is kept), out its outputs, and the inputs those in par."""
        self._s = None
        self._fresh = True
        self.inputs = Inputs(*self.par[k.P_V:k.P_V + len(INPUTS)].tolist())
