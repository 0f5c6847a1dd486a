"""The FMU state of an FMI face: what a saved state holds (`FaceState`), what
deserialization returns for bytes it cannot read (`BadState`), and the one codec of the
serialized form (format version, the build's identity, size bounds, finite values; no
pickle, no compression), with the codec of a dataclass model state (`encode_dataclass`,
`decode_dataclass`, `check_layout`). The face (fmi_face.py) decides what a refusal
becomes for the binary that calls it.
"""
from __future__ import annotations

import dataclasses
import json
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

FACE_VERSION = "3"     # the serialized FMU state's format (3: with the start time)
MAX_STATE_BYTES = 64 << 20   # a serialized state larger than this is refused unread
MAX_HEAD_BYTES = 1 << 20
# s: the largest |time| a state may have (about 32 years); there a float64 time still
# resolves 1.2e-7 s, far below a 1 ms communication step
MAX_TIME = 1e9


@dataclass(frozen=True)
class FaceState:
    """A saved FMU state: treat as immutable (the host may keep several)."""
    owner: str            # class name and build settings: a state fits only its own build
    start: float          # setupExperiment's start time
    time: float
    phase: str
    values: dict
    outputs: dict
    model: Any            # the slave's own state (get_model_state)


@dataclass(frozen=True)
class BadState:
    """What deserialization returns for bytes it cannot read (it has no instance to log
    to): setting it logs the reason and leaves the instance as it was."""
    reason: str


_MAGIC = b"FMIFACE" + FACE_VERSION.encode()


# ---- the codec of a dataclass model state -------------------------------------------------
_DTYPES = {"<f8", "<i8", "<i4", "|i1", "|u1", "|b1"}


def encode_dataclass(obj) -> bytes:
    """A dataclass of floats, ints and numpy arrays as bytes: a JSON head
    [[field, dtype, shape], ...] and the raw little-endian values (no pickle)."""
    head, blobs = [], []
    for f in dataclasses.fields(obj):
        x = getattr(obj, f.name)
        if isinstance(x, (bool, np.bool_)):
            a = np.asarray(x, "|b1")
        elif isinstance(x, (int, np.integer)):
            a = np.asarray(x, "<i8")
        elif isinstance(x, (float, np.floating)):
            a = np.asarray(x, "<f8")
        else:
            a = np.ascontiguousarray(x)
            a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        if a.dtype.str not in _DTYPES:
            raise TypeError(f"state field {f.name}: dtype {a.dtype} not supported")
        head.append([f.name, a.dtype.str, list(a.shape)])
        blobs.append(a.tobytes())
    h = json.dumps(head).encode()
    return struct.pack("<I", len(h)) + h + b"".join(blobs)


def decode_dataclass(cls, blob: bytes):
    """The inverse of encode_dataclass, checking each field: the dataclass's fields in
    order, allowed dtypes, sizes that add up exactly (a decoded state never allocates
    more than the blob's size), finite floats."""
    if len(blob) < 4:
        raise ValueError("model state truncated")
    (n,) = struct.unpack("<I", blob[:4])
    if n > MAX_HEAD_BYTES or 4 + n > len(blob):
        raise ValueError(f"model state head of {n} bytes does not fit the blob")
    head = json.loads(blob[4:4 + n])
    names = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(head, list) or [h[0] for h in head] != names:
        raise ValueError(f"model state fields {[h[0] for h in head] if isinstance(head, list) else head!r} "
                         f"are not {names}")
    pos, kw = 4 + n, {}
    for name, dtype, shape in head:
        if dtype not in _DTYPES or not isinstance(shape, list) or len(shape) > 2 \
                or not all(isinstance(k, int) and 0 <= k for k in shape):
            raise ValueError(f"model state field {name}: bad dtype/shape {dtype} {shape}")
        size = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        if pos + size > len(blob):
            raise ValueError(f"model state truncated in field {name}")
        a = np.frombuffer(blob, dtype, int(np.prod(shape, dtype=np.int64)), pos).reshape(shape)
        pos += size
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise ValueError(f"model state field {name} is not finite")
        kw[name] = a.item() if not shape else a.astype(a.dtype.newbyteorder("="))
    if pos != len(blob):
        raise ValueError(f"model state has {len(blob) - pos} bytes too many")
    return cls(**kw)


def check_layout(state, like) -> None:
    """ValueError unless dataclass `state` has the field types, dtypes and shapes of
    `like` (a state this instance made): a state of another build does not fit."""
    for f in dataclasses.fields(like):
        a, b = getattr(state, f.name), getattr(like, f.name)
        if isinstance(b, np.ndarray):
            if not isinstance(a, np.ndarray) or a.shape != b.shape or a.dtype != b.dtype:
                raise ValueError(f"model state field {f.name}: "
                                 f"{getattr(a, 'dtype', type(a).__name__)} "
                                 f"{getattr(a, 'shape', ())}, this instance needs "
                                 f"{b.dtype} {b.shape}")
        elif type(a) is not type(b):
            raise ValueError(f"model state field {f.name}: {type(a).__name__}, this "
                             f"instance needs {type(b).__name__}")


