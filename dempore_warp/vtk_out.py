"""VTK output for ParaView (pyvista), SI units throughout (m, m^2, m^3, Pa, s).

Four kinds of dataset, all 2D (z = 0) PolyData saved as ``.vtp``:

- spheres: a point cloud, point data ``radius``, ``phase``, ``velocity`` (+ extra fields);
- pores: the virtual-pore (VP) triangles of a ``PoreNetwork``, cell data ``pore_volume``,
  ``pore_area`` (+ fields);
- channels: one line per throat between the VP centroids, cell data ``aperture``, ``virtual``
  (int8), ``length`` (+ fields);
- contacts (DEM bonds and contacts): one line per contact between the two sphere centres, cell
  data ``state`` (0 frictional, 1 bonded, 2 broken), ``broken`` (int8), ``normal_force`` (N,
  compression positive), ``shear_force`` (N), ``rest_overlap`` (m), as YADE's VTKRecorder's
  interactions: threshold ``broken`` = 1 in ParaView to see the cracks.

A ``.pvd`` collection orders the files in time; its ``part`` attribute lets one time step hold
several datasets (spheres part 0, pores part 1, channels part 2, contacts part 3). Every file is written
atomically (a temporary name in the same folder, then ``os.replace``), so an interrupted run
never leaves a half-written file, and ``VtkSeries`` rewrites the ``.pvd`` after each step.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

PART_SPHERES, PART_PORES, PART_CHANNELS, PART_CONTACTS = 0, 1, 2, 3


# ----------------------------------------------------------------------------- helpers
def _xyz(xy):
    """(n, 2) -> (n, 3) float64 points with z = 0."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([xy, np.zeros(len(xy))])


def _as_field(name, values, n, what):
    """values as an array with first dimension n (bool -> int8); ValueError naming the field."""
    arr = np.asarray(values)
    if arr.ndim == 0 or arr.shape[0] != n:
        raise ValueError(f"{what} field {name!r}: expected length {n}, got shape {arr.shape}")
    if arr.dtype == bool:
        arr = arr.astype(np.int8)
    return arr


def _add_fields(data, fields, n, what):
    """Check every entry of fields (name -> array of length n), then store them in data."""
    checked = {str(k): _as_field(k, v, n, what) for k, v in (fields or {}).items()}
    for k, v in checked.items():
        data[k] = v


def pyvista_available():
    """Whether pyvista (the meshes' writer) can be imported, checked before a run that writes VTK."""
    return importlib.util.find_spec("pyvista") is not None


def _save_atomic(mesh, path):
    """Save a pyvista mesh to path via a temporary file of the same extension, then rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        mesh.save(tmp, binary=True)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _write_text_atomic(path, text):
    """Write text to path via a temporary file in the same folder, then rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


# ----------------------------------------------------------------------------- datasets
def sphere_cloud(x, y, r, phase, vx=None, vy=None, extra=None):
    """Point cloud of discs: centres (m) at z = 0, point data ``radius`` (m), ``phase`` and,
    when vx and vy (m/s) are given, ``velocity`` (n, 3). extra: dict name -> (n,) or (n, k)."""
    import pyvista as pv  # pyvista: optional, only for these meshes

    x = np.asarray(x, dtype=np.float64).ravel()
    n = x.shape[0]
    y = _as_field("y", np.asarray(y, dtype=np.float64).ravel(), n, "sphere")
    cloud = pv.PolyData(_xyz(np.column_stack([x, y])))
    cloud["radius"] = _as_field("radius", r, n, "sphere")
    cloud["phase"] = _as_field("phase", phase, n, "sphere")
    if (vx is None) != (vy is None):
        raise ValueError("sphere_cloud: give both vx and vy, or neither")
    if vx is not None:
        vx = _as_field("vx", np.asarray(vx, dtype=np.float64).ravel(), n, "sphere")
        vy = _as_field("vy", np.asarray(vy, dtype=np.float64).ravel(), n, "sphere")
        cloud["velocity"] = np.column_stack([vx, vy, np.zeros(n)])
    _add_fields(cloud.point_data, extra, n, "sphere")
    return cloud


