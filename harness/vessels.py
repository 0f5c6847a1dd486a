"""Vessel centerlines into the CSV the FMUs take (docs/harness.md, "vessel").

Readers (pure parsing, no VTK needed) for VMTK centerlines (`.vtp` VTK XML PolyData with
a `MaximumInscribedSphereRadius` point array; ascii, inline binary and appended data,
raw or base64, zlib-compressed or not; and the `.dat` form: a header line of array
names, then one point a line), SimVascular / Vascular Model Repository paths (`.pth`
XML; the radius from `.ctgr` contour groups or a constant, as stEVE does) and plain
`x, y, z[, r]` tables. Each format has a default unit (VMTK mm, SimVascular cm, a
table m; `unit` overrides it).

`prepare` turns a read path into the vessel CSV's: scaled to m, resampled at a stated
spacing, moved rigidly so that the entry (the first point) is at the origin and the
first segment points along +x, with the roll about x that puts a planar path in z = 0
(the first turn towards +y), and checked (`check`): self-intersection and a radius below
the catheter's are errors, a curvature radius below the vessel's and a junction (where
the inscribed-sphere radius is biased) are warnings. `write` writes the CSV (x_m, y_m,
z_m[, R_v_m]), a JSON of provenance beside it and a picture (matplotlib 3D, off-screen).

The synthetic vessels of models/vessels (helix, type-I aortic arch, 3D tortuous path;
their provenance in models/vessels/README.md) are made by `synthetic` through the same
prepare / check / write.
"""
from __future__ import annotations

import base64
import json
import math
import re
import struct
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6}
DEFAULT_UNIT = {".vtp": "mm", ".dat": "mm", ".pth": "cm", ".csv": "m", ".txt": "m", ".tsv": "m"}
RADIUS_NAMES = ("MaximumInscribedSphereRadius", "Radius", "radius", "R_v_m", "r")
DEFAULT_SPACING = 1e-3    # m
R_C_DEFAULT = 5e-4        # m: the paper's catheter radius (catheter.R_c), for the check
JUNCTION_SLOPE = 0.5      # |dR/ds| above which the radius is taken as a junction's bias
ZERO_Z = 1e-9             # |z| below this fraction of the path's extent is a planar path's 0


class VesselImportError(ValueError):
    """A file that cannot be read or a path that fails its checks (the message says which)."""


@dataclass
class Path3D:
    """A centerline: points (k, 3) and radius (k,) or None, in `unit` (m after prepare);
    `blank` (k,) marks VMTK's bifurcation points (Blanking), `others` the other
    centerlines of the same file (for the junction check), `meta` the provenance."""
    points: np.ndarray
    radius: np.ndarray | None
    unit: str
    blank: np.ndarray | None = None
    others: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


# ---- readers ---------------------------------------------------------------------------
def read(path, unit=None, centerline=0, radius=None, ctgr=None) -> Path3D:
    """Read a centerline file by its suffix (.vtp, .dat, .pth, else a table). unit
    overrides the format's default; centerline picks one of a VMTK file's; radius (in the
    file's unit) or ctgr (a .ctgr file) give a .pth path its radius."""
    path = Path(path)
    if not path.is_file():
        raise VesselImportError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".vtp":
        p = read_vtp(path, centerline)
    elif suffix == ".dat":
        p = read_vmtk_dat(path, centerline)
    elif suffix == ".pth":
        p = read_pth(path, radius, ctgr)
    else:
        p = read_table(path)
    if unit is not None:
        if unit not in UNITS:
            raise VesselImportError(f"unit {unit!r}: use one of {', '.join(UNITS)}")
        p.unit = unit
    if radius is not None and p.radius is None:
        p.radius = np.full(len(p.points), float(radius))
    p.meta.update(source=path.name, format=suffix.lstrip(".") or "table", unit=p.unit)
    return p


