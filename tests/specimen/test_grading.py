"""Graded concrete specimen (grading.py): aggregate fraction and sieve curve against the Fuller
curve in closed form, clumps apart, ITZ discs in their band, mortar porosity, determinism, errors.
Every measure is recomputed here from the discs (numpy / scipy), not read from the generator."""

import numpy as np
import pytest
from scipy.ndimage import binary_dilation, binary_erosion, binary_fill_holes
from scipy.spatial import cKDTree

from dempore_warp.config import ConfigError, GradingConfig
from dempore_warp.specimen import (
    PHASE_AGGREGATE,
    PHASE_ITZ,
    PHASE_MORTAR,
    check_geometry,
    fingerprint,
    generate_specimen,
)

SIDE, DMAX = 0.03, 8e-3
GRADING = GradingConfig(d_max=DMAX)
W_ITZ = 3 * 0.25e-3
N = 1200  # raster of the checks: 25 um cells
OPEN = 0.5e-3  # the mortar region is swept by a disc of this radius (a mean mortar diameter)


@pytest.fixture(scope="module")
def conc():
    return generate_specimen("concrete", seed=1, width=SIDE, height=SIDE, grading=GRADING)


def raster(x, y, r, side, n):
    """Cell-centre raster (n x n) of the union of discs, one disc at a time."""
    g = (np.arange(n) + 0.5) * side / n
    cov = np.zeros((n, n), bool)
    for xi, yi, ri in zip(x, y, r):
        sx, sy = np.abs(g - xi) <= ri, np.abs(g - yi) <= ri
        cov[np.ix_(sy, sx)] |= (g[sy, None] - yi) ** 2 + (g[None, sx] - xi) ** 2 <= ri * ri
    return cov


def test_aggregate_area_fraction(conc):
    a = conc.phase == PHASE_AGGREGATE
    frac = raster(conc.x[a], conc.y[a], conc.r[a], SIDE, 1200).mean()
    assert frac == pytest.approx(0.45, abs=0.03)


def test_sieve_curve_follows_fuller(conc):
    """Area-weighted sizes (Feret diameter of each clump) against F(d) = (d^q - dmin^q) /
    (dmax^q - dmin^q): Kolmogorov distance below the largest aggregate's area share + 0.05."""
    sizes, areas = [], []
    u = np.linspace(0, np.pi, 361)[:-1]
    for k in np.unique(conc.clump[conc.clump >= 0]):
        m = conc.clump == k
        c, r = np.column_stack([conc.x[m], conc.y[m]]), conc.r[m]
        proj = c[:, :1] * np.cos(u) + c[:, 1:] * np.sin(u)
        sizes.append(np.max(np.max(proj + r[:, None], 0) - np.min(proj - r[:, None], 0)))
        areas.append(raster(c[:, 0], c[:, 1], r, SIDE, 1200).sum() * (SIDE / 1200) ** 2)
    sizes, areas = np.array(sizes), np.array(areas)
    assert sizes.max() <= DMAX * 1.02 and sizes.min() >= 2e-3 * 0.9 and len(sizes) > 20
    o = np.argsort(sizes)
    cum = np.cumsum(areas[o]) / areas.sum()
    q, d0, d1 = 0.5, 2e-3, DMAX
    f = (np.clip(sizes[o], d0, d1) ** q - d0**q) / (d1**q - d0**q)
    ks = max(np.max(np.abs(cum - f)), np.max(np.abs(np.concatenate([[0], cum[:-1]]) - f)))
    assert ks < areas.max() / areas.sum() + 0.05


def test_clumps_do_not_overlap_and_are_rigid_bodies(conc):
    a = conc.phase == PHASE_AGGREGATE
    assert np.all(conc.clump[a] >= 0) and np.all(conc.clump[~a] == -1)
    P, r, cl = np.column_stack([conc.x[a], conc.y[a]]), conc.r[a], conc.clump[a]
    pr = cKDTree(P).query_pairs(2 * r.max() + 0.25e-3, output_type="ndarray")
    other = cl[pr[:, 0]] != cl[pr[:, 1]]
    gap = np.hypot(*(P[pr[other, 0]] - P[pr[other, 1]]).T) - r[pr[other, 0]] - r[pr[other, 1]]
    assert np.all(gap >= 0.25e-3 * (1 - 1e-9))  # one ITZ disc between any two clumps


def test_filled_aggregates_are_solid(conc):
    """An aggregate above 4 mm (outline filled with smaller discs) encloses no void: the holes of
    its discs' union (binary_fill_holes on a raster of 25 um cells) are < 0.5 % of its area."""
    filled = 0
    for k in np.unique(conc.clump[conc.clump >= 0]):
        m = conc.clump == k
        if m.sum() <= 12:  # the paper's 12-disc clump: not filled
            continue
        filled += 1
        cov = raster(conc.x[m], conc.y[m], conc.r[m], SIDE, N)
        assert (binary_fill_holes(cov) & ~cov).sum() < 0.005 * cov.sum()
    assert filled > 0


