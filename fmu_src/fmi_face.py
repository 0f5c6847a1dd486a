"""Generic FMI 2.0 co-simulation face over pythonfmu 0.7.0 (the slave). No physics here.

The face's jobs, by file: this one, the generic slave (FMI entry points, values, outputs,
logging, the native step's switch); fmi_variables.py, the variable and unit table and its
FMI rules; fmi_state.py, the FMU state and its codec; fmi_build.py, build-time code that
is not shipped in the FMU (the modelDescription's finishing, the docs table). A slave
gets every name it needs from this module (Var, Unit, check_layout, ...).

A slave derives from `FmiFace`, lists its interface as a table of `Var` (one place: the
modelDescription, the getters/setters and the docs are all generated from it) and fills in
a handful of hooks. The face does what pythonfmu leaves out or gets wrong (docs/model.md §8):

- registration of the table with explicit causality / variability / initial, arrays
  expanded to structured names `name[1]..name[n]`;
- modelDescription post-processing at build time (fmi_build.py): units, display units,
  `<UnitDefinitions>`, min/max, exact start values, ModelStructure (Outputs with
  `dependencies=""`, InitialUnknowns), capability flags, a content-derived GUID;
- no Python exception ever reaches pythonfmu's C++ layer (which turns it into fmi2Fatal
  and frees the Python object under the host's feet): every FMI entry point is guarded,
  logs a message naming the variable and value, and `do_step` refuses with False, which
  pythonfmu returns as fmi2Discard. The slave's state is unchanged by a refused step;
- outputs are never a silent NaN: before the model has computed any (before
  initialization, after a refused one) they read the outputs of start_model at the
  declared start values; after a refused step, the last good ones;
- FMU state get/set/serialize of the WHOLE instance (start time and time, all variable
  values, outputs, the slave's own model state), with one codec (fmi_state.py: format
  version, the build's identity, size bound, shape/dtype/finiteness checks; no pickle, no
  compression): a slave whose model state is a dataclass of floats, ints and numpy arrays
  (STATE_TYPE) writes no state code of its own. A state is checked whole against the
  instance before any of it is applied (_check_state), and what the slave refuses is
  rolled back: a refused state leaves the instance as it was. A running state set before
  initialization ends is the initial state; after terminate no state is set;
- build settings that are missing, or make another variable table than the
  modelDescription.xml beside the resources folder, refuse the instance;
- the values live in flat buffers indexed by value reference (`_fmi_buffers()`): the
  project's C layer (fmu_src/binary) reads and writes them directly, without calling
  Python; `self.values` is a name-keyed view of them and `self.outputs` writes them;
- build settings read per instance from a JSON file in `resources/` (not module globals:
  two builds of one FMU loaded in one process share their Python modules).

Hooks of a slave (see catheter_vessel_fmu.py for a complete one):
    CONFIG_FILE = "<name>.json"            # build settings in resources/, read into self.config
    STATE_TYPE = SomeDataclass             # the model state kept in self.state (codec)
    def variables(self) -> list[Var]       # the table; may depend on self.config
    def start_model(self) -> dict          # exitInitializationMode: build, return outputs
    def step_model(self, t, dt) -> dict    # one communication step, return outputs;
                                           # must not change the state if it raises
    def get_model_state(self) / set_model_state(obj)  # default: self.state
    def check_state_outputs(self, outputs) # optional: refuse a state's outputs that its
                                           # model state (just set) contradicts
    def values_set(self, names)            # optional: names set since the last step
    def output_layout(self)                # optional: [(name, offset, size)] of a flat
                                           # float array that start/step_model may return
    def native_entry(self) / native_done(self)  # optional: a C function the C layer calls
                                           # for plain steps, without Python (below)
Values of inputs and parameters are in `self.values` (by FMI name); `self.outputs` holds
the latest outputs (by base name; arrays as tuples). A slave that returns its outputs as
one flat array (output_layout) has them copied into the buffers by a few precomputed
slice copies per step, and turned into the `self.outputs` dict only when it is read.

The native step: a slave whose step exists as a C function (a compiled kernel's entry)
returns it from native_entry(); after each step the face took in Python with nothing left
pending, it arms the C layer ("Native" in _fmi_buffers: [armed, generation]) to take the
next steps itself: inputs set in range go straight into the function's input array, its
flat outputs into the buffers (_fmi_native: the maps). The function declines any step
that needs a message, and any step with something unusual about it (a value out of
range, a restored state) goes through do_step as before.
Before any other call into Python the C layer calls _fmi_native_done, which brings the
face's caches up to date (and the slave's, native_done).

The FMU's time has one owner, the C layer: it refuses a step off the FMU's time, past the
stop time or of a bad size before any path runs, and advances the time after a step;
the face reads it from the "Time" buffer (`time`) and keeps no copy.

This module is imported by the slave under a content-derived name (fmi_bootstrap.py)
so that two FMUs shipping different versions of it can run in one process.
"""
from __future__ import annotations

import contextlib
import json
import logging
import math
import sys
import traceback
import xml.etree.ElementTree as ET
from collections.abc import MutableMapping
from pathlib import Path
from typing import Optional

