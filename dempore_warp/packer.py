"""Overlap relaxation and porosity search that scale to 1e6 discs (the "scalable" generator).

The exact generator (specimen.py) relaxes each trial growth factor to a tight force balance
(gtol 1e-5) and searches the ITZ with a fine interface shift: its cost grows faster than the disc
count (1e4 discs: ~1000 L-BFGS-B iterations per trial). Here:

- every neighbour search is a cKDTree query (free-free pairs, free-fixed pairs, the k nearest
  fixed discs for the soft walls): no dense (free x fixed) array, so any number of fixed
  aggregate discs;
- a relaxation stops at a loose force balance or an iteration budget: the porosity is measured on
  the configuration that is returned, so an unfinished relaxation costs accuracy of nothing but
  the force balance (the DEM records each contact's rest overlap, docs/model.md §3);
- each trial growth factor starts from the previous trial's relaxed centres (warm start): after
  the first relaxation a trial costs tens of iterations;
- the raster (``covered``) is stamped disc by disc in vectorised chunks, with cells of a fixed
  fraction of the mean radius, so its cost is linear in the disc count.

Units are internal (the generator's length unit L, the mean mortar radius).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import Bounds, minimize
from scipy.spatial import cKDTree

from .blas import single_thread

TAU = 0.1  # smoothing length of the outline distance (as specimen._TAU)
K_NEAREST = 8  # fixed discs in the soft-min of the outline distance
SKIN = 1.0  # neighbour-list skin, x the mean radius (a rebuild after a move of half of it)
GTOL = 1e-2  # force balance a relaxation stops at (x k R, internal units)
MAXITER_FIRST = 150  # iteration budget of the first relaxation (from random centres)
MAXITER_WARM = 60  # ... and of a warm-started one
FIELD_STIFFNESS = 4.0  # a region wall (RegionField) is this many times a wall contact's stiffness
MORTAR_WALL = 0.5  # pockets: a mortar centre lies this many radii inside the mortar region ...
ITZ_WALL = 0.75  # ... an ITZ centre this many radii inside the ITZ region (the discs straddle the interface)


def covered(x, y, r, width, height, nx, ny, chunk_cells=4_000_000):
    """Boolean (ny, nx) raster [iy, ix]: cell centre inside the union of the discs.

    The test of one disc at a time, (gy - y)^2 + (gx - x)^2 <= r^2 on the cell centres of its
    index ranges, stamped for many discs at once."""
    x, y, r = (np.asarray(v, dtype=np.float64) for v in (x, y, r))
    dx, dy = width / nx, height / ny
    gx, gy = (np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dy
    cov = np.zeros(ny * nx, dtype=bool)
    i0 = np.maximum(((x - r) / dx - 0.5).astype(np.int64), 0)
    i1 = np.minimum(((x + r) / dx + 0.5).astype(np.int64) + 1, nx)
    j0 = np.maximum(((y - r) / dy - 0.5).astype(np.int64), 0)
    j1 = np.minimum(((y + r) / dy + 0.5).astype(np.int64) + 1, ny)
    ok = (i0 < i1) & (j0 < j1)
    idx = np.flatnonzero(ok)
    if not len(idx):
        return cov.reshape(ny, nx)
    span = int(max(np.max(i1[idx] - i0[idx]), np.max(j1[idx] - j0[idx])))
    step = max(1, chunk_cells // (span * span))
    a = np.arange(span)
    for s in range(0, len(idx), step):
        k = idx[s : s + step]
        ii = i0[k, None, None] + a[None, None, :]
        jj = j0[k, None, None] + a[None, :, None]
        inside = (ii < i1[k, None, None]) & (jj < j1[k, None, None])
        ii, jj = np.minimum(ii, nx - 1), np.minimum(jj, ny - 1)
        ddx = (gx[ii] - x[k, None, None]) ** 2
        ddy = (gy[jj] - y[k, None, None]) ** 2
        hit = inside & (ddy + ddx <= (r[k] * r[k])[:, None, None])
        cov[(jj * nx + ii)[hit]] = True
    return cov.reshape(ny, nx)


def nearest_surface(px, py, ax, ay, ar, nearest=32, chunk=65536):
    """(distance, index): for each point (px, py) min_k(|p - c_k| - r_k) over the discs (ax, ay,
    ar), negative inside one, and the disc k that gives it.

    Each point's minimum runs over its ``nearest`` closest centres (a k-d tree): a disc farther
    than the last of them, at distance >= D, can only win where D - max r < the minimum found, and
    only such points scan every centre within (minimum + max r). The terms are those of the
    direct loop over all discs, so the distance is the same bit for bit, in O(points log discs)."""
    ax, ay, ar = (np.asarray(v, dtype=np.float64) for v in (ax, ay, ar))
    px, py = np.asarray(px, dtype=np.float64).ravel(), np.asarray(py, dtype=np.float64).ravel()
    k = min(int(nearest), len(ax))
    tree, r_max = cKDTree(np.column_stack([ax, ay])), float(ar.max())
    d, which = np.empty(px.shape), np.empty(px.shape, dtype=np.intp)
    for a in range(0, len(px), chunk):
        qx, qy = px[a : a + chunk], py[a : a + chunk]
        dist, idx = tree.query(np.column_stack([qx, qy]), k=k)
        dist, idx = dist.reshape(len(qx), k), idx.reshape(len(qx), k)
        terms = np.hypot(qx[:, None] - ax[idx], qy[:, None] - ay[idx]) - ar[idx]
        best = np.argmin(terms, axis=1)
        dc, wc = terms[np.arange(len(qx)), best], idx[np.arange(len(qx)), best]
        far = np.nonzero(dist[:, -1] - r_max <= dc)[0] if k < len(ax) else []  # a disc beyond may win
        if len(far):
            for t, cand in zip(far, tree.query_ball_point(np.column_stack([qx[far], qy[far]]), dc[far] + r_max)):
                c = np.asarray(cand, dtype=np.intp)
                v = np.hypot(qx[t] - ax[c], qy[t] - ay[c]) - ar[c]
                j = int(np.argmin(v))
                if v[j] < dc[t]:
                    dc[t], wc[t] = v[j], c[j]
        d[a : a + chunk], which[a : a + chunk] = dc, wc
    return d, which


class Raster:
    """Cell-centre raster of the box with cells of about ``cell`` (internal units) a side."""

    def __init__(self, W, H, cell):
        self.W, self.H = W, H
        self.nx, self.ny = max(8, int(np.ceil(W / cell))), max(8, int(np.ceil(H / cell)))

    def cover(self, x, y, r):
        return covered(x, y, r, self.W, self.H, self.nx, self.ny)

    def centres(self):
        return ((np.arange(self.nx) + 0.5) * (self.W / self.nx), (np.arange(self.ny) + 0.5) * (self.H / self.ny))


def relax(
    xy,
    r,
    W,
    H,
    fixed=None,
    lo=None,
    hi=None,
    gtol=GTOL,
    maxiter=MAXITER_FIRST,
    tick=None,
    field=None,
    flo=None,
    fhi=None,
):
    """Minimise the harmonic overlap energy of specimen._relax (same pair stiffness, walls and
    soft virtual walls) with neighbour lists only; returns (centres, iterations).

    fixed = (centres (k, 2), radii (k,)) of fixed discs or None; lo/hi (m,) limits (+-inf
    allowed) on each centre's distance to the outline of the fixed discs (union of discs).
    The outline distance of a centre is the soft-min over its K_NEAREST nearest fixed discs,
    chosen when the neighbour lists are built (a disc farther away weighs < exp(-skin / TAU)).
    field (a RegionField) with flo/hi (m,): soft walls flo <= field(centre) <= fhi on a signed
    distance field (stiffness FIELD_STIFFNESS x 2 R), in place of or beside the outline's."""
    m = len(r)
    lo = np.full(m, -np.inf) if lo is None else lo
    hi = np.full(m, np.inf) if hi is None else hi
    skin = SKIN * float(r.mean())
    F = np.zeros((0, 2)) if fixed is None else np.asarray(fixed[0], float)
    rho = np.zeros(0) if fixed is None else np.asarray(fixed[1], float)
    ftree = cKDTree(F) if len(rho) else None
    walls = bool(np.isfinite(lo).any() or np.isfinite(hi).any()) and ftree is not None
    kn = min(K_NEAREST, len(rho))
    soft = TAU * np.log(kn + 1.0)
    nb = {}

    def build(P0):
        tree = cKDTree(P0)
        pr = tree.query_pairs(2.0 * float(r.max()) + skin, output_type="ndarray")
        i, j = (pr[:, 0], pr[:, 1]) if len(pr) else (np.zeros(0, int), np.zeros(0, int))
        keep = np.hypot(*(P0[i] - P0[j]).T) < r[i] + r[j] + skin
        i, j = i[keep], j[keep]
        ia = ka = np.zeros(0, int)
        if ftree is not None:
            sd = tree.sparse_distance_matrix(ftree, float(r.max() + rho.max()) + skin, output_type="ndarray")
            sel = sd["v"] < r[sd["i"]] + rho[sd["j"]] + skin
            ia, ka = sd["i"][sel].astype(int), sd["j"][sel].astype(int)
        ib, kb = np.zeros(0, int), np.zeros((0, max(kn, 1)), int)
        if walls:
            dk, kk = ftree.query(P0, k=kn)
            dk, kk = dk.reshape(m, kn), kk.reshape(m, kn)
            da0 = np.min(dk - rho[kk], axis=1)
            ib = np.flatnonzero((da0 < lo + skin + soft) | (da0 > hi - skin))
            kb = kk[ib]
        nb.update(
            P0=P0.copy(),
            i=i,
            j=j,
            kij=2.0 * r[i] * r[j] / (r[i] + r[j]),
            ia=ia,
            ka=ka,
            kak=2.0 * r[ia] * rho[ka] / (r[ia] + rho[ka]),
            ib=ib,
            kb=kb,
            idx=np.concatenate([i, j, ia]),
        )

    def fun(z):
        P = z.reshape(m, 2)
        if not nb or np.max(np.sum((P - nb["P0"]) ** 2, axis=1)) > (0.5 * skin) ** 2:
            build(P)
        i, j, ia, ka, ib, kb = (nb[k] for k in ("i", "j", "ia", "ka", "ib", "kb"))
        d = P[i] - P[j]
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
        dl = np.maximum(r[i] + r[j] - dist, 0.0)
        da = P[ia] - F[ka]
        dista = np.maximum(np.hypot(da[:, 0], da[:, 1]), 1e-12)
        dla = np.maximum(r[ia] + rho[ka] - dista, 0.0)
        e = 0.5 * (np.sum(nb["kij"] * dl * dl) + np.sum(nb["kak"] * dla * dla))
        f = (nb["kij"] * dl / dist)[:, None] * d
        fa = (nb["kak"] * dla / dista)[:, None] * da
        w = np.vstack([-f, f, -fa])
        g = np.column_stack([np.bincount(nb["idx"], w[:, c], m) for c in (0, 1)])
        if len(ib):
            Db = P[ib, None, :] - F[kb]
            dist_b = np.maximum(np.hypot(Db[..., 0], Db[..., 1]), 1e-12)
            s = dist_b - rho[kb]
            s0 = s.min(axis=1)
            ex = np.exp(-(s - s0[:, None]) / TAU)
            db = s0 - TAU * np.log(ex.sum(axis=1))
            u = np.sum((ex / ex.sum(axis=1)[:, None] / dist_b)[..., None] * Db, axis=1)
            under = np.maximum(lo[ib] - db, 0.0)
            over = np.maximum(db - hi[ib], 0.0)
            e += np.sum(r[ib] * (under**2 + over**2))
            g[ib] += (2.0 * r[ib] * (over - under))[:, None] * u
        if field is not None:
            D, gD = field(P)
            under = np.maximum(flo - D, 0.0)
            over = np.maximum(D - fhi, 0.0)
            e += FIELD_STIFFNESS * np.sum(r * (under**2 + over**2))
            g += (2.0 * FIELD_STIFFNESS * r * (over - under))[:, None] * gD
        return e, g.ravel()

    lb = np.column_stack([r, r]).ravel()
    ub = np.column_stack([W - r, H - r]).ravel()
    count = [0]

    def callback(_xk):
        count[0] += 1
        tick(count[0])

    with single_thread():
        res = minimize(
            fun,
            np.clip(xy.ravel(), lb, ub),
            jac=True,
            method="L-BFGS-B",
            bounds=Bounds(lb, ub),
            callback=callback if tick is not None else None,
            options={"maxiter": maxiter, "gtol": gtol, "ftol": 1e-12, "maxcor": 10},
        )
    return res.x.reshape(m, 2), int(res.nit)


