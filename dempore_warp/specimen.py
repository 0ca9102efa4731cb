"""Seeded, deterministic 2D specimens: mortar, mortar + aggregate, + ITZ (numpy + scipy only).

Units: metres. Porosity = 2D void fraction: area of a region not covered by the union of
the discs / area of the region (docs/model.md §2).

Method ("random placement -> overlap relaxation -> common radius growth")
1. Aggregate ("aggregate", "itz"): `aggregate_spheres` overlapping discs, an inner and an outer
   ring with seeded jitter, stretched 1.1-1.25x and rotated; scaled so that its largest width
   (Feret diameter) is `aggregate_size`; disc-area centroid at the box centre. One rigid clump
   (phase 1, clump 0), held fixed while the free discs relax.
2. Random placement: mortar discs (phase 0, d uniform in [d_min, d_max]) with centres outside
   the aggregate / ITZ annulus; ITZ discs (phase 2, d = itz_d) inside the annulus of width
   w = itz_layers * itz_d around the aggregate outline (distance to the union of its discs).
3. Relaxation: L-BFGS-B on the harmonic overlap energy sum k_ij delta_ij^2 / 2 with
   k_ij = 2 R_i R_j / (R_i + R_j) (the DEM K_n for equal moduli), Verlet neighbour lists from
   scipy.spatial.cKDTree. Box walls are exact bounds R <= x <= W - R (same in y): no disc sticks
   out, and the discs pressed on a wall touch it exactly (flat faces for the loading plates).
   "itz": the annulus edge (distance w + shift) is a soft virtual wall (stiffness 2 R, like a
   wall contact, on a smoothed outline distance) pushing mortar discs out and ITZ discs in;
   both penetrate it a little, so mortar and ITZ discs touch across it.
4. Porosity: all mortar radii times one growth factor g, found by a bracketed secant (Illinois)
   search, relaxing again (warm start) at each trial g; the porosity of the mortar region (box
   minus aggregate and annulus) is estimated on the generator's own 800 x 800 raster. ITZ
   discs keep d = itz_d: the ITZ porosity is set by their number (integer search, ~0.6 % per
   disc) and then by a micrometre shift of the ITZ / mortar interface (continuous). With 400
   discs, 5 % porosity needs g ~ 1.06-1.14 (mean overlap ~0.16 R, coordination ~5.2); 20 % is
   below jamming (g ~ 0.97): discs touch (gaps < 1e-3 R) but barely overlap.
`measure_porosity` (1000 x 1000 raster of cell centres) is the independent check.
"""

from __future__ import annotations

import csv
import hashlib
import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import Bounds, minimize
from scipy.spatial import cKDTree

from . import packer
from .blas import single_thread
from .config import ConfigError
from .grading import generate_concrete
from .output import atomic_path
from .packing_core import (
    GROWTH_RANGE,
    PACK_CELL,
    PHASE_AGGREGATE,
    PHASE_ITZ,
    PHASE_MORTAR,
    POROSITY_TOLERANCE,
    Packing,
    assemble,
    first_growth,
    make_aggregate,
    packing_info,
    unreachable,
)

KINDS = ("mortar", "aggregate", "itz", "concrete")
_COLUMNS = ("x", "y", "r", "phase", "clump")
_TAU = 0.1  # smoothing length of the aggregate outline distance in the relaxation (x mean R)


# ----------------------------------------------------------------------------- raster
def _grid(width, height, cells):
    """Cell-centre coordinates (1D) of a cells x cells raster of the box."""
    return ((np.arange(cells) + 0.5) * (width / cells), (np.arange(cells) + 0.5) * (height / cells))


def measure_porosity(p: Packing, cells: int = 1000, region_mask=None) -> float:
    """2D void fraction on a cells x cells raster of cell centres (independent of the generator).

    region_mask: optional callable (X, Y) -> bool array (X, Y in metres, shape (cells, cells));
    the porosity is then the void fraction of the cells inside that region.
    """
    cov = packer.covered(p.x, p.y, p.r, p.width, p.height, cells, cells)
    if region_mask is None:
        return float(1.0 - cov.mean())
    gx, gy = _grid(p.width, p.height, cells)
    X, Y = np.meshgrid(gx, gy)
    m = np.asarray(region_mask(X, Y), dtype=bool)
    if not m.any():
        raise ValueError("measure_porosity: region_mask selects no cell")
    return float(1.0 - cov[m].mean())


