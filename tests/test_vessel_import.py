"""Vessel import (harness/vessels.py): the readers on files written here or by VTK 9.7
(tests/data/vessel_import/*.vtp, made once by vtkXMLPolyDataWriter in its five modes),
the rigid move, resampling and checks, the command, and the shipped synthetic vessels."""
import math

import numpy as np
import pytest

from catheter_physics.spatial import vessel as v3
from harness import cli, vessels as V
from harness.paths import MODELS

DATA = __import__("pathlib").Path(__file__).parent / "data" / "vessel_import"
VTP_MODES = ["ascii", "binary_zlib", "appended_b64_zlib", "appended_raw", "binary_uint64"]


def fixture_lines():
    """The two centerlines written into the .vtp fixtures (mm): a rising arc, and a branch
    sharing its first 5 points, then going up; radius 2 + 0.1 i at point i; Blanking 3..5."""
    a = np.array([(20 * math.cos(0.1 * i), 20 * math.sin(0.1 * i), 0.2 * i) for i in range(15)])
    b = np.vstack((a[:5], [a[4] + (0, 0, 2.0 * j) for j in range(1, 8)]))
    return a, b


@pytest.mark.parametrize("mode", VTP_MODES)
def test_vtp_written_by_vtk_reads_in_every_mode(mode):
    a, b = fixture_lines()
    p = V.read(DATA / f"{mode}.vtp")
    assert p.unit == "mm" and p.meta["centerlines_in_file"] == 2
    np.testing.assert_allclose(p.points, a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p.radius, 2 + 0.1 * np.arange(15), atol=1e-12)
    np.testing.assert_array_equal(p.blank, (np.arange(15) >= 3) & (np.arange(15) <= 5))
    np.testing.assert_allclose(p.others[0], b, atol=1e-12)
    q = V.read(DATA / f"{mode}.vtp", centerline=1)
    np.testing.assert_allclose(q.points, b, atol=1e-12)
    np.testing.assert_allclose(q.radius, 2 + 0.1 * np.r_[np.arange(5), np.arange(15, 22)], atol=1e-12)


def test_vmtk_dat_with_several_centerlines(tmp_path):
    a, b = fixture_lines()
    f = tmp_path / "cl.dat"
    rows = [f"{x} {y} {z} {2.5} 0 {i}" for i, (x, y, z) in enumerate(a)]
    rows += [f"{x} {y} {z} {1.5} 1 {i}" for i, (x, y, z) in enumerate(b)]
    f.write_text("X Y Z MaximumInscribedSphereRadius CenterlineIds TractIds\n" + "\n".join(rows) + "\n")
    p = V.read(f, centerline=1)
    np.testing.assert_allclose(p.points, b)
    assert p.unit == "mm" and np.all(p.radius == 1.5) and len(p.others) == 1
    # without CenterlineIds (VMTK's plain pointdata writer): split where the points jump
    f.write_text("X Y Z MaximumInscribedSphereRadius\n" + "\n".join(f"{x} {y} {z} 2.0" for x, y, z in
                                                                      np.vstack((a, b + 100))) + "\n")
    np.testing.assert_allclose(V.read(f, centerline=1).points, b + 100)
    np.testing.assert_allclose(V.read(f).points, a)
    f.write_text("X Y Z\n0 0 0\n1 2\n")
    with pytest.raises(V.VesselImportError, match="3 names"):
        V.read(f)


def test_vtp_refusals_name_the_problem(tmp_path):
    text = (DATA / "binary_zlib.vtp").read_text()
    f = tmp_path / "x.vtp"
    f.write_text(text.replace("vtkZLibDataCompressor", "vtkLZ4DataCompressor"))
    with pytest.raises(V.VesselImportError, match="LZ4.*only zlib"):
        V.read(f)
    f.write_text(text.replace('type="PolyData"', 'type="UnstructuredGrid"', 1))
    with pytest.raises(V.VesselImportError, match="not PolyData"):
        V.read(f)
    with pytest.raises(V.VesselImportError, match="centerline 2 of 2"):
        V.read(DATA / "ascii.vtp", centerline=2)