def outline_distance(points, fixed):
    """Distance of points (n, 2) to the union of the fixed discs (exact: every disc whose
    surface is nearer than the K_NEAREST nearest centres' is among them when the radii of
    neighbouring fixed discs differ by less than their spacing); +inf without fixed discs."""
    if fixed is None or not len(fixed[1]):
        return np.full(len(points), np.inf)
    F, rho = fixed
    kn = min(K_NEAREST, len(rho))
    dk, kk = cKDTree(F).query(points, k=kn)
    return np.min(dk.reshape(len(points), kn) - rho[kk.reshape(len(points), kn)], axis=1)


def sample(rng, n, W, H, ok, batch=None):
    """n uniform centres in the box that pass ok(points) -> bool (rejection sampling)."""
    out, got = [], 0
    while got < n:
        c = rng.uniform([0.0, 0.0], [W, H], (batch or 2 * n + 16, 2))
        c = c[ok(c)]
        out.append(c)
        got += len(c)
    return np.vstack(out)[:n]


def _slope(porosity):
    """d(porosity)/d(ln g) of a relaxed packing, a first guess for the secant: below jamming
    (no overlap) p = 1 - g^2 phi gives -2 (1 - p); the dense 5 % packings measure about -0.7."""
    return -2.0 * (1.0 - porosity) if porosity >= 0.15 else -0.7