def _outline_distance(X, Y, ax, ay, ar):
    """min_k(|p - c_k| - r_k): distance from points to the union of discs (exact outside it,
    negative inside), shaped as X. Same unit as the inputs (packer.nearest_surface)."""
    return packer.nearest_surface(X, Y, ax, ay, ar)[0].reshape(np.shape(X))


def _regions(p: Packing):
    """(aggregate discs (x, y, r) or None, ITZ width) from info, else from the phases (a CSV
    specimen: aggregate = phase-1 discs, ITZ width = 3 x the mean ITZ diameter)."""
    i, m = p.info or {}, p.phase == PHASE_AGGREGATE
    agg = (
        tuple(np.asarray(i[k]) for k in ("aggregate_x", "aggregate_y", "aggregate_r"))
        if "aggregate_x" in i
        else ((p.x[m], p.y[m], p.r[m]) if m.any() else None)
    )
    mi = p.phase == PHASE_ITZ
    w = float(i["itz_width"]) if "itz_width" in i else (6.0 * p.r[mi].mean() if mi.any() else 0.0)
    return agg, w


def _pocket_mask(p: Packing, agg, w, which):
    """Mask callable of a concrete specimen's mortar (which 0) or ITZ (1) region (packer.pocket_masks:
    narrow pockets are ITZ) on the cell-centre raster of the box that X, Y sample."""

    def mask(X, Y):
        ny, nx = np.shape(X)
        return packer.pocket_masks(
            p.width, p.height, nx, ny, (np.column_stack(agg[:2]), agg[2]), w, float(p.info["mortar_opening"])
        )[which]

    return mask


def itz_region(p: Packing):
    """Mask callable (X, Y) -> bool of the ITZ annulus: 0 < distance to the aggregate outline
    <= ITZ width (metres); a concrete specimen's ITZ region (bands and narrow pockets) on the
    raster X, Y sample; None without an ITZ."""
    agg, w = _regions(p)
    if agg is None or w <= 0.0:
        return None
    if "mortar_opening" in (p.info or {}):
        return _pocket_mask(p, agg, w, 1)
    return lambda X, Y: (lambda d: (d > 0.0) & (d <= w))(_outline_distance(X, Y, *agg))


def mortar_region(p: Packing):
    """Mask callable of the mortar region (box minus aggregate and ITZ annulus; a concrete
    specimen's: minus its narrow pockets too); None for mortar."""
    agg, w = _regions(p)
    if agg is not None and "mortar_opening" in (p.info or {}):
        return _pocket_mask(p, agg, w, 0)
    return None if agg is None else (lambda X, Y: _outline_distance(X, Y, *agg) > w)


