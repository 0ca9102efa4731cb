"""Conservative remap between pore-network meshes (dempore_warp.remap) against oracles:
analytic polygon areas, a raster point count, conservation and tiling identities."""

import numpy as np
import pytest

from dempore_warp.network import build_network
from dempore_warp.remap import remap_masses, remap_matrix, remap_networks, triangle_overlaps

W_BOX = H_BOX = 4e-3  # m


def _pair(p, q):
    """Overlap area of two single triangles (3, 2) via the public function."""
    nodes = np.concatenate([p, q])
    A = triangle_overlaps(nodes, [[0, 1, 2]], nodes, [[3, 4, 5]])
    return A.toarray()[0, 0]


def _area(t):
    return 0.5 * abs((t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[1, 1] - t[0, 1]) * (t[2, 0] - t[0, 0]))


def _inside(t, x, y):
    """Point-in-triangle mask (either orientation) for grid points x, y."""

    def s(a, b):
        return (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])

    d0, d1, d2 = s(t[0], t[1]), s(t[1], t[2]), s(t[2], t[0])
    return ((d0 >= 0) & (d1 >= 0) & (d2 >= 0)) | ((d0 <= 0) & (d1 <= 0) & (d2 <= 0))


def test_analytic_pairs():
    t = np.array([[0.1, 0.2], [1.3, 0.4], [0.5, 1.1]])
    a = _area(t)
    # point reflection through the centroid: the intersection is a hexagon of 2/3 the area
    refl = 2.0 * t.mean(0) - t
    assert _pair(t, refl) == pytest.approx(2.0 / 3.0 * a, rel=1e-13)
    assert _pair(t, t) == pytest.approx(a, rel=1e-13)  # itself
    assert _pair(t, t[::-1]) == pytest.approx(a, rel=1e-13)  # clockwise input
    assert _pair(t[::-1], t + 5.0) == 0.0  # disjoint
    # a triangle nested inside another: the small one's area
    small = t.mean(0) + 0.3 * (t - t.mean(0))
    assert _pair(t, small) == pytest.approx(0.09 * a, rel=1e-12)
    # unit square halves: lower-left / upper-right triangles meet along the diagonal only
    assert _pair(np.array([[0, 0], [1, 0], [0, 1.0]]), np.array([[1, 0], [1, 1], [0, 1.0]])) == pytest.approx(
        0.0, abs=1e-15
    )


def test_random_pairs_vs_raster():
    """Random triangle and a rotated, scaled, shifted copy vs a 1000 x 1000 point count over
    the first one's bounding box (the intersection lies inside it)."""
    rng = np.random.default_rng(7)
    n = 1000
    for _ in range(5):
        p = rng.random((3, 2))
        while _area(p) < 0.05:
            p = rng.random((3, 2))
        phi, s = rng.uniform(0, 2 * np.pi), rng.uniform(0.6, 1.4)
        rot = s * np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        q = (p - p.mean(0)) @ rot.T + p.mean(0) + rng.uniform(-0.1, 0.1, 2)
        lo, hi = p.min(0), p.max(0)
        gx = lo[0] + (np.arange(n) + 0.5) / n * (hi[0] - lo[0])
        gy = lo[1] + (np.arange(n) + 0.5) / n * (hi[1] - lo[1])
        x, y = np.meshgrid(gx, gy)
        est = np.count_nonzero(_inside(p, x, y) & _inside(q, x, y)) * np.prod(hi - lo) / n**2
        assert est > 0.1 * _area(p)
        assert _pair(p, q) == pytest.approx(est, rel=1e-2)


def _discs(rng, n=60):
    """Jittered 8 x 8 lattice (0.5 mm pitch) in the 4 mm box, 60 discs of radius 0.15-0.3 mm."""
    gx, gy = np.meshgrid((np.arange(8) + 0.5) * 0.5e-3, (np.arange(8) + 0.5) * 0.5e-3)
    xy = np.stack([gx.ravel(), gy.ravel()], 1)[rng.permutation(64)[:n]]
    xy += rng.uniform(-0.1e-3, 0.1e-3, xy.shape)
    return xy, rng.uniform(0.15e-3, 0.3e-3, n)


def _tri_areas(net):
    P, t = net.node_coords, net.pore_triangle
    a, b, c = P[t[:, 0]], P[t[:, 1]], P[t[:, 2]]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


