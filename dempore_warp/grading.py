"""Graded concrete meso-structure (``specimen.kind: concrete``): aggregates from a sieve curve.

1. Sizes: the aggregates' area follows the Fuller curve P(d) = (d / d_max)^q between the grading's
   d_min and d_max, renormalised to that range: F(d) = (d^q - d_min^q) / (d_max^q - d_min^q) is the
   share of the aggregate area in sizes <= d. Sizes are drawn largest first by area quantiles
   (one seeded uniform draw inside each aggregate's own share of the area) until the aggregate
   area reaches ``fraction`` x box area: the area-weighted sizes follow F to within the largest
   aggregate's share. The size of an aggregate is its largest width (Feret diameter).
2. Shape: the paper's aggregate (packing_core.make_aggregate: 12 overlapping discs, stretched and
   rotated, scaled to the size). Up to TEMPLATE_MAX those 12 discs are the clump; a larger
   aggregate's outline is filled with smaller discs (radius min(mortar d_max, half the smallest
   template radius)): a ring along the outline, inside it a triangular lattice, so that the
   clump's discs stay near the mortar's size for the DEM's neighbour search.
3. Placement: random sequential addition, largest first, each aggregate a rigid clump (phase 1,
   its own clump id) at least one ITZ disc diameter from every placed one (the ITZ bands of two
   near aggregates merge) and half of it from the walls.
4. Matrix: the mortar region is the part of the box farther than w from the aggregates' outlines
   that a disc of radius OPENING x the mean mortar radius (a mean mortar diameter) sweeps (a
   morphological opening); the ITZ region is the rest outside the aggregates: the bands within w
   of the outlines and the pockets between close aggregates too narrow for mortar, where the two
   bands merge (the wall effect of both aggregates). ITZ discs (phase 2, itz_d) fill the ITZ
   region to the ITZ porosity, mortar discs (phase 0, diameters uniform in the configured
   d_min..d_max, never grown) the mortar region to the mortar porosity, both relaxed with the
   scalable generator (packer.py, pockets mode: soft walls on the signed distance to the mortar
   region hold each kind in its region, the discs straddling the interface). The mortar
   porosity is set by the mortar disc count (a secant from the paper's 400 per 10 x 10 mm times
   the bulk packing's overlap factor), the ITZ porosity by the ITZ disc count.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from . import packer
from .config import ConfigError, GradingConfig
from .packing_core import GROWTH_RANGE, PACK_CELL, assemble, first_growth, make_aggregate

TEMPLATE_MAX = 4.0e-3  # m: aggregates up to this size are the paper's 12-disc clump
PAPER_DENSITY = 400 / 1e-4  # mortar discs per m^2 of mortar region (the paper's 400 in 10 x 10 mm)
OPENING = 2.0  # mortar region: swept by a disc of this radius, x the mean mortar radius
CANDIDATES = 256  # trial positions per batch of the random sequential addition
MAX_BATCHES = 400  # batches before an aggregate is declared not placeable


def fuller_cdf(d, exponent, d_min, d_max):
    """Share of the aggregate area in sizes <= d: the Fuller curve renormalised to [d_min, d_max]."""
    d = np.clip(np.asarray(d, dtype=float), d_min, d_max)
    return (d**exponent - d_min**exponent) / (d_max**exponent - d_min**exponent)


def fuller_inverse(u, exponent, d_min, d_max):
    """The size d with fuller_cdf(d) = u (0 <= u <= 1)."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return (d_min**exponent + u * (d_max**exponent - d_min**exponent)) ** (1.0 / exponent)


def feret(c, r, directions=180):
    """Largest width of a union of discs (centres (n, 2), radii (n,)) over ``directions`` angles."""
    u = np.linspace(0.0, np.pi, directions + 1)[:-1]
    proj = c[:, :1] * np.cos(u) + c[:, 1:] * np.sin(u)
    return float(np.max(np.max(proj + r[:, None], 0) - np.min(proj - r[:, None], 0)))