# ----------------------------------------------------------------------------- relaxation
def _relax(xy, r, W, H, agg, lo, hi, gtol=1e-5, maxiter=4000, tick=None):
    """Minimise the harmonic overlap energy (scaled units); returns (centres, iterations).

    xy (m, 2) free centres, r (m,) radii; agg = (centres (k, 2), radii (k,)) of fixed discs or
    None; lo/hi (m,) limits (may be +-inf) on each centre's distance to the aggregate outline
    (soft virtual walls, stiffness 2 R). Box walls are exact bounds R <= x <= W - R.
    Neighbours: Verlet lists (cKDTree) with a skin, rebuilt inside the energy whenever a centre
    moved more than skin / 2 since the last build, so every evaluation is exact.
    ``tick(iteration)`` (optional) is called after every L-BFGS-B iteration (progress; it only
    observes)."""
    m = len(r)
    skin = 0.5 * float(r.min())
    ak = np.zeros((0, 2)) if agg is None else agg[0]
    ar = np.zeros(0) if agg is None else agg[1]
    nb = {}

    def build(P0):
        pr = cKDTree(P0).query_pairs(2.0 * float(r.max()) + skin, output_type="ndarray")
        i, j = (pr[:, 0], pr[:, 1]) if len(pr) else (np.zeros(0, int), np.zeros(0, int))
        keep = np.hypot(*(P0[i] - P0[j]).T) < r[i] + r[j] + skin
        i, j = i[keep], j[keep]
        D0 = np.hypot(P0[:, None, 0] - ak[None, :, 0], P0[:, None, 1] - ak[None, :, 1])
        ia, ka = np.nonzero(D0 < r[:, None] + ar[None, :] + skin)
        da0 = (D0 - ar[None, :]).min(axis=1) if len(ar) else np.zeros(m)
        soft = _TAU * np.log(len(ar) + 1.0)  # soft-min lies below the min by < this
        ib = np.nonzero((da0 < lo + skin + soft) | (da0 > hi - skin))[0]
        nb.update(
            P0=P0.copy(),
            i=i,
            j=j,
            kij=2.0 * r[i] * r[j] / (r[i] + r[j]),
            ia=ia,
            ka=ka,
            kak=2.0 * r[ia] * ar[ka] / (r[ia] + ar[ka]),
            ib=ib,
            idx=np.concatenate([i, j, ia]),
        )

    def fun(z):
        P = z.reshape(m, 2)
        if not nb or np.max(np.sum((P - nb["P0"]) ** 2, axis=1)) > (0.5 * skin) ** 2:
            build(P)
        i, j, ia, ka, ib = nb["i"], nb["j"], nb["ia"], nb["ka"], nb["ib"]
        d = P[i] - P[j]
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
        dl = np.maximum(r[i] + r[j] - dist, 0.0)
        da = P[ia] - ak[ka]
        dista = np.maximum(np.hypot(da[:, 0], da[:, 1]), 1e-12)
        dla = np.maximum(r[ia] + ar[ka] - dista, 0.0)
        # np.sum, not np.dot (BLAS): the result must not depend on the number of threads
        e = 0.5 * (np.sum(nb["kij"] * dl * dl) + np.sum(nb["kak"] * dla * dla))
        f = (nb["kij"] * dl / dist)[:, None] * d
        fa = (nb["kak"] * dla / dista)[:, None] * da
        w = np.vstack([-f, f, -fa])
        g = np.column_stack([np.bincount(nb["idx"], w[:, c], m) for c in (0, 1)])
        if len(ib):  # virtual walls around the aggregate
            Db = P[ib, None, :] - ak[None, :, :]
            dist_b = np.maximum(np.hypot(Db[..., 0], Db[..., 1]), 1e-12)
            s = dist_b - ar[None, :]  # soft-min (length TAU) of the
            s0 = s.min(axis=1)  # distances: smooth in the cusps
            ex = np.exp(-(s - s0[:, None]) / _TAU)
            db = s0 - _TAU * np.log(ex.sum(axis=1))
            u = np.sum((ex / ex.sum(axis=1)[:, None] / dist_b)[..., None] * Db, axis=1)
            under = np.maximum(lo[ib] - db, 0.0)
            over = np.maximum(db - hi[ib], 0.0)
            e += np.sum(r[ib] * (under**2 + over**2))  # 1/2 k x^2 with k = 2 R
            g[ib] += (2.0 * r[ib] * (over - under))[:, None] * u
        return e, g.ravel()

    lb = np.column_stack([r, r]).ravel()
    ub = np.column_stack([W - r, H - r]).ravel()
    count = [0]

    def callback(_xk):
        count[0] += 1
        tick(count[0])

    with single_thread():  # L-BFGS-B's BLAS sums follow the thread count, and the packing with them
        res = minimize(
            fun,
            np.clip(xy.ravel(), lb, ub),
            jac=True,
            method="L-BFGS-B",
            bounds=Bounds(lb, ub),
            callback=callback if tick is not None else None,
            options={"maxiter": maxiter, "gtol": gtol, "ftol": 1e-15, "maxcor": 20},
        )
    return res.x.reshape(m, 2), int(res.nit)


def _secant(f, x0, x1, tol, maxit, integer=False):
    """Root of a decreasing f: bracket, then Illinois regula falsi. Returns (best x, evals)."""
    hist = {}
    ev = lambda x: hist.setdefault(x, f(x))  # noqa: E731
    a, b = min(x0, x1), max(x0, x1)
    fa, fb = ev(a), ev(b)
    while fa * fb > 0 and len(hist) < maxit:  # extend until the root is bracketed
        step = max(1, int(round(1.6 * (b - a)))) if integer else 1.6 * (b - a)
        if fb > 0:
            a, fa, b = b, fb, b + step
            fb = ev(b)
        else:
            b, fb, a = a, fa, a - step
            fa = ev(a)
    side = 0
    while fa * fb < 0 and len(hist) < maxit and min(map(abs, hist.values())) > tol:
        c = (a * fb - b * fa) / (fb - fa)
        if integer and ((c := min(max(int(round(c)), a + 1), b - 1)) <= a or c in hist):
            break
        fc = ev(c)
        if fc > 0:
            a, fa, fb, side = c, fc, (fb * 0.5 if side == 1 else fb), 1
        else:
            b, fb, fa, side = c, fc, (fa * 0.5 if side == -1 else fa), -1
    return min(hist, key=lambda x: abs(hist[x])), len(hist)


