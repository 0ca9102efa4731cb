"""Pore network: Delaunay bookkeeping (Euler counts, exact tiling), VP void area against closed
forms and an independent raster, channel apertures against the law by hand, conductances,
the OpenPNM export with a steady Darcy solve (flow conservation), determinism."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from dempore_warp.network import (
    build_network,
    hydraulic_conductance,
    network_from_packing,
    save_npz,
    to_openpnm,
    triangle_area,
    virtual_aperture,
    void_area,
    wall_nodes,
)
from dempore_warp.specimen import generate_specimen, measure_porosity

MU = 1.002e-3  # water, Pa s


@pytest.fixture(scope="module")
def small():
    return generate_specimen("mortar", seed=1, width=0.004, height=0.004, n_spheres=64)


@pytest.fixture(scope="module")
def dense():
    return generate_specimen("mortar", seed=1, porosity=0.05)


@pytest.fixture(scope="module")
def loose():
    return generate_specimen("mortar", seed=1, porosity=0.20)


def _nodes(net, packing):
    """Node coordinates and radii (spheres, then wall nodes) rebuilt as the module defines them."""
    wxy, _ = wall_nodes(packing.width, packing.height, 2.0 * packing.r.mean())
    P = np.concatenate([np.stack([packing.x, packing.y], 1), wxy])
    return P, np.concatenate([packing.r, np.zeros(len(wxy))]), len(wxy)


# ----------------------------------------------------------------------------- 1. bookkeeping
@pytest.mark.parametrize("name", ["small", "dense"])
def test_delaunay_bookkeeping(name, request, paper_network_params):
    pk = request.getfixturevalue(name)
    net = network_from_packing(pk, paper_network_params())
    P, _, n_wall = _nodes(net, pk)
    V, B = pk.n + n_wall, n_wall  # all wall nodes lie on the hull
    n_tri, n_thr, n_face = net.n_pores, net.n_throats, len(net.boundary_pore)
    assert net.info["n_degenerate_dropped"] == 0 and net.info["n_closed_edges"] == 0
    assert n_tri == 2 * V - B - 2  # Euler, triangulated convex polygon
    assert n_thr == 3 * V - 2 * B - 3 and n_face == B
    assert 3 * n_tri == 2 * n_thr + n_face
    total = triangle_area(P, net.pore_triangle).sum()
    assert abs(total - pk.width * pk.height) <= 1e-12 * pk.width * pk.height

    # every edge: 2 triangles <-> a channel between exactly those, 1 <-> a boundary face
    edges = {}
    for t, tri in enumerate(net.pore_triangle):
        for k in range(3):
            edges.setdefault(tuple(sorted((tri[k], tri[(k + 1) % 3]))), []).append(t)
    assert set(len(v) for v in edges.values()) <= {1, 2}
    chans = {tuple(e): tuple(c) for e, c in zip(net.throat_spheres, net.throat_conns)}
    assert chans == {e: tuple(v) for e, v in edges.items() if len(v) == 2}
    faces = sorted(v[0] for v in edges.values() if len(v) == 1)
    assert faces == sorted(net.boundary_pore.tolist())
    assert np.all(net.throat_conns[:, 0] < net.throat_conns[:, 1])

    # faces per side: the wall-node intervals of that edge
    nx = int(round(pk.width / (2 * pk.r.mean())))
    assert np.bincount(net.boundary_side, minlength=4).tolist() == [nx, nx, nx, nx]
    c = net.pore_coords
    assert np.allclose(c, P[net.pore_triangle].mean(1))
    assert np.allclose(net.throat_length, np.linalg.norm(c[net.throat_conns[:, 0]] - c[net.throat_conns[:, 1]], axis=1))


# ----------------------------------------------------------------------------- 2. VP area
def _lens(d, r):
    return 2 * r * r * math.acos(d / (2 * r)) - 0.5 * d * math.sqrt(4 * r * r - d * d)


@pytest.mark.parametrize("r", [0.3, 0.55])  # apart / pairwise overlapping, no triple
def test_void_area_equilateral(r):
    P = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2]])
    void, lost = void_area(P, np.full(3, r), np.array([[0, 1, 2]]), np.full((1, 3), -1))
    exact = math.sqrt(3) / 4 - math.pi * r * r / 2 + (1.5 * _lens(1.0, r) if r > 0.5 else 0.0)
    assert void[0] == pytest.approx(exact, rel=1e-12) and lost == 0.0


def test_void_area_clipped_disc_goes_to_neighbour():
    # unit square, diagonal (1,0)-(0,1); disc at (0,0) reaches across the diagonal
    P = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    R = np.array([0.85, 0.0, 0.0, 0.0])
    tris = np.array([[0, 1, 2], [1, 3, 2]])
    nbr = np.array([[1, -1, -1], [-1, 0, -1]])
    void, lost = void_area(P, R, tris, nbr)
    d, r = 1 / math.sqrt(2), 0.85
    seg = r * r * math.acos(d / r) - d * math.sqrt(r * r - d * d)
    assert void[0] == pytest.approx(0.5 - (math.pi * r * r / 4 - seg), rel=1e-12)
    assert void[1] == pytest.approx(0.5 - seg, rel=1e-12)
    assert void.sum() == pytest.approx(1 - math.pi * r * r / 4, rel=1e-12) and lost == 0.0


def _raster_void_per_triangle(pk, P, tris, cells=1000):
    """Void cells (cell centres outside every disc) of each triangle, m^2: independent of N2."""
    g = (np.arange(cells) + 0.5) / cells
    X, Y = np.meshgrid(g * pk.width, g * pk.height)
    void = np.ones(X.shape, dtype=bool)
    for x, y, r in zip(pk.x, pk.y, pk.r):
        void &= (X - x) ** 2 + (Y - y) ** 2 > r * r
    cell, out = pk.width * pk.height / cells**2, np.zeros(len(tris))
    for t, (a, b, c) in enumerate(P[tris]):
        lo, hi = np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)
        ix = slice(int(lo[0] / pk.width * cells), int(math.ceil(hi[0] / pk.width * cells)) + 1)
        iy = slice(int(lo[1] / pk.height * cells), int(math.ceil(hi[1] / pk.height * cells)) + 1)
        x, y, v = X[iy, ix], Y[iy, ix], void[iy, ix]
        s = [(q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0]) for p, q in ((a, b), (b, c), (c, a))]
        inside = ((s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)) | ((s[0] <= 0) & (s[1] <= 0) & (s[2] <= 0))
        out[t] = np.count_nonzero(inside & v) * cell
    return out


@pytest.mark.parametrize("name", ["dense", "loose"])
def test_void_area_vs_raster(name, request, paper_network_params):
    pk = request.getfixturevalue(name)
    net = network_from_packing(pk, paper_network_params())
    box = pk.width * pk.height
    raw = net.info["void_area_total"]
    assert raw == pytest.approx(measure_porosity(pk) * box, rel=0.02)
    P, R, _ = _nodes(net, pk)
    ras = _raster_void_per_triangle(pk, P, net.pore_triangle)
    assert ras.sum() == pytest.approx(raw, rel=0.02)
    tri_area = triangle_area(P, net.pore_triangle)
    raw_each = np.minimum(net.pore_area, tri_area)  # undo the floor where it applied
    ok = net.pore_area > net.info["pore_area_floor"]
    assert np.abs(raw_each - ras)[ok].mean() < 5e-3 * tri_area.mean()
    # floor: pore_area >= v_min_fraction * mean(raw area), counted
    assert net.pore_area.min() >= net.info["pore_area_floor"] * (1 - 1e-12)
    assert net.info["n_pores_floored"] == int((~ok).sum())
    assert np.allclose(net.pore_volume, net.depth * net.pore_area, rtol=1e-15)


# ----------------------------------------------------------------------------- 3. apertures
W4 = 4e-3
# A, B overlap by 40 um (contact); C, D are apart; D touches the bottom wall
X4 = np.array([1.5, 2.5, 2.0, 2.0]) * 1e-3
Y4 = np.array([2.0, 2.0, 3.2, 0.4]) * 1e-3
R4 = np.array([0.52, 0.52, 0.4, 0.4]) * 1e-3


def _throat(net, i, j):
    m = np.flatnonzero((net.throat_spheres[:, 0] == i) & (net.throat_spheres[:, 1] == j))
    assert len(m) == 1, f"edge ({i}, {j}) is not a channel"
    return m[0]


def test_apertures_hand_made(paper_network_params):
    p = paper_network_params()
    net = build_network(X4, Y4, R4, W4, W4, 1e-3, p)
    ab, ac = _throat(net, 0, 1), _throat(net, 0, 2)
    assert net.throat_virtual[ab] and not net.throat_virtual[ac]
    assert net.throat_gap[ab] == pytest.approx(-40e-6, rel=1e-9)
    g_ac = math.hypot(0.5e-3, 1.2e-3) - 0.92e-3
    assert net.throat_gap[ac] == pytest.approx(g_ac, rel=1e-12)
    assert net.throat_aperture[ac] == pytest.approx(0.012 * g_ac, rel=1e-12)
    assert net.throat_aperture[ab] == pytest.approx(3.25e-6, rel=1e-12)  # rest: no force
    # given contact force: the exp law; huge force -> h_inf
    F = 20.0
    s = F / (math.pi * 0.52e-3**2)
    for cf in ({(1, 0): F}, lambda i, j: np.full(i.shape, F)):
        n2 = build_network(X4, Y4, R4, W4, W4, 1e-3, p, contact_force=cf)
        assert n2.throat_sigma_e[ab] == pytest.approx(s, rel=1e-12)
        assert n2.throat_aperture[ab] == pytest.approx(4.5e-8 + (3.25e-6 - 4.5e-8) * math.exp(-s / 1e6), rel=1e-12)
    n3 = build_network(X4, Y4, R4, W4, W4, 1e-3, p, contact_force={(0, 1): 1e9})
    assert n3.throat_aperture[ab] == pytest.approx(4.5e-8, rel=1e-12)
    n4 = build_network(X4, Y4, R4, W4, W4, 1e-3, p, contact_force={(0, 1): -5.0})
    assert n4.throat_aperture[ab] == pytest.approx(3.25e-6, rel=1e-12)  # tension: sigma 0
    # geometric: F = K_n * overlap, K_n = 2 E Ra Rb / (Ra + Rb)
    ng = build_network(X4, Y4, R4, W4, W4, 1e-3, paper_network_params(sigma_mode="geometric"))
    Fg = 16.8e9 * 0.52e-3 * 40e-6
    assert ng.throat_sigma_e[ab] == pytest.approx(Fg / (math.pi * 0.52e-3**2), rel=1e-9)
    assert ng.throat_aperture[ab] == pytest.approx(virtual_aperture(ng.throat_sigma_e[ab], p))
    # ch multiplies gamma and beta
    n5 = build_network(X4, Y4, R4, W4, W4, 1e-3, paper_network_params(ch=3.0), contact_force={(0, 1): F})
    assert n5.throat_aperture[ac] == pytest.approx(3 * 0.012 * g_ac, rel=1e-12)
    assert n5.throat_aperture[ab] == pytest.approx(4.5e-8 + (3.25e-6 - 4.5e-8) * math.exp(-3 * s / 1e6), rel=1e-12)


def test_wall_channels_and_faces(paper_network_params):
    net = build_network(X4, Y4, R4, W4, W4, 1e-3, paper_network_params())
    P = np.concatenate([np.stack([X4, Y4], 1), wall_nodes(W4, W4, 2 * R4.mean())[0]])
    R = np.concatenate([R4, np.zeros(len(P) - 4)])
    dist = lambda q, s: [q[1], W4 - q[1], q[0], W4 - q[0]][s]  # noqa: E731
    for t, s, h, L in zip(net.boundary_pore, net.boundary_side, net.boundary_aperture, net.boundary_length):
        tri = net.pore_triangle[t]
        on = [v for v in tri if v >= 4 and abs(dist(P[v], s)) < 1e-15]
        third = [v for v in tri if v not in on]
        assert len(on) == 2 and len(third) == 1
        g = dist(P[third[0]], s) - R[third[0]]
        assert h == pytest.approx(3.25e-6 if g <= 1e-14 else 0.012 * g, rel=1e-12)
        assert L == pytest.approx(np.linalg.norm(net.pore_coords[t] - P[on].mean(0)), rel=1e-12)
    # D touches the bottom: its wall edges are virtual at zero stress; no wall-wall channel on
    # the boundary, and a disc-wall edge uses the distance to the wall line
    wall_d = (net.throat_spheres[:, 0] == 3) & (P[net.throat_spheres[:, 1], 1] == 0.0)
    assert wall_d.any() and np.all(net.throat_virtual[wall_d])
    assert np.allclose(net.throat_aperture[wall_d], 3.25e-6, rtol=1e-12)
    top_c = (net.throat_spheres[:, 0] == 2) & (P[net.throat_spheres[:, 1], 1] == W4)
    assert top_c.any() and np.allclose(net.throat_aperture[top_c], 0.012 * 0.4e-3, rtol=1e-12)


def test_ch_scaling_on_packing(dense, paper_network_params):
    base, wide = (
        network_from_packing(dense, params=paper_network_params(ch=c, sigma_mode="geometric")) for c in (1.0, 2.0)
    )
    act, vir = ~base.throat_virtual, base.throat_virtual
    assert act.any() and vir.any()
    assert np.array_equal(base.throat_virtual, wide.throat_virtual)
    assert np.allclose(wide.throat_aperture[act], 2 * base.throat_aperture[act], rtol=1e-13)
    stressed = vir & (base.throat_sigma_e > 0) & (base.throat_aperture > 1.01 * 4.5e-8)
    assert stressed.any()
    assert np.all(wide.throat_aperture[stressed] < base.throat_aperture[stressed])
    free = vir & (base.throat_sigma_e == 0)
    assert np.allclose(wide.throat_aperture[free], 3.25e-6, rtol=1e-13)
    assert np.all(wide.throat_aperture[vir] >= 4.5e-8) and np.all(base.throat_aperture <= 1e-4)


def test_params_validated(paper_network_params):
    for key, value in (
        ("gamma", 0.0),
        ("sigma_mode", "elastic"),
        ("h_inf", 1e-5),
        ("contact_gap", -1.0),
        ("wall_sigma_e", -1.0),
    ):
        with pytest.raises(ValueError, match=key):
            paper_network_params(**{key: value})
    with pytest.raises(ValueError, match="sigma_mode 'rest' only"):
        build_network(
            X4, Y4, R4, W4, W4, 1e-3, paper_network_params(sigma_mode="geometric"), contact_force={(0, 1): 1.0}
        )
    with pytest.raises(ValueError, match="inside the box"):
        build_network([0.0], [1e-3], [1e-4], 2e-3, 2e-3, 1e-3, paper_network_params())


# ----------------------------------------------------------------------------- 4. conductance
def test_conductance(small, paper_network_params):
    net = network_from_packing(small, paper_network_params())
    g, gb = hydraulic_conductance(net, MU)
    assert np.allclose(g, net.depth * net.throat_aperture**3 / (12 * MU * net.throat_length), rtol=1e-14)
    assert np.allclose(gb, net.depth * net.boundary_aperture**3 / (12 * MU * net.boundary_length), rtol=1e-14)
    g2, _ = hydraulic_conductance(net, MU, depth=2 * net.depth)
    assert np.allclose(g2, 2 * g, rtol=1e-14)


# ----------------------------------------------------------------------------- 5. OpenPNM
def darcy(d):
    """Steady incompressible solve on an OpenPNM dict, p = 1 at the inlet, 0 at the outlet:
    (pressure, inflow, outflow) with flows in m^3/s per Pa of drop."""
    c, g, N = d["throat.conns"], d["throat.hydraulic_conductance"], len(d["pore.coords"])
    i, j = c[:, 0], c[:, 1]
    A = sp.coo_matrix((np.r_[g, g, -g, -g], (np.r_[i, j, i, j], np.r_[i, j, j, i])), shape=(N, N)).tocsr()
    fixed = d["pore.inlet"] | d["pore.outlet"]
    p = d["pore.inlet"].astype(float)
    p[~fixed] = spl.spsolve(A[~fixed][:, ~fixed].tocsc(), -A[~fixed][:, fixed] @ p[fixed])
    q = A @ p
    return p, q[d["pore.inlet"]].sum(), -q[d["pore.outlet"]].sum()


def test_openpnm_export_and_darcy(dense, tmp_path, paper_network_params):
    net = network_from_packing(dense, paper_network_params())
    d = to_openpnm(net, MU)
    npo, nt = net.n_pores, len(d["throat.conns"])
    assert d["pore.coords"].shape == (npo + 2, 3) and np.all(d["pore.coords"][:, 2] == 0)
    for k in ("pore.volume", "pore.area", "pore.inlet", "pore.outlet"):
        assert d[k].shape == (npo + 2,)
    for k in ("throat.aperture", "throat.length", "throat.hydraulic_conductance", "throat.virtual"):
        assert d[k].shape == (nt,)
    assert d["throat.conns"].dtype.kind == "i" and d["pore.inlet"].dtype == bool
    assert np.flatnonzero(d["pore.inlet"]).tolist() == [npo]
    assert np.flatnonzero(d["pore.outlet"]).tolist() == [npo + 1]
    assert np.all(d["pore.volume"][npo:] == 0) and np.all(d["throat.hydraulic_conductance"] > 0)
    c = d["throat.conns"]
    for res, side in ((npo, 0), (npo + 1, 1)):
        nb = np.sort(c[(c == res).any(1)].min(1))
        assert np.array_equal(nb, np.sort(net.boundary_pore[net.boundary_side == side]))
        yw = 0.0 if side == 0 else dense.height
        P, _, _ = _nodes(net, dense)
        assert all(np.sum(np.abs(P[net.pore_triangle[t], 1] - yw) < 1e-15) == 2 for t in nb)
    assert nt == net.n_throats + np.sum(net.boundary_side <= 1)

    p, qin, qout = darcy(d)
    assert qin > 0 and abs(qin - qout) <= 1e-10 * qin
    assert p.min() >= -1e-12 and p.max() <= 1 + 1e-12  # maximum principle
    kappa = MU * qin * dense.height / (dense.width * net.depth)
    assert 1e-17 < kappa < 1e-13  # slit bundle, rest

    path = tmp_path / "net.npz"
    save_npz(net, path, MU)
    with np.load(path) as z:
        assert set(z.files) == set(d) and all(np.array_equal(z[k], d[k]) for k in d)
    side = to_openpnm(net, MU, inlet_side=2, outlet_side=3)
    assert len(side["throat.conns"]) == net.n_throats + np.sum(net.boundary_side >= 2)
    with pytest.raises(ValueError):
        to_openpnm(net, MU, inlet_side=1, outlet_side=1)


# ----------------------------------------------------------------------------- 6. determinism
def test_deterministic(small, paper_network_params):
    a, b = network_from_packing(small, paper_network_params()), network_from_packing(small, paper_network_params())
    for k, v in vars(a).items():
        if isinstance(v, np.ndarray):
            assert v.dtype == getattr(b, k).dtype and np.array_equal(v, getattr(b, k)), k
    assert a.info == b.info


def _jittered_grid(seed):
    """36 touching discs (r = 0.26 mm) on a jittered 0.5 mm grid in a 3 mm box."""
    rng = np.random.default_rng(seed)
    g = (np.arange(6) + 0.5) * 0.5e-3
    gx, gy = np.meshgrid(g, g)
    return (gx.ravel() + rng.uniform(-5e-5, 5e-5, 36), gy.ravel() + rng.uniform(-5e-5, 5e-5, 36), np.full(36, 0.26e-3))


def test_sealed_aggregate_has_no_channel_between_its_discs(paper_network_params):
    from dempore_warp.network import build_network

    x, y, r = _jittered_grid(11)
    group = np.full(36, -1)
    group[[14, 15, 20, 21]] = 0  # a 2 x 2 cluster in the middle
    open_ = build_network(x, y, r, 3e-3, 3e-3, 5e-4, paper_network_params())
    sealed = build_network(x, y, r, 3e-3, 3e-3, 5e-4, paper_network_params(), sealed_groups=group)
    ga = np.concatenate([group, np.full(len(open_.node_coords) - 36, -1)])
    inside = (ga[open_.throat_spheres[:, 0]] == 0) & (ga[open_.throat_spheres[:, 1]] == 0)
    assert inside.sum() >= 4  # the cluster's own edges: an independent count on the open network
    assert sealed.n_throats == open_.n_throats - inside.sum() == open_.n_throats - sealed.info["n_sealed_edges"]
    gs = ga[sealed.throat_spheres]
    assert not np.any((gs[:, 0] == 0) & (gs[:, 1] == 0))
    np.testing.assert_array_equal(sealed.pore_volume, open_.pore_volume)


def test_itz_channels_take_the_itz_h0_and_contact_gap(paper_network_params):
    from dempore_warp.network import build_network

    x, y, r = _jittered_grid(12)
    itz = np.zeros(36, dtype=bool)
    itz[[14, 15, 20, 21]] = True
    p = paper_network_params(h0=1e-6, itz_h0=2e-6, itz_contact_gap=1e-3)  # every ITZ edge a contact
    net = build_network(x, y, r, 3e-3, 3e-3, 5e-4, p, itz_discs=itz)
    nodes = np.concatenate([itz, np.zeros(len(net.node_coords) - 36, dtype=bool)])
    edge_itz = nodes[net.throat_spheres].any(1)
    assert edge_itz.sum() >= 8
    assert net.throat_virtual[edge_itz].all()  # the ITZ's contact gap makes them all virtual
    np.testing.assert_allclose(net.throat_aperture[edge_itz], 2e-6)  # sigma_e = 0 at rest: h = itz_h0
    rest = net.throat_virtual & ~edge_itz & (net.throat_spheres < 36).all(1)
    np.testing.assert_allclose(net.throat_aperture[rest], 1e-6)