def union_area(c, r, cells=160):
    """Area of a union of discs on a cells x cells raster of its bounding box (cell centres)."""
    lo, hi = np.min(c - r[:, None], 0), np.max(c + r[:, None], 0)
    h = (hi - lo) / cells
    gx, gy = lo[0] + (np.arange(cells) + 0.5) * h[0], lo[1] + (np.arange(cells) + 0.5) * h[1]
    X, Y = np.meshgrid(gx, gy)
    inside = np.zeros(X.shape, bool)
    for (cx, cy), cr in zip(c, r):
        inside |= (X - cx) ** 2 + (Y - cy) ** 2 <= cr * cr
    return float(inside.mean() * (hi - lo).prod())


def _outline(c, rho, spacing):
    """Points on the outline of the union of discs (c, rho), about ``spacing`` apart."""
    pts = []
    for k, ((cx, cy), rk) in enumerate(zip(c, rho)):
        n = max(8, int(math.ceil(2 * math.pi * rk / spacing)))
        th = 2 * math.pi * np.arange(n) / n
        p = np.column_stack([cx + rk * np.cos(th), cy + rk * np.sin(th)])
        d = np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1]) - rho[None, :]
        d[:, k] = np.inf
        pts.append(p[np.all(d >= -1e-12 * rk, axis=1)])
    return np.vstack(pts)


def _fill(c, rho, a):
    """Discs of radius a filling the union of discs (c, rho): centres on the outline shrunk by a
    (arc spacing a) and a triangular lattice (spacing 1.5 a) at least 1.5 a deep, the depth
    measured to the union's outline, so that the lattice reaches into the junctions of the
    template's discs and overlaps the ring: the clump's discs leave no hole (the enclosed voids
    are < 0.1 % of its area)."""
    s = rho - a
    pts = []
    for (cx, cy), sk in zip(c, s):
        if sk <= 0:
            continue
        n = max(6, int(math.ceil(2 * math.pi * sk / a)))
        th = 2 * math.pi * np.arange(n) / n
        p = np.column_stack([cx + sk * np.cos(th), cy + sk * np.sin(th)])
        d = np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1]) - s[None, :]
        pts.append(p[np.all(d >= -1e-9 * a, axis=1)])
    ring = np.vstack(pts)
    lo, hi = np.min(c - rho[:, None], 0), np.max(c + rho[:, None], 0)
    hx, hy = 1.5 * a, 1.5 * a * math.sqrt(3) / 2
    gy = np.arange(lo[1], hi[1], hy)
    lat = np.vstack(
        [
            np.column_stack(
                [
                    np.arange(lo[0] + (k % 2) * hx / 2, hi[0], hx),
                    np.full(len(np.arange(lo[0] + (k % 2) * hx / 2, hi[0], hx)), y),
                ]
            )
            for k, y in enumerate(gy)
        ]
    )
    inside = np.any(np.hypot(lat[:, None, 0] - c[None, :, 0], lat[:, None, 1] - c[None, :, 1]) < rho[None, :], axis=1)
    lat = lat[inside]
    depth = cKDTree(_outline(c, rho, 0.1 * a)).query(lat)[0]  # distance to the union's outline
    lat = lat[depth >= 1.5 * a]  # 0.5 a inside the ring's centres
    xy = np.vstack([ring, lat])
    return xy, np.full(len(xy), a)


def make_clump(rng, size, a_cap):
    """One aggregate of Feret diameter ~``size`` centred at the origin: (centres, radii)."""
    c, rho = make_aggregate(rng, 12, 1.0, 0.0, 0.0)
    return _scaled(c, rho, size, a_cap)


def _scaled(c, rho, size, a_cap):
    """A unit-size template scaled to ``size``, filled with smaller discs above TEMPLATE_MAX."""
    c, rho = c * size, rho * size
    if size <= TEMPLATE_MAX:
        return c, rho
    return _fill(c, rho, min(a_cap, 0.5 * float(rho.min())))


