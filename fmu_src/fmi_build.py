"""Build-time code of the FMI face, run by build_fmu.py and never shipped in an FMU:
the modelDescription's finishing (units, min/max, exact starts, ModelStructure, capability
flags, a content-derived GUID; docs/model.md §7-8) and the markdown variable table that
docs/using_fmu.md holds (`python build_fmu.py --doc`), generated from a modelDescription.
"""
from __future__ import annotations

import hashlib
import re
import uuid
import xml.etree.ElementTree as ET

import numpy as np


def _fmt(x) -> str:
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return repr(float(x))  # shortest exact repr (pythonfmu's .16g is not always exact)


def finish_model_description(root: ET.Element, slave) -> ET.Element:
    """Complete pythonfmu's modelDescription (docs/model.md §7-8): capability flags, units, min/max,
    exact starts, ModelStructure with Outputs/InitialUnknowns, content-derived GUID."""
    cs = root.find("CoSimulation")
    for k, v in slave.COSIMULATION.items():
        cs.set(k, v)
    rows = slave._rows
    used = []
    for sv in root.iter("ScalarVariable"):
        v = rows[sv.get("name")]
        typ = sv[0]
        if v.unit and v.unit not in used:
            used.append(v.unit)
        attrs = {"unit": v.unit, "displayUnit": v.display_unit,
                 "min": None if v.min is None else _fmt(v.min),
                 "max": None if v.max is None else _fmt(v.max),
                 "start": None if v.start is None else _fmt(slave.values[v.name])}
        typ.attrib.clear()
        typ.attrib.update({k: a for k, a in attrs.items() if a is not None})
    # <UnitDefinitions> goes right after <CoSimulation>
    ud = ET.Element("UnitDefinitions")
    for name in sorted(used):
        u = slave.units[name]
        ue = ET.SubElement(ud, "Unit", {"name": name})
        if u.base is not None:
            ET.SubElement(ue, "BaseUnit", {k: str(e) for k, e in u.base.items()})
        for dname, factor, offset in u.display:
            attrs = {"name": dname, "factor": repr(float(factor))}
            if offset:
                attrs["offset"] = repr(float(offset))
            ET.SubElement(ue, "DisplayUnit", attrs)
    if used:
        root.insert(list(root).index(cs) + 1, ud)
    # ModelStructure, rebuilt: outputs depend on no input within a step (no feedthrough);
    # initial unknowns: the calculated outputs, depending on all knowns (no attribute).
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    outs, init = [], []
    for i, sv in enumerate(root.iter("ScalarVariable"), start=1):
        v = rows[sv.get("name")]
        if v.causality == "output":
            outs.append(i)
            if v.initial in ("approx", "calculated"):
                init.append(i)
    if outs:
        oe = ET.SubElement(ms, "Outputs")
        for i in outs:
            ET.SubElement(oe, "Unknown", {"index": str(i), "dependencies": ""})
    if init:
        ie = ET.SubElement(ms, "InitialUnknowns")
        for i in init:
            ET.SubElement(ie, "Unknown", {"index": str(i)})
    # GUID from the content, so that a rebuild of the same interface has the same GUID
    root.set("guid", "")
    stamp = root.get("generationDateAndTime")
    root.set("generationDateAndTime", "")
    digest = hashlib.sha256(ET.tostring(root)).hexdigest()
    root.set("guid", "{" + str(uuid.UUID(digest[:32])) + "}")
    root.set("generationDateAndTime", stamp or "")
    return root


# ---- documentation from a modelDescription --------------------------------------------
def variables_markdown(model_description: str) -> str:
    """A markdown table of the variables of a modelDescription.xml (text), with arrays
    name[1..n] folded into one row name[i]."""
    root = ET.fromstring(model_description)
    rows, arrays = [], {}
    for sv in root.iter("ScalarVariable"):
        typ = sv[0]
        name, vr = sv.get("name"), sv.get("valueReference")
        m = re.fullmatch(r"(.*)\[(\d+)\]", name)
        desc = sv.get("description", "")
        if m:
            if m.group(1) in arrays:
                arrays[m.group(1)][1:] = [int(m.group(2)), vr]
                continue
            desc = re.sub(r" \(i = \d+\)$", "", desc)
        start = typ.get("start", "")
        if start and typ.tag == "Real":
            start = f"{float(start):.6g}"
        lo, hi = typ.get("min"), typ.get("max")
        g = lambda x: f"{float(x):.6g}"
        rng = ("" if lo is None and hi is None else f"≥ {g(lo)}" if hi is None
               else f"≤ {g(hi)}" if lo is None else f"[{g(lo)}, {g(hi)}]")
        row = [name, vr, typ.tag, sv.get("causality", "local"),
               sv.get("variability", "continuous"),
               typ.get("unit", "–") if typ.tag == "Real" else "–", start, rng, desc]
        rows.append(row)
        if m:
            arrays[m.group(1)] = [row, int(m.group(2)), vr]
    for base, (row, last, last_vr) in arrays.items():
        row[0] = f"{base}[i], i = 1..{last}"
        row[1] = f"{row[1]}..{last_vr}"
    head = ["name", "vr", "type", "causality", "variability", "unit", "start", "range",
            "description"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        r = [c.replace("|", "\\|") for c in r]
        r[0] = f"`{r[0]}`"
        lines.append("| " + " | ".join(r) + " |")
    return "\n".join(lines) + "\n"
