"""catheter.start = 2 (spatial.Rod.thread): the catheter threaded along the vessel's
centerline from its entry and relaxed to static equilibrium at initialization."""
import math
from pathlib import Path

import numpy as np
import pytest

from catheter_physics import ModelError
from catheter_physics import spatial
from catheter_physics.spatial import vessel
from spatial_util import assemble, base

ROOT = Path(__file__).resolve().parents[1]
K_V = 1e6


def at_rest(rod):
    """The largest residual of the rod's state as a static equilibrium (damping 0, base held),
    per joint stiffness."""
    r, _, _ = assemble(base(rod.hdr[2]), rod.q, rod.K, rod.K * rod.theta0, rod.p.link_length,
                       wall=(rod.geo, rod.hdr[1], rod.p.R_c, K_V, rod.s.copy(), 4 * rod.p.link_length))
    return np.max(np.abs(r) / rod.K)


def test_threaded_in_a_straight_vessel_is_the_straight_start():
    geo = vessel.bend(5e-3, 0.0, R_v=5.1e-4)
    a = spatial.Rod(spatial.Params(n_links=20, start=2), geo, spatial.Inputs(K_v=K_V))
    b = spatial.Rod(spatial.Params(n_links=20), geo, spatial.Inputs(K_v=K_V))
    assert np.array_equal(a.q, b.q) and a.hdr[0] == 0.0
    assert np.array_equal(spatial.outputs(a)["points"], spatial.outputs(b)["points"])


def test_threaded_through_an_in_plane_bend_is_a_planar_equilibrium_inside_the_lumen():
    """A 60 deg bend with a 1 mm fillet, the Table 1 chain (30 links): where the straight
    start would leave the vessel."""
    geo = vessel.bend(1e-3, math.radians(60), 1e-3, 0.0, R_v=5.1e-4)
    p = spatial.Params(n_links=30)
    with pytest.raises(ModelError, match="leaves the vessel"):
        spatial.Rod(p, geo)
    rod = spatial.Rod(p.replace(start=2), geo, spatial.Inputs(K_v=K_V))
    out = spatial.outputs(rod)
    assert out["time"] == 0.0 and out["proximal.x"] == 0.0
    assert np.all(out["points"][:, 2] == 0) and np.all(rod.q[:, 1:3] == 0)
    assert out["tip.angle"] > math.radians(45)                      # through the bend
    assert out["contact.max_penetration"] < 0.2 * p.R_c
    assert at_rest(rod) <= 1e-12
    # and stepping on from it: held still, it stays
    before = rod.q.copy()
    rod.set_inputs(spatial.Inputs(K_v=K_V, v_proximal=0.0))
    rod.step(1e-3)
    assert np.max(np.abs(rod.q - before)) <= 1e-12


def test_threaded_into_the_helix_vessel():
    """models/vessels/helix.csv (a 3D polyline with its radius), filleted at 2 mm: 100
    links of 0.5 mm threaded and relaxed, then pushed on at 1 mm/s."""
    P, table = vessel.load_csv(ROOT / "models/vessels/helix.csv")
    geo = vessel.polyline(P, 2e-3, table)
    p = spatial.Params(n_links=100, link_length=5e-4, EI=1e-6, R_c=5e-4, start=2)
    rod = spatial.Rod(p, geo, spatial.Inputs(K_v=K_V))
    out = spatial.outputs(rod)
    assert abs(out["tip.z"]) > 5e-3                                 # out of the plane
    assert out["contact.max_penetration"] < 0.1 * p.R_c and at_rest(rod) <= 1e-12
    rod.set_inputs(spatial.Inputs(K_v=K_V, v_proximal=1e-3))
    for _ in range(20):
        rod.step(1e-3)
    assert spatial.outputs(rod)["contact.max_penetration"] < 0.1 * p.R_c


def test_threading_needs_a_vessel_through_the_origin():
    with pytest.raises(ModelError, match="needs a vessel"):
        spatial.Rod(spatial.Params(start=2))
    off = vessel.polyline([(0.0, 1e-3, 0.0), (5e-3, 1e-3, 0.0)], R_v=2e-3)
    with pytest.raises(ModelError, match="misses the base"):
        spatial.Rod(spatial.Params(start=2), off)
    with pytest.raises(ModelError, match="catheter.start"):
        spatial.Rod(spatial.Params(start=3))