# ----------------------------------------------------------------------------- generator
JAMMING = 0.8  # below this disc-area fraction a relaxed packing has no overlap
PROGRESS_AFTER = 5.0  # s: the generation logs each relaxation after this


def _too_few_spheres(porosity, n_spheres, d_min, d_max, width, height, d_needed):
    return ConfigError(
        f"config keys 'specimen.porosity' / 'specimen.n_spheres': porosity {porosity:g} with {n_spheres} spheres "
        f"of d_min..d_max = {d_min:g}..{d_max:g} m needs discs of diameter ~{d_needed:.3g} m, as wide as the "
        f"{width:g} x {height:g} m box: raise specimen.n_spheres or specimen.porosity"
    )


EXACT_MAX_SPHERES = 2000  # generator "auto": the exact generator up to this many spheres, else "scalable"
GENERATORS = ("auto", "exact", "scalable")


def pick_generator(generator, n_spheres):
    """ "exact" or "scalable" for a ``specimen.generator`` value ("auto": exact up to
    EXACT_MAX_SPHERES spheres, where it takes seconds, the scalable one above)."""
    if generator not in GENERATORS:
        raise ConfigError(f"config key 'specimen.generator': got {generator!r}, allowed: one of {GENERATORS}")
    if generator == "auto":
        return "exact" if n_spheres <= EXACT_MAX_SPHERES else "scalable"
    return generator