def read_table(path) -> Path3D:
    """A plain table: x, y, z[, r] per row, separated by commas, semicolons, tabs or
    spaces; m. An optional header line names the columns (x..., y..., z..., r... or
    R_v...; without a z column z = 0, so the vessel CSVs read too), and names ending in
    _m, _mm, _cm, _um set the unit."""
    rows, names, unit = [], None, DEFAULT_UNIT.get(Path(path).suffix.lower(), "m")
    for i, line in enumerate(Path(path).read_text().splitlines()):
        tok = [t for t in re.split(r"[,;\s]+", line.strip()) if t]
        if not tok or tok[0].startswith("#"):
            continue
        try:
            rows.append([float(t) for t in tok])
        except ValueError:
            if rows or names:
                raise VesselImportError(f"{path}: line {i + 1} is not numbers: {line!r}") from None
            names = [t.lower() for t in tok]
            m = re.search(r"_(m|mm|cm|um)$", names[0])
            unit = m.group(1) if m else unit
    if not rows or len({len(r) for r in rows}) != 1:
        raise VesselImportError(f"{path}: no rows, or rows of different lengths")
    a = np.array(rows)
    if names is None:
        if a.shape[1] not in (3, 4):
            raise VesselImportError(f"{path}: needs rows of 3 (x, y, z) or 4 (x, y, z, r) numbers")
        return Path3D(a[:, :3], a[:, 3] if a.shape[1] == 4 else None, unit)
    if len(names) != a.shape[1]:
        raise VesselImportError(f"{path}: {len(names)} names in the header, rows of {a.shape[1]} numbers")
    col = lambda *first: next((i for i, n in enumerate(names) if n[0] in first), None)
    ix, iy, iz, ir = col("x"), col("y"), col("z"), col("r")
    if ix is None or iy is None:
        raise VesselImportError(f"{path}: no x and y columns in the header {names}")
    z = a[:, iz] if iz is not None else np.zeros(len(a))
    return Path3D(np.column_stack((a[:, ix], a[:, iy], z)), None if ir is None else a[:, ir], unit)


def read_vmtk_dat(path, centerline=0) -> Path3D:
    """VMTK's point-data .dat: a header line of array names (X Y Z, then each array's
    components), one point a line; the radius column MaximumInscribedSphereRadius (else
    Radius, else a 5th column); several centerlines split by CenterlineIds; mm."""
    lines = [ln.split() for ln in Path(path).read_text().splitlines() if ln.strip()]
    if len(lines) < 3:
        raise VesselImportError(f"{path}: needs a header line and at least 2 points")
    names = lines[0]
    bad = next((i for i, ln in enumerate(lines[1:]) if len(ln) != len(names)), None)
    if bad is not None:
        raise VesselImportError(f"{path}: {len(names)} names in the header, {len(lines[bad + 1])} "
                                f"numbers on point line {bad + 1}")
    try:
        a = np.array([[float(t) for t in ln] for ln in lines[1:]])
    except ValueError as e:
        raise VesselImportError(f"{path}: a point line is not numbers ({e})") from None
    col = {n.lower(): i for i, n in enumerate(names)}
    xyz = [col.get(c) for c in ("x", "y", "z")]
    if None in xyz:
        xyz = [col.get(c) for c in ("points0", "points1", "points2")]
    if None in xyz:
        raise VesselImportError(f"{path}: no X Y Z columns in the header {names}")
    ir = next((col[n.lower()] for n in RADIUS_NAMES if n.lower() in col), None)
    data = {n: a[:, i] for n, i in col.items()}
    ids = data.get("centerlineids")
    if ids is None:
        # the centerlines one after the other, without ids: a new one where the points jump
        step = np.linalg.norm(np.diff(a[:, xyz], axis=0), axis=1)
        ids = np.r_[0, np.cumsum(step > 10 * np.median(step))]
    return _from_arrays(a[:, xyz], None if ir is None else a[:, ir], data.get("blanking"),
                        _runs(ids), centerline, path)


def _runs(ids):
    """Index arrays of the runs of equal values (one centerline each)."""
    cut = np.flatnonzero(np.diff(ids) != 0) + 1
    return np.split(np.arange(len(ids)), cut)


def _from_arrays(P, R, blank, cells, centerline, path) -> Path3D:
    cells = cells or [np.arange(len(P))]
    if not 0 <= centerline < len(cells):
        raise VesselImportError(f"{path}: centerline {centerline} of {len(cells)} (0 .. {len(cells) - 1})")
    sel = cells[centerline]
    p = Path3D(P[sel], None if R is None else R[sel], "mm",
               None if blank is None else blank[sel] > 0.5,
               [P[c] for i, c in enumerate(cells) if i != centerline])
    p.meta["centerlines_in_file"] = len(cells)
    p.meta["centerline"] = centerline
    return p


_VTK_TYPES = {"Float32": "f4", "Float64": "f8", "Int8": "i1", "UInt8": "u1", "Int16": "i2",
              "UInt16": "u2", "Int32": "i4", "UInt32": "u4", "Int64": "i8", "UInt64": "u8"}