def pack(
    rng,
    W,
    H,
    r0,
    porosity,
    g0,
    *,
    fixed=None,
    w=0.0,
    ri=0.0,
    itz_porosity=0.0,
    cell=0.25,
    growth_range=(0.5, 2.0),
    tol=5e-4,
    maxevals=10,
    log=None,
    label="",
    opening=0.0,
    pockets=False,
    n_mortar=None,
):
    """Mortar discs (nominal radii r0, grown by one factor g) and, with w > 0, ITZ discs (radius
    ri) within w of the fixed discs' outline, relaxed and searched until the mortar region's
    porosity (box minus the fixed discs and the w band) is ``porosity`` within tol, and the ITZ
    band's is ``itz_porosity`` within max(2 tol, 0.6 x one disc's share) (its disc count from the band area, corrected after
    each relaxation). Internal units; returns a dict (centres, radii, g, n_itz, errors, counts).

    The porosity is measured on a raster of cells ~``cell`` a side (unbiased for randomly placed
    discs; its standard error falls as 1 / sqrt(disc count)); the secant steps on ln g start
    with ``_slope``; every relaxation starts from the previous one's centres."""
    t0, seen = time.perf_counter(), {"last": time.perf_counter(), "k": 0}
    pockets = bool(pockets and fixed is not None and len(fixed[1]) and w > 0 and opening > 0)
    R, mort_mask, itz_mask = (pocket_regions if pockets else regions)(W, H, cell, fixed, w, opening)
    field = RegionField(pocket_regions(W, H, 0.5 * cell, fixed, w, opening)[1], W, H) if pockets else None
    by_count = n_mortar is not None
    r_pool = np.asarray(r0, float)
    m_n = int(n_mortar) if by_count else len(r0)
    r0 = r_pool[:m_n]
    say = log if log is not None else (lambda *_: None)
    if fixed is not None and not len(fixed[1]):
        fixed = None
    cell_area = (W / R.nx) * (H / R.ny)
    n_i, pool = 0, np.zeros((0, 2))
    if w > 0 and ri > 0 and fixed is not None:
        n_i = int(round((1.0 - itz_porosity) * itz_mask.sum() * cell_area / (np.pi * ri * ri)))
        if pockets:
            pool = sample(
                rng,
                int(1.3 * n_i) + 64,
                W,
                H,
                lambda c: (outline_distance(c, fixed) > 0.5 * ri) & (field(c)[0] > 0.5 * ri),
            )
        else:
            pool = sample(
                rng,
                int(1.3 * n_i) + 64,
                W,
                H,
                lambda c: (lambda d: (d > 0.5 * ri) & (d < w - 0.5 * ri))(outline_distance(c, fixed)),
            )
    if pockets:

        def ok(c):
            return field(c)[0] < -0.5 * r_pool.max()
    elif fixed is None:

        def ok(c):
            return np.ones(len(c), bool)
    else:

        def ok(c):
            return outline_distance(c, fixed) > w + 0.5 * r0.max()

    m_pool = sample(rng, len(r_pool), W, H, ok)
    xy_m = m_pool[:m_n]
    say(
        f"  specimen{label}: {m_n} mortar + {n_i} ITZ discs placed, raster {R.nx} x {R.ny}, "
        f"{time.perf_counter() - t0:.0f} s"
    )

    def tick(it):
        now = time.perf_counter()
        if now - seen["last"] > 10.0:
            say(
                f"  specimen{label}: relaxation {seen['k'] + 1}, L-BFGS-B iteration {it}, "
                f"{m_n + n_i} free discs, {now - t0:.0f} s"
            )
            seen["last"] = now

    one_disc = np.pi * ri * ri / max(itz_mask.sum() * cell_area, 1e-300)  # ITZ porosity per disc
    tol_i = max(2.0 * tol, 0.6 * one_disc)
    one_mortar = np.pi * float(np.mean(r_pool**2)) / max(mort_mask.sum() * cell_area, 1e-300)
    tol_m = min(max(tol, 0.25 * one_mortar), 4 * tol) if by_count else tol
    xy, hist, iters = np.vstack([xy_m, pool[:n_i]]), [], 0
    g = 1.0 if by_count else float(np.clip(g0, *growth_range))
    best = None  # by count: the best relaxation is returned
    for k in range(2 * maxevals if by_count else maxevals):
        rr = np.concatenate([g * r0, np.full(n_i, ri)])
        lo = np.concatenate([w + g * r0 if n_i or w > 0 else np.full(m_n, -np.inf), np.full(n_i, -np.inf)])
        hi = np.concatenate([np.full(m_n, np.inf), np.full(n_i, w - ri)])
        seen["k"] = k
        walls = {}
        if pockets:
            lo, hi = np.full(len(rr), -np.inf), np.full(len(rr), np.inf)
            walls = dict(
                field=field,
                flo=np.concatenate([np.full(m_n, -np.inf), np.full(n_i, ITZ_WALL * ri)]),
                fhi=np.concatenate([-MORTAR_WALL * g * r0, np.full(n_i, np.inf)]),
            )
        xy, it = relax(
            xy, rr, W, H, fixed, lo, hi, maxiter=MAXITER_FIRST if k == 0 else MAXITER_WARM, tick=tick, **walls
        )
        iters += it
        cov = R.cover(xy[:, 0], xy[:, 1], rr)
        e_m = float(1.0 - cov[mort_mask].mean()) - porosity
        e_i = float(1.0 - cov[itz_mask].mean()) - itz_porosity if n_i else 0.0
        hist.append((m_n if by_count else g, e_m))
        say(
            f"  specimen{label}: relaxation {k + 1} ("
            + (f"{m_n} mortar discs" if by_count else f"growth {g:.4g}")
            + f", porosity {porosity + e_m:.4g}"
            + (f", ITZ {itz_porosity + e_i:.4g} with {n_i} discs" if n_i else "")
            + f", {it} iterations), {time.perf_counter() - t0:.0f} s"
        )
        if by_count and (best is None or max(abs(e_m) / tol_m, abs(e_i) / tol_i) < best[0]):
            best = (max(abs(e_m) / tol_m, abs(e_i) / tol_i), xy.copy(), rr.copy(), n_i, e_m, e_i)
        if abs(e_m) <= tol_m and abs(e_i) <= tol_i:
            break
        if n_i and abs(e_i) > tol_i:  # ITZ count: one disc ~ pi ri^2 of the band
            dn = int(round(e_i * itz_mask.sum() * cell_area / (np.pi * ri * ri)))
            if dn:
                n_new = int(np.clip(n_i + dn, 1, len(pool)))
                xy = np.vstack([xy[: m_n + min(n_i, n_new)], pool[n_i:n_new]]) if n_new > n_i else xy[: m_n + n_new]
                n_i = n_new
        if len(hist) >= 2 and hist[-1][1] != hist[-2][1] and hist[-1][0] != hist[-2][0]:
            (ga, ea), (gb, eb) = hist[-2], hist[-1]
            s = (eb - ea) / (np.log(gb) - np.log(ga))
            s = s if s < 0 else _slope(porosity)
        else:
            s = _slope(porosity)
        if not by_count:
            g = float(np.clip(g * np.exp(-e_m / s), *growth_range))
        elif abs(e_m) > tol_m:  # mortar count: a secant on ln(count)
            s = (
                s
                if len(hist) >= 2 and hist[-1][1] != hist[-2][1] and hist[-1][0] != hist[-2][0]
                else 0.5 * _slope(porosity)
            )
            n_new = int(np.clip(round(m_n * np.exp(-e_m / s)), 1, len(r_pool)))
            if n_new == m_n:
                n_new = int(np.clip(m_n + (1 if e_m > 0 else -1), 1, len(r_pool)))
            keep = xy[: min(m_n, n_new)]
            xy = np.vstack([keep, m_pool[m_n:n_new], xy[m_n:]]) if n_new > m_n else np.vstack([keep, xy[m_n:]])
            m_n, r0 = n_new, r_pool[:n_new]
    if by_count:
        _, xy, rr, n_i, e_m, e_i = best
    return dict(
        xy=xy,
        r=rr,
        g=1.0 if by_count else hist[-1][0],
        n_itz=n_i,
        e_m=e_m,
        e_i=e_i,
        evals=len(hist),
        iters=iters,
        cells=(R.nx, R.ny),
    )