PTH = """<?xml version="1.0" encoding="UTF-8" ?>
<format version="1.0" />
<path id="1" method="0" calculation_number="100" spacing="0" version="1.0">
    <timestep id="0">
        <path_element method="0" calculation_number="100" spacing="0">
            <control_points>
                <point id="0" x="0" y="0" z="0" />
                <point id="1" x="9" y="9" z="9" />
            </control_points>
            <path_points>
{points}
            </path_points>
        </path_element>
    </timestep>
</path>
"""
CTGR = """<?xml version="1.0" encoding="UTF-8" ?>
<format version="1.0" />
<contourgroup path_name="p" path_id="1" reslice_size="5" version="1.0">
    <timestep id="0">
{contours}
    </timestep>
</contourgroup>
"""


def pth_points(n=40):
    """A planar arc of radius 3 cm in a tilted plane (cm)."""
    t = np.linspace(0, 1.5, n)
    e1, e2 = np.array([1.0, 2.0, 2.0]) / 3, np.array([2.0, -2.0, 1.0]) / 3
    return np.outer(3 * np.sin(t), e1) + np.outer(3 * (1 - np.cos(t)), e2) + 1.0


def write_pth(tmp_path, P):
    pts = "\n".join(f'<path_point id="{i}"><pos x="{x:.17g}" y="{y:.17g}" z="{z:.17g}" /><tangent x="1" y="0" z="0" />'
                    f'<rotation x="0" y="1" z="0" /></path_point>' for i, (x, y, z) in enumerate(P))
    f = tmp_path / "aorta.pth"
    f.write_text(PTH.format(points=pts))
    return f


def test_pth_in_cm_with_ctgr_contours_and_a_constant(tmp_path):
    """A .pth is cm; its radius: .ctgr contours (equal-area radius of each 64-gon, at its
    path point, linear between: r sqrt(N sin(2 pi/N)/(2 pi)) of the circle's r) or a
    constant; rigidly moved, a planar path lands in z = 0."""
    P = pth_points()
    f = write_pth(tmp_path, P)
    N = 64
    ang = 2 * np.pi * np.arange(N) / N
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, 0.6, 0.8])

    def contour(i, r):
        c = P[i]
        pts = "\n".join(f'<point id="{k}" x="{x:.17g}" y="{y:.17g}" z="{z:.17g}" />' for k, (x, y, z) in
                        enumerate(c + r * (np.outer(np.cos(ang), e1) + np.outer(np.sin(ang), e2))))
        return (f'<contour id="{i}" type="Circle" method="Manual"><path_point id="{i}"><pos x="{c[0]:.17g}" '
                f'y="{c[1]:.17g}" z="{c[2]:.17g}" /></path_point><control_points><point id="0" x="0" y="0" z="0" />'
                f'</control_points><contour_points>{pts}</contour_points></contour>')
    g = tmp_path / "aorta.ctgr"
    g.write_text(CTGR.format(contours=contour(5, 1.0) + contour(30, 0.5)))
    p = V.read(f, ctgr=g)
    k = math.sqrt(N * math.sin(2 * math.pi / N) / (2 * math.pi))
    s = V._arclength(P)
    np.testing.assert_allclose(p.radius, np.interp(s, s[[5, 30]], [k, 0.5 * k]), rtol=1e-12)
    q = V.prepare(p, spacing=2e-3)
    assert np.all(q.points[:, 2] == 0) and q.radius.max() == pytest.approx(1e-2 * k)
    assert q.meta["length_m"] == pytest.approx(1e-2 * s[-1], rel=1e-3)
    c = V.read(f, radius=0.4)
    assert np.all(c.radius == 0.4) and c.unit == "cm"
    assert "no radius" in V.read(f).warnings[0]