def read_vtp(path, centerline=0) -> Path3D:
    """A VTK XML PolyData file (VMTK's centerlines): the points, the radius array
    (MaximumInscribedSphereRadius, else Radius), Blanking where present, and the lines
    (one cell a centerline); mm."""
    raw = Path(path).read_bytes()
    appended = b""
    i = raw.find(b"<AppendedData")
    if i >= 0:
        j = raw.index(b"_", raw.index(b">", i)) + 1
        appended = raw[j:raw.rindex(b"</AppendedData>")].rstrip()
        head = raw[:i] + b"</VTKFile>"
        enc = re.search(rb'encoding="(\w+)"', raw[i:j])
        appended_b64 = bool(enc) and enc.group(1) == b"base64"
    else:
        head, appended_b64 = raw, False
    try:
        root = ET.fromstring(head)
    except ET.ParseError as e:
        raise VesselImportError(f"{path}: not VTK XML ({e})") from None
    if root.get("type") != "PolyData":
        raise VesselImportError(f"{path}: a VTK {root.get('type')!r} file, not PolyData")
    comp = root.get("compressor") or ""
    if comp and comp != "vtkZLibDataCompressor":
        raise VesselImportError(f"{path}: compressor {comp} (only zlib is read here; write the file "
                                "with zlib or none, e.g. vtkXMLPolyDataWriter's defaults)")
    fmt = dict(endian="<" if root.get("byte_order", "LittleEndian") == "LittleEndian" else ">",
               hs=8 if root.get("header_type") == "UInt64" else 4, zlib=bool(comp),
               appended=appended, b64=appended_b64, path=path)
    piece = root.find("PolyData/Piece")
    if piece is None:
        raise VesselImportError(f"{path}: no PolyData Piece")
    pts = piece.find("Points/DataArray")
    P = _vtk_array(pts, fmt).reshape(-1, 3)
    pd = {a.get("Name"): _vtk_array(a, fmt) for a in piece.findall("PointData/DataArray")}
    R = next((pd[n] for n in RADIUS_NAMES if n in pd), None)
    cells = None
    lines = {a.get("Name"): _vtk_array(a, fmt).astype(np.int64) for a in piece.findall("Lines/DataArray")}
    if "connectivity" in lines and "offsets" in lines:
        starts = np.r_[0, lines["offsets"][:-1]]
        cells = [lines["connectivity"][a:b] for a, b in zip(starts, lines["offsets"])]
    return _from_arrays(P, R, pd.get("Blanking"), cells, centerline, path)


def _vtk_array(el, fmt) -> np.ndarray:
    dt = np.dtype(_VTK_TYPES[el.get("type")]).newbyteorder(fmt["endian"])
    form = el.get("format", "ascii")
    if form == "ascii":
        return np.array((el.text or "").split(), dtype=float)
    if form == "binary":
        data = _vtk_block((el.text or "").strip().encode(), fmt, b64=True)
    elif form == "appended":
        data = _vtk_block(fmt["appended"][int(el.get("offset", 0)):], fmt, b64=fmt["b64"])
    else:
        raise VesselImportError(f"{fmt['path']}: DataArray format {form!r}")
    return np.frombuffer(data, dtype=dt).astype(float)


def _vtk_block(buf: bytes, fmt, b64: bool) -> bytes:
    """One DataArray's bytes from its binary record: a header (the byte count, or with
    zlib: blocks, block size, last block's size, each block's compressed size) and the
    data; base64 records encode the header by itself when compressed, else with the data."""
    hs, e = fmt["hs"], fmt["endian"] + ("Q" if fmt["hs"] == 8 else "I")
    dec = (lambda b: base64.b64decode(b)) if b64 else (lambda b: b)
    clen = lambda nbytes: 4 * math.ceil(nbytes / 3) if b64 else nbytes   # encoded length
    if not fmt["zlib"]:
        if b64:
            raw = base64.b64decode(buf[:clen(hs)])
            n = struct.unpack(e, raw[:hs])[0]
            return base64.b64decode(buf[:clen(hs + n)])[hs:hs + n]
        n = struct.unpack(e, buf[:hs])[0]
        return buf[hs:hs + n]
    nb = struct.unpack(e, dec(buf[:clen(3 * hs)])[:hs])[0]
    hlen = clen((3 + nb) * hs)
    head = struct.unpack(fmt["endian"] + e[1] * (3 + nb), dec(buf[:hlen])[:(3 + nb) * hs])
    sizes = head[3:]
    body = dec(buf[hlen:hlen + clen(sum(sizes))])
    out, o = [], 0
    for s in sizes:
        out.append(zlib.decompress(body[o:o + s]))
        o += s
    return b"".join(out)


def _sv_xml(path):
    """A SimVascular XML file (two root elements, <format/> then the data): its data root."""
    text = Path(path).read_text()
    text = re.sub(r"<\?xml[^>]*\?>", "", text)
    text = re.sub(r"<format[^>]*/>", "", text)
    try:
        return ET.fromstring(text.strip())
    except ET.ParseError as e:
        raise VesselImportError(f"{path}: not SimVascular XML ({e})") from None


def _xyz(el):
    return [float(el.get(c)) for c in ("x", "y", "z")]