def generate_specimen(
    kind: str,
    *,
    seed: int,
    width=0.01,
    height=0.01,
    n_spheres=400,
    d_min=0.25e-3,
    d_max=0.75e-3,
    porosity=0.05,
    aggregate_spheres=12,
    aggregate_size=3.0e-3,
    itz_layers=3,
    itz_d=0.25e-3,
    itz_porosity=0.20,
    log=None,
    generator="auto",
    grading=None,
) -> Packing:
    """Generate a specimen (method: module docstring). kind: "mortar", "aggregate", "itz" or
    "concrete" (graded aggregates, grading.py; ``grading``: a config.GradingConfig or None for
    its defaults; n_spheres is then set by the box: the paper's 400 discs per 10 x 10 mm);
    generator: "exact" (module docstring), "scalable" (packer.py: neighbour lists, loose
    relaxations, warm-started growth search; linear in the sphere count) or "auto" (exact up to
    EXACT_MAX_SPHERES; concrete is always scalable);
    lengths in metres; porosity / itz_porosity: 2D void fractions of the mortar region / ITZ
    annulus. Mortar count: n_spheres x (mortar-region area / box area). The relaxations run
    with one BLAS thread (blas.py): the same seed gives the same specimen on any number of cores,
    and on any CPU whose OpenBLAS picks the same kernels (info["blas"]; blas.py).
    A porosity out of reach of the diameters (growth factor outside GROWTH_RANGE, see
    ``packing_core.unreachable``) raises a ValueError naming specimen.porosity and the reachable range.
    ``log``: progress lines (each relaxation) once the generation has taken PROGRESS_AFTER s."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "concrete":
        return generate_concrete(
            seed=seed,
            width=width,
            height=height,
            d_min=d_min,
            d_max=d_max,
            porosity=porosity,
            itz_layers=itz_layers,
            itz_d=itz_d,
            itz_porosity=itz_porosity,
            grading=grading,
            log=log,
        )
    args = dict(
        width=width,
        height=height,
        d_min=d_min,
        d_max=d_max,
        n_spheres=n_spheres,
        aggregate_spheres=aggregate_spheres,
        aggregate_size=aggregate_size,
        itz_layers=itz_layers,
        itz_d=itz_d,
        porosity=porosity,
        itz_porosity=itz_porosity,
    )
    for name, v in args.items():
        if not (np.isfinite(v) and v > 0 and (v < 1 or "porosity" not in name)) or (name == "d_max" and v < d_min):
            raise ValueError(f"{name} = {v!r} out of range (lengths and counts > 0, 0 < porosity < 1, d_max >= d_min)")
    if pick_generator(generator, n_spheres) == "scalable":
        return _generate_scalable(kind, seed, log=log, **args)
    rng = np.random.default_rng(seed)
    L = 0.25 * (d_min + d_max)  # internal length unit: mean radius
    W, H, cells = width / L, height / L, 800
    X, Y = np.meshgrid(*_grid(W, H, cells))
    agg, agg_c, agg_r, w = None, np.zeros((0, 2)), np.zeros(0), 0.0
    mort_mask = np.ones(X.shape, bool)
    if kind != "mortar":
        agg_c, agg_r = make_aggregate(rng, int(aggregate_spheres), aggregate_size / L, W, H)
        agg, w = (agg_c, agg_r), (itz_layers * itz_d / L if kind == "itz" else 0.0)
        dist_grid = _outline_distance(X, Y, agg_c[:, 0], agg_c[:, 1], agg_r)
        mort_mask = dist_grid > w
    n_m = int(round(n_spheres * mort_mask.mean()))
    r0 = rng.uniform(d_min, d_max, n_m) / (2 * L)  # nominal mortar radii
    if n_m < 1:
        raise ValueError(
            f"specimen.n_spheres = {n_spheres}: no mortar sphere outside the aggregate and ITZ "
            f"({mort_mask.mean():.3g} of the box); raise specimen.n_spheres"
        )
    phi_sum = np.pi * np.sum(r0**2) / (mort_mask.mean() * W * H)
    loosest = 1.0 - GROWTH_RANGE[0] ** 2 * phi_sum  # exact below jamming: the discs do not overlap
    if porosity > loosest and GROWTH_RANGE[0] ** 2 * phi_sum < JAMMING:
        raise unreachable(porosity, f"at most {loosest:.4g}", n_spheres, d_min, d_max)
    t_start, seen = time.perf_counter(), {"n": 0, "last": time.perf_counter()}

    def progress(what):
        seen["n"] += 1
        if log is not None and time.perf_counter() - t_start > PROGRESS_AFTER:
            log(
                f"  specimen: relaxation {seen['n']} ({what}), {n_spheres} spheres, "
                f"{time.perf_counter() - t_start:.0f} s"
            )
            seen["last"] = time.perf_counter()

    def tick(iteration):  # within a long relaxation
        now = time.perf_counter()
        if log is not None and now - seen["last"] > 2 * PROGRESS_AFTER:
            log(
                f"  specimen: relaxation {seen['n'] + 1}, L-BFGS-B iteration {iteration}, {n_spheres} spheres, "
                f"{now - t_start:.0f} s"
            )
            seen["last"] = now

    def sample(n, ok):  # rejection sampling of centres
        out = np.empty((0, 2))
        while len(out) < n:
            c = rng.uniform([0, 0], [W, H], (4 * n + 16, 2))
            out = np.vstack([out, c[ok(c)]])
        return out[:n]

    def da_of(c):
        return _outline_distance(c[:, 0], c[:, 1], agg_c[:, 0], agg_c[:, 1], agg_r)

    # ITZ discs: first guess of their number from an ITZ-only relaxation
    ri, pool, n_i = 0.5 * itz_d / L, np.zeros((0, 2)), 0
    if kind == "itz":
        itz_mask = (dist_grid > 0) & (dist_grid <= w)
        a_disc = np.pi * ri * ri / (itz_mask.mean() * W * H)  # one disc / annulus area
        n_est = int(round((1 - itz_porosity) / a_disc))
        if n_est < 1:
            raise ValueError(
                f"config key 'specimen.itz_porosity': got {itz_porosity:g}, which leaves no ITZ disc of "
                f"specimen.itz_d = {itz_d:g} m in the annulus; reachable: at most "
                f"{1 - a_disc:.4g}"
            )
        pool = sample(3 * n_est + 50, lambda c: (da_of(c) > 0.5 * ri) & (da_of(c) < w - 0.5 * ri))

        def itz_alone(n):
            xy, _ = _relax(pool[:n], np.full(n, ri), W, H, agg, np.full(n, -np.inf), np.full(n, w - ri), gtol=1e-4)
            cov = packer.covered(xy[:, 0], xy[:, 1], np.full(n, ri), W, H, cells, cells)
            return (1.0 - cov[itz_mask].mean()) - itz_porosity

        n_i, _ = _secant(itz_alone, n_est, n_est + 8, 1e-3, 6, integer=True)

    xy_m = sample(
        n_m, (lambda c: da_of(c) > w + 0.5 * r0.max()) if agg is not None else (lambda c: np.ones(len(c), bool))
    )
    state = {"xy": np.vstack([xy_m, pool[:n_i]]), "iters": 0, "evals": 0}

    def joint(g, n, sh):
        """Relax mortar (radii g r0) + n ITZ discs, ITZ/mortar interface at distance w + sh,
        warm start; returns the (mortar, ITZ) porosity errors on the generator's raster."""
        if (g, n, sh) not in state:
            xy = state["xy"][: n_m + n]
            if n > len(xy) - n_m:  # more ITZ discs: from the pool
                xy = np.vstack([xy, pool[len(xy) - n_m : n]])
            rr = np.concatenate([g * r0, np.full(n, ri)])
            if 2.0 * rr.max() >= min(W, H):
                raise _too_few_spheres(porosity, n_spheres, d_min, d_max, width, height, 2.0 * rr.max() * L)
            lo = np.concatenate([w + sh + g * r0 if kind == "itz" else np.full(n_m, -np.inf), np.full(n, -np.inf)])
            hi = np.concatenate([np.full(n_m, np.inf), np.full(n, w + sh - ri)])
            xy, it = _relax(xy, rr, W, H, agg, lo, hi, tick=tick if log is not None else None)
            cov = packer.covered(xy[:, 0], xy[:, 1], rr, W, H, cells, cells)
            e_i = (1.0 - cov[itz_mask].mean()) - itz_porosity if kind == "itz" else 0.0
            state[(g, n, sh)] = (xy, (1.0 - cov[mort_mask].mean()) - porosity, e_i)
            progress(f"growth {g:.4g}, porosity {porosity + state[(g, n, sh)][1]:.4g}, {it} iterations")
            state["iters"] += it
            state["evals"] += 1
        state["xy"] = state[(g, n, sh)][0]
        return state[(g, n, sh)][1:]

    def mortar_error(t):
        """joint's mortar error at growth t; a t beyond GROWTH_RANGE means the target is out of
        reach: the error names the porosity at the range's end."""
        lo_g, hi_g = GROWTH_RANGE
        if lo_g <= t <= hi_g:
            return joint(t, n_i, sh)[0]
        e = joint(min(max(t, lo_g), hi_g), n_i, sh)[0]
        if (e > 0) if t > hi_g else (e < 0):
            densest, loose = porosity + joint(hi_g, n_i, sh)[0], porosity + joint(lo_g, n_i, sh)[0]
            raise unreachable(porosity, f"{densest:.4g} to {loose:.4g}", n_spheres, d_min, d_max)
        return e

    g = math.sqrt((1.0 - porosity) / phi_sum)  # no-overlap estimate
    g1, sh = g * (1.12 if porosity < 0.15 else 1.04), 0.0
    for _ in range(3 if kind == "itz" else 1):  # alternate: g (mortar); n, shift (ITZ)
        g, _ = _secant(mortar_error, g, g1, 5e-4, 12)
        g = min(max(g, GROWTH_RANGE[0]), GROWTH_RANGE[1])
        e_m, e_i = joint(g, n_i, sh)
        if abs(e_i) > 1.5e-3:  # ITZ count: coarse, ~0.6 % per disc
            n1 = n_i + int(np.sign(e_i)) * max(1, int(round(abs(e_i) / (0.8 * a_disc))))
            n_i, _ = _secant(lambda k: joint(g, k, sh)[1], n_i, n1, 1.5e-3, 6, integer=True)
            e_m, e_i = joint(g, n_i, sh)
        if abs(e_i) > 5e-4:  # interface shift: fine, ~0.1 % per um
            sh, _ = _secant(lambda t: -joint(g, n_i, t)[1], sh, sh - 4.0 * e_i, 5e-4, 5)
            e_m, e_i = joint(g, n_i, sh)
        if abs(e_m) <= 5e-4:
            break
        g1 = g * (1.01 if e_m > 0 else 0.99)
    xy = state[(g, n_i, sh)][0]
    e_m, e_i = joint(g, n_i, sh)
    if abs(e_m) > POROSITY_TOLERANCE:
        raise unreachable(porosity, f"the generator got {porosity + e_m:.4g} at best", n_spheres, d_min, d_max)
    if kind == "itz" and abs(e_i) > POROSITY_TOLERANCE:
        raise ValueError(
            f"specimen.itz_porosity = {itz_porosity:g} cannot be reached with {n_i} discs of "
            f"specimen.itz_d = {itz_d:g} m in {itz_layers} layers: the generator got "
            f"{itz_porosity + e_i:.4g} at best"
        )

    n_a = len(agg_r)
    x, y = (np.concatenate([xy[:, k], agg_c[:, k]]) * L for k in (0, 1))
    r = np.concatenate([g * r0, np.full(n_i, ri), agg_r]) * L
    phase = np.repeat(np.int32([PHASE_MORTAR, PHASE_ITZ, PHASE_AGGREGATE]), [n_m, n_i, n_a])
    clump = np.repeat(np.int32([-1, 0]), [n_m + n_i, n_a])
    info = packing_info(
        kind,
        seed,
        cells,
        g,
        state["evals"],
        state["iters"],
        x,
        y,
        r,
        clump,
        (n_m, n_i, n_a),
        (d_min, d_max),
        porosity,
        e_m,
    )
    if agg is not None:
        info.update(
            aggregate_x=(agg_c[:, 0] * L).tolist(),
            aggregate_y=(agg_c[:, 1] * L).tolist(),
            aggregate_r=(agg_r * L).tolist(),
            aggregate_size=aggregate_size,
            itz_width=w * L,
        )
    if kind == "itz":
        info.update(
            itz_d=itz_d,
            itz_layers=int(itz_layers),
            itz_porosity_target=itz_porosity,
            itz_porosity_estimate=float(itz_porosity + e_i),
            itz_interface_shift_m=sh * L,
        )
    return Packing(x, y, r, phase, clump, float(width), float(height), info)