def regions(conc):
    """(aggregate, mortar, ITZ) masks on the N x N raster, recomputed from the aggregate discs:
    mortar = the cells outside the ITZ band (within W_ITZ of the aggregates) that a disc of radius
    OPEN sweeps (binary erosion, the outside of the box free, then dilation); ITZ = the rest of
    the matrix (the bands and the pockets too narrow for that disc)."""
    a = conc.phase == PHASE_AGGREGATE
    inside = raster(conc.x[a], conc.y[a], conc.r[a], SIDE, N)
    free = ~raster(conc.x[a], conc.y[a], conc.r[a] + W_ITZ, SIDE, N)
    k = int(round(OPEN / (SIDE / N)))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    disc = xx * xx + yy * yy <= k * k
    mortar = binary_dilation(binary_erosion(free, structure=disc, border_value=1), structure=disc) & free
    return inside, mortar, ~inside & ~mortar


@pytest.fixture(scope="module")
def masks(conc):
    return regions(conc)


def distance_to(mask, pts):
    """Distance from points to the nearest cell centre of a mask (cKDTree)."""
    g = (np.arange(N) + 0.5) * SIDE / N
    iy, ix = np.nonzero(mask)
    return cKDTree(np.column_stack([g[ix], g[iy]])).query(pts)[0]


def test_itz_discs_lie_in_the_itz_region(conc, masks):
    """Every ITZ disc is outside the aggregates and its centre at least half its radius (less half
    a cell) from the mortar region: the ITZ fills the bands and the narrow pockets only."""
    _, mortar, _ = masks
    a, i = conc.phase == PHASE_AGGREGATE, conc.phase == PHASE_ITZ
    P, r = np.column_stack([conc.x[a], conc.y[a]]), conc.r[a]
    c = np.column_stack([conc.x[i], conc.y[i]])
    d, k = cKDTree(P).query(c, k=16)
    assert i.sum() > 1000 and np.allclose(2 * conc.r[i], 0.25e-3)
    assert np.all(np.min(d - r[k], axis=1) > 0)
    assert np.all(distance_to(mortar, c) >= 0.5 * 0.125e-3 - 0.5 * SIDE / N)


def test_mortar_discs_lie_in_the_mortar_region_at_their_size(conc, masks):
    """Mortar centres at least a quarter radius inside the mortar region; their diameters in the
    configured d range 0.25-0.75 mm (the porosity is set by their count, not by growing them)."""
    inside, _, itz = masks
    mo = conc.phase == PHASE_MORTAR
    c = np.column_stack([conc.x[mo], conc.y[mo]])
    assert np.all(distance_to(inside | itz, c) >= 0.25 * conc.r[mo] - 0.5 * SIDE / N)
    d = 2 * conc.r[mo]
    assert d.min() >= 0.25e-3 * (1 - 1e-12) and d.max() <= 0.75e-3 * (1 + 1e-12)
    assert d.min() < 0.27e-3 and d.max() > 0.73e-3  # the whole range is drawn


def test_mortar_and_itz_porosity(conc, masks):
    inside, mortar, itz = masks
    cov = raster(conc.x, conc.y, conc.r, SIDE, N)
    assert (conc.phase == PHASE_MORTAR).sum() > 100 and mortar.mean() > 0.03
    assert 1 - cov[mortar].mean() == pytest.approx(0.05, abs=0.01)
    assert 1 - cov[itz].mean() == pytest.approx(0.20, abs=0.01)
    check_geometry(conc)


def test_close_aggregates_reach_the_porosity():
    """24 x 24 mm with aggregates up to 6 mm: close aggregates, the mortar porosity still on target."""
    p = generate_specimen("concrete", seed=1, width=0.024, height=0.024, grading=GradingConfig(d_max=6e-3))
    mo = p.phase == PHASE_MORTAR
    d = 2 * p.r[mo]
    assert d.min() >= 0.25e-3 * (1 - 1e-12) and d.max() <= 0.75e-3 * (1 + 1e-12)
    assert abs(p.info["porosity_estimate"] - 0.05) <= 5e-3 and abs(p.info["itz_porosity_estimate"] - 0.2) <= 5e-3


def test_concrete_specimen_deterministic_by_seed():
    """The whole concrete specimen (aggregates, ITZ, mortar): one seed gives the same fingerprint
    twice, another seed another one."""

    def make(seed):
        return fingerprint(
            generate_specimen(
                "concrete",
                seed=seed,
                width=0.016,
                height=0.016,
                grading=GradingConfig(d_min=2e-3, d_max=5e-3, fraction=0.35),
            )
        )

    a = make(3)
    assert a == make(3) and a != make(4)


def test_a_fraction_the_box_cannot_hold_names_the_key():
    with pytest.raises(ConfigError, match="specimen.grading.fraction"):
        generate_specimen(
            "concrete", seed=1, width=0.012, height=0.012, grading=GradingConfig(d_min=3e-3, d_max=8e-3, fraction=0.7)
        )
    with pytest.raises(ConfigError, match="specimen.grading.d_max"):
        generate_specimen("concrete", seed=1, width=0.01, height=0.01, grading=GradingConfig(d_max=16e-3))
