"""The building blocks the specimen generators share (specimen.py, grading.py).

The Packing (discs, their phases and clumps, in metres), the phase codes, the aggregate template
(one irregular blob of overlapping discs), the growth range of the mortar radii, and the
assembly of a packer.pack result (internal units) into a Packing with its info. Both
generators import this module, and it imports neither, so their imports go one way.

Units: metres, except where a docstring names the generator's internal unit L (the mean
mortar radius).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .blas import kernels
from .config import ConfigError

PHASE_MORTAR, PHASE_AGGREGATE, PHASE_ITZ = 0, 1, 2
GROWTH_RANGE = (0.5, 2.0)  # mortar radii may be scaled by this much to reach the porosity
POROSITY_TOLERANCE = 5e-3  # a generated porosity this far from its target is an error
PACK_CELL = 0.25  # scalable generator's raster cell, x the mean mortar radius


@dataclass
class Packing:
    """Discs in the box [0, width] x [0, height] (metres); phase 0/1/2, clump -1 = free disc."""

    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    phase: np.ndarray
    clump: np.ndarray
    width: float
    height: float
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.x, self.y, self.r = (np.asarray(v, dtype=np.float64) for v in (self.x, self.y, self.r))
        self.phase, self.clump = (np.asarray(v, dtype=np.int32) for v in (self.phase, self.clump))

    @property
    def n(self) -> int:
        return int(self.x.shape[0])


def unreachable(porosity, reachable, n_spheres, d_min, d_max):
    """A config error (exit 2 at the CLI) naming the porosity the generator cannot reach."""
    return ConfigError(
        f"config key 'specimen.porosity': got {porosity:g}, which {n_spheres} spheres of diameters "
        f"{d_min:g}..{d_max:g} m (scaled by at most {GROWTH_RANGE[0]:g}..{GROWTH_RANGE[1]:g}) cannot reach; "
        f"reachable: {reachable}; change specimen.porosity, specimen.n_spheres or specimen.d_min/d_max"
    )


def make_aggregate(rng, n_agg, size, W, H):
    """Irregular elongated blob of n_agg overlapping discs (inner + outer ring, stretched,
    rotated); largest width (Feret diameter) = size; disc-area centroid at the box centre."""
    n_in = n_agg // 3 if n_agg >= 4 else min(n_agg, 1)
    pts, rad = [], []
    for n, dist, rr, jit in ((n_in, 0.25, 0.50, 0.3), (n_agg - n_in, 0.62, 0.36, 0.15)):
        if n == 0:
            continue
        th = 2 * np.pi * (np.arange(n) + rng.uniform(-jit, jit, n)) / n + rng.uniform(0, 2 * np.pi)
        dd = (dist if n > 1 else 0.0) * rng.uniform(0.9, 1.1, n)
        pts.append(np.column_stack([dd * np.cos(th), dd * np.sin(th)]))
        rad.append(rr * rng.uniform(0.88, 1.12, n))
    c, rad = np.vstack(pts), np.concatenate(rad)
    a, phi = rng.uniform(1.1, 1.25), rng.uniform(0, np.pi)
    cx, cy = c[:, 0] * a, c[:, 1] / a
    c = np.column_stack([cx * np.cos(phi) - cy * np.sin(phi), cx * np.sin(phi) + cy * np.cos(phi)])
    c -= np.average(c, axis=0, weights=rad**2)
    u = np.linspace(0, np.pi, 181)[:-1]
    proj = c[:, :1] * np.cos(u) + c[:, 1:] * np.sin(u)  # (n_agg, 180) projections
    feret = np.max(np.max(proj + rad[:, None], 0) - np.min(proj - rad[:, None], 0))
    s = size / feret
    return c * s + [0.5 * W, 0.5 * H], rad * s


def contact_stats(x, y, r, clump):
    """Over pairs with overlap > 0 (not within a clump): coordination 2 N_c / N, mean overlap /
    mean pair radius; and the coordination counting near-contacts (gap < 1 % of that radius)."""
    P = np.column_stack([x, y])
    pr = cKDTree(P).query_pairs(2.0 * r.max(), output_type="ndarray")
    i, j = pr[:, 0], pr[:, 1]
    rel = (r[i] + r[j] - np.hypot(*(P[i] - P[j]).T)) / (0.5 * (r[i] + r[j]))
    other = ~((clump[i] >= 0) & (clump[i] == clump[j]))
    s = (rel > 0) & other
    return (
        2.0 * s.sum() / len(r),
        float(rel[s].mean()) if s.any() else 0.0,
        2.0 * np.sum((rel > -0.01) & other) / len(r),
    )


def first_growth(porosity, phi_sum):
    """First trial growth factor of the scalable search: the no-overlap estimate, raised for a
    dense packing by the overlap a large 5 % packing has (~8.5 %)."""
    return math.sqrt((1.0 - porosity) / phi_sum) * (1.085 if porosity < 0.15 else 1.0)


def packing_info(
    kind, seed, cells, growth, relaxations, iterations, x, y, r, clump, counts, d_range, porosity, e_m, **origin
):
    """What both generators record of a packing (Packing.info): its origin (``origin``: the
    generator's name where it is not the exact one), the relaxation's counts, the phases' sizes
    (``counts``: mortar, ITZ, aggregate discs, in that order in x, y, r), the contact statistics
    of the whole packing and of its mortar, the diameters asked (``d_range``) and got, the
    porosity asked and reached (``e_m`` its error), with the CPU's BLAS kernels, which the
    relaxation follows (blas.py)."""
    n_m, n_i, n_a = counts
    z, ov, zn = contact_stats(x, y, r, clump)
    zm, ovm, _ = contact_stats(x[:n_m], y[:n_m], r[:n_m], clump[:n_m])
    return dict(
        kind=kind,
        seed=seed,
        **origin,
        generator_cells=cells,
        growth_factor=float(growth),
        growth_factor_itz=1.0,
        relaxations=relaxations,
        relax_iterations=iterations,
        n_mortar=n_m,
        n_itz=n_i,
        n_aggregate=n_a,
        coordination=z,
        coordination_near=zn,
        mean_overlap_over_R=ov,
        coordination_mortar=zm,
        mean_overlap_over_R_mortar=ovm,
        d_min=d_range[0],
        d_max=d_range[1],
        d_mortar_min=float(2 * r[:n_m].min()),
        d_mortar_max=float(2 * r[:n_m].max()),
        porosity_target=porosity,
        porosity_estimate=float(porosity + e_m),
        blas="; ".join(kernels()),
    )


def assemble(kind, seed, out, fixed, L, width, height, porosity, d_min, d_max, extra) -> Packing:
    """The Packing (metres) of a packer.pack result: mortar, then ITZ, then the fixed discs (one
    clump id per aggregate: ``extra["clump_of"]``, else all clump 0); errors for a porosity out
    of reach; info as the exact generator's."""
    e_m, e_i, n_i = out["e_m"], out["e_i"], out["n_itz"]
    n_m = len(out["r"]) - n_i
    if abs(e_m) > POROSITY_TOLERANCE:
        raise unreachable(porosity, f"the generator got {porosity + e_m:.4g} at best", n_m, d_min, d_max)
    if n_i and abs(e_i) > POROSITY_TOLERANCE:
        raise ValueError(
            f"specimen.itz_porosity = {extra['itz_porosity_target']:g} cannot be reached with "
            f"{n_i} discs of specimen.itz_d = {extra['itz_d']:g} m: the generator got "
            f"{extra['itz_porosity_target'] + e_i:.4g} at best"
        )
    fc, fr = (np.zeros((0, 2)), np.zeros(0)) if fixed is None else fixed
    clump_of = np.asarray(extra.pop("clump_of", np.zeros(len(fr), np.int32)), np.int32)
    x, y = (np.concatenate([out["xy"][:, k], fc[:, k]]) * L for k in (0, 1))
    r = np.concatenate([out["r"], fr]) * L
    phase = np.repeat(np.int32([PHASE_MORTAR, PHASE_ITZ, PHASE_AGGREGATE]), [n_m, n_i, len(fr)])
    clump = np.concatenate([np.full(n_m + n_i, -1, np.int32), clump_of])
    info = packing_info(
        kind,
        seed,
        list(out["cells"]),
        out["g"],
        out["evals"],
        out["iters"],
        x,
        y,
        r,
        clump,
        (n_m, n_i, len(fr)),
        (d_min, d_max),
        porosity,
        e_m,
        generator="scalable",
    )
    if fixed is not None:
        info.update(
            aggregate_x=(fc[:, 0] * L).tolist(), aggregate_y=(fc[:, 1] * L).tolist(), aggregate_r=(fr * L).tolist()
        )
        info.update({k: v for k, v in extra.items() if k not in ("itz_d", "itz_layers", "itz_porosity_target")})
    if n_i:
        info.update(
            itz_d=extra["itz_d"],
            itz_layers=extra["itz_layers"],
            itz_porosity_target=extra["itz_porosity_target"],
            itz_porosity_estimate=float(extra["itz_porosity_target"] + e_i),
            itz_interface_shift_m=0.0,
        )
    return Packing(x, y, r, phase, clump, float(width), float(height), info)
