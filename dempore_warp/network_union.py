"""Many pore networks as one (flow batching): the disjoint union that one flow model advances.

Independent specimens (seeds, or network parameters such as h0 or ch) have no channel between
them, so their networks side by side are one network whose Jacobian is block diagonal: one kernel
launch per flow stage advances them all, and one linear solve (LU or BiCGSTAB + AMG) solves
them all. That is what fills a GPU with the paper's 870-VP networks (a step of one costs about
as much as a step of 1e5 VPs there). What the worlds share is what the flow model holds as
scalars: the fluid, the flow options and the boundary conditions (``flow.build_flow``), and
one time step (the adaptive implicit dt is that of the hardest world).

Depth: the flow model has one depth t_z (``FlowModel.depth``), while a seed's t_z follows its
mean radius (``dem.depth_rule``). The union takes the first world's t_z and scales each
world's channel and face lengths by t_ref / t_z of its own world, so that every conductance
k = h^3 t_ref / (12 L') equals its own h^3 t_z / (12 L); the VP volumes are each world's own.
Lengths enter the flow only through k (fluxes.py), so the union's flow is each world's flow,
exactly. Per-world quantities that use t_z (areas, Reynolds numbers) take the world's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .network import PoreNetwork


@dataclass
class NetworkUnion:
    """The union ``net`` of ``worlds`` and which world each VP, throat and face belongs to."""

    net: PoreNetwork
    worlds: list
    pore_world: np.ndarray  # (np,) world of each VP
    throat_world: np.ndarray  # (nt,)
    face_world: np.ndarray  # (nb,)

    @property
    def n_worlds(self):
        return len(self.worlds)

    def per_world(self, values, where, mask=None):
        """Sum of ``values`` (over ``mask`` if given) per world; ``where``: 'pore' | 'throat' |
        'face', what the values belong to (each world's are contiguous: one world sums as numpy does)."""
        idx = {"pore": self.pore_world, "throat": self.throat_world, "face": self.face_world}[where]
        ends = np.searchsorted(idx, np.arange(self.n_worlds + 1))
        values = np.asarray(values, dtype=np.float64)
        out = np.zeros(self.n_worlds)
        for k in range(self.n_worlds):
            v = values[ends[k] : ends[k + 1]]
            out[k] = (v if mask is None else v[np.asarray(mask)[ends[k] : ends[k + 1]]]).sum()
        return out


def union_networks(nets) -> NetworkUnion:
    """The disjoint union of ``nets`` (PoreNetworks). One network is returned as it is."""
    nets = list(nets)
    if not nets:
        raise ValueError("union_networks: no network")
    W = len(nets)
    npo = np.array([n.n_pores for n in nets])
    nth = np.array([len(n.throat_conns) for n in nets])
    nfa = np.array([len(n.boundary_pore) for n in nets])
    pore_world = np.repeat(np.arange(W), npo)
    throat_world = np.repeat(np.arange(W), nth)
    face_world = np.repeat(np.arange(W), nfa)
    if W == 1:
        return NetworkUnion(nets[0], nets, pore_world, throat_world, face_world)
    off = np.concatenate([[0], np.cumsum(npo)[:-1]])
    t_ref = float(nets[0].depth)
    scale = [t_ref / float(n.depth) for n in nets]  # L' = L t_ref / t_z keeps k = h^3 t_z / (12 L)

    def cat(name, shift=None, factor=None):
        parts = []
        for k, n in enumerate(nets):
            a = np.asarray(getattr(n, name))
            if shift is not None:
                a = a + shift[k]
            if factor is not None:
                a = a * factor[k]
            parts.append(a)
        return np.concatenate(parts)

    union = PoreNetwork(
        pore_coords=cat("pore_coords"),
        pore_area=cat("pore_area"),
        pore_volume=cat("pore_volume"),
        pore_triangle=np.full((int(npo.sum()), 3), -1, dtype=np.int64),  # node ids belong to each world
        throat_conns=cat("throat_conns", shift=off),
        throat_length=cat("throat_length", factor=scale),
        throat_aperture=cat("throat_aperture"),
        throat_virtual=cat("throat_virtual"),
        throat_spheres=np.full((int(nth.sum()), 2), -1, dtype=np.int64),
        throat_gap=cat("throat_gap"),
        throat_sigma_e=cat("throat_sigma_e"),
        boundary_pore=cat("boundary_pore", shift=off),
        boundary_side=cat("boundary_side"),
        boundary_length=cat("boundary_length", factor=scale),
        boundary_aperture=cat("boundary_aperture"),
        boundary_virtual=cat("boundary_virtual"),
        depth=t_ref,
        width=max(float(n.width) for n in nets),
        height=max(float(n.height) for n in nets),
        info={"worlds": W},
    )
    return NetworkUnion(union, nets, pore_world, throat_world, face_world)