def regions(W, H, cell, fixed, w, opening=0.0):
    """(raster, mortar mask, ITZ mask): the mortar region is farther than w from the outline of
    the fixed discs, the ITZ band within w of it and outside every fixed disc. opening > 0: the
    mortar region is opened by a disc of that radius (pockets between close aggregates that no
    mortar disc of that radius fits in belong to neither region)."""
    R = Raster(W, H, cell)
    if fixed is None or not len(fixed[1]):
        return R, np.ones((R.ny, R.nx), bool), np.zeros((R.ny, R.nx), bool)
    F, rho = fixed
    inside = R.cover(F[:, 0], F[:, 1], rho)
    band = R.cover(F[:, 0], F[:, 1], rho + w) if w > 0 else inside
    mortar = ~band
    if opening > 0:
        from scipy.ndimage import binary_opening

        k = int(round(opening / cell))
        yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
        mortar = binary_opening(mortar, structure=xx * xx + yy * yy <= k * k, border_value=1)
    return R, mortar, band & ~inside


def region_fractions(W, H, cell, fixed, w, opening=0.0, pockets=False):
    """(mortar, ITZ) area fractions of the box (regions, or pocket_regions with ``pockets``)."""
    _, mm, im = (pocket_regions if pockets else regions)(W, H, cell, fixed, w, opening)
    return float(mm.mean()), float(im.mean())