@pytest.fixture(scope="module")
def rebuild(paper_network_params):
    rng = np.random.default_rng(2024)
    xy, r = _discs(rng)
    old = build_network(xy[:, 0], xy[:, 1], r, W_BOX, H_BOX, 1e-3, paper_network_params())
    xy2 = np.clip(xy + rng.uniform(-0.05e-3, 0.05e-3, xy.shape), 1e-5, W_BOX - 1e-5)
    new = build_network(xy2[:, 0], xy2[:, 1], r, W_BOX, H_BOX, 1e-3, paper_network_params())
    return rng, old, new


def test_forced_rebuild_conserves(rebuild):
    rng, old, new = rebuild
    before = {tuple(sorted(t)) for t in old.pore_triangle.tolist()}
    after = {tuple(sorted(t)) for t in new.pore_triangle.tolist()}
    assert before != after  # the topology did change
    liq = rng.uniform(0.0, 1e-9, old.n_pores)  # kg per VP
    gas = rng.uniform(0.0, 1e-12, old.n_pores)
    (liq2, gas2), diag = remap_networks(old, new, liq, gas)
    assert liq2.shape == gas2.shape == (new.n_pores,) and liq2.dtype == np.float64
    assert abs(liq2.sum() - liq.sum()) <= 1e-12 * liq.sum()
    assert abs(gas2.sum() - gas.sum()) <= 1e-12 * gas.sum()
    assert np.all(liq2 >= 0) and np.all(gas2 >= 0)
    A = triangle_overlaps(old.node_coords, old.pore_triangle, new.node_coords, new.pore_triangle)
    np.testing.assert_allclose(np.asarray(A.sum(1)).ravel(), _tri_areas(old), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(A.sum(0)).ravel(), _tri_areas(new), rtol=1e-9)
    assert A.sum() == pytest.approx(W_BOX * H_BOX, rel=1e-12)
    assert diag["area_old"] == pytest.approx(W_BOX * H_BOX, rel=1e-12)
    assert diag["area_new"] == pytest.approx(W_BOX * H_BOX, rel=1e-12)
    assert diag["max_row_defect"] < 1e-9 and diag["max_col_defect"] < 1e-9
    np.testing.assert_allclose(np.asarray(remap_matrix(A).sum(1)).ravel(), 1.0, rtol=1e-14)


def test_identity(rebuild):
    _, old, _ = rebuild
    A = triangle_overlaps(old.node_coords, old.pore_triangle, old.node_coords, old.pore_triangle)
    Wm = remap_matrix(A).toarray()
    assert np.max(np.abs(Wm - np.eye(old.n_pores))) < 1e-12


def test_uniform_density_stays_uniform(rebuild):
    _, old, new = rebuild
    rho = 3.7  # kg/m^2
    (m2,), _ = remap_networks(old, new, rho * _tri_areas(old))
    np.testing.assert_allclose(m2 / _tri_areas(new), rho, rtol=1e-12)


def test_errors_and_a_large_mesh(rebuild, paper_network_params):
    _, old, new = rebuild
    A = triangle_overlaps(old.node_coords, old.pore_triangle, new.node_coords, new.pore_triangle)
    with pytest.raises(ValueError, match="remap_matrix"):
        remap_matrix(A[:, :0])
    with pytest.raises(ValueError, match="mass #0"):
        remap_masses(remap_matrix(A), np.ones(3))
    # ~900-triangle meshes (a jittered lattice in a 15 mm box, part of it empty): the areas still tile
    rng = np.random.default_rng(3)
    g = (np.arange(30) + 0.5) * 0.5e-3
    gx, gy = np.meshgrid(g, g)
    xy = np.stack([gx.ravel(), gy.ravel()], 1)[:440] + rng.uniform(-0.1e-3, 0.1e-3, (440, 2))
    r = np.full(440, 0.2e-3)
    a = build_network(xy[:, 0], xy[:, 1], r, 15e-3, 15e-3, 1e-3, paper_network_params())
    xy2 = xy + rng.uniform(-0.05e-3, 0.05e-3, xy.shape)
    b = build_network(xy2[:, 0], xy2[:, 1], r, 15e-3, 15e-3, 1e-3, paper_network_params())
    A = triangle_overlaps(a.node_coords, a.pore_triangle, b.node_coords, b.pore_triangle)
    assert a.n_pores > 800
    assert A.sum() == pytest.approx(15e-3 * 15e-3, rel=1e-12)