def network_mesh(net, fields=None):
    """PolyData of the VP triangles of net (points: node_coords at z = 0, one triangle cell per
    pore) with cell data ``pore_volume`` (m^3), ``pore_area`` (m^2) and every entry of fields
    (dict name -> (n_pores,) or (n_pores, k) array; a wrong length raises ValueError)."""
    import pyvista as pv  # pyvista: optional, only for these meshes

    if net.node_coords is None:
        raise ValueError("network_mesh: the network has no node_coords")
    tris = np.asarray(net.pore_triangle, dtype=np.int64).reshape(-1, 3)
    faces = np.column_stack([np.full(len(tris), 3, dtype=np.int64), tris]).ravel()
    mesh = pv.PolyData(_xyz(net.node_coords), faces=faces)
    n = net.n_pores
    mesh.cell_data["pore_volume"] = _as_field("pore_volume", net.pore_volume, n, "pore")
    mesh.cell_data["pore_area"] = _as_field("pore_area", net.pore_area, n, "pore")
    _add_fields(mesh.cell_data, fields, n, "pore")
    return mesh


def channel_mesh(net, fields=None):
    """PolyData of the channels of net: points are the VP centroids at z = 0, one line cell per
    throat (throat_conns), cell data ``aperture`` (m), ``virtual`` (int8), ``length`` (m) and
    every entry of fields (dict name -> (n_throats,) or (n_throats, k) array; ValueError on a
    wrong length)."""
    import pyvista as pv  # pyvista: optional, only for these meshes

    conns = np.asarray(net.throat_conns, dtype=np.int64).reshape(-1, 2)
    lines = np.column_stack([np.full(len(conns), 2, dtype=np.int64), conns]).ravel()
    mesh = pv.PolyData(_xyz(net.pore_coords), lines=lines)
    n = net.n_throats
    mesh.cell_data["aperture"] = _as_field("aperture", net.throat_aperture, n, "channel")
    mesh.cell_data["virtual"] = np.asarray(net.throat_virtual).astype(np.int8).reshape(n)
    mesh.cell_data["length"] = _as_field("length", net.throat_length, n, "channel")
    _add_fields(mesh.cell_data, fields, n, "channel")
    return mesh


def contact_mesh(x, y, i, j, state, fn, fs=None, rest_overlap=None):
    """PolyData of DEM contacts: points are the sphere centres (m) at z = 0, one line cell per
    contact (i, j), cell data ``state`` (int8: 0 frictional, 1 bonded, 2 broken), ``broken``
    (int8), ``normal_force`` (N, compression positive) and, when given, ``shear_force`` (N)
    and ``rest_overlap`` (m)."""
    import pyvista as pv  # pyvista: optional, only for these meshes

    x = np.asarray(x, dtype=np.float64).ravel()
    n = x.shape[0]
    y = _as_field("y", np.asarray(y, dtype=np.float64).ravel(), n, "sphere")
    i, j = np.asarray(i, dtype=np.int64).ravel(), np.asarray(j, dtype=np.int64).ravel()
    m = i.shape[0]
    if j.shape[0] != m or (m and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n)):
        raise ValueError(f"contact_mesh: contact_i/contact_j must be {m} pairs of sphere indices in 0..{n - 1}")
    lines = np.column_stack([np.full(m, 2, dtype=np.int64), i, j]).ravel()
    mesh = pv.PolyData(_xyz(np.column_stack([x, y])), lines=lines)
    state = _as_field("state", np.asarray(state).astype(np.int8), m, "contact")
    mesh.cell_data["state"] = state
    mesh.cell_data["broken"] = (state == 2).astype(np.int8)
    mesh.cell_data["normal_force"] = _as_field("normal_force", np.asarray(fn, dtype=np.float64), m, "contact")
    if fs is not None:
        mesh.cell_data["shear_force"] = _as_field("shear_force", np.asarray(fs, dtype=np.float64), m, "contact")
    if rest_overlap is not None:
        mesh.cell_data["rest_overlap"] = _as_field(
            "rest_overlap", np.asarray(rest_overlap, dtype=np.float64), m, "contact"
        )
    return mesh


