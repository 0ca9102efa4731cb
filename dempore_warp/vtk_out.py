"""VTK output for ParaView (pyvista): spheres as points with radius, phase and velocity per
snapshot, and a ``.pvd`` collection that orders them in time."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_sphere_series(folder, packing, snapshots, prefix="spheres"):
    import pyvista as pv

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, (name, snap) in enumerate(snapshots):
        pts = np.stack([snap["x"], snap["y"], np.zeros_like(snap["x"])], 1)
        cloud = pv.PolyData(pts)
        cloud["radius"] = packing.r
        cloud["phase"] = packing.phase
        cloud["velocity"] = np.stack([snap["vx"], snap["vy"], np.zeros_like(snap["x"])], 1)
        fname = f"{prefix}_{k:03d}.vtp"
        cloud.save(folder / fname)
        entries.append((float(snap["time"]), fname))
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
    lines += [f'    <DataSet timestep="{t:.9g}" part="0" file="{f}"/>' for t, f in entries]
    lines += ["  </Collection>", "</VTKFile>"]
    (folder / f"{prefix}.pvd").write_text("\n".join(lines) + "\n")
    return folder / f"{prefix}.pvd"
