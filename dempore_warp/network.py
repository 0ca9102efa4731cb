"""Pore network of a 2D disc packing (docs/model.md §5) as flat numpy arrays.

A "pore" is a virtual pore (VP): one Delaunay triangle, its node at the centroid. A "throat" is
an interior channel: one per triangle edge shared by two VPs. A "boundary face" is a triangle
edge on the box boundary; it joins its VP to the reservoir of that side (the flow code decides
which sides are open). Units: SI (m, m^2, m^3, N, Pa, Pa s); conductances in m^3/(Pa s).

Named choices (docs/model.md §5)
- N1 wall nodes: the disc centres plus radius-0 nodes along the four box edges, corners
  included, ``round(edge / mean diameter)`` equal intervals per edge. The Delaunay hull is then
  the box: the triangles tile it exactly. Triangles of area <= 1e-12 x mean are dropped (none
  occur for discs inside the box); an edge left without its partner is closed.
- N2 VP area = triangle area - area covered by discs, by the sector rule:
  (a) each vertex disc covers its exact intersection with the triangle: the sector
      r^2 * angle / 2 minus the circular segment that reaches beyond the opposite edge;
  (b) that clipped segment is charged to the VP across the opposite edge (where the disc is not
      a vertex), so covered area is neither lost nor double counted;
  (c) two overlapping vertex discs share a lens, symmetric about their common edge: half of it
      is added back (inclusion-exclusion; triple overlaps are ignored);
  (d) the result is clamped to [0, triangle area] and floored at v_min_fraction x mean (of the
      clamped areas). Against a raster it is within ~0.3 % (total) for the 5 % and 20 % packings.
- N3 channels: length = centroid distance, floored at 1e-3 x mean length. Gap g of an edge:
  two discs: |c_i - c_j| - r_i - r_j (negative = overlap); a disc and a wall node: distance of
  the disc centre to that wall's line minus r (a corner node: the nearer of its two walls);
  two wall nodes (an interior edge across a corner): their distance.
- N4 apertures: g > contact_gap + 1e-12 x box size (round-off, e.g. of discs pressed on a
  wall): actual channel, h = gamma * ch * g. Otherwise virtual:
  h = h_inf + (h0 - h_inf) exp(-(beta * ch) * sigma_e / 1 MPa), sigma_e = max(F_n, 0) /
  (pi R_min^2); F_n from ``contact_force`` (sigma_mode "rest": stress-free bonds, missing pairs
  0 N) or F_n = K_n * overlap with K_n = 2 E Ra Rb / (Ra + Rb) (sigma_mode "geometric": the
  packing's prestress). A disc touching a wall is an interior contact against a rigid wall:
  "geometric" K_n = 2 E r times its wall overlap, "rest" sigma_e = wall_sigma_e (the network's
  walls carry no DEM force). The pore-pressure correction of sigma_e and the max(virtual,
  actual) rule for freshly broken bonds belong to the flow/coupling code (``virtual_aperture``
  is public for that). In the midplane reading a dense 2D packing has no open path (touching
  discs enclose every pore), so kappa hinges on virtual channels and on contact_gap; N8's layer
  reading opens the gaps.
- N5 boundary faces: aperture by N4 from the gap between the VP's third node and the wall;
  length = distance from the VP centroid to the face midpoint.
- N7 ITZ channels (optional): a channel with an ITZ disc takes ``itz_ch``, ``itz_h0`` and
  ``itz_contact_gap``, calibrated on the p = 20 % specimen (T6: the paper chose the ITZ's
  permeability, 10 x the mortar's, separately).
- N8 hydraulic geometry: "midplane" (the gaps of N3, contacts by N4) or "layer" (the discs
  read as a layer of spheres): the hydraulic gap of two discs is their gap + hydraulic_offset
  (a disc and a wall node: + offset / 2), every edge whose discs overlap by at least
  virtual_overlap is a virtual channel (N4's stress law), every other edge an actual channel
  gamma ch (hydraulic gap), floored at h_inf; VP storage (N2) stays the packing's void.
- N6 sealed groups (optional): no channel joins two discs of one group (the 12 discs of a rigid
  aggregate: the paper's aggregate is a barrier to the flow, not a porous cluster). VPs inside
  the aggregate keep their volume and no channel.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial import Delaunay

BOTTOM, TOP, LEFT, RIGHT = 0, 1, 2, 3
SIDE_NAMES = ("bottom", "top", "left", "right")
_SIGMA_MODES = ("rest", "geometric")
HYDRAULIC_GEOMETRIES = ("midplane", "layer")
_ROUND_OFF = 1e-12  # x box size: gaps this small are round-off (discs pressed on a wall)


@dataclass
class NetworkParams:
    """Channel-aperture law, hydraulic geometry and VP floors (SI). No defaults: the values come
    from the config schema (scene.network_params), so a run and a test use the same ones."""

    ch: float  # channel aperture factor: multiplies both gamma and beta
    gamma: float  # actual channels: h = gamma * ch * gap
    beta: float  # virtual channels, 1/MPa: exp(-(beta * ch) * sigma_e / 1e6)
    h_inf: float  # m, virtual aperture at infinite stress
    h0: float  # m, virtual aperture at zero stress
    contact_gap: float  # m: gap <= contact_gap -> in contact (virtual channel)
    v_min_fraction: float  # VP area floor / mean VP area
    sigma_mode: str  # "rest" | "geometric" (N4)
    young_modulus: float  # Pa, for sigma_mode "geometric"
    wall_sigma_e: float  # Pa, sigma_e of discs touching a wall (no overlap there)
    itz_h0: float | None  # m, h0 of channels with an ITZ disc (N7; None = h0)
    itz_contact_gap: float | None  # m, contact_gap of channels with an ITZ disc (None = contact_gap)
    itz_ch: float | None  # aperture factor of channels with an ITZ disc (N7; None = ch)
    hydraulic_geometry: str  # "midplane" | "layer" (N8)
    hydraulic_offset: float  # m, layer: hydraulic gap = mechanical gap + offset (two discs)
    virtual_overlap: float  # m, layer: a contact whose overlap reaches it is a virtual channel

    def __post_init__(self):
        if self.itz_ch is not None and not self.itz_ch > 0.0:
            raise ValueError(f"NetworkParams.itz_ch must be > 0, got {self.itz_ch!r}")
        for k in ("ch", "gamma", "h_inf", "h0", "young_modulus"):
            if not getattr(self, k) > 0.0:
                raise ValueError(f"NetworkParams.{k} must be > 0, got {getattr(self, k)!r}")
        for k in ("beta", "v_min_fraction", "contact_gap", "wall_sigma_e", "hydraulic_offset", "virtual_overlap"):
            if not getattr(self, k) >= 0.0:
                raise ValueError(f"NetworkParams.{k} must be >= 0, got {getattr(self, k)!r}")
        if self.h_inf > self.h0:
            raise ValueError(f"NetworkParams: h_inf ({self.h_inf}) must be <= h0 ({self.h0})")
        if self.hydraulic_geometry not in HYDRAULIC_GEOMETRIES:
            raise ValueError(
                f"NetworkParams.hydraulic_geometry: got {self.hydraulic_geometry!r}, allowed {HYDRAULIC_GEOMETRIES}"
            )
        if self.hydraulic_geometry == "layer" and self.virtual_overlap > self.hydraulic_offset:
            raise ValueError(
                f"NetworkParams.virtual_overlap ({self.virtual_overlap}) must be <= "
                f"hydraulic_offset ({self.hydraulic_offset}): a contact that is not virtual "
                "must have an open hydraulic gap"
            )
        if self.sigma_mode not in _SIGMA_MODES:
            raise ValueError(f"NetworkParams.sigma_mode: got {self.sigma_mode!r}, allowed {_SIGMA_MODES}")


@dataclass
class PoreNetwork:
    """VPs, channels and boundary faces (m, m^2, m^3). Node ids: spheres first, then walls."""

    pore_coords: np.ndarray  # (np, 2) VP centroid
    pore_area: np.ndarray  # (np,) void area, floored (N2)
    pore_volume: np.ndarray  # (np,) depth * pore_area
    pore_triangle: np.ndarray  # (np, 3) node ids
    throat_conns: np.ndarray  # (nt, 2) VP ids, i < j
    throat_length: np.ndarray  # (nt,)
    throat_aperture: np.ndarray  # (nt,) hydraulic aperture h
    throat_virtual: np.ndarray  # (nt,) bool: edge nodes in contact
    throat_spheres: np.ndarray  # (nt, 2) node ids of the edge
    throat_gap: np.ndarray  # (nt,) N3 gap, negative = overlap
    throat_sigma_e: np.ndarray  # (nt,) Pa, contact stress of virtual channels (0 for actual)
    boundary_pore: np.ndarray  # (nb,) VP id of each boundary face
    boundary_side: np.ndarray  # (nb,) 0 bottom, 1 top, 2 left, 3 right
    boundary_length: np.ndarray  # (nb,) centroid to face midpoint
    boundary_aperture: np.ndarray  # (nb,)
    boundary_virtual: np.ndarray  # (nb,) bool: third node touches the wall
    depth: float
    width: float
    height: float
    info: dict = field(default_factory=dict)
    node_coords: np.ndarray | None = None  # (n_nodes, 2) Delaunay nodes: sphere centres, then wall nodes
    pore_neighbors: np.ndarray | None = None  # (np, 3) VP across the edge opposite each vertex, -1 = none
    throat_h0: np.ndarray | None = None  # (nt,) zero-stress aperture of each channel (N7)
    boundary_node: np.ndarray | None = None  # (nb,) node id of each face's VP opposite the face (N5)
    throat_hydraulic_gap: np.ndarray | None = None  # (nt,) m, gap the apertures of actual channels use (N8)
    throat_ch: np.ndarray | None = None  # (nt,) aperture factor of each channel (N7)

    @property
    def n_pores(self) -> int:
        return int(self.pore_area.shape[0])

    @property
    def n_throats(self) -> int:
        return int(self.throat_length.shape[0])


# ----------------------------------------------------------------------------- apertures
def actual_aperture(gap, params: NetworkParams, ch=None):
    """h = gamma * ch * gap (m), for open gaps (m); ch: per channel (N7), default params.ch."""
    ch = params.ch if ch is None else np.asarray(ch, dtype=np.float64)
    return params.gamma * ch * np.asarray(gap, dtype=np.float64)


def virtual_aperture(sigma_e, params: NetworkParams, h0=None, ch=None):
    """h (m) of a contact under effective normal stress sigma_e (Pa; negative counts as 0);
    h0 and ch: the zero-stress aperture and the aperture factor, per channel (N7), default
    params.h0 and params.ch."""
    s = np.maximum(np.asarray(sigma_e, dtype=np.float64), 0.0)
    h0 = params.h0 if h0 is None else np.asarray(h0, dtype=np.float64)
    ch = params.ch if ch is None else np.asarray(ch, dtype=np.float64)
    return params.h_inf + (h0 - params.h_inf) * np.exp(-(params.beta * ch) * s / 1e6)


def _open_aperture(hgap, params: NetworkParams, ch=None):
    """Aperture (m) of channels that are not contacts, from their hydraulic gap (m): gamma ch gap;
    the layer geometry floors it at h_inf, the aperture of the most compressed contact."""
    h = actual_aperture(np.maximum(hgap, 0.0), params, ch)
    return np.maximum(h, params.h_inf) if params.hydraulic_geometry == "layer" else h


def _wall_sigma(params: NetworkParams, r, gap):
    """Contact stress (Pa) of discs (radii r, m) touching a wall at gap (m, negative = overlap):
    sigma_mode "geometric" as an interior contact, K_n = 2 E r (a rigid wall) times the overlap
    over pi r^2; "rest" (no DEM force on the walls of the network) ``wall_sigma_e``."""
    if params.sigma_mode == "geometric":
        r = np.asarray(r, dtype=np.float64)
        overlap = np.maximum(-np.asarray(gap, dtype=np.float64), 0.0)
        return np.where(r > 0, 2.0 * params.young_modulus * overlap / (np.pi * np.where(r > 0, r, 1.0)), 0.0)
    return np.full(np.shape(gap), params.wall_sigma_e, dtype=np.float64)


# ----------------------------------------------------------------------------- geometry
def wall_nodes(width, height, spacing):
    """Wall nodes (N1): (xy (m, 2), side membership (m, 4) bool), corners once, CCW order."""
    nx, ny = max(int(round(width / spacing)), 1), max(int(round(height / spacing)), 1)
    tx, ty = np.linspace(0.0, width, nx + 1), np.linspace(0.0, height, ny + 1)
    xy = np.concatenate(
        [
            np.stack([tx[:-1], np.zeros(nx)], 1),  # bottom, from (0, 0)
            np.stack([np.full(ny, width), ty[:-1]], 1),  # right, from (W, 0)
            np.stack([tx[::-1][:-1], np.full(nx, height)], 1),  # top, from (W, H)
            np.stack([np.zeros(ny), ty[::-1][:-1]], 1),
        ]
    )  # left, from (0, H)
    tol = 1e-12 * max(width, height)
    side = np.stack([xy[:, 1] <= tol, xy[:, 1] >= height - tol, xy[:, 0] <= tol, xy[:, 0] >= width - tol], 1)
    return xy, side


def _wall_distance(xy, width, height):
    """(m, 4) distance of points to the bottom, top, left and right wall lines."""
    return np.stack([xy[:, 1], height - xy[:, 1], xy[:, 0], width - xy[:, 0]], 1)


def _cross(a, b):
    """z component of the cross product of (n, 2) vectors."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _disc_wedge_area(a, b, r):
    """Area of disc(0, r) inside triangle(0, a, b) (a, b: (n, 2) relative to the centre)."""
    d = b - a
    A = np.einsum("ij,ij->i", d, d)
    B = np.einsum("ij,ij->i", a, d)
    disc = B * B - A * (np.einsum("ij,ij->i", a, a) - r * r)
    sq = np.sqrt(np.maximum(disc, 0.0))
    hit = disc > 0.0
    u1 = np.clip(np.where(hit, (-B - sq) / A, 0.0), 0.0, 1.0)
    u2 = np.where(hit, np.clip((-B + sq) / A, 0.0, 1.0), u1)
    p, q = a + u1[:, None] * d, a + u2[:, None] * d

    def sector(s, t):
        return 0.5 * r * r * np.arctan2(_cross(s, t), np.einsum("ij,ij->i", s, t))

    return np.abs(sector(a, p) + 0.5 * _cross(p, q) + sector(q, b))


