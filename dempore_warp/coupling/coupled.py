"""The flow and the skeleton advanced together (docs/model.md §8).

Mechanics modes (``mechanics.mode``):
- ``none``: a rigid skeleton; the network is built once (from the DEM contact state after the
  held load, if any) and the flow alone is integrated.
- ``quasi_static``: after each flow step the VP pressures load the spheres, the DEM relaxes to
  equilibrium, and the network geometry (V, h, L) follows.
- ``dynamic``: the DEM runs its own steps with the current pressures; every
  ``coupling_interval`` DEM steps the geometry follows and the flow is sub-cycled over the same
  time (the paper's fully coupled explicit scheme).

Between remeshes the topology is kept: masses stay, the new volumes enter the EOS (the pressure
follows). A remesh (new Delaunay triangulation) happens when a bond breaks
(``rebuild_on_break``), when a sphere moved more than ``rebuild_displacement`` x the mean radius
since the last one, or when a triangle turned over; the phase masses are remapped by triangle
overlap areas (remap.py: conservative to round-off), the cumulative boundary masses carry over.
"""

from __future__ import annotations

import numpy as np

from ..flow import build_flow, set_masses
from ..flow.eos import update_pressure
from ..remap import remap_masses, remap_matrix, triangle_areas, triangle_overlaps
from .geometry import ContactMemory, skeleton_network, topology_valid


class SkeletonLost(RuntimeError):
    """The skeleton fell apart (a fragment left the specimen box): the network cannot follow it,
    so the coupled run ends there, with what was computed kept."""


def set_geometry(fm, fd, net):
    """Copy a network's V, h, L into a flow model of the same topology; the EOS gives the new
    pressures from the kept masses. Returns max |dV / V|."""
    dt_ = fm.precision.np_dtype
    v_old = fd.vp_volume.numpy().astype(np.float64)
    fm.throat_aperture.assign(net.throat_aperture.astype(dt_))
    fm.throat_length.assign(net.throat_length.astype(dt_))
    fm.face_aperture.assign(net.boundary_aperture.astype(dt_))
    fm.face_length.assign(net.boundary_length.astype(dt_))
    fd.vp_volume.assign(net.pore_volume.astype(dt_))
    update_pressure(fm, fd)
    return float(np.max(np.abs(net.pore_volume - v_old) / v_old)) if len(v_old) else 0.0