def _generate_scalable(
    kind,
    seed,
    *,
    width,
    height,
    n_spheres,
    d_min,
    d_max,
    porosity,
    aggregate_spheres,
    aggregate_size,
    itz_layers,
    itz_d,
    itz_porosity,
    log=None,
) -> Packing:
    """generate_specimen with generator "scalable" (packer.py): the same steps, aggregate and
    phases as the exact generator, for any sphere count; another packing for the same seed."""
    rng = np.random.default_rng(seed)
    L = 0.25 * (d_min + d_max)
    W, H = width / L, height / L
    fixed, w = None, 0.0
    if kind != "mortar":
        fixed = make_aggregate(rng, int(aggregate_spheres), aggregate_size / L, W, H)
        w = itz_layers * itz_d / L if kind == "itz" else 0.0
    mort_frac = packer.region_fractions(W, H, PACK_CELL, fixed, w)[0]
    n_m = int(round(n_spheres * mort_frac))
    if n_m < 1:
        raise ValueError(
            f"specimen.n_spheres = {n_spheres}: no mortar sphere outside the aggregate and ITZ; "
            "raise specimen.n_spheres"
        )
    r0 = rng.uniform(d_min, d_max, n_m) / (2 * L)
    phi_sum = np.pi * np.sum(r0**2) / (mort_frac * W * H)
    if 2.0 * GROWTH_RANGE[1] * r0.max() >= min(W, H):
        raise _too_few_spheres(porosity, n_spheres, d_min, d_max, width, height, 2.0 * r0.max() * L)
    out = packer.pack(
        rng,
        W,
        H,
        r0,
        porosity,
        first_growth(porosity, phi_sum),
        fixed=fixed,
        w=w,
        ri=0.5 * itz_d / L if kind == "itz" else 0.0,
        itz_porosity=itz_porosity,
        cell=PACK_CELL,
        growth_range=GROWTH_RANGE,
        log=log,
    )
    return assemble(
        kind,
        seed,
        out,
        fixed,
        L,
        width,
        height,
        porosity,
        d_min,
        d_max,
        dict(
            aggregate_size=aggregate_size,
            itz_d=itz_d,
            itz_layers=int(itz_layers),
            itz_porosity_target=itz_porosity,
            itz_width=w * L,
        ),
    )