def _lens_area(d, ra, rb):
    """Area common to two discs at centre distance d (0 when apart or nested)."""
    ok = (d < ra + rb) & (d > np.abs(ra - rb)) & (ra > 0) & (rb > 0)
    d, ra, rb = np.where(ok, d, 1.0), np.where(ok, ra, 1.0), np.where(ok, rb, 1.0)
    ca = np.clip((d * d + ra * ra - rb * rb) / (2 * d * ra), -1.0, 1.0)
    cb = np.clip((d * d + rb * rb - ra * ra) / (2 * d * rb), -1.0, 1.0)
    k = np.sqrt(np.maximum((-d + ra + rb) * (d + ra - rb) * (d - ra + rb) * (d + ra + rb), 0.0))
    return np.where(ok, ra * ra * np.arccos(ca) + rb * rb * np.arccos(cb) - 0.5 * k, 0.0)


def triangle_area(P, tris):
    """(nt,) area of the triangles tris (nt, 3) of the points P (n, 2)."""
    a, b, c = P[tris[:, 0]], P[tris[:, 1]], P[tris[:, 2]]
    return 0.5 * np.abs(_cross(b - a, c - a))


def void_area(P, R, tris, neighbors):
    """Void area (m^2) of each triangle by rule N2 (a)-(c), clamped to [0, triangle area].

    P (n, 2), R (n,) node centres and radii; tris (nt, 3); neighbors (nt, 3): triangle opposite
    vertex k, -1 for none (scipy.spatial.Delaunay convention). Returns (void, lost): lost is the
    covered area clipped across edges without a neighbour (m^2, 0 for discs inside the box).
    """
    area = triangle_area(P, tris)
    covered = np.zeros(len(tris))
    lost = 0.0
    for k in range(3):
        v, i, j = tris[:, k], tris[:, (k + 1) % 3], tris[:, (k + 2) % 3]
        a, b = P[i] - P[v], P[j] - P[v]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        sector = 0.5 * R[v] ** 2 * np.arccos(np.clip(cos, -1.0, 1.0))
        inside = _disc_wedge_area(a, b, R[v])
        covered += inside
        beyond, nb = np.maximum(sector - inside, 0.0), neighbors[:, k]
        np.add.at(covered, nb[nb >= 0], beyond[nb >= 0])  # (b)
        lost += float(beyond[nb < 0].sum())
        covered -= 0.5 * _lens_area(np.linalg.norm(P[j] - P[i], axis=1), R[i], R[j])  # (c)
    return np.clip(area - covered, 0.0, area), lost