def pocket_regions(W, H, cell, fixed, w, opening):
    """(raster, mortar mask, ITZ mask) of a matrix whose narrow pockets are ITZ: the mortar
    region is the part farther than w from the fixed discs' outline that a disc of radius
    ``opening`` sweeps (erosion of the cells outside the band by the disc, then dilation, both
    by Euclidean distance transforms, the box's outside counting as free); the ITZ region is the
    rest outside the fixed discs (the bands and the pockets between close aggregates too narrow
    for that disc)."""

    R = Raster(W, H, cell)
    return (R,) + pocket_masks(W, H, R.nx, R.ny, fixed, w, opening)


def pocket_masks(W, H, nx, ny, fixed, w, opening):
    """(mortar, ITZ) masks [iy, ix] of pocket_regions on an nx x ny cell-centre raster."""
    from scipy.ndimage import distance_transform_edt

    F, rho = np.asarray(fixed[0], float), np.asarray(fixed[1], float)
    inside = covered(F[:, 0], F[:, 1], rho, W, H, nx, ny)
    free = ~covered(F[:, 0], F[:, 1], rho + w, W, H, nx, ny)
    h = (H / ny, W / nx)
    core = distance_transform_edt(free, sampling=h) > opening
    mortar = ((distance_transform_edt(~core, sampling=h) <= opening) & free) if core.any() else np.zeros_like(free)
    return mortar, ~inside & ~mortar