def draw_aggregates(rng, area, g, a_cap):
    """Clumps [(centres at the origin, radii, Feret size, area)] largest first, until their area
    reaches ``area`` (m^2). Each takes the next share of the area: its size is the Fuller
    quantile at a seeded uniform point inside its own share (fixed point: the share is its area)."""
    out, done = [], 0.0
    while done < area:
        c1, rho1 = make_aggregate(rng, 12, 1.0, 0.0, 0.0)  # unit-size template
        k, v = union_area(c1, rho1), rng.uniform()
        d = g.d_max
        for _ in range(30):
            d = float(fuller_inverse(1.0 - (done + v * k * d * d) / area, g.exponent, g.d_min, g.d_max))
        c, r = _scaled(c1, rho1, d, a_cap)
        a = union_area(c, r)
        out.append((c, r, feret(c, r), a))
        done += a
    return out


def _no_room(g, placed, total, d, W, H):
    return ConfigError(
        f"config key 'specimen.grading.fraction': got {g.fraction:g}, which the {W:g} x {H:g} m box cannot hold: "
        f"an aggregate of {d * 1e3:.3g} mm found no room after {placed} aggregates ({total:.3g} of the box); "
        "lower specimen.grading.fraction or specimen.grading.d_max, or enlarge the box"
    )


def place(rng, clumps, W, H, gap, g):
    """Random sequential addition of the clumps (largest first): each at a uniform position where
    every disc is >= gap from every placed clump's discs and >= gap / 2 inside the walls.
    Returns [(centres, radii)] in the box."""
    placed, pts, rad = [], np.zeros((0, 2)), np.zeros(0)
    tree, r_max = None, 0.0
    for c, r, d, _ in clumps:
        lo, hi = np.min(c - r[:, None], 0) - 0.5 * gap, np.max(c + r[:, None], 0) + 0.5 * gap
        span = np.array([W, H]) - (hi - lo)
        if np.any(span <= 0):
            raise _no_room(g, len(placed), rad.size and sum(a for *_, a in clumps[: len(placed)]) / (W * H), d, W, H)
        for _ in range(MAX_BATCHES):
            shift = rng.uniform(0.0, 1.0, (CANDIDATES, 2)) * span - lo
            if tree is None:
                ok = np.ones(CANDIDATES, bool)
            else:
                q = (c[None, :, :] + shift[:, None, :]).reshape(-1, 2)
                kq = min(16, len(rad))
                dist, idx = tree.query(q, k=kq, distance_upper_bound=float(r.max() + r_max + gap))
                dist, idx = dist.reshape(len(q), kq), idx.reshape(len(q), kq)
                far = idx >= len(rad)
                need = np.tile(r, CANDIDATES)[:, None] + rad[np.minimum(idx, len(rad) - 1)] + gap
                ok = np.all(far | (dist >= need), axis=1).reshape(CANDIDATES, len(r)).all(axis=1)
            if ok.any():
                s = shift[np.argmax(ok)]
                break
        else:
            area = sum(a for *_, a in clumps[: len(placed)]) / (W * H)
            raise _no_room(g, len(placed), area, d, W, H)
        placed.append((c + s, r))
        pts, rad = np.vstack([pts, c + s]), np.concatenate([rad, r])
        tree, r_max = cKDTree(pts), float(rad.max())
    return placed


def check_grading(g, W, H, where="specimen.grading"):
    """Refuse a grading the box cannot take, naming the key."""
    if g.curve != "fuller":
        raise ConfigError(f"config key '{where}.curve': got {g.curve!r}, allowed: 'fuller'")
    if not 0 < g.d_min < g.d_max:
        raise ConfigError(
            f"config key '{where}.d_min': got {g.d_min!r}, allowed: 0 < d_min < {where}.d_max = {g.d_max!r}"
        )
    if g.d_max >= 0.8 * min(W, H):
        raise ConfigError(
            f"config key '{where}.d_max': got {g.d_max:g} m, allowed: < 0.8 x the box side "
            f"{min(W, H):g} m (specimen.width, specimen.height)"
        )
    if not 0 < g.fraction < 0.75:
        raise ConfigError(f"config key '{where}.fraction': got {g.fraction!r}, allowed: 0 < fraction < 0.75")