def _edge_gap(P, R, side, a, b, width, height):
    """N3 gap (m) of the edges (a, b) (node ids); a disc facing a wall node sees a flat wall."""
    gap = np.linalg.norm(P[a] - P[b], axis=1) - R[a] - R[b]
    wa, wb = side[a].any(1), side[b].any(1)
    one = wa ^ wb
    wall, disc = np.where(wa, a, b)[one], np.where(wa, b, a)[one]
    dist = np.where(side[wall], _wall_distance(P[disc], width, height), np.inf).min(1)
    gap[one] = dist - R[disc]
    return gap


def _pair_forces(contact_force, i, j):
    """F_n (N, compression positive) of the sphere pairs (i, j) from a dict or a callable."""
    if contact_force is None or len(i) == 0:
        return np.zeros(len(i))
    if callable(contact_force):
        return np.broadcast_to(np.asarray(contact_force(i, j), dtype=np.float64), i.shape).copy()
    get = contact_force.get
    return np.array([get((p, q), get((q, p), 0.0)) for p, q in zip(i.tolist(), j.tolist())], dtype=np.float64)


def build_network(
    x,
    y,
    r,
    width,
    height,
    depth,
    params: NetworkParams,
    contact_force=None,
    triangulation=None,
    sealed_groups=None,
    itz_discs=None,
) -> PoreNetwork:
    """Pore network of discs (centres x, y, radii r: m) in the box [0, width] x [0, height].

    depth: t_z (m), turns VP areas into volumes. contact_force (sigma_mode "rest"): None, a dict
    {(i, j): F_n} (N, compression positive; either order; missing pairs 0 N) or a callable
    f(i, j) -> F_n taking int arrays of sphere ids (i < j) and returning an array.
    triangulation: None (a new Delaunay triangulation) or (pore_triangle, pore_neighbors) of an
    earlier network of the same nodes: the topology is kept (the VP, channel and face order too)
    and only the geometry follows the discs, as the coupling needs between two remeshes.
    sealed_groups: None or (n,) int group id per disc (-1 = none), e.g. the clump ids: an edge
    between two discs of one group is no channel (N6: a rigid aggregate is a barrier).
    itz_discs: None or (n,) bool, the ITZ discs: a channel with one of them takes the ITZ's
    h0 and contact gap (N7).
    """
    p = params
    if contact_force is not None and p.sigma_mode != "rest":
        raise ValueError(
            f"build_network: contact_force is used by sigma_mode 'rest' only, got sigma_mode {p.sigma_mode!r}"
        )
    x, y, r = (np.asarray(v, dtype=np.float64).ravel() for v in (x, y, r))
    n = x.shape[0]
    if n == 0 or y.shape[0] != n or r.shape[0] != n:
        raise ValueError(f"build_network: x, y, r need one equal, non-zero length ({n}, {y.shape[0]}, {r.shape[0]})")
    if not (np.all(r > 0) and depth > 0):
        raise ValueError("build_network: radii and depth must be > 0")
    if np.any((x <= 0) | (x >= width) | (y <= 0) | (y >= height)):
        raise ValueError("build_network: every sphere centre must lie strictly inside the box")
    spacing = 2.0 * float(r.mean())
    wxy, wside = wall_nodes(width, height, spacing)
    P = np.concatenate([np.stack([x, y], 1), wxy])
    R = np.concatenate([r, np.zeros(len(wxy))])
    side = np.concatenate([np.zeros((n, 4), dtype=bool), wside])
    if triangulation is None:
        dl = Delaunay(P)
        if dl.coplanar.size:
            raise ValueError(
                f"build_network: {len(dl.coplanar)} nodes left out of the Delaunay triangulation (duplicate centres?)"
            )
        # VPs: drop degenerate triangles, remap the neighbour table
        area = triangle_area(P, dl.simplices)
        live = area > 1e-12 * area.mean()
        new_id = np.where(live, np.cumsum(live) - 1, -1)
        tris = dl.simplices[live].astype(np.int64)
        nbr = dl.neighbors[live]
        nbr = np.where(nbr >= 0, new_id[nbr], -1)
    else:
        tris, nbr = (np.asarray(a, dtype=np.int64) for a in triangulation)
        if tris.max() >= len(P):
            raise ValueError("build_network: the triangulation names more nodes than there are")
        live = np.ones(len(tris), dtype=bool)
    void, lost = void_area(P, R, tris, nbr)
    floor = p.v_min_fraction * float(void.mean())
    pore_area = np.maximum(void, floor)
    centroid = P[tris].mean(1)

    # edges: (triangle t, opposite vertex k) -> nodes (a, b), neighbour o
    t = np.repeat(np.arange(len(tris)), 3)
    k = np.tile(np.arange(3), len(tris))
    a, b, o = tris[t, (k + 1) % 3], tris[t, (k + 2) % 3], nbr[t, k]
    interior = (o >= 0) & (t < o)
    n_sealed = 0
    if sealed_groups is not None:
        g = np.concatenate([np.asarray(sealed_groups, dtype=np.int64), np.full(len(wxy), -1)])
        sealed = interior & (g[a] >= 0) & (g[a] == g[b])
        n_sealed = int(sealed.sum())
        interior &= ~sealed
    face = (o < 0) & (side[a] & side[b]).any(1)
    a, b = np.minimum(a, b), np.maximum(a, b)

    # interior channels
    ti, to, ta, tb = t[interior], o[interior], a[interior], b[interior]
    order = np.lexsort((to, ti))
    ti, to, ta, tb = ti[order], to[order], ta[order], tb[order]
    gap = _edge_gap(P, R, side, ta, tb, width, height)
    touch = p.contact_gap + _ROUND_OFF * max(width, height)
    itz = np.zeros(len(P), dtype=bool)
    if itz_discs is not None:
        itz[:n] = np.asarray(itz_discs, dtype=bool)
    in_itz = itz[ta] | itz[tb]
    gap_itz = p.contact_gap if p.itz_contact_gap is None else p.itz_contact_gap
    h0 = np.where(in_itz, p.h0 if p.itz_h0 is None else p.itz_h0, p.h0)
    ch = np.where(in_itz, p.ch if p.itz_ch is None else p.itz_ch, p.ch)
    layer = p.hydraulic_geometry == "layer"
    if layer:  # N8: hydraulic gap = mechanical gap + offset / 2 per disc; virtual by overlap
        hgap = gap + 0.5 * p.hydraulic_offset * ((ta < n).astype(np.float64) + (tb < n))
        virtual = gap <= -p.virtual_overlap
    else:
        hgap = gap
        virtual = gap <= np.where(in_itz, gap_itz + _ROUND_OFF * max(width, height), touch)
    pair = virtual & (ta < n) & (tb < n)
    on_wall = virtual & ~pair
    Rmin = np.minimum(R[ta], R[tb])[pair]
    if p.sigma_mode == "geometric":
        Ra, Rb = R[ta][pair], R[tb][pair]
        force = 2.0 * p.young_modulus * Ra * Rb / (Ra + Rb) * np.maximum(-gap[pair], 0.0)
    else:
        force = _pair_forces(contact_force, ta[pair], tb[pair])
    sigma = np.zeros(len(gap))
    sigma[on_wall] = _wall_sigma(p, np.maximum(R[ta], R[tb])[on_wall], gap[on_wall])
    sigma[pair] = np.maximum(force, 0.0) / (np.pi * Rmin * Rmin)
    h = np.where(virtual, virtual_aperture(sigma, p, h0, ch), _open_aperture(hgap, p, ch))
    length = np.linalg.norm(centroid[ti] - centroid[to], axis=1)
    l_floor = 1e-3 * float(length.mean()) if len(length) else 0.0

    # boundary faces: the face's side is the one its two wall nodes share
    bt, fa, fb, third = t[face], a[face], b[face], tris[t[face], k[face]]
    bside = np.argmax(side[fa] & side[fb], axis=1)
    bgap = _wall_distance(P[third], width, height)[np.arange(len(bt)), bside] - R[third]
    if layer:
        bhgap = bgap + 0.5 * p.hydraulic_offset * (third < n)
        bvirt = bgap <= -p.virtual_overlap
    else:
        bhgap, bvirt = bgap, bgap <= touch
    bch = np.where(itz[third], p.ch if p.itz_ch is None else p.itz_ch, p.ch)
    bh = np.where(bvirt, virtual_aperture(_wall_sigma(p, R[third], bgap), p, ch=bch), _open_aperture(bhgap, p, bch))
    blen = np.linalg.norm(centroid[bt] - 0.5 * (P[fa] + P[fb]), axis=1)
    border = np.lexsort((bt, bside))

    info = {
        "n_spheres": n,
        "n_wall_nodes": len(wxy),
        "wall_node_spacing": spacing,
        "contact_tolerance": touch,
        "n_pores": len(tris),
        "n_degenerate_dropped": int((~live).sum()),
        "n_throats": len(ti),
        "n_actual": int((~virtual).sum()),
        "n_virtual": int(virtual.sum()),
        "n_boundary_faces": int(face.sum()),
        "n_boundary_faces_by_side": {s: int((bside == i).sum()) for i, s in enumerate(SIDE_NAMES)},
        "n_closed_edges": int(((o < 0) & ~face).sum()),
        "n_sealed_edges": n_sealed,
        "n_pores_zero_void": int((void <= 0.0).sum()),
        "n_pores_floored": int((void < floor).sum()),
        "pore_area_floor": floor,
        "void_area_total": float(void.sum()),
        "void_fraction": float(void.sum()) / (width * height),
        "covered_area_lost": lost,
        "throat_length_floor": l_floor,
        "n_throats_length_floored": int((length < l_floor).sum()),
        "params": asdict(p),
    }
    return PoreNetwork(
        pore_coords=centroid,
        pore_area=pore_area,
        pore_volume=depth * pore_area,
        pore_triangle=tris,
        throat_conns=np.stack([ti, to], 1),
        throat_length=np.maximum(length, l_floor),
        throat_aperture=h,
        throat_virtual=virtual,
        throat_spheres=np.stack([ta, tb], 1),
        throat_gap=gap,
        throat_sigma_e=sigma,
        boundary_pore=bt[border],
        boundary_side=bside[border].astype(np.int64),
        boundary_length=np.maximum(blen, l_floor)[border],
        boundary_aperture=bh[border],
        boundary_virtual=bvirt[border],
        depth=float(depth),
        width=float(width),
        height=float(height),
        info=info,
        node_coords=P,
        pore_neighbors=nbr,
        throat_h0=h0,
        boundary_node=third[border],
        throat_hydraulic_gap=hgap,
        throat_ch=ch,
    )


