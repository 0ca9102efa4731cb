"""Conservative remap of per-VP fluid masses between two pore-network meshes.

When discs move or bonds break the Delaunay mesh is rebuilt (``network.build_network``), and
the fluid state (liquid and gas mass per VP, kg) has to move from the old triangles to the new
ones without creating or losing mass. The remap is the first-order conservative one: the
content of old triangle i is assumed uniform over its area and handed to each new triangle j in
proportion to the exact overlap area |T_i ∩ T_j| (m^2). Both meshes tile the same box, so every
old triangle is covered by new ones and the weights of a row sum to 1; total mass is conserved
to round-off, and a uniform density stays uniform.

With ``pore_fraction`` (the new VPs' pore area / triangle area) the content goes to the new
triangles in proportion to the overlap *pore* area, |T_i ∩ T_j| x phi_j: the part of an old
triangle that a new triangle's discs fill gets nothing. Without it a liquid-filled VP remeshed
onto a triangle of less pore space is over-filled, and a stiff liquid (c_l = 1e-10 1/Pa) turns
1 % of excess mass into 1e8 Pa — which, pushed onto the spheres, blew a crushed specimen apart.

Units: SI (m, m^2, kg). numpy / scipy only.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix, diags
from scipy.spatial import cKDTree

_MAX_VERTS = 7  # a triangle clipped by 3 half-planes has at most 6 vertices; one spare


def _ccw(nodes, tris):
    """(nt, 3, 2) triangle vertices, reordered counter-clockwise (clipping needs CCW edges)."""
    v = np.asarray(nodes, dtype=np.float64)[np.asarray(tris, dtype=np.int64)]
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0.0
    v[cw] = v[cw][:, [0, 2, 1]]
    return v


def _candidate_pairs(a, b):
    """Index pairs (i, j) of triangles a[i], b[j] whose bounding boxes overlap.

    A cKDTree on the new centroids is queried, per old triangle, within (its centroid-to-vertex
    radius + the largest such radius of b): O(n log n) for meshes of similar triangle size,
    rather than testing all n_old * n_new pairs. The ball test is a superset; the exact
    bounding-box test then trims it.
    """
    ca, cb = a.mean(1), b.mean(1)
    ra = np.linalg.norm(a - ca[:, None], axis=2).max(1)
    rb = np.linalg.norm(b - cb[:, None], axis=2).max(1)
    hits = cKDTree(cb).query_ball_point(ca, ra + rb.max() * (1.0 + 1e-12), return_sorted=False)
    i = np.repeat(np.arange(len(a)), [len(h) for h in hits])
    j = np.fromiter((k for h in hits for k in h), dtype=np.int64, count=len(i))
    lo_a, hi_a, lo_b, hi_b = a.min(1), a.max(1), b.min(1), b.max(1)
    keep = np.all((lo_a[i] <= hi_b[j]) & (lo_b[j] <= hi_a[i]), axis=1)
    return i[keep], j[keep]


def _clip_area(p, q):
    """Area of p[k] ∩ q[k] for CCW triangles p, q (m, 3, 2), by vectorised Sutherland-Hodgman.

    The polygon (padded to _MAX_VERTS vertices, count per pair) is clipped against the three
    edges of q in turn. A vertex on an edge counts as inside, so coincident edges (the identity
    remap) keep the full triangle; each sign change emits the edge crossing. Coordinates are
    taken relative to p's first vertex so that the shoelace sum does not lose digits.
    """
    m = p.shape[0]
    origin = p[:, :1, :]
    q = q - origin
    poly = np.zeros((m, _MAX_VERTS, 2))
    poly[:, :3] = p - origin
    count = np.full(m, 3)
    rows = np.arange(m)[:, None]
    slot = np.arange(_MAX_VERTS)[None, :]
    for k in range(3):
        e0, e1 = q[:, k], q[:, (k + 1) % 3]
        t = e1 - e0
        d = t[:, None, 0] * (poly[..., 1] - e0[:, None, 1]) - t[:, None, 1] * (poly[..., 0] - e0[:, None, 0])
        valid = slot < count[:, None]
        nxt = np.where(slot + 1 < count[:, None], slot + 1, 0)
        dn, vn = d[rows, nxt], poly[rows, nxt]
        inside, inside_n = d >= 0.0, dn >= 0.0
        cross = valid & (inside != inside_n)
        s = np.where(cross, d / np.where(cross, d - dn, 1.0), 0.0)
        x = poly + s[..., None] * (vn - poly)
        cand = np.stack([poly, x], axis=2).reshape(m, 2 * _MAX_VERTS, 2)
        emit = np.stack([valid & inside, cross], axis=2).reshape(m, 2 * _MAX_VERTS)
        pos = np.cumsum(emit, axis=1) - 1
        r, c = np.nonzero(emit & (pos < _MAX_VERTS))
        poly = np.zeros_like(poly)
        poly[r, pos[r, c]] = cand[r, c]
        count = np.minimum(emit.sum(1), _MAX_VERTS)
    valid = slot < count[:, None]
    nxt = np.where(slot + 1 < count[:, None], slot + 1, 0)
    vn = poly[rows, nxt]
    w = np.where(valid, poly[..., 0] * vn[..., 1] - poly[..., 1] * vn[..., 0], 0.0)
    return np.maximum(0.5 * w.sum(1), 0.0)


def triangle_overlaps(old_nodes, old_tris, new_nodes, new_tris) -> csr_matrix:
    """A (n_old, n_new) csr: A[i, j] = area (m^2) of old triangle i ∩ new triangle j.

    old_nodes, new_nodes (n, 2) m; old_tris, new_tris (nt, 3) node ids, either orientation.
    Only pairs with overlapping bounding boxes are clipped; zero areas are not stored.
    """
    a, b = _ccw(old_nodes, old_tris), _ccw(new_nodes, new_tris)
    i, j = _candidate_pairs(a, b)
    area = _clip_area(a[i], b[j]) if len(i) else np.zeros(0)
    nz = area > 0.0
    return csr_matrix((area[nz], (i[nz], j[nz])), shape=(len(a), len(b)))


def remap_matrix(A, pore_fraction=None) -> csr_matrix:
    """W (n_old, n_new) csr: A (columns scaled by ``pore_fraction`` when given) with each row
    divided by its sum.

    Normalising by the row sum (not by the triangle's own area) makes every old triangle hand
    out exactly all of its content, whatever the round-off of the clipping: sum_j W[i, j] = 1.
    An old triangle that overlaps nothing cannot give its mass anywhere: ValueError.
    """
    A = csr_matrix(A, dtype=np.float64)
    if pore_fraction is not None:
        A = csr_matrix(A @ diags(np.asarray(pore_fraction, dtype=np.float64)))
    s = np.asarray(A.sum(axis=1)).ravel()
    bad = np.flatnonzero(~(s > 0.0))
    if bad.size:
        raise ValueError(
            f"remap_matrix: old triangle(s) {bad[:10].tolist()} overlap no new triangle (row sum 0); {bad.size} in all"
        )
    return csr_matrix(diags(1.0 / s) @ A)


def remap_masses(W, *masses):
    """New per-VP masses W.T @ m (kg, float64, (n_new,)) for each old array m (n_old,)."""
    out = []
    for k, m in enumerate(masses):
        m = np.asarray(m, dtype=np.float64).ravel()
        if m.shape[0] != W.shape[0]:
            raise ValueError(f"remap_masses: mass #{k} has {m.shape[0]} entries, W has {W.shape[0]} rows")
        out.append(np.asarray(W.T @ m, dtype=np.float64).ravel())
    return tuple(out)


def triangle_areas(nodes, tris):
    """(nt,) geometric areas (m^2) of the triangles ``tris`` of ``nodes``."""
    return _tri_area(_ccw(nodes, tris))


def _tri_area(v):
    """(nt,) areas of CCW triangles v (nt, 3, 2)."""
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def remap_networks(old_net, new_net, *masses):
    """Remap per-VP masses from old_net's triangles to new_net's (two ``PoreNetwork``s).

    Returns (new masses tuple, diagnostics). Diagnostics: area_old, area_new (m^2, triangle
    totals), overlap_total (sum of A), max_row_defect = max |rowsum(A) - area(old tri)| / area
    and max_col_defect (same for columns vs new triangles) before normalisation: ~1e-12 when
    both meshes tile the same box, larger if they do not (mass is still conserved then, but
    spread over the covered part only). Also n_pairs (stored overlaps).
    """
    for name, net in (("old_net", old_net), ("new_net", new_net)):
        if net.node_coords is None:
            raise ValueError(f"remap_networks: {name}.node_coords is None")
    A = triangle_overlaps(old_net.node_coords, old_net.pore_triangle, new_net.node_coords, new_net.pore_triangle)
    W = remap_matrix(A)
    ao = _tri_area(_ccw(old_net.node_coords, old_net.pore_triangle))
    an = _tri_area(_ccw(new_net.node_coords, new_net.pore_triangle))
    rs, cs = np.asarray(A.sum(1)).ravel(), np.asarray(A.sum(0)).ravel()
    diag = {
        "area_old": float(ao.sum()),
        "area_new": float(an.sum()),
        "overlap_total": float(rs.sum()),
        "max_row_defect": float(np.max(np.abs(rs - ao) / ao)),
        "max_col_defect": float(np.max(np.abs(cs - an) / an)),
        "n_pairs": int(A.nnz),
    }
    return remap_masses(W, *masses), diag