def read_pth(path, radius=None, ctgr=None) -> Path3D:
    """A SimVascular path (.pth): its path points (the spline through the control points),
    cm. It has no radius: `radius` (a constant, cm) or the .ctgr file's contours (each
    contour's equal-area radius at its path point, interpolated along the path)."""
    root = _sv_xml(path)
    P = np.array([_xyz(pp.find("pos")) for pp in root.iter("path_point") if pp.find("pos") is not None])
    if len(P) < 2:                                        # no spline: the control points
        P = np.array([_xyz(q) for cp in root.iter("control_points") for q in cp.iter("point")])
    if len(P) < 2:
        raise VesselImportError(f"{path}: fewer than 2 path points")
    p = Path3D(P, None, "cm")
    if ctgr is not None:
        p.radius = _ctgr_radius(P, ctgr)
        p.meta["radius_from"] = Path(ctgr).name
    elif radius is None:
        p.warnings.append("the .pth path has no radius: give --radius or --ctgr for an R_v_m column")
    return p


def _ctgr_radius(P, ctgr) -> np.ndarray:
    """Radius at the path points P from a .ctgr: sqrt(area/pi) of each contour (its
    points projected onto their plane), placed at the arclength of its path point and
    interpolated linearly (constant beyond the first and last contour)."""
    root = _sv_xml(ctgr)
    s = _arclength(P)
    at, r = [], []
    for c in root.iter("contour"):
        pos, cp = c.find("path_point/pos"), c.find("contour_points")
        pts = np.array([_xyz(q) for q in cp.iter("point")]) if cp is not None else np.zeros((0, 3))
        if pos is None or len(pts) < 3:
            continue
        q = pts - pts.mean(axis=0)
        nrm = np.linalg.svd(q)[2][2]                       # the contour's plane normal
        area = 0.5 * abs(np.dot(np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0), nrm))
        at.append(s[int(np.argmin(np.linalg.norm(P - _xyz(pos), axis=1)))])
        r.append(math.sqrt(area / math.pi))
    if not r:
        raise VesselImportError(f"{ctgr}: no contours with points")
    o = np.argsort(at)
    return np.interp(s, np.asarray(at)[o], np.asarray(r)[o])


# ---- prepare ---------------------------------------------------------------------------
def _arclength(P):
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]


def resample(P, R, spacing):
    """Points (and radii) at equal arclength steps <= spacing along the polyline P, its
    ends kept."""
    s = _arclength(P)
    n = max(1, math.ceil(s[-1] / spacing - 1e-9))
    t = np.linspace(0.0, s[-1], n + 1)
    Q = np.column_stack([np.interp(t, s, P[:, i]) for i in range(3)])
    return Q, None if R is None else np.interp(t, s, R)