import fmi_state
import numpy as np
from fmi_state import BadState, FaceState, check_layout, check_pose, decode_dataclass, encode_dataclass  # noqa: F401
from fmi_variables import UNITS, Unit, Var, check_table  # noqa: F401  (the slaves' names)
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

C_BINARY = "catheter-c"      # what fmu_src/binary sets as _fmi_binary


def _esc(msg: str) -> str:
    return str(msg).replace("%", "%%")


class _Values(MutableMapping):
    """self.values: the inputs/parameters/locals by FMI name, a view of the buffers."""
    __slots__ = ("_slots",)

    def __init__(self, slots: dict):
        self._slots = slots      # name -> (buffer, value reference, conversion)

    def __getitem__(self, name):
        buf, vr, conv = self._slots[name]
        return conv(buf[vr])

    def __setitem__(self, name, x):
        buf, vr, _ = self._slots[name]
        buf[vr] = x

    def __delitem__(self, name):
        raise TypeError("FMI variables cannot be removed")

    def __iter__(self):
        return iter(self._slots)

    def __len__(self):
        return len(self._slots)


@contextlib.contextmanager
def forward_log(name: str, slave, level=logging.WARNING):
    """Within the block, records of Python logger `name` at `level` and above go to the
    slave's FMU log (warnings as fmi2Warning, errors as fmi2Error)."""
    class _Forward(logging.Handler):
        def emit(self, record):
            status = Fmi2Status.error if record.levelno >= logging.ERROR else Fmi2Status.warning
            slave.log_msg(status, f"{record.name}: {record.getMessage()}")
    handler = _Forward(level)
    logger = logging.getLogger(name)
    logger.addHandler(handler)
    try:
        yield
    finally:
        logger.removeHandler(handler)



def _num(x):
    """Plain Python scalar, or a tuple of floats for an array (immutable: snapshots of
    the outputs need no copies; indexing it is faster than indexing numpy)."""
    t = type(x)
    if t is float or t is int:
        return x
    if t is np.ndarray:
        return tuple(x.astype(float, copy=False).ravel().tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x)
    return tuple(np.asarray(x, dtype=float).ravel().tolist())


