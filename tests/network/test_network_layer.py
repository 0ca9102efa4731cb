"""The layer hydraulic geometry of the pore network (docs/model.md, rule N8) against closed forms:
the hydraulic gap of two discs and of a disc and a wall, which contacts are virtual, the
permeability of a regular triangular lattice (an affine pressure field solves it exactly:
kappa = h^3 / (12 a)), and percolation of the open channels of the shipped mortar packing."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from dempore_warp.network import BOTTOM, TOP, build_network, hydraulic_conductance
from dempore_warp.specimen import load_csv

ROOT = Path(__file__).resolve().parents[2]
MU = 1e-3


def layer(paper_network_params, **kw):
    return paper_network_params(
        **{"hydraulic_geometry": "layer", "h0": 3.25e-6, "hydraulic_offset": 80e-6, "virtual_overlap": 60e-6, **kw}
    )


def darcy_kappa(net):
    """kappa (m^2) of a network between a bottom (p = 1) and a top (p = 0) reservoir, sides sealed,
    by a direct sparse solve of the conductance Laplacian (independent of the flow code)."""
    n, c = net.n_pores, net.throat_conns
    G, Gf = hydraulic_conductance(net, MU)
    side = net.boundary_side
    open_ = (side == BOTTOM) | (side == TOP)
    fp, Gf, pf = net.boundary_pore[open_], Gf[open_], (side[open_] == BOTTOM).astype(float)
    rows = np.r_[c[:, 0], c[:, 1], c[:, 0], c[:, 1], fp]
    cols = np.r_[c[:, 0], c[:, 1], c[:, 1], c[:, 0], fp]
    A = sp.csc_matrix((np.r_[G, G, -G, -G, Gf], (rows, cols)), shape=(n, n))
    p = spsolve(A, np.bincount(fp, weights=Gf * pf, minlength=n))
    top = side[open_] == TOP
    Q = float((Gf[top] * p[fp[top]]).sum())
    return MU * Q * net.height / (net.width * net.depth)


def pair_throat(net, i, j):
    k = np.flatnonzero((net.throat_spheres[:, 0] == min(i, j)) & (net.throat_spheres[:, 1] == max(i, j)))
    assert len(k) == 1
    return int(k[0])


@pytest.mark.parametrize("gap", [30e-6, -20e-6, -70e-6])
def test_two_discs_hydraulic_gap(gap, paper_network_params):
    """Two discs 2r + gap apart: open (hydraulic gap gap + offset, aperture gamma ch (gap + offset)),
    overlapping less than virtual_overlap (still open), or a virtual channel at h0 (no stress)."""
    r = 2.5e-4
    x = np.array([4e-3, 4e-3 + 2 * r + gap, 4e-3 + r + gap / 2])
    y = np.array([5e-3, 5e-3, 5e-3 + 1.2e-3])
    p = layer(paper_network_params, ch=2.0)
    net = build_network(x, y, np.array([r, r, r]), 10e-3, 10e-3, 2 * r, p)
    k = pair_throat(net, 0, 1)
    assert net.throat_gap[k] == pytest.approx(gap, abs=1e-12)
    assert net.throat_hydraulic_gap[k] == pytest.approx(gap + 80e-6, abs=1e-12)
    if -gap >= 60e-6:
        assert net.throat_virtual[k] and net.throat_aperture[k] == pytest.approx(3.25e-6, rel=1e-12)
    else:
        assert not net.throat_virtual[k]
        assert net.throat_aperture[k] == pytest.approx(0.012 * 2.0 * (gap + 80e-6), rel=1e-12)
    # the mid-plane reading of the same discs: virtual as soon as they touch, gamma ch gap when open
    mid = build_network(x, y, np.array([r, r, r]), 10e-3, 10e-3, 2 * r, paper_network_params(ch=2.0))
    km = pair_throat(mid, 0, 1)
    assert bool(mid.throat_virtual[km]) == (gap <= 0)
    if gap > 0:
        assert mid.throat_aperture[km] == pytest.approx(0.012 * 2.0 * gap, rel=1e-12)


def test_disc_and_wall_take_half_the_offset(paper_network_params):
    """A disc at a gap w from the bottom wall: its boundary faces' hydraulic gap is w + offset / 2."""
    r, w = 2.5e-4, 10e-6
    x, y = np.array([5e-3, 2e-3, 8e-3]), np.array([r + w, 6e-3, 6e-3])
    net = build_network(x, y, np.full(3, r), 10e-3, 10e-3, 2 * r, layer(paper_network_params, ch=1.0))
    faces = (net.boundary_node == 0) & (net.boundary_side == BOTTOM)
    assert faces.any()
    assert np.allclose(net.boundary_aperture[faces], 0.012 * (w + 40e-6), rtol=1e-12)
    assert not net.boundary_virtual[faces].any()


