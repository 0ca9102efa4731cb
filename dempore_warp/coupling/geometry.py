"""Solids -> fluid (docs/model.md §5, §8): the pore network of the skeleton's current state.

- The contact stress of a virtual channel is F_n / (pi R_min^2) from the DEM contact force minus
  the mean gauge pressure of the two VPs it joins (effective stress), floored at 0 [C].
- A channel whose bond broke and whose hydraulic gap opened takes max(virtual at sigma_e = 0,
  actual), so its aperture is continuous when it opens.
- On a kept topology (``triangulation``) the VP, channel and face order stays, so the flow state
  carries over as is; ``topology_valid`` says whether it may be kept (no triangle turned over or
  collapsed).
"""

from __future__ import annotations

import numpy as np

from ..network import actual_aperture, build_network, triangle_area, virtual_aperture


def _cross_z(P, tris):
    a, b, c = P[tris[:, 0]], P[tris[:, 1]], P[tris[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def topology_valid(net, x, y, min_area_fraction=1e-3):
    """True if every triangle of ``net`` keeps its orientation and more than
    ``min_area_fraction`` of its area at the sphere centres (x, y)."""
    P = np.array(net.node_coords, dtype=np.float64)
    n = len(x)
    orient0 = _cross_z(net.node_coords, net.pore_triangle)
    P[:n, 0], P[:n, 1] = x, y
    orient = _cross_z(P, net.pore_triangle)
    return bool(np.all(orient * np.sign(orient0) > min_area_fraction * np.abs(orient0)))


class ContactTable:
    """The DEM's occupied contacts as sorted pair codes, looked up for arrays of pairs at once:
    ``force(a, b)`` (compressive F_n, N; 0 for pairs without a contact or with a wall node) and
    ``broken(a, b)`` (a bond that broke). Pairs are (a, b) with a < b."""

    def __init__(self, i, j, fn, broken, n_spheres):
        self.n = int(n_spheres)
        code = np.asarray(i, dtype=np.int64) * self.n + np.asarray(j, dtype=np.int64)
        order = np.argsort(code)
        self.code, self.fn = code[order], np.asarray(fn, dtype=np.float64)[order]
        self.is_broken = np.asarray(broken, dtype=bool)[order]

    def _find(self, a, b):
        """(slot, found) of each pair; a pair with a wall node gets code -1 and is never found."""
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
        code = np.where((a < self.n) & (b < self.n), a * self.n + b, -1)
        if not len(self.code):
            return np.zeros(code.shape, dtype=np.int64), np.zeros(code.shape, dtype=bool)
        k = np.minimum(np.searchsorted(self.code, code), len(self.code) - 1)
        return k, self.code[k] == code

    def force(self, a, b):
        k, hit = self._find(a, b)
        return np.where(hit, self.fn[k], 0.0) if len(self.fn) else np.zeros(hit.shape)

    def broken(self, a, b):
        k, hit = self._find(a, b)
        return hit & self.is_broken[k] if len(self.is_broken) else hit

    def __call__(self, a, b):  # build_network's contact_force callable
        return self.force(a, b)


class ContactMemory:
    """Edges (node pairs) and boundary faces (node, side) that were contacts: they stay virtual
    channels until their bond breaks (``skeleton_network``). Codes: a * n_nodes + b for edges,
    4 * node + side for faces (the wall nodes are the same in every mesh)."""

    def __init__(self):
        self.edges = np.zeros(0, dtype=np.int64)
        self.faces = np.zeros(0, dtype=np.int64)

    @staticmethod
    def _keep(known, code, now):
        """(the known codes with the ones in contact now, which of ``code`` are known)."""
        known = np.union1d(known, code[now])
        return known, np.isin(code, known)


def skeleton_network(
    net_params,
    packing,
    depth,
    x,
    y,
    contacts_now,
    gauge_pressure=None,
    triangulation=None,
    memory=None,
    sealed_groups=None,
    itz_discs=None,
):
    """PoreNetwork of the discs at (x, y) with the DEM contacts (a ContactTable) and the
    effective-stress and broken-bond rules of the module doc. gauge_pressure: (np,) Pa of the
    VPs of ``triangulation`` (None: no pressure correction). ``memory`` (a ContactMemory): the
    edges and faces that were contacts stay virtual channels (their aperture follows the contact
    stress) until their bond breaks, so a bonded contact that the pressure opens by a picometre
    does not turn into an actual channel of aperture gamma x 1e-12 m [C]; new contacts are added."""
    cf = contacts_now if net_params.sigma_mode == "rest" else None
    net = build_network(
        x,
        y,
        packing.r,
        packing.width,
        packing.height,
        depth,
        net_params,
        contact_force=cf,
        triangulation=triangulation,
        sealed_groups=sealed_groups,
        itz_discs=itz_discs,
    )
    n = len(x)
    ta, tb = net.throat_spheres[:, 0], net.throat_spheres[:, 1]
    spheres = (ta < n) & (tb < n)
    if memory is not None:
        h_wall = virtual_aperture(net_params.wall_sigma_e, net_params)
        n_nodes = len(net.node_coords)
        memory.edges, known = memory._keep(memory.edges, ta * n_nodes + tb, net.throat_virtual)
        kept = known & ~net.throat_virtual
        net.throat_virtual = net.throat_virtual | kept
        net.throat_aperture[kept & ~spheres] = h_wall
        memory.faces, known = memory._keep(
            memory.faces, 4 * net.boundary_node + net.boundary_side, net.boundary_virtual
        )
        fk = known & ~net.boundary_virtual
        net.boundary_virtual = net.boundary_virtual | fk
        net.boundary_aperture[fk] = h_wall
    pair = net.throat_virtual & spheres
    sigma = net.throat_sigma_e.copy()
    if cf is not None:  # pairs kept virtual above have no stress from build_network yet
        rmin = np.minimum(packing.r[np.minimum(ta, n - 1)], packing.r[np.minimum(tb, n - 1)])
        sigma[pair] = np.maximum(cf.force(ta[pair], tb[pair]), 0.0) / (np.pi * rmin[pair] ** 2)
    if gauge_pressure is not None and len(gauge_pressure) == net.n_pores:
        q = np.asarray(gauge_pressure, dtype=np.float64)
        c = net.throat_conns
        sigma[pair] = np.maximum(sigma[pair] - 0.5 * (q[c[pair, 0]] + q[c[pair, 1]]), 0.0)
    h = net.throat_aperture.copy()
    h[pair] = virtual_aperture(sigma[pair], net_params, net.throat_h0[pair], net.throat_ch[pair])
    hgap = net.throat_hydraulic_gap
    opened = contacts_now.broken(ta, tb) & (hgap > 0)
    if opened.any():
        h[opened] = np.maximum(
            virtual_aperture(0.0, net_params, net.throat_h0[opened], net.throat_ch[opened]),
            actual_aperture(hgap[opened], net_params, net.throat_ch[opened]),
        )
        net.throat_virtual = net.throat_virtual & ~opened
        if memory is not None:
            memory.edges = np.setdiff1d(memory.edges, (ta * len(net.node_coords) + tb)[opened])
    net.throat_sigma_e, net.throat_aperture = sigma, h
    net.info["triangle_area_min"] = float(triangle_area(net.node_coords, net.pore_triangle).min())
    return net
