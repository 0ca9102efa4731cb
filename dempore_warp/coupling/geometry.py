"""Solids -> fluid (MODEL.md 3, 5): the pore network of the skeleton's current state.

- The contact stress of a virtual channel is F_n / (pi R_min^2) from the DEM contact force minus
  the mean gauge pressure of the two VPs it joins (effective stress), floored at 0 [C].
- A channel whose bond broke and whose gap opened takes max(virtual at sigma_e = 0, actual), so
  its aperture is continuous when it opens.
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


def _face_third_node(net):
    """(nb,) the node of each boundary face's triangle farthest from the face's wall."""
    P = net.node_coords[net.pore_triangle[net.boundary_pore]]  # (nb, 3, 2)
    side = net.boundary_side
    dist = np.where(side[:, None] == 0, P[..., 1], 0.0)
    dist = np.where(side[:, None] == 1, net.height - P[..., 1], dist)
    dist = np.where(side[:, None] == 2, P[..., 0], dist)
    dist = np.where(side[:, None] == 3, net.width - P[..., 0], dist)
    k = np.argmax(dist, axis=1)
    return net.pore_triangle[net.boundary_pore, k]


def skeleton_network(net_params, packing, depth, x, y, contact_force, broken, gauge_pressure=None,
                     triangulation=None, contacts=None, sealed_groups=None, itz_discs=None):
    """PoreNetwork of the discs at (x, y) with the DEM contact forces ({(i, j): F_n}) and the
    effective-stress and broken-bond rules of the module doc. gauge_pressure: (np,) Pa of the
    VPs of ``triangulation`` (None: no pressure correction). ``contacts``: a set of sphere pairs
    (i < j) that were in contact when the run began; they stay virtual channels (their aperture
    follows the contact stress) until their bond breaks, so a bonded contact that the pressure
    opens by a picometre does not turn into an actual channel of aperture gamma x 1e-12 m [C].
    New contacts (gap <= the contact tolerance) are added to the set."""
    cf = contact_force if net_params.sigma_mode == "rest" else None
    net = build_network(x, y, packing.r, packing.width, packing.height, depth, net_params, contact_force=cf,
                        triangulation=triangulation, sealed_groups=sealed_groups, itz_discs=itz_discs)
    n = len(x)
    ta, tb = net.throat_spheres[:, 0], net.throat_spheres[:, 1]
    spheres = (ta < n) & (tb < n)
    keys = [(int(a), int(b)) for a, b in zip(ta, tb)]
    if contacts is not None:
        contacts.update(k for k, v in zip(keys, net.throat_virtual) if v)
        kept = np.array([k in contacts for k in keys], dtype=bool) & ~net.throat_virtual
        net.throat_virtual = net.throat_virtual | kept
        h_wall = virtual_aperture(net_params.wall_sigma_e, net_params)
        net.throat_aperture[kept & ~spheres] = h_wall
        # boundary faces: (third node, side) of a face whose disc touched the wall stays virtual
        third = _face_third_node(net)
        fkeys = [("face", int(a), int(b)) for a, b in zip(third, net.boundary_side)]
        contacts.update(k for k, v in zip(fkeys, net.boundary_virtual) if v)
        fk = np.array([k in contacts for k in fkeys], dtype=bool) & ~net.boundary_virtual
        net.boundary_virtual = net.boundary_virtual | fk
        net.boundary_aperture[fk] = h_wall
    pair = net.throat_virtual & spheres
    sigma = net.throat_sigma_e.copy()
    if cf is not None:
        rmin = np.minimum(packing.r[np.minimum(ta, n - 1)], packing.r[np.minimum(tb, n - 1)])
        fn = np.array([max(contact_force.get(k, 0.0), 0.0) for k in keys])
        sigma[pair] = fn[pair] / (np.pi * rmin[pair] ** 2)
    if gauge_pressure is not None and len(gauge_pressure) == net.n_pores:
        q = np.asarray(gauge_pressure, dtype=np.float64)
        c = net.throat_conns
        sigma[pair] = np.maximum(sigma[pair] - 0.5 * (q[c[pair, 0]] + q[c[pair, 1]]), 0.0)
    h = net.throat_aperture.copy()
    h[pair] = virtual_aperture(sigma[pair], net_params, net.throat_h0[pair])
    if broken:
        opened = np.array([k in broken for k in keys], dtype=bool) & (net.throat_gap > 0)
        h[opened] = np.maximum(virtual_aperture(0.0, net_params, net.throat_h0[opened]),
                               actual_aperture(net.throat_gap[opened], net_params))
        net.throat_virtual = net.throat_virtual & ~opened
        if contacts is not None:
            contacts.difference_update(k for k, o in zip(keys, opened) if o)
    net.throat_sigma_e, net.throat_aperture = sigma, h
    net.info["triangle_area_min"] = float(triangle_area(net.node_coords, net.pore_triangle).min())
    return net
