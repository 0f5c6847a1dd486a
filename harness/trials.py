"""Friction-apparatus trial folders (docs/model.md §5.2): reading with validation, writing.

A folder holds `trials.csv` (columns `file,alpha_deg,specimen`) and one CSV per trial with
columns `t_s,y_mm,theta_deg,F_a_N,F_v_N`: time (s), descent of the shaft's pivot from first
contact (mm, positive down), shaft angle (deg), tester force (N) and shear force on the
specimen (N). A trial is returned as `(meta, samples)`: meta a dict (file, alpha_deg,
specimen), samples a structured array with those five float fields.

Bad data raises `TrialDataError` naming the file, the column and what looks wrong.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

INDEX_COLUMNS = ("file", "alpha_deg", "specimen")
CHANNELS = ("t_s", "y_mm", "theta_deg", "F_a_N", "F_v_N")
SAMPLE_DTYPE = np.dtype([(c, float) for c in CHANNELS])

# The apparatus's forces are 0.01-30 N (10 N class load cells, L*k = 1.6 N spring); a
# reading above this is far more likely mN than N.
MAX_FORCE_N = 100.0
# y is the descent from first contact (1 mm in the paper); beyond the shaft length L the
# geometry of Eqs. 4-5 is meaningless, so such a y is in the wrong unit (um?).
MAX_Y_MM = 47.0


class TrialDataError(ValueError):
    """A trial folder or file that cannot be reduced; the message says where and why."""


def _read_csv(path: Path, required) -> tuple[list[str], list[list[str]]]:
    if not path.is_file():
        raise TrialDataError(f"{path}: file not found")
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    if not rows:
        raise TrialDataError(f"{path}: empty file")
    header = [c.strip() for c in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise TrialDataError(f"{path}: missing column(s) {', '.join(missing)} "
                             f"(has {', '.join(header)}; needs {', '.join(required)})")
    return header, rows[1:]


def read_index(folder) -> list[dict]:
    """The rows of `folder/trials.csv` as dicts {file, alpha_deg (float), specimen (str)}."""
    path = Path(folder) / "trials.csv"
    header, rows = _read_csv(path, INDEX_COLUMNS)
    if not rows:
        raise TrialDataError(f"{path}: no trials listed")
    col = {c: header.index(c) for c in INDEX_COLUMNS}
    out = []
    for i, r in enumerate(rows, start=2):
        try:
            alpha = float(r[col["alpha_deg"]])
        except (ValueError, IndexError):
            raise TrialDataError(f"{path} line {i}: alpha_deg is not a number: {r!r}") from None
        if not (math.isfinite(alpha) and abs(alpha) < 90.0):
            raise TrialDataError(f"{path} line {i}: alpha_deg = {alpha!r} must be finite, in (-90, 90)")
        out.append({"file": r[col["file"]].strip(), "alpha_deg": alpha,
                    "specimen": r[col["specimen"]].strip()})
    return out


def read_samples(path) -> np.ndarray:
    """One trial CSV as a structured array (SAMPLE_DTYPE), validated."""
    path = Path(path)
    header, rows = _read_csv(path, CHANNELS)
    if len(rows) < 2:
        raise TrialDataError(f"{path}: needs at least 2 samples, has {len(rows)}")
    idx = [header.index(c) for c in CHANNELS]
    data = np.empty(len(rows), SAMPLE_DTYPE)
    for i, r in enumerate(rows):
        try:
            data[i] = tuple(float(r[j]) for j in idx)
        except (ValueError, IndexError):
            raise TrialDataError(f"{path} line {i + 2}: not numeric: {r!r}") from None
    for c in CHANNELS:
        bad = ~np.isfinite(data[c])
        if bad.any():
            i = int(np.argmax(bad))
            raise TrialDataError(f"{path} line {i + 2}: column {c} is {float(data[c][i])} "
                                 f"({int(bad.sum())} non-finite value(s) in {c})")
    for c in ("F_a_N", "F_v_N"):
        peak = float(np.max(np.abs(data[c])))
        if peak > MAX_FORCE_N:
            raise TrialDataError(
                f"{path}: column {c} reaches {peak:.4g}, above {MAX_FORCE_N:g} N: forces look like "
                f"mN, not N (the apparatus measures 0.01-30 N); convert to N")
    y_peak = float(np.max(np.abs(data["y_mm"])))
    if y_peak > MAX_Y_MM:
        raise TrialDataError(f"{path}: y_mm reaches {y_peak:.4g}, beyond the shaft length "
                             f"{MAX_Y_MM:g} mm: is y in um? (y is the descent in mm)")
    th_peak = float(np.max(np.abs(data["theta_deg"])))
    if th_peak >= 90.0:
        raise TrialDataError(f"{path}: theta_deg reaches {th_peak:.4g}, must stay below 90 deg")
    return data


def read_trials(folder) -> list[tuple[dict, np.ndarray]]:
    """All trials of a folder: [(meta, samples), ...] in trials.csv order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TrialDataError(f"{folder}: not a directory")
    return [(m, read_samples(folder / m["file"])) for m in read_index(folder)]


def write_trials(folder, trials, digits: int = 10) -> None:
    """Write [(meta, samples), ...] as a trial folder (creates it)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(INDEX_COLUMNS)
        for meta, _ in trials:
            w.writerow([meta["file"], f"{meta['alpha_deg']:g}", meta["specimen"]])
    for meta, samples in trials:
        np.savetxt(folder / meta["file"], np.column_stack([samples[c] for c in CHANNELS]),
                   delimiter=",", header=",".join(CHANNELS), comments="", fmt=f"%.{digits}g")