class CoupledFlow:
    """Flow on the network of a skeleton; ``advance_to(t)`` in the chosen mechanics mode.

    ``sealed_groups``, ``itz_discs``: build_network's, for every network of the skeleton
    (scene.sealed_groups and scene.itz_discs of the config and packing)."""

    def __init__(
        self,
        cfg,
        net_params,
        packing,
        depth,
        flow_params,
        make_runner,
        skeleton=None,
        sealed_groups=None,
        itz_discs=None,
    ):
        self.cfg, self.mc, self.params = cfg, cfg.mechanics, flow_params
        self.net_params, self.packing, self.depth = net_params, packing, depth
        self.make_runner = make_runner
        self.sealed_groups, self.itz_discs = sealed_groups, itz_discs
        self.skel = skeleton
        self.counters = {"geometry_updates": 0, "remeshes": 0, "max_volume_change": 0.0, "dem_steps": 0}
        self.contacts = ContactMemory()  # edges that stay virtual channels (geometry.skeleton_network)
        self.net = self._network(None, skeleton=skeleton) if skeleton is not None else None  # the DEM contact state
        if self.mc.mode == "none":
            self.skel = None  # rigid from here on: a scene models only what it needs

    def start(self, net=None):
        """Build the flow on ``net`` (or the skeleton's network) and the runner."""
        if net is not None:
            self.net = net
        self.fm, self.fd = build_flow(self.net, self.params, device=self.cfg.device, precision=self.cfg.precision)
        self.runner = self.make_runner(self.fm, self.fd)
        self._steps0 = self._retries0 = 0
        if self.skel is not None:
            self.skel.attach(self.net)
            self._mesh_x = np.stack(self.skel.centres(), 1)
            self._broken = self.skel.broken_bonds()
            self._dem_t0 = self.skel.d.time

    # ------------------------------------------------------------------ views
    @property
    def steps(self):
        return self._steps0 + self.runner.steps

    @property
    def retries(self):
        return self._retries0 + self.runner.retries

    def gauge_pressure(self):
        return self.fd.vp_pressure.numpy().astype(np.float64)

    # ------------------------------------------------------------------ solids -> fluid
    def _network(self, triangulation, pressure=None, skeleton=None):
        skel = skeleton or self.skel
        x, y = skel.centres()
        return skeleton_network(
            self.net_params,
            self.packing,
            self.depth,
            x,
            y,
            skel.contact_state(),
            gauge_pressure=pressure,
            triangulation=triangulation,
            memory=self.contacts,
            sealed_groups=self.sealed_groups,
            itz_discs=self.itz_discs,
        )

    def update_geometry(self):
        x, y = self.skel.centres()
        w, h = self.packing.width, self.packing.height
        out = np.flatnonzero(~((x > 0) & (x < w) & (y > 0) & (y < h)))
        if len(out):
            failed = self.counters.get("failed_at_s")
            raise SkeletonLost(
                f"t = {self.fd.time:.4g} s, DEM step {self.skel.d.step}: sphere {out[0]} at ({x[out[0]]:.4g}, "
                f"{y[out[0]]:.4g}) m left the {w:g} x {h:g} m specimen"
                + (f" (it failed at t = {failed:.4g} s)" if failed is not None else "")
                + f"; {len(out)} sphere(s) outside: the pore network cannot follow a fragment out of the box"
            )
        moved = float(np.max(np.hypot(x - self._mesh_x[:, 0], y - self._mesh_x[:, 1])))
        broken = self.skel.broken_bonds()
        remesh = (
            (self.mc.rebuild_on_break and broken != self._broken)
            or moved > self.mc.rebuild_displacement * float(np.mean(self.packing.r))
            or not topology_valid(self.net, x, y)
        )
        if remesh:
            self.remesh(self._network(None, None))
            self._broken = broken
        else:
            net = self._network((self.net.pore_triangle, self.net.pore_neighbors), self.gauge_pressure())
            dv = set_geometry(self.fm, self.fd, net)
            self.net = net
            self.runner.refresh_geometry()
            self.counters["max_volume_change"] = max(self.counters["max_volume_change"], dv)
        self.counters["geometry_updates"] += 1

    def remesh(self, new_net):
        """Move the flow onto a new triangulation: masses by overlap areas, balance carried."""
        old, fd = self.net, self.fd
        A = triangle_overlaps(old.node_coords, old.pore_triangle, new_net.node_coords, new_net.pore_triangle)
        phi = new_net.pore_area / triangle_areas(new_net.node_coords, new_net.pore_triangle)
        W = remap_matrix(A, pore_fraction=phi)  # mass goes where the new mesh has pore space
        ml, mg = (a.numpy().astype(np.float64) for a in (fd.vp_liquid_mass, fd.vp_gas_mass))
        q = self.gauge_pressure()
        ml_new, mg_new, qw = remap_masses(W, ml, mg, q)
        weight = np.asarray(W.sum(axis=0)).ravel()
        guess = self.fm.p0 + qw / np.maximum(weight, 1e-300)
        carried = (fd.boundary_mass.numpy().copy(), fd.clipped_mass.numpy().copy(), fd.initial_mass, fd.step, fd.time)
        steps, retries, dt = self.steps, self.retries, self.runner.dt
        self.net = new_net
        self.fm, self.fd = build_flow(new_net, self.params, device=self.cfg.device, precision=self.cfg.precision)
        set_masses(self.fm, self.fd, ml_new, mg_new, guess=guess)
        self.fd.boundary_mass.assign(carried[0])
        self.fd.clipped_mass.assign(carried[1])
        self.fd.initial_mass, self.fd.step, self.fd.time = carried[2], carried[3], carried[4]
        self.runner = self.make_runner(self.fm, self.fd, dt_init=dt)
        self._steps0, self._retries0 = steps, retries
        self.skel.attach(new_net)
        self._mesh_x = np.stack(self.skel.centres(), 1)
        self.counters["remeshes"] += 1

    # ------------------------------------------------------------------ the step
    def advance_to(self, t, callback=None):
        mode = self.mc.mode
        if mode == "none":
            self.runner.advance_to(t, callback)
            return
        while t - self.fd.time > 1e-12 * max(t, 1e-300):
            if mode == "quasi_static":
                self.runner.advance_to(min(t, self.fd.time + self.runner.dt), callback)  # one flow step
                self.skel.set_pressure(self.gauge_pressure())
                self.counters["dem_steps"] += self.skel.relax(self.mc.relax_max_steps, self.mc.relax_speed)
            else:  # dynamic: coupling_interval DEM steps, then the flow over the same time
                self.skel.set_pressure(self.gauge_pressure())
                try:
                    self.skel.advance(1)
                except FloatingPointError as e:
                    q = self.gauge_pressure()
                    k = int(np.argmax(np.abs(q)))
                    raise FloatingPointError(
                        f"{e}. Coupled (mechanics.mode: dynamic, t = {self.fd.time:.4g} s, {self.counters['remeshes']} "
                        f"remeshes): the largest pore pressure on the spheres is {q[k]:.3g} Pa (VP {k}); liquid-filled "
                        f"pores squeezed faster than they drain (fluid.liquid_compressibility = {self.cfg.fluid.liquid_compressibility:g}) "
                        f"push the spheres apart: lower load.flow_strain_rate or mechanics.coupling_interval"
                    ) from None
                self.counters["dem_steps"] += self.skel.runner.chunk
                if self.skel.drive_check():  # a specimen crushed during the flow: its plates stop
                    self.counters["failed_at_s"] = self.skel.d.time - self._dem_t0
                    self.counters["peak_stress_Pa"] = self.skel.drive_peak
                self.runner.advance_to(min(t, self.skel.d.time - self._dem_t0), callback)
            self.update_geometry()
            if callback is not None:
                callback()
