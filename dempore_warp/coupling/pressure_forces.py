"""Fluid -> solids (docs/model.md §8): each VP pushes on the arc of each of its spheres.

A uniform pressure p on the arc of a disc of radius r cut by the triangle's two edges at the
disc's vertex equals p t_z times the chord between the two cut points, normal to the chord and
through the centre (no torque). Around a sphere the chords of its triangles close a polygon, so a
uniform pressure gives no net force: only pressure differences push. Wall nodes carry no disc;
their share goes to the rigid boundary and is not applied. A reservoir pushes on the spheres of
the boundary VPs through those VPs' pressures (a face's VP sits at about the reservoir's
pressure) [C]. Overlaps of neighbouring discs are ignored (the arc is taken whole) [C].
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def node_xy(k: int, n_spheres: int, x: wp.array(dtype=Any), wall_xy: wp.array(dtype=Any)):
    if k < n_spheres:
        return x[k]
    return wall_xy[k - n_spheres]


@wp.kernel
def vp_pressure_forces(
    # Model:
    pore_nodes: wp.array(dtype=wp.int32),  # (3 np,) node ids of each VP's triangle
    n_spheres: int,
    wall_xy: wp.array(dtype=Any),  # (n_wall,) vec2, fixed wall nodes
    radius: wp.array(dtype=Any),
    depth: Any,
    # Data in:
    x: wp.array(dtype=Any),
    vp_pressure: wp.array(dtype=Any),  # (np,) gauge Pa
    # Data out:
    force: wp.array(dtype=Any),
):
    t = wp.tid()
    p = vp_pressure[t]
    for k in range(3):
        a = pore_nodes[3 * t + k]
        if a < n_spheres:
            b = pore_nodes[3 * t + (k + 1) % 3]
            c = pore_nodes[3 * t + (k + 2) % 3]
            xa = x[a]
            e1 = wp.normalize(node_xy(b, n_spheres, x, wall_xy) - xa)
            e2 = wp.normalize(node_xy(c, n_spheres, x, wall_xy) - xa)
            chord = (e2 - e1) * radius[a]
            nrm = type(chord)(-chord[1], chord[0])
            # the force points from the VP into the disc: against the bisector e1 + e2
            if wp.dot(nrm, e1 + e2) > type(p)(0.0):
                nrm = -nrm
            wp.atomic_add(force, a, nrm * (p * depth))


class PressureLoad:
    """Device arrays of one network's triangles and its VP pressures, and the launch that adds
    their forces to the DEM (``external`` of DemRunner). ``set_network`` swaps the triangles
    after a remesh (the runner's graphs must then be reset); ``set_pressure`` copies new
    gauge pressures in (captured graphs see the new values)."""

    def __init__(self, dem_model, node_coords, pore_triangle, pressure=None):
        self.m = dem_model
        self.set_network(node_coords, pore_triangle)
        if pressure is not None:
            self.set_pressure(pressure)

    def set_network(self, node_coords, pore_triangle):
        m = self.m
        prec = m.precision
        walls = np.asarray(node_coords, dtype=np.float64)[m.n :]
        self.n_pores = len(pore_triangle)
        self.nodes = wp.array(np.asarray(pore_triangle, dtype=np.int32).ravel(), dtype=wp.int32, device=m.device)
        self.wall_xy = wp.array(walls.astype(prec.np_dtype).reshape(-1, 2), dtype=prec.vec2, device=m.device)
        self.pressure = wp.zeros(self.n_pores, dtype=prec.scalar, device=m.device)

    def set_pressure(self, gauge):
        self.pressure.assign(np.asarray(gauge, dtype=np.float64).astype(self.m.precision.np_dtype))

    def __call__(self, m, d):
        p = m.precision
        wp.launch(
            vp_pressure_forces,
            self.n_pores,
            inputs=[self.nodes, m.n, self.wall_xy, m.radius, p.s(m.depth), d.x, self.pressure],
            outputs=[d.force],
            device=m.device,
        )
