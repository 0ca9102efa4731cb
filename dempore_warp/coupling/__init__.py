"""Two-way DEM / pore-network coupling (docs/model.md §8).

pressure_forces: VP pressure -> forces on the spheres of its triangle (Warp kernel)
skeleton:        the DEM specimen the flow runs in: preload by plates, relax, contact state
geometry:        skeleton -> network geometry (V, h, L) on a kept topology, or a rebuild
coupled:         the flow and the skeleton advanced together (mechanics none / quasi_static / dynamic)
"""