# ---- the serialized FMU state ---------------------------------------------------------
def to_bytes(state: FaceState, encode_model) -> bytes:
    """`state` serialized: magic and format, a JSON head (owner, time, phase, values,
    outputs; arrays by offset), the output arrays' raw values, then the model state as
    `encode_model` writes it."""
    if isinstance(state, BadState):
        raise ValueError(state.reason)
    blobs, outs = [], {}
    offset = 0
    for k, v in state.outputs.items():
        if isinstance(v, (tuple, list, np.ndarray)):
            b = np.asarray(v, dtype="<f8").tobytes()
            outs[k] = {"array": [offset, len(b)]}
            blobs.append(b)
            offset += len(b)
        else:
            outs[k] = v
    model = b"" if state.model is None else encode_model(state.model)
    head = {"format": FACE_VERSION, "owner": state.owner, "start": state.start,
            "time": state.time,
            "phase": state.phase, "values": state.values, "outputs": outs,
            "model": None if state.model is None else [offset, len(model)]}
    h = json.dumps(head, sort_keys=True).encode()
    return _MAGIC + struct.pack("<Q", len(h)) + h + b"".join(blobs) + model


def bad_bytes(reason: str) -> bytes:
    """What a serialization that failed writes where it may not raise (pythonfmu's
    binary): from_bytes raises `reason` when it reads them."""
    return _MAGIC + b"BAD" + reason.encode()


def from_bytes(data: bytes, identity: str, decode_model) -> FaceState:
    """A FaceState, checked: magic and format version, size bounds, the build's
    `identity`, finite values of known names, output arrays that add up, the model
    state through `decode_model`. ValueError for bytes it cannot read."""
    data = bytes(data)
    if len(data) > MAX_STATE_BYTES:
        raise ValueError(f"a serialized state of {len(data)} bytes: more than "
                         f"{MAX_STATE_BYTES} is refused unread")
    if not data.startswith(_MAGIC):
        raise ValueError("not a serialized state of this FMU (bad magic or format "
                         "version)")
    rest = data[len(_MAGIC):]
    if rest.startswith(b"BAD"):
        raise ValueError(rest[3:].decode(errors="replace"))
    if len(rest) < 8:
        raise ValueError("serialized state truncated")
    (n,) = struct.unpack("<Q", rest[:8])
    if n > MAX_HEAD_BYTES or 8 + n > len(rest):
        raise ValueError(f"serialized state truncated or its head ({n} bytes) too "
                         f"large")
    head = json.loads(rest[8:8 + n])
    if not isinstance(head, dict) or head.get("format") != FACE_VERSION:
        raise ValueError(f"serialized state format {head.get('format') if isinstance(head, dict) else None!r}, "
                         f"this FMU reads {FACE_VERSION!r}")
    owner = str(head["owner"])
    if not owner.startswith(identity + " "):
        raise ValueError(f"a state of {owner!r}, not of this build ({identity!r})")
    body = rest[8 + n:]
    values = head["values"]
    if not isinstance(values, dict) or not all(
            isinstance(x, (int, float)) and math.isfinite(x) for x in values.values()):
        raise ValueError("serialized state: values must be finite numbers")
    outputs, end = {}, 0
    for k, v in head["outputs"].items():
        if isinstance(v, dict):
            o, ln = v["array"]
            if not (0 <= o and 0 <= ln and o + ln <= len(body) and ln % 8 == 0):
                raise ValueError(f"serialized state: output {k} out of bounds")
            outputs[k] = tuple(np.frombuffer(body, "<f8", ln // 8, o).tolist())
            end = max(end, o + ln)
        elif isinstance(v, (int, float)):
            outputs[k] = v
        else:
            raise ValueError(f"serialized state: output {k} = {v!r}")
    model = None
    if head["model"] is not None:
        o, ln = head["model"]
        if not (o == end and o + ln == len(body)):
            raise ValueError("serialized state: model state out of bounds")
        model = decode_model(body[o:o + ln])
    elif end != len(body):
        raise ValueError("serialized state: bytes beyond its content")
    return FaceState(owner, head["start"], head["time"], str(head["phase"]), values,
                     outputs, model)


def check_times(start, time) -> None:
    """ValueError unless a state's start time and time are finite numbers, |t| <=
    MAX_TIME, and start <= time (a state is never before its own start)."""
    for name, t in (("start time", start), ("time", time)):
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) \
                or abs(t) > MAX_TIME:
            raise ValueError(f"state {name} = {t!r}: must be a finite number of at most "
                             f"{MAX_TIME!r} s in magnitude")
    if time < start:
        raise ValueError(f"state time = {time!r}: before its start time {start!r}")