def entry_frame(P):
    """The rotation (3, 3) taking P (entry at P[0]) to the frame: P[1] - P[0] along +x, the
    normal of the plane through the x axis that fits the path best (least squares) along
    +z, the first turn towards +y."""
    Q = P - P[0]
    ex = Q[1] / np.linalg.norm(Q[1])
    a = np.array([1.0, 0, 0]) if abs(ex[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(ex, a); e1 /= np.linalg.norm(e1)
    e2 = np.cross(ex, e1)
    yz = Q @ np.column_stack((e1, e2))
    w, v = np.linalg.eigh(yz.T @ yz)
    n = v[:, 0] if w[1] > 0 else np.array([0.0, 1.0])    # the plane's normal, in (e1, e2)
    ez = n[0] * e1 + n[1] * e2
    ey = np.cross(ez, ex)
    Rm = np.array([ex, ey, ez])
    y = Q @ ey
    first = np.flatnonzero(np.abs(y) > 1e-9 * max(1.0, np.abs(Q).max()))
    if first.size and y[first[0]] < 0:                    # the first turn towards +y
        Rm[1:] *= -1
    return Rm


def prepare(p: Path3D, spacing=DEFAULT_SPACING, reverse=False, lead_in=0.0) -> Path3D:
    """The path in m, reversed if asked (the entry is the first point), resampled at
    spacing (m), with a straight lead-in of that length (m) before the entry along its
    direction, moved into the entry frame (entry_frame); a straight start of constant
    radius is one segment (the FMU drives the base along it); meta records the move."""
    P = np.asarray(p.points, float) * UNITS[p.unit]
    R = None if p.radius is None else np.asarray(p.radius, float) * UNITS[p.unit]
    blank = None if p.blank is None else np.asarray(p.blank, float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
        raise VesselImportError("the points must be finite (k, 3)")
    if R is not None and not np.all(np.isfinite(R) & (R > 0)):
        raise VesselImportError("the radii must be finite and > 0")
    if not spacing > 0:
        raise VesselImportError(f"spacing {spacing!r}: must be > 0")
    keep = np.r_[True, np.linalg.norm(np.diff(P, axis=0), axis=1) > 0]     # repeated points
    if keep.sum() < 2:
        raise VesselImportError("fewer than 2 distinct points")
    order = np.flatnonzero(keep)[::-1 if reverse else 1]
    P, R, blank = P[order], None if R is None else R[order], None if blank is None else blank[order]
    s_in = _arclength(P)
    Q, Rq = resample(P, R, spacing)
    bq = None if blank is None else np.interp(_arclength(Q), s_in, blank) > 0.5
    if lead_in > 0:
        e = (Q[1] - Q[0]) / np.linalg.norm(Q[1] - Q[0])
        Q = np.vstack((Q[0] - lead_in * e, Q))
        Rq = None if Rq is None else np.r_[Rq[0], Rq]
        bq = None if bq is None else np.r_[False, bq]
    Rm = entry_frame(Q)
    origin = Q[0].copy()
    X = (Q - origin) @ Rm.T
    tol = ZERO_Z * np.abs(X).max()
    i = 1                                 # the straight start (R_v linear in s): one segment
    while (i + 1 < len(X) and np.all(np.abs(X[i + 1, 1:]) <= tol) and X[i + 1, 0] > X[i, 0]
           and (Rq is None or np.allclose(Rq[1:i + 1], np.interp(X[1:i + 1, 0], X[[0, i + 1], 0],
                                                                  Rq[[0, i + 1]]), rtol=1e-12, atol=0))):
        i += 1
    sel = np.r_[0, np.arange(i, len(X))]
    X, Rq, bq = X[sel], None if Rq is None else Rq[sel], None if bq is None else bq[sel]
    X[0], X[1, 1:] = 0.0, 0.0                             # the first segment exactly on +x
    if np.all(np.abs(X[:, 2]) <= tol):
        X[:, 2] = 0.0                                     # a planar path: z = 0
    out = Path3D(X, Rq, "m", bq, [(o * UNITS[p.unit] - origin) @ Rm.T for o in p.others],
                 dict(p.meta), list(p.warnings))
    out.meta.update(spacing_m=spacing, reversed=bool(reverse), lead_in_m=lead_in,
                    rotation=Rm.tolist(), origin_m=origin.tolist(), points=len(X),
                    length_m=float(_arclength(X)[-1]))
    return out


# ---- checks ----------------------------------------------------------------------------
def curvature_radius(P):
    """The radius of the circle through each point and its neighbours (inf on a straight
    run; the ends inf), m."""
    rho = np.full(len(P), np.inf)
    a, b, c = P[:-2], P[1:-1], P[2:]
    ab, bc, ca = (np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                  np.linalg.norm(a - c, axis=1))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho[1:-1] = np.where(area2 > 0, ab * bc * ca / (2 * area2), np.inf)
    return rho


def check(p: Path3D, R_c=R_C_DEFAULT, R_v=None):
    """(errors, warnings), each a list of sentences naming where (arclength, mm):
    self-intersection (two parts of the tube farther apart along it than 2 (R_i + R_j)
    but closer in space than R_i + R_j), a radius below R_c, a curvature radius below the
    vessel's radius, and junctions (VMTK Blanking, another centerline of the file
    splitting off, or |dR/ds| > JUNCTION_SLOPE) where the inscribed-sphere radius is
    biased. R_v: the constant radius where the path has none."""
    P, s = p.points, _arclength(p.points)
    R = p.radius if p.radius is not None else np.full(len(P), R_v if R_v else 0.0)
    errors, warns = [], list(p.warnings)
    mm = lambda x: f"{1e3 * x:.1f} mm"
    # without a radius: two parts of the centerline closer than half its spacing
    Rs = R if R.any() else np.full(len(P), 0.25 * np.median(np.diff(s)))
    for i in range(len(P)):
        d = np.linalg.norm(P[i + 1:] - P[i], axis=1)
        j = np.flatnonzero((d < Rs[i] + Rs[i + 1:]) & (s[i + 1:] - s[i] > 2 * (Rs[i] + Rs[i + 1:])))
        if j.size:
            errors.append(f"self-intersection: the tube at s = {mm(s[i])} overlaps itself at "
                          f"s = {mm(s[i + 1 + j[0]])} ({mm(d[j[0]])} apart)")
            break
    if p.radius is not None and np.any(R < R_c):
        i = int(np.argmin(R))
        errors.append(f"radius {mm(R[i])} at s = {mm(s[i])} is below the catheter radius {mm(R_c)}")
    rho = curvature_radius(P)
    bad = np.flatnonzero(rho < R)
    if bad.size and R.any():
        i = bad[np.argmin(rho[bad] / R[bad])]
        warns.append(f"curvature radius {mm(rho[i])} below the vessel radius {mm(R[i])} at s = "
                     f"{mm(s[i])} ({bad.size} points): the wall folds on the bend's inside")
    junction = np.zeros(len(P), bool)
    if p.blank is not None:
        junction |= p.blank
    for o in p.others:                                    # where another centerline leaves this one
        d = np.min(np.linalg.norm(P[:, None, :] - o[None, :, :], axis=2), axis=1)
        near = d < 0.5 * np.maximum(R, 1e-12)
        split = np.flatnonzero(near[:-1] & ~near[1:])
        for k in split:
            junction |= np.abs(s - s[k]) < 2 * max(R[k], 1e-12)
    if p.radius is not None and len(P) > 2:
        junction[1:] |= np.abs(np.diff(R) / np.diff(s)) > JUNCTION_SLOPE
    if junction.any():
        runs = np.split(np.flatnonzero(junction), np.flatnonzero(np.diff(np.flatnonzero(junction)) > 1) + 1)
        where = ", ".join(f"{mm(s[r[0]])}-{mm(s[r[-1]])}" for r in runs[:5])
        warns.append(f"junction at s = {where}: the maximum inscribed sphere radius is biased "
                     "there (larger than the vessel's)")
    return errors, warns


# ---- writing ---------------------------------------------------------------------------
def write(p: Path3D, out, picture=True, extra=None, svg=True) -> list[Path]:
    """The CSV (x_m, y_m, z_m[, R_v_m]), its JSON (provenance, checks, `extra`) and the
    picture (out's stem .png/.svg) beside it; returns the files written."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cols = ["x_m", "y_m", "z_m"] + (["R_v_m"] if p.radius is not None else [])
    A = p.points if p.radius is None else np.column_stack((p.points, p.radius))
    lines = [",".join(cols)] + [",".join(f"{v:.10g}" for v in row) for row in A]
    out.write_text("\n".join(lines) + "\n")
    meta = dict(p.meta, **(extra or {}))
    js = out.with_suffix(".json")
    js.write_text(json.dumps(meta, indent=1) + "\n")
    files = [out, js]
    if picture:
        files += picture_of(p, out.with_suffix(""), extra, svg)
    return files


def picture_of(p: Path3D, base, extra=None, svg=True) -> list[Path]:
    """A 3D view of the centerline with the tube's wall as rings (every ~1/40 of its
    length; the axes to scale, a span below 1/5 of the largest stretched), the entry and
    any ostia, and R_v(s) with the curvature radius beside it:
    base.png (and base.svg)."""
    from . import plotstyle

    plt = plotstyle.pyplot()
    P, s = 1e3 * p.points, 1e3 * _arclength(p.points)
    R = None if p.radius is None else 1e3 * p.radius
    fig = plt.figure(figsize=(9, 4.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    plain = dict(marker="", ls="-")
    ax.plot(*P.T, color=plotstyle.COLORS[0], lw=1.0, **plain)
    if R is not None:
        ang = np.linspace(0, 2 * math.pi, 25)
        for sj in np.linspace(0, s[-1], 41):
            k = min(int(np.searchsorted(s, sj, side="right")) - 1, len(P) - 2)
            t = (P[k + 1] - P[k]) / (s[k + 1] - s[k])
            c, r = P[k] + (sj - s[k]) * t, np.interp(sj, s, R)
            e1 = np.cross(t, [0, 0, 1.0] if abs(t[2]) < 0.9 else [1.0, 0, 0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(t, e1)
            ring = c + r * (np.outer(np.cos(ang), e1) + np.outer(np.sin(ang), e2))
            ax.plot(*ring.T, color="0.6", lw=0.5, **plain)
    ax.quiver(0, 0, 0, 0.08 * s[-1], 0, 0, color=plotstyle.COLORS[1], lw=1.5)
    ax.text(0, 0, 0, "entry  ", color=plotstyle.COLORS[1], ha="right", fontsize=7)
    for i, o in enumerate((extra or {}).get("ostia", [])):
        q = 1e3 * np.asarray(o["point_m"])
        ax.scatter(*q, color=plotstyle.COLORS[2 + i], marker=plotstyle.MARKERS[1 + i], s=25,
                   depthshade=False, label=o["name"].replace("_", " "))
    if (extra or {}).get("ostia"):
        ax.legend(loc="upper left", fontsize=6.5)
    lo, hi = P.min(axis=0) - (R.max() if R is not None else 0), P.max(axis=0) + (R.max() if R is not None else 0)
    ax.set_box_aspect(np.maximum(hi - lo, 0.2 * (hi - lo).max()))    # to scale above 1/5
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]),
           xlabel="x [mm]", ylabel="y [mm]", zlabel="z [mm]")
    ax.set_title(f"{len(P)} points, {s[-1]:.0f} mm", fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    every = max(1, len(P) // 12)
    if R is not None:
        ax2.plot(s, R, **plotstyle.series(0, markevery=every), label="R_v")
    rho = 1e3 * curvature_radius(p.points)
    cap = 5 * (R.max() if R is not None else 1.0)
    ax2.plot(s, np.minimum(rho, cap), **plotstyle.series(1, markevery=every),
             label=f"curvature radius (cut at {cap:.3g} mm)")
    ax2.legend()
    ax2.set(xlabel="s [mm]", ylabel="[mm]", title="along the centerline")
    fig.suptitle(str(p.meta.get("source", "")), fontsize=8)
    fig.tight_layout()
    files = plotstyle.save(fig, base)
    if not svg:
        files[1].unlink()
        files = files[:1]
    return files


def import_file(path, out, unit=None, spacing=DEFAULT_SPACING, reverse=False, lead_in=0.0,
                centerline=0, radius=None, ctgr=None, R_c=R_C_DEFAULT, force=False,
                picture=True):
    """read -> prepare -> check -> write. Returns (files, warnings); raises
    VesselImportError on a check's error unless force (then they are warnings)."""
    p = prepare(read(path, unit, centerline, radius, ctgr), spacing, reverse, lead_in)
    errors, warns = check(p, R_c)
    if errors and not force:
        raise VesselImportError(f"{path}: " + "; ".join(errors) + " (--force writes it anyway)")
    warns = errors + warns
    return write(p, out, picture, {"warnings": warns}), warns


# ---- synthetic vessels (models/vessels/README.md) ----------------------------------------
def _helix():
    """A helical tube: 30 mm straight, then 3 turns of a helix of radius 5 mm and pitch
    15 mm (curvature radius 6.1 mm, torsion 1/12.8 mm), turned about z so that it leaves
    the straight part tangentially; R_v 1.5 mm."""
    a, c = 5.0, 15.0 / (2 * math.pi)
    th = np.linspace(0.0, 6 * math.pi, 4000)
    H = np.column_stack((c * th, a * np.sin(th), a * (1 - np.cos(th))))
    phi = math.atan2(a, c)
    Rz = np.array([[math.cos(phi), math.sin(phi), 0], [-math.sin(phi), math.cos(phi), 0], [0, 0, 1]])
    P = np.vstack(([[-30.0, 0, 0]], H @ Rz.T)) + (30.0, 0, 0)
    meta = dict(helix_radius_mm=a, helix_pitch_mm=2 * math.pi * c, turns=3,
                curvature_radius_mm=(a * a + c * c) / a, torsion_per_mm=c / (a * a + c * c))
    return Path3D(P, np.full(len(P), 1.5), "mm", meta=meta), {}


# the arch (mm): width (descending to ascending centerline) and height of its half-ellipse,
# the ascending aorta's bow out of the arch plane over the arch and its tilt, leg lengths
ARCH = dict(W=65.0, H=38.0, D=12.0, tilt_deg=20.0, L_desc=100.0, L_asc=40.0)
# centerline diameters (mm) at arclengths from the ascending end's landmarks (Hager 2002)
ARCH_DIAMETERS = (("descending, entry", 22.0), ("isthmus", 23.0), ("distal arch", 25.0),
                  ("apex", 27.0), ("proximal arch", 28.0), ("ascending", 30.0), ("root", 31.0))
# ostia: (name, arclength from the apex towards the ascending end, branch radius), mm
ARCH_OSTIA = (("left_subclavian", -14.0, 4.5), ("left_common_carotid", 1.0, 3.5),
              ("brachiocephalic", 14.0, 6.0))


def _arch():
    """A type-I aortic arch entered from the descending aorta (a transfemoral catheter):
    straight descending aorta up to the isthmus, the arch a half-ellipse (ARCH W, H) bowed
    out of its plane by D, the ascending aorta down to the root, bent by tilt out of the
    plane; the ostia of ARCH_OSTIA on the arch's outer wall. In the arch's own frame: u
    from the descending towards the ascending aorta, v out of the plane, w cranial."""
    W, H, D, L_d, L_a = (ARCH[k] for k in ("W", "H", "D", "L_desc", "L_asc"))
    g = math.tan(math.radians(ARCH["tilt_deg"]))
    desc = np.column_stack((np.zeros(200), np.zeros(200), np.linspace(-L_d, 0.0, 200, endpoint=False)))
    th = np.linspace(0.0, math.pi, 3000, endpoint=False)
    arch = np.column_stack((W / 2 * (1 - np.cos(th)), D / 2 * (1 - np.cos(th)), H * np.sin(th)))
    w = np.linspace(0.0, -L_a, 400)
    asc = np.column_stack((np.full(w.size, W), D + g * w * w / (2 * L_a), w))
    P = np.vstack((desc, arch, asc))
    s = _arclength(P)
    s_isth, s_root = L_d, s[-1]
    s_apex = s[len(desc) + np.argmax(arch[:, 2])]
    s_asc0 = s[len(desc) + len(arch)]                      # the arch's end, the ascending's start
    marks = np.array([0.0, s_isth, s_apex - 25.0, s_apex, s_apex + 25.0, s_asc0 + 10.0, s_root])
    R = np.interp(s, marks, [d / 2 for _, d in ARCH_DIAMETERS])
    ostia = []
    for name, ds, r_b in ARCH_OSTIA:
        k = int(np.argmin(np.abs(s - (s_apex + ds))))
        t = P[min(k + 1, len(P) - 1)] - P[k - 1]
        t /= np.linalg.norm(t)
        centre = np.array([W / 2, P[k, 1], 0.0])           # the half-ellipse's centre at that v
        out = P[k] - centre - ((P[k] - centre) @ t) * t   # the outer normal, in the arch's plane
        out /= np.linalg.norm(out)
        up = np.array([0.0, 0.0, 1.0])
        d = out + up
        ostia.append(dict(name=name, centerline_mm=P[k].tolist(), wall_mm=(P[k] + R[k] * out).tolist(),
                          direction=(d / np.linalg.norm(d)).tolist(), branch_radius_m=r_b * 1e-3))
    # type I: the BCT's ostium less than one LCCA diameter below the outer curvature's top
    top_outer = float(np.max(P[:, 2]) + np.interp(s_apex, s, R))
    bct = next(o for o in ostia if o["name"] == "brachiocephalic")
    meta = dict(ARCH, diameters_mm=dict(ARCH_DIAMETERS),
                bct_below_arch_top_mm=round(top_outer - bct["wall_mm"][2], 2))
    return Path3D(P, R, "mm", meta=meta), dict(ostia=ostia)


def _tortuous():
    """A 3D tortuous path (a coronary-like vessel): 30 mm straight, then 100 mm along x
    with bends in two planes, y = 4 mm w sin(2 pi x / 25 mm), z = 3 mm w sin(2 pi x /
    17 mm + 1), w a ramp over the first 10 mm (the path leaves the straight part
    tangentially); R_v 1.8 mm tapering linearly to 1.0 mm."""
    x = np.linspace(0.0, 100.0, 5000)
    ramp = np.where(x < 10.0, 0.5 * (1 - np.cos(math.pi * np.minimum(x, 10.0) / 10.0)), 1.0)
    P = np.column_stack((x, 4.0 * ramp * np.sin(2 * math.pi * x / 25.0),
                         3.0 * ramp * np.sin(2 * math.pi * x / 17.0 + 1.0)))
    P = np.vstack(([[-30.0, 0, 0]], P)) + (30.0, 0, 0)
    s = _arclength(P)
    R = np.where(s <= 30.0, 1.8, 1.8 - 0.8 * (s - 30.0) / (s[-1] - 30.0))
    return Path3D(P, R, "mm", meta=dict(amplitudes_mm=[4.0, 3.0], wavelengths_mm=[25.0, 17.0])), {}


SYNTHETIC = {"helix": _helix, "aortic_arch": _arch, "tortuous_3d": _tortuous}


def synthetic(name, out_dir, spacing=DEFAULT_SPACING, picture=True):
    """Make the synthetic vessel `name` (SYNTHETIC) as out_dir/NAME.csv with its JSON (the
    arch's: the ostia, moved with the path, and their arclength s on the CSV's polyline)
    and picture; returns (files, warnings)."""
    from catheter_physics.spatial import vessel as v3

    p, extra = SYNTHETIC[name]()
    p.meta.update(source=f"synthetic: harness.vessels.{SYNTHETIC[name].__name__}", unit="mm")
    q = prepare(p, spacing)
    Rm, origin = np.array(q.meta["rotation"]), np.array(q.meta["origin_m"])
    move = lambda x_mm: ((1e-3 * np.asarray(x_mm) - origin) @ Rm.T)
    geo = v3.polyline(q.points, 0.0, tuple(zip(_arclength(q.points), q.radius)))
    loc = np.zeros(v3.L_SIZE)
    for o in extra.get("ostia", []):
        c = move(o.pop("centerline_mm"))
        v3.locate(geo, *c, math.nan, 0.0, loc)
        o.update(s_m=round(float(loc[v3.L_S]), 6), point_m=move(o.pop("wall_mm")).round(6).tolist(),
                 direction=(np.asarray(o["direction"]) @ Rm.T).round(6).tolist())
    errors, warns = check(q)
    if errors:
        raise VesselImportError(f"synthetic {name}: " + "; ".join(errors))
    files = write(q, Path(out_dir) / f"{name}.csv", picture, dict(extra, warnings=warns), svg=False)
    return files, warns