def triangular_lattice(n, a):
    """Discs on a triangular lattice of spacing a, columns along y, in a box that fits it."""
    cols = int(round(n * 2 / np.sqrt(3)))
    j, i = np.divmod(np.arange(cols * n), n)
    x = (j + 0.5) * a * np.sqrt(3) / 2
    y = (i + 0.5 + 0.5 * (j % 2)) * a
    return x, y, cols * a * np.sqrt(3) / 2, (n + 1) * a


@pytest.mark.parametrize("geometry", ["layer", "midplane"])
def test_triangular_lattice_permeability(geometry, paper_network_params):
    """A triangular lattice of equal discs (spacing a, gap g): every VP an equilateral triangle,
    every channel of length a / sqrt(3) and aperture h, so an affine pressure field satisfies mass
    balance at every VP and kappa = h^3 / (12 a) (walls perturb it by O(a / L))."""
    a, r, offset = 5e-4, 2.0e-4, 40e-6
    x, y, W, H = triangular_lattice(20, a)
    p = paper_network_params(ch=2.0, hydraulic_geometry=geometry, hydraulic_offset=offset)
    net = build_network(x, y, np.full(len(x), r), W, H, 2 * r, p)
    h = 0.012 * 2.0 * (a - 2 * r + (offset if geometry == "layer" else 0.0))
    assert darcy_kappa(net) == pytest.approx(h**3 / (12 * a), rel=0.01)


def percolates(net):
    """True if the open (not virtual) channels join a bottom face to a top face (scipy components)."""
    c = net.throat_conns[~net.throat_virtual]
    g = sp.coo_matrix((np.ones(len(c)), (c[:, 0], c[:, 1])), shape=(net.n_pores, net.n_pores))
    _, label = connected_components(g, directed=False)
    open_face = ~net.boundary_virtual
    bottom = set(label[net.boundary_pore[open_face & (net.boundary_side == BOTTOM)]])
    top = set(label[net.boundary_pore[open_face & (net.boundary_side == TOP)]])
    return bool(bottom & top)


def test_open_gaps_percolate_in_the_layer_reading(paper_network_params):
    """The shipped 5 % mortar packing: its mid-plane gaps do not form a path from bottom to top, so
    kappa hardly grows with ch; in the layer reading they do, and kappa grows by more than 100x over
    ch = 1 ... 20 (at most ch^3 = 8000x, the growth of a network of open channels alone)."""
    pk = load_csv(ROOT / "configs" / "specimens" / "mortar_seed1.csv")
    depth = float(np.mean(pk.r))

    def net(p):
        return build_network(pk.x, pk.y, pk.r, pk.width, pk.height, depth, p)

    assert not percolates(net(paper_network_params(h0=1.4256e-6)))
    lay = net(layer(paper_network_params, ch=1.0, virtual_overlap=68e-6))
    assert percolates(lay)
    k1, k20 = darcy_kappa(lay), darcy_kappa(net(layer(paper_network_params, ch=20.0, virtual_overlap=68e-6)))
    assert 100.0 < k20 / k1 < 8000.0
    m1, m20 = (
        darcy_kappa(net(paper_network_params(h0=1.4256e-6))),
        darcy_kappa(net(paper_network_params(h0=1.4256e-6, ch=20.0))),
    )
    assert m20 / m1 < 3.0


def test_layer_params_refuse_a_closed_open_channel(paper_network_params):
    """virtual_overlap above hydraulic_offset would leave overlapping discs neither virtual nor open."""
    with pytest.raises(ValueError, match="virtual_overlap"):
        paper_network_params(hydraulic_geometry="layer", hydraulic_offset=50e-6, virtual_overlap=60e-6)