class FmiFace(Fmi2Slave):
    """Generic FMI face. Subclass and fill in the hooks (module docstring)."""

    CONFIG_FILE: Optional[str] = None
    DEFAULT_CONFIG: dict = {}
    STATE_TYPE = None          # dataclass of the model state (codec); None: bytes hooks
    _fmi_binary: Optional[str] = None   # set by the calling binary (C_BINARY) or None
    UNITS: dict = {}  # a slave's extra units, merged over the face's UNITS
    COSIMULATION = {
        "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "canNotUseMemoryManagementFunctions": "true",
    }

    # ---- construction ------------------------------------------------------------------
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.config = self._read_config()
        self.units = {**UNITS, **self.UNITS}
        self.table = list(self.variables())
        check_table([s for v in self.table for s in v.expand()], self.units)
        self._slots: dict = {}         # name -> (buffer, vr, conversion)
        self._bounds: dict = {}        # name -> (buffer, vr, lowest, highest allowed value)
        self._outputs: dict = {}
        self._out_slots: dict = {}     # output base name -> (buffer, index or slice)
        self.start_time = 0.0          # setupExperiment's (a saved state keeps it)
        self.phase = "instantiated"   # -> "initialization" -> "stepping"
        self.ready = False             # start_model succeeded
        self._terminated = False       # fmi2Terminate: only reset/free lead on
        self._restored = False         # a running state set before initialization ended
        self._base_rows = {row.name: row for row in self.table}
        self._dirty = set()            # names set since their last check
        self._rows: dict = {}          # scalar name -> Var (expanded rows)
        self._getters = {"Real": {}, "Integer": {}, "Boolean": {}, "String": {}}
        self._setters = {"Real": {}, "Integer": {}, "Boolean": {}, "String": {}}
        self._output_names = {row.name for row in self.table if row.causality == "output"}
        n_vr = sum(1 if row.size is None else row.size for row in self.table)
        self._buffers = {"Real": np.zeros(n_vr), "Integer": np.zeros(n_vr, np.int32),
                         "Boolean": np.zeros(n_vr, np.int32),
                         "Changed": np.zeros(n_vr, np.uint8)}
        self._changed = self._buffers["Changed"]
        # the FMU's time, s: one place, written by the C layer (its owner), read here
        self._clock = self._buffers["Time"] = np.zeros(1)
        # the C layer's switch for native steps (module docstring), if the slave has them
        self._native = None
        if type(self).native_entry is not FmiFace.native_entry:
            self._native = self._buffers["Native"] = np.zeros(2, np.int64)
        self._native_src = None        # the native_entry() dict the generation stands for
        self.values = _Values(self._slots)
        for row in self.table:
            first = None
            for i, s in enumerate(s for s in row.expand()):
                vr = self._register(s, row.name, i if row.size is not None else None, row.size)
                first = vr if first is None else first
            if row.causality == "output":
                buf = self._buffers[row.type]
                self._out_slots[row.name] = (buf, first if row.size is None
                                             else slice(first, first + row.size),
                                             {"Real": float, "Integer": int, "Boolean": bool}[row.type])
        self._vr_names = {vr: v.name for vr, v in self.vars.items()}
        self._start_values = dict(self.values)
        self._fallback_outputs = None  # computed on first need (_fallback)
        self._unchanged = bytes(n_vr)  # Changed as it is with nothing set
        self._flat = None              # the flat output array _copies reads (output_layout)
        self._copies = ()              # (buffer view, flat array view) pairs
        self._check_build()

    def _read_config(self) -> dict:
        """The build settings (resources/CONFIG_FILE) over DEFAULT_CONFIG. Missing or
        unreadable: ValueError (no instance), since defaults would make another model
        than the one the FMU's variable table describes."""
        cfg = dict(self.DEFAULT_CONFIG)
        if self.CONFIG_FILE:
            path = Path(self.resources or ".") / self.CONFIG_FILE
            try:
                cfg.update(json.loads(path.read_text()))
            except (OSError, ValueError) as exc:
                raise ValueError(f"resources folder {path.parent}: the build settings "
                                 f"{self.CONFIG_FILE} cannot be read ({exc}); they say which "
                                 f"model this FMU was built as: unzip the FMU again") from None
        return cfg

    _described: dict = {}   # modelDescription.xml (path, mtime, size) -> [(vr, name)]

    def _check_build(self) -> None:
        """ValueError if the modelDescription.xml beside the resources folder (an
        unzipped FMU) lists other variables than the build settings make here: the
        resources of another build."""
        if not self.resources:
            return
        md = Path(self.resources).parent / "modelDescription.xml"
        try:
            st = md.stat()
        except OSError:
            return   # not an unzipped FMU (a build's staging folder, a test's folder)
        key = (str(md), st.st_mtime_ns, st.st_size)
        listed = self._described.get(key)
        if listed is None:
            root = ET.parse(md).getroot()
            if root.get("modelName") != self.modelName:
                return
            listed = [(int(sv.get("valueReference")), sv.get("name"))
                      for sv in root.iter("ScalarVariable")]
            FmiFace._described[key] = listed
        here = sorted((vr, v.name) for vr, v in self.vars.items())
        if listed != here:
            diff = next(((a, b) for a, b in zip(listed, here) if a != b), None)
            raise ValueError(
                f"resources folder {self.resources}: its build settings {self.config} make "
                f"{len(here)} variables, the modelDescription.xml beside it lists "
                f"{len(listed)}" + (f" (first difference: {diff[0]} there, {diff[1]} here)"
                                    if diff else "") + ": the resources of another build")

    def _fmi_buffers(self) -> dict:
        """The value buffers by FMI type, indexed by value reference ("Changed": set to 1
        by a set through the C layer). The same arrays for the instance's life: the face
        copies into them, never replaces them."""
        return self._buffers

    @property
    def outputs(self) -> dict:
        """The latest outputs by base name (scalars; arrays as tuples, or as the slave
        returned them); {} while the model has computed none."""
        if self._outputs is None:   # the last step wrote them flat: read them back, once
            self._outputs = {name: (conv(buf[i]) if type(i) is int else tuple(buf[i].tolist()))
                             for name, (buf, i, conv) in self._out_slots.items()}
        return self._outputs

    @outputs.setter
    def outputs(self, out):
        """A dict by base name, or the flat array of output_layout."""
        if type(out) is np.ndarray:
            if out is not self._flat:
                self._bind_flat(out)
            for dst, src in self._copies:
                dst[...] = src
            self._outputs = None
            return
        self._outputs = out
        slots = self._out_slots
        for name, x in out.items():
            slot = slots.get(name)
            if slot is not None:
                slot[0][slot[1]] = x

    def _bind_flat(self, flat: np.ndarray) -> None:
        """The copies from `flat` (laid out by output_layout) into the buffers: runs
        contiguous in both, one slice copy each."""
        runs = []   # [buffer, first vr, first offset, length]
        for name, off, size in self.output_layout():
            slot = self._out_slots.get(name)
            if slot is None:
                continue
            buf, i, _ = slot
            vr, ln = (i, 1) if type(i) is int else (i.start, size)
            last = runs[-1] if runs else None
            if last and last[0] is buf and last[1] + last[3] == vr and last[2] + last[3] == off:
                last[3] += ln
            else:
                runs.append([buf, vr, off, ln])
        missing = set(self._out_slots) - {name for name, _, _ in self.output_layout()}
        if missing:
            raise ValueError(f"output_layout has no {sorted(missing)}")
        self._copies = tuple((buf[vr:vr + ln], flat[off:off + ln]) for buf, vr, off, ln in runs)
        self._flat = flat

    def _flat_outputs(self, flat: np.ndarray) -> dict:
        """A flat output array as an outputs dict (copies)."""
        out = {}
        for name, off, size in self.output_layout():
            slot = self._out_slots.get(name)
            if slot is not None:
                out[name] = slot[2](flat[off]) if size is None else tuple(flat[off:off + size].tolist())
        return out

    def _collect_changed(self) -> None:
        """Names set through the C layer's buffers since the last call, into _dirty."""
        raw = self._changed.tobytes()     # a copy and a compare: 10x faster than .any()
        if raw == self._unchanged:
            return
        names, dirty = self._vr_names, self._dirty
        vr = raw.find(1)                  # the C layer sets 1; a few are set per step
        while vr >= 0:
            dirty.add(names[vr])
            vr = raw.find(1, vr + 1)
        self._changed.fill(0)
        self._disarm()                    # the values wait here now: do_step takes them

    def _register(self, v: Var, base: str, index: Optional[int], size: Optional[int]):
        cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean}[v.type]
        conv = {"Real": float, "Integer": int, "Boolean": bool}[v.type]
        kw = dict(causality=Fmi2Causality[v.causality], variability=Fmi2Variability[v.variability],
                  description=v.description)
        if v.initial is not None:
            kw["initial"] = Fmi2Initial[v.initial]
        self._rows[v.name] = v
        setter = None
        if v.causality == "output":
            # never a silent NaN (docs/model.md §7): an output the model has not computed yet (before
            # initialization, after a refused one) reads the start-value outputs
            if index is None:
                def getter(base=base):
                    x = self.outputs.get(base)
                    return self._fallback(base) if x is None else x
            else:
                def getter(base=base, index=index):
                    x = self.outputs.get(base)
                    return (self._fallback(base) if x is None else x)[index]
        var = cls(v.name, getter=None, setter=None, **kw)
        self.register_variable(var, nested=False)
        vr = var.value_reference
        if v.causality != "output":
            buf = self._buffers[v.type]
            self._slots[v.name] = (buf, vr, conv)
            # check_values' one comparison lo <= x <= hi: a Real's finite range by default
            big = sys.float_info.max if v.type == "Real" else math.inf
            self._bounds[v.name] = (buf, vr, -big if v.min is None else v.min,
                                    big if v.max is None else v.max)
            buf[vr] = conv(v.start)
            getter = lambda: conv(buf[vr])
            if v.variability != "constant":
                setter = lambda x: self._set(v, conv(x))
        var.getter, var.setter = getter, setter
        self._getters[v.type][vr] = getter
        if setter is not None:
            self._setters[v.type][vr] = setter
        return vr

    def _set(self, v: Var, value):
        if v.variability == "fixed" and self.phase == "stepping":
            self.log_msg(Fmi2Status.error, f"{v.name} = {value!r} ignored: a fixed parameter "
                         f"can be set only before exitInitializationMode (value stays "
                         f"{self.values[v.name]!r}; use reset)")
            return
        self.values[v.name] = value
        self._dirty.add(v.name)
        self._disarm()

    # ---- hooks (override) --------------------------------------------------------------
    def variables(self) -> list:
        raise NotImplementedError

    def start_model(self) -> dict:
        return {}

    def step_model(self, t: float, dt: float) -> dict:
        return self.outputs

    def get_model_state(self):
        """The slave's own state (immutable, or a copy): by default self.state."""
        return getattr(self, "state", None)

    def set_model_state(self, obj) -> None:
        self.state = obj

    def values_set(self, names) -> None:
        """Parameters/inputs `names` (a set, valid during the call) were set since the
        last step (or since the model was started) and are within their declarations;
        called before the step that uses them."""

    def output_layout(self) -> list:
        """[(output base name, offset, size or None)] of the flat float array that
        start_model/step_model return instead of a dict, if they do."""
        raise NotImplementedError

    def native_entry(self) -> Optional[dict]:
        """The next steps as a C function, or None (the default: every step is do_step's).
        {"fn": the address of int64 fn(int64 *context, double h, int64 inputs_changed),
        "context": int64 array (its first argument), "inputs": float64 array it reads when
        inputs_changed, "input_names": the inputs' names in that array's order, "outputs":
        the flat float64 array (output_layout) it writes}. fn returns 0 when it took the
        step (model state and outputs advanced by h); anything else: it changed nothing
        and declines (do_step takes the step). Asked after each step do_step took; the
        same dict while it holds (the C layer keeps views of its arrays)."""
        return None

    def native_done(self) -> None:
        """Native steps advanced the model state, inputs and outputs behind Python's back:
        bring the slave's own caches up to date (called before anything else of it)."""

    def check_state_outputs(self, outputs: dict) -> None:
        """Optional: raise ValueError naming an output of a state being set (`outputs`,
        by base name) that its model state, just set, contradicts. Default: none."""

    @classmethod
    def encode_model_state(cls, obj) -> bytes:
        if cls.STATE_TYPE is not None:
            return encode_dataclass(obj)
        return b"" if obj is None else bytes(obj)

    @classmethod
    def decode_model_state(cls, blob: bytes):
        if cls.STATE_TYPE is not None:
            return decode_dataclass(cls.STATE_TYPE, blob)
        return blob or None

    # ---- logging -----------------------------------------------------------------------
    def log_msg(self, status: Fmi2Status, msg: str) -> None:
        """self.log without the printf trap. The project's C layer (_fmi_binary ==
        C_BINARY) passes the text to the host as data and always forwards warnings and
        errors; pythonfmu's own binary (e.g. win64) passes it on as a printf format
        (so % is doubled here) and drops every message unless the host enabled debug
        logging. Errors also go to stderr (hosts that show no FMU log still show them)."""
        self.log(str(msg) if self._fmi_binary == C_BINARY else _esc(msg), status)
        if status >= Fmi2Status.error:
            try:
                sys.stderr.write(f"[{self.modelName} {self.instance_name!r}] "
                                 f"{status.name.upper()}: {msg}\n")
                sys.stderr.flush()
            except Exception:
                pass

    def log_exception(self, where: str, exc: BaseException) -> None:
        """One error message naming the variable and value where the exception has them
        (attributes .name/.value, like catheter_physics.ModelError)."""
        if hasattr(exc, "name") and hasattr(exc, "value"):
            reason = getattr(exc, "reason", str(exc))
            msg = f"{where}: bad value {exc.name} = {exc.value!r}: {reason}"
        else:
            tb = traceback.extract_tb(exc.__traceback__)
            at = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
            msg = f"{where}: {type(exc).__name__}: {exc}{at}"
        self.log_msg(Fmi2Status.error, msg)

    # ---- checks of the declared bounds (interface level, the physics checks the rest) --
    def check_values(self, names=None) -> Optional[str]:
        """None, or a message naming the first parameter/input (of `names`, default all)
        outside its declaration."""
        bounds = self._bounds
        for name in (self.values if names is None else sorted(names)):
            buf, vr, lo, hi = bounds[name]
            if not lo <= buf[vr] <= hi:    # False for nan too
                return self._bad_value(name)
        return None

    def _bad_value(self, name) -> str:
        """What check_values says of `name`, outside its declaration."""
        x, v = self.values[name], self._rows[name]
        if v.type == "Real" and not math.isfinite(x):
            return f"bad value {name} = {x!r}: must be finite"
        if v.min is not None and x < v.min:
            return f"bad value {name} = {x!r}: below its min {v.min!r}"
        return f"bad value {name} = {x!r}: above its max {v.max!r}"

    def _start(self, where: str) -> bool:
        self._disarm()
        self._changed[:] = 0
        bad = self.check_values()
        if bad:
            self.log_msg(Fmi2Status.error, f"{where}: {bad}")
            return False
        try:
            out = self.start_model()
        except Exception as exc:
            self.log_exception(where, exc)
            return False
        self.outputs = self._keep_outputs(out)
        self.ready = True
        self._dirty.clear()
        return True

    def _fallback(self, base: str):
        """The value of output `base` while the model has computed none: the outputs of
        start_model at the declared start values (t = start, computed once per instance),
        so an output never reads NaN, not even after a refused initialization (whose
        refusal and message stay: doStep keeps refusing). Last resort (start_model fails
        at the start values, a bug of the slave): 0 / False, with an error logged once."""
        if self._fallback_outputs is None:
            self._fallback_outputs = {}
            values, outputs, ready = dict(self.values), self.outputs, self.ready
            saved = self.get_model_state() if ready else None
            try:
                self.values.update(self._start_values)
                self._fallback_outputs = self._keep_outputs(self.start_model())
            except Exception as exc:
                self.log_exception("outputs at the start values (reading 0 instead)", exc)
            finally:
                # start_model may have set the slave's state: harmless while not ready
                # (the next _start sets it again), restored otherwise
                self.values.update(values)
                self.outputs, self.ready = outputs, ready
                if ready:
                    self.set_model_state(saved)
        x = self._fallback_outputs.get(base)
        if x is None:
            row = next(r for r in self.table if r.name == base)
            zero = {"Real": 0.0, "Integer": 0, "Boolean": False}[row.type]
            x = zero if row.size is None else (zero,) * row.size
            self._fallback_outputs[base] = x
        return x

    def _keep_outputs(self, out) -> dict:
        """A snapshot of outputs `out` (a dict or the flat array): immutable values."""
        if type(out) is np.ndarray:
            return self._flat_outputs(out)
        names = self._output_names
        return {k: _num(v) for k, v in out.items() if k in names}

    # ---- the FMU's time ------------------------------------------------------------------
    @property
    def time(self) -> float:
        """The FMU's time, s. The C layer owns it: it checks each doStep's communication
        point and step size, advances the time after a step (native or here) and keeps it
        in the "Time" buffer, which this reads; the face writes it only when restoring an
        FMU state. Without the C layer (pythonfmu's own binary, a slave called from
        Python) the face checks and advances it itself (_own_time)."""
        return float(self._clock[0])

    def _own_time(self, t: float) -> None:
        """Set the time where no C layer owns it."""
        if self._fmi_binary != C_BINARY:
            self._clock[0] = t

    # ---- FMI entry points (all guarded) ------------------------------------------------
    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        try:
            if self._restored:   # the state set before it holds (its time included; the
                # C layer keeps it too: fmi2SetupExperiment after fmi2SetFMUstate)
                if float(start_time) != self.time:
                    self.log_msg(Fmi2Status.warning,
                                 f"setupExperiment(startTime = {start_time!r}): the FMU state "
                                 f"set before it is at t = {self.time!r}; the instance goes "
                                 f"on from that state (startTime not applied)")
                return
            self.start_time = float(start_time)
            self._own_time(self.start_time)
        except Exception as exc:
            self.log_exception("setupExperiment", exc)

    def enter_initialization_mode(self):
        self.phase = "initialization"

    def exit_initialization_mode(self):
        """False if the values are refused (logged): the C layer returns fmi2Error and
        stays in Initialization Mode; pythonfmu ignores it (doStep then refuses)."""
        try:
            self.phase = "stepping"
            if self._restored:   # a state set before: it is the initial state
                bad = self.check_values()
                if bad:
                    self.log_msg(Fmi2Status.error, f"exitInitializationMode: {bad}")
                    return False
                self._restored = False
                return True
            return self._start("exitInitializationMode")
        except Exception as exc:
            self.log_exception("exitInitializationMode", exc)
            return False

    def do_step(self, current_time: float, step_size: float) -> bool:
        # the call's name for messages, built only when one is logged (this is the hot path)
        def where():
            return f"doStep(t = {current_time!r}, h = {step_size!r})"
        self._disarm()
        try:
            if not (isinstance(step_size, (int, float)) and 0.0 < step_size < math.inf):
                self.log_msg(Fmi2Status.error, f"{where()}: bad value communicationStepSize = "
                             f"{step_size!r}: must be a finite number > 0")
                return False
            if self.phase != "stepping":
                self.phase = "stepping"
            if not self.ready and not self._start(where()):
                return False
            self._collect_changed()
            if self._dirty:
                bad = self.check_values(self._dirty)
                if bad:
                    self.log_msg(Fmi2Status.error, f"{where()}: {bad}")
                    return False
                self.values_set(self._dirty)    # read during the call, then cleared
                self._dirty.clear()
            t, h = float(current_time), float(step_size)
            if self._fmi_binary != C_BINARY and not abs(t - self.time) <= 1e-9 * max(1.0, abs(self.time)):
                # (the C layer refuses this before calling: fmi2DoStep's check_step)
                self.log_msg(Fmi2Status.error, f"{where()}: currentCommunicationPoint must be "
                             f"the FMU's time, t = {self.time!r}; nothing was done")
                return False
            # a dict, or the slave's flat array: copied into the buffers, converted to
            # a dict only when read (a saved state converts, _get_fmu_state)
            self.outputs = self.step_model(t, h)
            self._own_time(t + h)
            self._arm()
            return True
        except Exception as exc:
            self.log_exception(where(), exc)
            return False

    # ---- the native step (module docstring) --------------------------------------------
    def _disarm(self) -> None:
        if self._native is not None:
            self._native[0] = 0

    def _arm(self) -> None:
        """After a step taken here with nothing left pending: the C layer may take the
        next ones natively (a new native_entry dict: a new generation, whose maps the C
        layer asks for with _fmi_native)."""
        sw = self._native
        if sw is None or self._dirty:
            return
        entry = self.native_entry()
        if entry is None:
            return
        if entry is not self._native_src:
            self._native_src = entry
            sw[1] += 1
        sw[0] = 1

    def _fmi_native(self) -> dict:
        """The armed native entry with what the C layer needs to feed it: input_index
        (int32 per value reference: its place in "inputs", or -1), bounds (float64 per
        value reference: declared min, max), output_map (int32 per flat output: value
        reference and kind, 0 Real, 1 Integer)."""
        e, n_vr = self._native_src, len(self._changed)
        index = np.full(n_vr, -1, np.int32)
        bounds = np.full(2 * n_vr, math.nan)
        for i, name in enumerate(e["input_names"]):
            _, vr, lo, hi = self._bounds[name]
            index[vr], bounds[2 * vr], bounds[2 * vr + 1] = i, lo, hi
        kinds = {id(self._buffers["Real"]): 0, id(self._buffers["Integer"]): 1}
        omap = np.full(2 * len(e["outputs"]), -1, np.int32)
        seen = set()
        for name, off, size in self.output_layout():
            slot = self._out_slots.get(name)
            if slot is None:
                continue
            buf, i, _ = slot
            if id(buf) not in kinds:
                raise TypeError(f"output {name}: only Real and Integer outputs can be native")
            first = i if type(i) is int else i.start
            for k in range(1 if size is None else size):
                omap[2 * (off + k)], omap[2 * (off + k) + 1] = first + k, kinds[id(buf)]
            seen.add(name)
        if seen != set(self._out_slots):
            raise ValueError(f"output_layout has no {sorted(set(self._out_slots) - seen)}")
        return {"fn": e["fn"], "context": e["context"], "inputs": e["inputs"],
                "outputs": e["outputs"], "input_index": index, "output_map": omap, "bounds": bounds}

    def _fmi_native_done(self, steps: int) -> None:
        """`steps` native steps were taken: the C layer wrote the outputs into the
        buffers, the time into Time, and took the inputs set in between."""
        self._outputs = None
        self.native_done()

    def terminate(self):
        self._terminated = True

    def _get(self, kind, vrs, default):
        if self.phase == "initialization" and not self.ready:
            self._initial_outputs()
        try:
            g = self._getters[kind]
            return [g[vr]() for vr in vrs]
        except Exception:
            pass
        out = []  # the slow path, one by one, naming what is wrong
        for vr in vrs:
            try:
                if vr not in self.vars:
                    raise KeyError(f"no variable with valueReference {vr}")
                if vr not in self._getters[kind]:
                    raise TypeError(f"{self.vars[vr].name} is not of type {kind}")
                out.append(self._getters[kind][vr]())
            except Exception as exc:
                self.log_exception(f"get{kind}(valueReference {vr})", exc)
                out.append(default)
        return out

    def _initial_outputs(self):
        """Outputs in Initialization Mode, where FMI 2 lets a master read calculated outputs
        (libcosim does, and passes them on to connected inputs before
        exitInitializationMode): those of start_model for the current values, recomputed
        when they change. A failure keeps the last good ones (or the start-value outputs,
        _fallback); exitInitializationMode and doStep report it. (Added for issue 7: a
        connected system in libcosim got nan inputs.)"""
        key = tuple(self.values.values())
        if key == getattr(self, "_init_key", None):
            return
        self._init_key = key
        if self.check_values() is None:
            try:
                self.outputs = self._keep_outputs(self.start_model())
            except Exception:
                pass

    def _put(self, kind, vrs, values):
        setters = self._setters[kind]
        for vr, x in zip(vrs, values):
            try:
                fn = setters.get(vr)
                if fn is None:
                    var = self.vars.get(vr)
                    if var is None:
                        raise KeyError(f"no variable with valueReference {vr}")
                    if vr not in self._getters[kind]:
                        raise TypeError(f"{var.name} is not of type {kind}")
                    raise TypeError(f"{var.name} is {var.causality.name}/"
                                    f"{var.variability.name}: cannot be set")
                fn(x)
            except Exception as exc:
                self.log_exception(f"set{kind}(valueReference {vr}, value {x!r})", exc)

    def get_real(self, vrs):
        return self._get("Real", vrs, math.nan)

    def get_integer(self, vrs):
        return self._get("Integer", vrs, 0)

    def get_boolean(self, vrs):
        return self._get("Boolean", vrs, False)

    def get_string(self, vrs):
        return self._get("String", vrs, "")

    def set_real(self, vrs, values):
        self._put("Real", vrs, values)

    def set_integer(self, vrs, values):
        self._put("Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._put("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._put("String", vrs, values)

    # ---- FMU state ---------------------------------------------------------------------
    @classmethod
    def _identity(cls) -> str:
        """The build a state belongs to: module (its name carries the build's content
        hash in a built FMU), class and model version."""
        return f"{cls.__module__}.{cls.__qualname__} {getattr(cls, 'version', None)}"

    def _owner(self) -> str:
        return f"{self._identity()} {json.dumps(self.config, sort_keys=True)}"

    def _refuse(self, where: str, exc: BaseException) -> bool:
        self.log_exception(where, exc)
        return False

    def _get_fmu_state(self):
        try:
            self._collect_changed()
            return FaceState(self._owner(), self.start_time, self.time, self.phase,
                             dict(self.values), self._keep_outputs(self.outputs),
                             self.get_model_state() if self.ready else None)
        except Exception as exc:
            if self._fmi_binary == C_BINARY:
                raise
            self.log_exception("getFMUstate", exc)
            return BadState(f"getFMUstate failed: {exc}")

    def _set_fmu_state(self, state):
        """The phase the instance is now in ("instantiated", "initialization" or
        "stepping"), or False (logged, the instance unchanged: the C layer returns
        fmi2Error) if the state does not fit. All of it is checked before anything is
        applied (_check_state); what only the slave can check (set_model_state,
        check_state_outputs) is rolled back when it refuses."""
        try:
            if self._terminated:
                raise ValueError("the instance is terminated (fmi2Terminate): only fmi2Reset "
                                 "or fmi2FreeInstance may follow; reset it, then set the state")
            if isinstance(state, BadState):
                raise ValueError(state.reason)
            if not isinstance(state, FaceState):
                raise TypeError(f"not an FMU state of this FMU: {type(state).__name__}")
            if state.owner != self._owner():
                raise ValueError(f"state of {state.owner!r} does not fit this instance "
                                 f"({self._owner()!r})")
            self._check_state(state)
            self._disarm()
            old = (self.start_time, self.time, self.phase, dict(self.values), self.outputs,
                   self.ready, self._restored, set(self._dirty),
                   self.get_model_state() if self.ready else None)
            before_init = self.phase in ("instantiated", "initialization")
            try:
                # the time into the C layer's clock (it reads it from there)
                self.start_time, self._clock[0], self.phase = state.start, state.time, state.phase
                self.values.update(state.values)
                self.outputs = dict(state.outputs)
                self._changed[:] = 0
                self._dirty = set(self.values)
                if state.model is None:
                    self.ready = False
                else:
                    self.set_model_state(state.model)
                    self.ready = True
                    self.check_state_outputs(self.outputs)
                self._restored = before_init and self.ready
                return self.phase
            except Exception:
                (self.start_time, self._clock[0], self.phase, values, self.outputs, self.ready,
                 self._restored, self._dirty, model) = old
                self.values.update(values)
                self._changed[:] = 0
                if model is not None:
                    self.set_model_state(model)
                raise
        except Exception as exc:
            return self._refuse("setFMUstate (the instance is unchanged)", exc)

    def _check_state(self, state: FaceState) -> None:
        """ValueError naming the first field of `state` this instance cannot take: its
        times (finite, |t| <= fmi_state.MAX_TIME, start <= time), its phase, a value of
        another type than its variable's (an Integer past 32 bits), an output of another
        shape or type, not finite or outside its declared range. Changes nothing. The
        values' ranges are checked as those of a set value, at the next doStep or
        exitInitializationMode (all are checked after a restore): a state saved with a
        bad input pending restores as it was, and its next step is refused."""
        fmi_state.check_times(state.start, state.time)
        if state.phase not in ("instantiated", "initialization", "stepping"):
            raise ValueError(f"state phase {state.phase!r}")
        if state.model is not None and state.phase != "stepping":
            raise ValueError(f"a state in phase {state.phase!r} has no model state")
        if set(state.values) != set(self._slots):
            raise ValueError("the state's variables are not this instance's")
        for name, x in state.values.items():
            bad = self._misfit(self._rows[name], x)
            if bad:
                raise ValueError(f"state value {name} = {x!r}: {bad}")
        for name, x in state.outputs.items():
            row = self._base_rows.get(name)
            if row is None or row.causality != "output":
                raise ValueError(f"state output {name}: no such output")
            xs = (x,) if row.size is None else x
            if (row.size is None) == isinstance(x, (tuple, list)) or len(xs) != (row.size or 1):
                raise ValueError(f"state output {name}: {type(x).__name__} of "
                                 f"{len(x) if isinstance(x, (tuple, list)) else 1} value(s), "
                                 f"this instance has {row.size or 'a scalar'}")
            lo = -math.inf if row.min is None else row.min
            hi = math.inf if row.max is None else row.max
            for i, xi in enumerate(xs):
                bad = self._outside(row, xi, (lo, hi))
                if bad:
                    at = name if row.size is None else f"{name}[{i + 1}]"
                    raise ValueError(f"state output {at} = {xi!r}: {bad}")

    _INT32 = (-2 ** 31, 2 ** 31 - 1)

    def _misfit(self, row: Var, x) -> Optional[str]:
        """Why `x` cannot be a value of `row`'s type (its buffer), or None."""
        if row.type == "Real":
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                return "must be a number"
            return None
        if isinstance(x, float) and x.is_integer():
            x = int(x)   # an Integer array output is serialized as float64
        if not isinstance(x, int):
            return f"must be an integer ({row.type})"
        if not self._INT32[0] <= x <= self._INT32[1]:
            return "does not fit a 32-bit integer"
        return None

    def _outside(self, row: Var, x, bounds) -> Optional[str]:
        """Why output value `x` does not fit `row` (declared `bounds` (lo, hi)), or None."""
        lo, hi = bounds
        bad = self._misfit(row, x)
        if bad:
            return bad
        if row.type == "Real" and not math.isfinite(x):
            return "must be a finite number"
        if x < lo:
            return f"below its min {lo!r}"
        if x > hi:
            return f"above its max {hi!r}"
        return None

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        # Called on the class (no instance to log to). Under pythonfmu's binary never
        # raise (it would turn into fmi2Fatal); under the C layer an error is fmi2Error.
        try:
            return fmi_state.to_bytes(state, cls.encode_model_state)
        except Exception as exc:
            if cls._fmi_binary == C_BINARY:
                raise
            return fmi_state.bad_bytes(f"serializeFMUstate failed: {exc!r}")

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes):
        """A FaceState, checked (fmi_state.from_bytes). Bytes it cannot read: BadState
        (pythonfmu's binary: setting it logs the reason) or ValueError (the C layer:
        fmi2Error)."""
        try:
            return fmi_state.from_bytes(data, cls._identity(), cls.decode_model_state)
        except Exception as exc:
            if cls._fmi_binary == C_BINARY:
                raise ValueError(f"deserializeFMUstate: {exc}") from None
            return BadState(f"deserializeFMUstate failed: {exc!r}")


    # ---- modelDescription (build time) ------------------------------------------------
    def to_xml(self, model_options: dict = {}):
        return self.finish_model_description(super().to_xml(model_options))

    def finish_model_description(self, root):
        """pythonfmu's modelDescription `root` completed from the table. Build time only
        (pythonfmu's builder calls to_xml): the code is fmi_build.py, which build_fmu.py
        imports and does not ship in the FMU."""
        import fmi_build
        return fmi_build.finish_model_description(root, self)