class RegionField:
    """Signed distance to a region of a raster (boolean mask [iy, ix] of the box W x H):
    negative inside, positive outside, the boundary half a cell beyond the last cell centre;
    bilinear between cell centres. field(points (n, 2)) -> (distance (n,), gradient (n, 2))."""

    def __init__(self, mask, W, H):
        from scipy.ndimage import distance_transform_edt

        self.ny, self.nx = mask.shape
        self.hx, self.hy = W / self.nx, H / self.ny
        s, half = (self.hy, self.hx), 0.5 * min(self.hx, self.hy)
        if not mask.any():
            self.D = np.full(mask.shape, np.inf)
            return
        inn = distance_transform_edt(mask, sampling=s)
        out = distance_transform_edt(~mask, sampling=s)
        self.D = np.where(mask, half - inn, out - half)

    def __call__(self, P):
        fx, fy = P[:, 0] / self.hx - 0.5, P[:, 1] / self.hy - 0.5
        i0 = np.clip(np.floor(fx).astype(np.int64), 0, self.nx - 2)
        j0 = np.clip(np.floor(fy).astype(np.int64), 0, self.ny - 2)
        tx, ty = np.clip(fx - i0, 0.0, 1.0), np.clip(fy - j0, 0.0, 1.0)
        D = self.D
        d00, d10, d01, d11 = D[j0, i0], D[j0, i0 + 1], D[j0 + 1, i0], D[j0 + 1, i0 + 1]
        val = (1 - tx) * (1 - ty) * d00 + tx * (1 - ty) * d10 + (1 - tx) * ty * d01 + tx * ty * d11
        gx = ((1 - ty) * (d10 - d00) + ty * (d11 - d01)) / self.hx
        gy = ((1 - tx) * (d01 - d00) + tx * (d11 - d10)) / self.hy
        return val, np.column_stack([gx, gy])