def test_table_units_header_and_override(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("x_mm, y_mm, z_mm, r_mm\n0, 0, 0, 2\n10, 0, 0, 2\n20, 5, 1, 2\n")
    assert V.read(f).unit == "mm"
    assert V.read(f, unit="cm").unit == "cm"
    g = tmp_path / "t.txt"
    g.write_text("0 0 0\n1 0 0\n2 1 0\n")
    p = V.read(g)
    assert p.unit == "m" and p.radius is None
    g.write_text("0 0 0\n1 0\n")
    with pytest.raises(V.VesselImportError, match="different lengths"):
        V.read(g)
    with pytest.raises(V.VesselImportError, match="unit"):
        V.read(f, unit="inch")
    planar = V.read(MODELS / "vessels" / "tortuous.csv")                  # x_m, y_m, R_v_m
    assert planar.unit == "m" and not planar.points[:, 2].any() and np.all(planar.radius == 6e-4)


def test_prepare_is_a_rigid_move_to_the_entry_frame_and_resamples():
    """A 3D curve anywhere: after prepare the entry is at 0, the first segment on +x, the
    first turn towards +y, the pairwise distances of the resampled points unchanged
    (rigid), the steps equal and <= spacing, the length kept (to the chords')."""
    rng = np.random.default_rng(7)
    t = np.linspace(0, 4, 400)
    C = np.column_stack((30 * t, 10 * np.sin(t), 6 * np.cos(1.3 * t)))            # mm
    Qr = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    P = C @ Qr.T + (40, -12, 7)
    p = V.prepare(V.Path3D(P, None, "mm"), spacing=2e-3)
    X = p.points
    Q, _ = V.resample(1e-3 * P, None, 2e-3)
    d = lambda A: np.linalg.norm(A[:, None] - A[None], axis=2)
    np.testing.assert_allclose(d(X), d(Q), atol=1e-12)
    assert np.all(X[0] == 0) and X[1, 0] > 0 and np.all(X[1, 1:] == 0)
    steps = np.linalg.norm(np.diff(X, axis=0), axis=1)
    assert steps.max() <= 2e-3 and np.ptp(steps) < 1e-4 * 2e-3     # equal along the input polyline
    assert X[np.argmax(np.abs(X[:, 1]) > 1e-6), 1] > 0
    assert V._arclength(X)[-1] == pytest.approx(1e-3 * V._arclength(P)[-1], rel=1e-4)


def test_a_straight_entry_and_a_lead_in_become_one_segment():
    P = np.vstack((np.column_stack((np.linspace(0, 30, 31), np.zeros(31), np.zeros(31))),
                   [[30 + 10 * math.sin(a), 10 * (1 - math.cos(a)), 0] for a in np.linspace(0.1, 1.5, 15)]))
    p = V.prepare(V.Path3D(P, np.full(len(P), 2.0), "mm"), spacing=1e-3, lead_in=5e-3)
    assert p.points[1, 0] == pytest.approx(35e-3, abs=1e-3) and np.all(p.points[1, 1:] == 0)
    assert np.all(p.points[:, 2] == 0) and np.all(p.points[2:, 1] > 0)


def test_checks_name_what_is_wrong():
    # a loop whose tube overlaps itself (ring of radius 5 mm, R = 3 mm, two turns)
    a = np.linspace(0, 4 * np.pi, 300)
    loop = V.prepare(V.Path3D(np.column_stack((5 * np.sin(a), 5 * (1 - np.cos(a)), 0.5 * a)),
                              np.full(300, 3.0), "mm"), 5e-4)
    errors, warns = V.check(loop)
    assert any("self-intersection" in e for e in errors) and warns == []
    tight = V.prepare(V.Path3D(np.column_stack((5 * np.sin(a[:60]), 5 * (1 - np.cos(a[:60])), 0 * a[:60])),
                               np.full(60, 6.0), "mm"), 5e-4)
    assert any("curvature radius" in w and "below the vessel radius 6.0 mm" in w for w in V.check(tight)[1])
    thin = V.prepare(V.Path3D(np.array([[0, 0, 0], [10, 0, 0], [20, 3, 0]]), np.array([0.4, 0.3, 0.6]),
                              "mm"), 1e-3)
    errors, _ = V.check(thin, R_c=5e-4)
    assert any("below the catheter radius" in e for e in errors)
    ok, _ = V.check(thin, R_c=2e-4)
    assert ok == []


def test_junctions_are_warned_about():
    for mode in ("binary_zlib", "appended_raw"):
        p = V.prepare(V.read(DATA / f"{mode}.vtp"), 5e-4)
        _, warns = V.check(p, R_c=1e-3)
        assert sum("junction" in w for w in warns) == 1
        p.blank = None                                    # the other centerline's split alone
        assert any("junction" in w for w in V.check(p, R_c=1e-3)[1])


def test_command_imports_writes_csv_json_and_picture(tmp_path, capsys):
    f = tmp_path / "cl.dat"
    a, _ = fixture_lines()
    f.write_text("X Y Z MaximumInscribedSphereRadius\n" + "\n".join(f"{x} {y} {z} 2.0" for x, y, z in a) + "\n")
    out = tmp_path / "v" / "imported.csv"
    rc = cli.main(["vessel", "import", str(f), "--out", str(out), "--spacing", "0.0005", "--lead-in", "0.01"])
    assert rc == 0, capsys.readouterr().err
    P, tab = v3.load_csv(out)
    assert np.all(P[0] == 0) and 0.01 < P[1, 0] < 0.01 + 2.1e-3 and np.all(P[1, 1:] == 0)
    assert tab[0][1] == pytest.approx(2e-3)
    v3.polyline(P, 0.0, tab)
    assert (tmp_path / "v" / "imported.png").stat().st_size > 20000
    assert '"unit": "mm"' in (tmp_path / "v" / "imported.json").read_text()
    rc = cli.main(["vessel", "import", str(f), "--out", str(out), "--catheter-radius", "0.003", "--no-picture"])
    assert rc == cli.EXIT_USAGE and "below the catheter radius" in capsys.readouterr().err
    assert cli.main(["vessel", "import", str(tmp_path / "none.vtp"), "--out", str(out)]) == cli.EXIT_USAGE


SHIPPED = ["helix", "aortic_arch", "tortuous_3d"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_synthetic_vessels_are_valid_3d_vessels(name):
    """Entry at the origin along +x (the straight start one segment), the checks pass,
    the 3D vessel builds from the CSV."""
    P, tab = v3.load_csv(MODELS / "vessels" / f"{name}.csv")
    assert np.all(P[0] == 0) and P[1, 0] >= 0.02 and np.all(P[1, 1:] == 0)
    errors, warns = V.check(V.Path3D(P, np.array([r for _, r in tab]), "m"))
    assert errors == [] and warns == []
    v3.polyline(P, 0.0, tab)


def test_helix_curvature_and_arch_ostia():
    """The helix's curvature radius (a^2 + c^2)/a = 6.14 mm at its resampled points (to
    the chords' 1e-3); the arch's ostia on its wall (|p - c| = R_v(s)), in the order a
    transfemoral catheter meets them, and type I (the BCT < 7 mm below the arch's top)."""
    P, _ = v3.load_csv(MODELS / "vessels" / "helix.csv")
    rho = V.curvature_radius(P)[3:-1]
    a, c = 5.0, 15 / (2 * math.pi)
    np.testing.assert_allclose(rho, 1e-3 * (a * a + c * c) / a, rtol=1e-3)
    import json
    meta = json.loads((MODELS / "vessels" / "aortic_arch.json").read_text())
    P, tab = v3.load_csv(MODELS / "vessels" / "aortic_arch.csv")
    geo = v3.polyline(P, 0.0, tab)
    out = np.zeros(v3.L_SIZE)
    names = [o["name"] for o in meta["ostia"]]
    assert names == ["left_subclavian", "left_common_carotid", "brachiocephalic"]
    s = [o["s_m"] for o in meta["ostia"]]
    assert 0.1 < s[0] < s[1] < s[2] < V._arclength(P)[-1]
    for o in meta["ostia"]:
        v3.locate(geo, *o["point_m"], o["s_m"], 5e-3, out)
        assert out[v3.L_DIST] == pytest.approx(out[v3.L_RV], rel=2e-3)
        assert out[v3.L_S] == pytest.approx(o["s_m"], abs=1.5e-3)
    assert meta["bct_below_arch_top_mm"] < 7.0


@pytest.mark.parametrize("name", SHIPPED)
def test_regression_synthetic_csv_rewrites_the_same_bytes(name, tmp_path):
    """Regression check: harness.vessels.synthetic writes the committed CSV again."""
    V.synthetic(name, tmp_path, picture=False)
    assert (tmp_path / f"{name}.csv").read_text() == (MODELS / "vessels" / f"{name}.csv").read_text()