def fingerprint(p: Packing) -> str:
    """16 hex digits of the SHA-1 of the box and every disc's x, y, r (float64) and phase, clump
    (int32): equal for bit-identical packings (a seed's packing follows the BLAS kernels,
    blas.py; a CSV round trip keeps it)."""
    h = hashlib.sha1(np.float64([p.width, p.height]).tobytes())
    for a, t in ((p.x, "<f8"), (p.y, "<f8"), (p.r, "<f8"), (p.phase, "<i4"), (p.clump, "<i4")):
        h.update(np.ascontiguousarray(a, dtype=t).tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- checks
MIN_SPHERES = 4  # a Delaunay network with interior VPs, and a bonded specimen between plates
WALL_TOLERANCE = 1e-3  # a disc may cross a box wall by this fraction of its radius (round-off)


def check_geometry(p: Packing, where="specimen") -> None:
    """Refuse a packing no test can use, with a ValueError naming ``where`` (the CSV file or the
    config keys) and the first offending sphere (line = index + 2 in a CSV): too few spheres
    (< MIN_SPHERES), a radius <= 0 or not finite, a centre not strictly inside the box
    [0, width] x [0, height], a disc crossing a wall by more than WALL_TOLERANCE x its radius,
    or two spheres at the same centre."""
    box = "the box [0, %g] x [0, %g] m (specimen.width, specimen.height)" % (p.width, p.height)
    if not (math.isfinite(p.width) and math.isfinite(p.height) and p.width > 0 and p.height > 0):
        raise ValueError(
            f"{where}: the box {p.width!r} x {p.height!r} m must be positive (specimen.width, specimen.height)"
        )
    if p.n < MIN_SPHERES:
        raise ValueError(f"{where}: {p.n} sphere(s); a test needs at least {MIN_SPHERES}")

    def first(bad):
        return int(np.flatnonzero(bad)[0])

    def at(k):
        return f"sphere {k} (CSV line {k + 2}) at ({p.x[k]:.6g}, {p.y[k]:.6g}) m, r = {p.r[k]:.6g} m"

    bad = ~(np.isfinite(p.x) & np.isfinite(p.y) & np.isfinite(p.r))
    if bad.any():
        raise ValueError(f"{where}: {at(first(bad))}: a coordinate or radius is not finite")
    bad = p.r <= 0
    if bad.any():
        raise ValueError(f"{where}: {at(first(bad))}: the radius must be > 0")
    bad = ~((p.x > 0) & (p.x < p.width) & (p.y > 0) & (p.y < p.height))
    if bad.any():
        raise ValueError(
            f"{where}: {at(first(bad))}: the centre is not strictly inside {box} ({int(bad.sum())} sphere(s) outside)"
        )
    tol = WALL_TOLERANCE * p.r
    out = np.maximum.reduce([p.r - p.x, p.x + p.r - p.width, p.r - p.y, p.y + p.r - p.height])
    bad = out > tol
    if bad.any():
        k = first(bad)
        raise ValueError(
            f"{where}: {at(k)}: the disc crosses a wall of {box} by {out[k]:.3g} m "
            f"({out[k] / p.r[k]:.3g} of its radius; at most {WALL_TOLERANCE:g}); "
            f"{int(bad.sum())} disc(s) cross a wall"
        )
    pairs = cKDTree(np.column_stack([p.x, p.y])).query_pairs(1e-6 * float(p.r.min()), output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(v) for v in pairs[0])
        raise ValueError(
            f"{where}: {at(j)}: same centre as sphere {i} (CSV line {i + 2}); {len(pairs)} duplicate pair(s)"
        )


# ----------------------------------------------------------------------------- CSV IO
def save_csv(p: Packing, path) -> None:
    """Write header "x,y,r,phase,clump" and one row per disc (metres, %.17g: exact round trip),
    atomically (output.atomic_path)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(",".join(_COLUMNS) + "\n")
        for row in zip(p.x, p.y, p.r, p.phase, p.clump):
            fh.write("%.17g,%.17g,%.17g,%d,%d\n" % tuple(row))


def load_csv(path, width=None, height=None) -> Packing:
    """Read a CSV as written by save_csv (columns in any order). The box defaults to [0, bbox]
    with the discs' bounding box rounded out to 0.1 mm. Bad data raise ValueError naming the
    file, the line (1 = header) and the column."""
    path = Path(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head = [h.strip() for h in rows[0]] if rows else []
    for c in _COLUMNS:
        if c not in head:
            raise ValueError(f"{path}: line 1: missing column {c!r} (header {head})")
    cols = {c: [] for c in _COLUMNS}
    for ln, row in enumerate(rows[1:], start=2):
        if not any(t.strip() for t in row):
            continue
        for c in _COLUMNS:
            k = head.index(c)
            t = row[k].strip() if k < len(row) else ""
            try:
                v = float(t)
            except ValueError:
                v = None
            bad = (
                "missing"
                if not t
                else "not a number"
                if v is None
                else "not finite"
                if not math.isfinite(v)
                else "radius must be > 0"
                if c == "r" and v <= 0
                else "not an integer"
                if c in ("phase", "clump") and v != int(v)
                else "phase must be 0, 1 or 2"
                if c == "phase" and v not in (0, 1, 2)
                else ""
            )
            if bad:
                raise ValueError(f"{path}: line {ln}: column {c!r}: {bad}: {t!r}")
            cols[c].append(v)
    if not cols["x"]:
        raise ValueError(f"{path}: line 2: no data rows")
    x, y, r = (np.array(cols[c], dtype=np.float64) for c in ("x", "y", "r"))

    def round_out(v):  # up to the next 0.1 mm (1e-9 m slack)
        return math.ceil((v - 1e-9) / 1e-4) / 1e4

    return Packing(
        x,
        y,
        r,
        cols["phase"],
        cols["clump"],
        float(width) if width is not None else round_out(float(np.max(x + r))),
        float(height) if height is not None else round_out(float(np.max(y + r))),
        {"source": str(path)},
    )