def generate_concrete(
    *, seed, width, height, d_min, d_max, porosity, itz_layers, itz_d, itz_porosity, grading=None, log=None
):
    """The concrete specimen (module docstring) as a packing_core.Packing: mortar, ITZ, then the
    aggregates' discs (phase 1, clump id = aggregate index, largest first)."""
    g = grading if grading is not None else GradingConfig()
    check_grading(g, width, height)
    say = log if log is not None else (lambda *_: None)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    w = itz_layers * itz_d
    clumps = draw_aggregates(rng, g.fraction * width * height, g, 0.5 * d_max)
    say(
        f"  specimen: {len(clumps)} aggregates drawn ({sum(len(c[1]) for c in clumps)} discs), "
        f"{time.perf_counter() - t0:.0f} s"
    )
    placed = place(rng, clumps, width, height, itz_d, g)
    say(f"  specimen: {len(placed)} aggregates placed, {time.perf_counter() - t0:.0f} s")
    L = 0.25 * (d_min + d_max)
    W, H = width / L, height / L
    fixed = (np.vstack([c for c, _ in placed]) / L, np.concatenate([r for _, r in placed]) / L)
    mort_frac = packer.region_fractions(W, H, PACK_CELL, fixed, w / L, opening=OPENING, pockets=True)[0]
    n_m = max(1, int(round(PAPER_DENSITY * mort_frac * width * height * (0.5e-3 / (0.5 * (d_min + d_max))) ** 2)))
    r_pool = rng.uniform(d_min, d_max, 3 * n_m + 64) / (2 * L)
    phi_sum = np.pi * np.sum(r_pool[:n_m] ** 2) / (mort_frac * W * H)
    n_first = int(round(n_m * first_growth(porosity, phi_sum) ** 2))  # the bulk's g^2 x the paper's count
    out = packer.pack(
        rng,
        W,
        H,
        r_pool,
        porosity,
        1.0,
        fixed=fixed,
        w=w / L,
        ri=0.5 * itz_d / L,
        itz_porosity=itz_porosity,
        cell=PACK_CELL,
        growth_range=GROWTH_RANGE,
        log=log,
        opening=OPENING,
        pockets=True,
        n_mortar=min(n_first, len(r_pool)),
    )
    sizes = np.array([c[2] for c in clumps])
    areas = np.array([c[3] for c in clumps])
    extra = dict(
        clump_of=np.repeat(np.arange(len(placed), dtype=np.int32), [len(r) for _, r in placed]),
        itz_d=itz_d,
        itz_layers=int(itz_layers),
        itz_porosity_target=itz_porosity,
        itz_width=w,
        mortar_opening=OPENING * L,
        aggregates=len(placed),
        aggregate_sizes=sizes.tolist(),
        aggregate_areas=areas.tolist(),
        aggregate_fraction=float(areas.sum() / (width * height)),
        grading_ks=grading_deviation(sizes, areas, g),
    )
    p = assemble("concrete", seed, out, fixed, L, width, height, porosity, d_min, d_max, extra)
    say(f"  specimen: concrete done, {p.n} discs, {time.perf_counter() - t0:.0f} s")
    return p


def grading_deviation(sizes, areas, g):
    """Kolmogorov distance between the area-weighted sizes and the Fuller curve: the largest
    |empirical - F| at the jumps of the empirical distribution (both sides of each jump)."""
    o = np.argsort(sizes)
    s, a = np.asarray(sizes)[o], np.asarray(areas)[o]
    cum = np.cumsum(a) / a.sum()
    f = fuller_cdf(s, g.exponent, g.d_min, g.d_max)
    return float(max(np.max(np.abs(cum - f)), np.max(np.abs(np.concatenate([[0.0], cum[:-1]]) - f))))