# ----------------------------------------------------------------------------- collections
def write_pvd(path, entries):
    """Write a ParaView collection (.pvd) atomically. entries: iterable of (time (s), part,
    file name relative to the .pvd's folder). Returns the path."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
    for t, part, fname in entries:
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"write_pvd: time of {fname!r} must be finite, got {t!r}")
        lines.append(f'    <DataSet timestep="{t!r}" part="{int(part)}" file={quoteattr(str(fname))}/>')
    lines += ["  </Collection>", "</VTKFile>"]
    return _write_text_atomic(path, "\n".join(lines) + "\n")


def write_sphere_series(folder, packing, snapshots, prefix="spheres"):
    """One ``<prefix>_NNN.vtp`` sphere cloud per (name, snapshot) plus ``<prefix>.pvd``; where the
    snapshot has its contacts (contact_i, contact_j, contact_state, contact_fn...), also
    ``contacts_NNN.vtp`` (:func:`contact_mesh`, part 3 of the same time step).

    packing gives r and phase; each snapshot dict gives time, x, y, vx, vy. Returns the .pvd path.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, (_name, snap) in enumerate(snapshots):
        cloud = sphere_cloud(snap["x"], snap["y"], packing.r, packing.phase, snap["vx"], snap["vy"])
        fname = f"{prefix}_{k:03d}.vtp"
        _save_atomic(cloud, folder / fname)
        entries.append((float(snap["time"]), PART_SPHERES, fname))
        if "contact_i" in snap:
            mesh = contact_mesh(
                snap["x"],
                snap["y"],
                snap["contact_i"],
                snap["contact_j"],
                snap["contact_state"],
                snap["contact_fn"],
                snap.get("contact_fs"),
                snap.get("contact_rest_overlap"),
            )
            cname = f"contacts_{k:03d}.vtp"
            _save_atomic(mesh, folder / cname)
            entries.append((float(snap["time"]), PART_CONTACTS, cname))
    return write_pvd(folder / f"{prefix}.pvd", entries)


class VtkSeries:
    """Time series of pores, channels and (optionally) spheres, for ParaView.

    Each ``add`` writes ``<prefix>_pores_NNN.vtp``, ``<prefix>_channels_NNN.vtp`` and, when
    spheres are given, ``<prefix>_spheres_NNN.vtp`` (NNN: index of the add call), then rewrites
    ``<prefix>.pvd``, so an interrupted run leaves a valid collection of the steps so far. Each
    step takes its own network (it may be remeshed between steps).
    """

    _SPHERE_KEYS = ("x", "y", "r", "phase", "vx", "vy")

    def __init__(self, folder, prefix="run"):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.prefix = str(prefix)
        self.entries: list[tuple[float, int, str]] = []
        self.n_steps = 0

    @property
    def pvd_path(self) -> Path:
        """Path of the ``.pvd`` collection."""
        return self.folder / f"{self.prefix}.pvd"

    def _spheres(self, spheres):
        """Sphere cloud from a dict with x, y, r, phase, optional vx, vy; other keys: extra."""
        missing = [k for k in ("x", "y", "r", "phase") if k not in spheres]
        if missing:
            raise ValueError(f"VtkSeries.add: spheres lacks {missing}")
        extra = {k: v for k, v in spheres.items() if k not in self._SPHERE_KEYS}
        return sphere_cloud(
            spheres["x"], spheres["y"], spheres["r"], spheres["phase"], spheres.get("vx"), spheres.get("vy"), extra
        )

    def add(self, time, net, pore_fields=None, channel_fields=None, spheres=None):
        """Write one step at time (s); returns {part name: path} of the files written.

        pore_fields / channel_fields: dicts name -> (n_pores,) / (n_throats,) arrays of this net.
        All meshes are built (and checked) before any file is written.
        """
        time = float(time)
        meshes = {}
        if spheres is not None:
            meshes["spheres"] = (PART_SPHERES, self._spheres(spheres))
        meshes["pores"] = (PART_PORES, network_mesh(net, pore_fields))
        meshes["channels"] = (PART_CHANNELS, channel_mesh(net, channel_fields))
        k = self.n_steps
        written = {}
        for name, (part, mesh) in meshes.items():
            fname = f"{self.prefix}_{name}_{k:03d}.vtp"
            written[name] = _save_atomic(mesh, self.folder / fname)
            self.entries.append((time, part, fname))
        self.n_steps += 1
        write_pvd(self.pvd_path, self.entries)
        return written