def network_from_packing(packing, params: NetworkParams, depth=None, contact_force=None) -> PoreNetwork:
    """build_network for a specimen.Packing; depth defaults to the mean diameter (docs/model.md §1)."""
    depth = 2.0 * float(np.mean(packing.r)) if depth is None else depth
    return build_network(packing.x, packing.y, packing.r, packing.width, packing.height, depth, params, contact_force)


# ----------------------------------------------------------------------------- flow data
def hydraulic_conductance(net: PoreNetwork, viscosity, depth=None):
    """Parallel-plate conductances depth * h^3 / (12 mu L) in m^3/(Pa s): (throats, faces)."""
    tz = net.depth if depth is None else depth
    g = tz * net.throat_aperture**3 / (12.0 * viscosity * net.throat_length)
    gb = tz * net.boundary_aperture**3 / (12.0 * viscosity * net.boundary_length)
    return g, gb


def _side_midpoint(net: PoreNetwork, s):
    w, h = net.width, net.height
    return [(0.5 * w, 0.0), (0.5 * w, h), (0.0, 0.5 * h), (w, 0.5 * h)][s]


def to_openpnm(net: PoreNetwork, viscosity, inlet_side=BOTTOM, outlet_side=TOP) -> dict:
    """OpenPNM-style dict of flat arrays (SI).

    Pores: the np VPs, then the inlet and the outlet reservoir (at the side midpoints).
    pore.coords (np+2, 3) m, z = 0; pore.volume m^3 and pore.area m^2 (reservoirs 0);
    pore.inlet, pore.outlet bool. Throats: the interior channels, then one per boundary face
    of the inlet / outlet side (VP -> reservoir); faces of the other sides are closed and left
    out. throat.conns (nt', 2) int; throat.aperture, throat.length m; throat.virtual bool;
    throat.hydraulic_conductance m^3/(Pa s) = depth * h^3 / (12 viscosity L), viscosity Pa s.
    """
    if inlet_side == outlet_side or not {inlet_side, outlet_side} <= {0, 1, 2, 3}:
        raise ValueError(
            f"to_openpnm: inlet_side {inlet_side!r} and outlet_side {outlet_side!r} must be two different sides in 0..3"
        )
    npo = net.n_pores
    g, gb = hydraulic_conductance(net, viscosity)
    conns, ap, ln, vi, gg = [net.throat_conns], [net.throat_aperture], [net.throat_length], [net.throat_virtual], [g]
    for res, s in ((npo, inlet_side), (npo + 1, outlet_side)):
        m = net.boundary_side == s
        conns.append(np.stack([net.boundary_pore[m], np.full(m.sum(), res)], 1))
        ap.append(net.boundary_aperture[m]), ln.append(net.boundary_length[m])
        vi.append(net.boundary_virtual[m]), gg.append(gb[m])
    coords = np.zeros((npo + 2, 3))
    coords[:npo, :2] = net.pore_coords
    coords[npo, :2], coords[npo + 1, :2] = _side_midpoint(net, inlet_side), _side_midpoint(net, outlet_side)
    inlet, outlet = np.zeros(npo + 2, dtype=bool), np.zeros(npo + 2, dtype=bool)
    inlet[npo], outlet[npo + 1] = True, True
    return {
        "pore.coords": coords,
        "pore.volume": np.concatenate([net.pore_volume, [0.0, 0.0]]),
        "pore.area": np.concatenate([net.pore_area, [0.0, 0.0]]),
        "pore.inlet": inlet,
        "pore.outlet": outlet,
        "throat.conns": np.concatenate(conns).astype(np.int64),
        "throat.aperture": np.concatenate(ap),
        "throat.length": np.concatenate(ln),
        "throat.hydraulic_conductance": np.concatenate(gg),
        "throat.virtual": np.concatenate(vi),
    }


def save_npz(net: PoreNetwork, path, viscosity, inlet_side=BOTTOM, outlet_side=TOP) -> None:
    """np.savez of to_openpnm(net, ...) (keys with dots, e.g. "throat.conns")."""
    np.savez(path, **to_openpnm(net, viscosity, inlet_side, outlet_side))


def grid_network(n_vps, params: NetworkParams, r=2.5e-4, seed=0):
    """A benchmark network of about n_vps VPs: a jittered square grid of n_vps / 2 equal discs
    of radius r, 2.2 r apart (open gaps of ~0.2 r, so every channel is actual)."""
    rng = np.random.default_rng(seed)
    side = max(int(np.sqrt(n_vps / 2.0)), 3)
    a = 2.2 * r
    jj, ii = np.divmod(np.arange(side * side), side)
    x = (ii + 0.5 + rng.uniform(-0.02, 0.02, side * side)) * a
    y = (jj + 0.5 + rng.uniform(-0.02, 0.02, side * side)) * a
    return build_network(x, y, np.full(side * side, r), side * a, side * a, 2 * r, params)
