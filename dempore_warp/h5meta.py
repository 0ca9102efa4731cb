"""Attributes that make ``results.h5`` self-describing (docs/outputs-files.md).

Convention, on every dataset:

- ``units``: the SI unit as text (``"Pa"``, ``"m"``, ``"m^2"``, ``"m^3/s"``, ``"s"``, ``"N"``,
  ``"rad"``); ``"1"`` for a dimensionless number, a count, an index or a flag;
- ``description``: one sentence saying what the numbers are;
- enumerations (a small set of integer codes) also carry ``flag_values`` (the codes) and
  ``flag_meanings`` (one word per code, space-separated, in the order of the codes), the
  convention of the CF metadata standard.

Every group has a ``description``. The root keeps ``config`` (YAML), ``summary`` (JSON),
``dempore_warp_version`` and gains ``conventions``.
"""

from __future__ import annotations

import re

import numpy as np

CONVENTIONS = (
    "dempore_warp results: SI units in each dataset's 'units' attribute ('1' = dimensionless, count, "
    "index or flag), a 'description' on every dataset and group, integer codes explained by "
    "'flag_values' and 'flag_meanings' (CF style)"
)

CONTACT_STATES = {"flag_values": np.array([0, 1, 2], dtype=np.int8), "flag_meanings": "frictional bonded broken"}
BOOL_FLAG = {"flag_values": np.array([0, 1], dtype=np.int8), "flag_meanings": "false true"}
PHASES = {"flag_values": np.array([0, 1, 2], dtype=np.int32), "flag_meanings": "mortar aggregate ITZ"}

GROUPS = {
    "specimen": "the packing at rest: one entry per disc (sphere of the 2D model)",
    "curve": "the test's time series, one entry per record",
    "sorptivity_curve": "the sorptivity stage of a capillary run (dry start, gas vented): Hall's i(t)",
    "snapshots": "DEM states during a uniaxial test, one subgroup per snapshot (NN_name, in time order)",
    "maps": "per-VP fields at the map times, one subgroup t_<time in s>",
    "network": "the pore network at rest: virtual pores (VPs, Delaunay triangles) and channels (throats)",
    "fields": "steady Darcy fields, one subgroup ch_<value> per aperture factor",
    "sweep": "the permeability per aperture factor ch, one entry per value",
}

# dataset name -> (units, description[, extra attributes]); group-specific entries first ("group/name")
DATASETS = {
    # specimen
    "specimen/x": ("m", "disc centre, x coordinate"),
    "specimen/y": ("m", "disc centre, y coordinate"),
    "specimen/r": ("m", "disc radius"),
    "phase": ("1", "phase of each disc", PHASES),
    "clump": ("1", "aggregate (rigid clump) index of each disc, -1 for a free disc"),
    # uniaxial curve
    "curve/step": ("1", "DEM step of the record"),
    "curve/time": ("s", "simulated time"),
    "curve/strain": ("1", "axial strain: plate approach / initial plate gap (compression positive)"),
    "curve/stress": (
        "Pa",
        "axial stress: the mean of the two plates' forces / (width x depth t_z), compression positive",
    ),
    "curve/stress_top": ("Pa", "axial stress on the top plate (force / (width x t_z)), compression positive"),
    "curve/stress_bottom": ("Pa", "axial stress on the bottom plate (force / (width x t_z)), compression positive"),
    "curve/broken_bonds": ("1", "number of broken bonds so far"),
    "curve/balanced": (
        "1",
        "1 where the two plate forces agree within uniaxial.balance_tolerance (quasi-static "
        "record, eligible for the peak)",
        BOOL_FLAG,
    ),
    # flow curves (sorptivity, capillary)
    "time_s": ("s", "simulated time"),
    "absorbed_m": ("m", "absorbed depth i: absorbed liquid volume / inlet area (inlet side length x t_z)"),
    "front_m": ("m", "wetting front: distance from the inlet of the farthest VP with s >= 0.5"),
    "saturated_height_m": ("m", "saturated zone: distance from the inlet of the farthest VP with s >= s_wet"),
    "mean_saturation": (
        "1",
        "mean liquid fraction of the VPs (volume-weighted in capillary runs, the plain mean in sorptivity runs)",
    ),
    "saturated_fraction": ("1", "fraction of the VPs that are saturated (s >= s_wet)"),
    "pc_max_active_Pa": ("Pa", "largest capillary pressure among the menisci present at that time"),
    "pressure_max_Pa": ("Pa", "largest VP pressure (absolute)"),
    "steps": ("1", "flow time steps so far"),
    "wall_s": ("s", "wall-clock time since the start of the test"),
    "fitted": ("1", "1 for the samples of Hall's sorptivity fit i = S sqrt(t) + i0", BOOL_FLAG),
    # DEM snapshots
    "snapshots/step": ("1", "DEM step of the snapshot"),
    "snapshots/time": ("s", "simulated time of the snapshot"),
    "snapshots/x": ("m", "disc centre, x coordinate"),
    "snapshots/y": ("m", "disc centre, y coordinate"),
    "vx": ("m/s", "disc velocity, x component"),
    "vy": ("m/s", "disc velocity, y component"),
    "theta": ("rad", "disc rotation angle (counter-clockwise)"),
    "plate_y": ("m", "y of the bottom and the top plate"),
    "contact_i": ("1", "first disc of each contact (index into the specimen arrays)"),
    "contact_j": ("1", "second disc of each contact (index into the specimen arrays)"),
    "contact_state": (
        "1",
        "contact state: 0 frictional (made after t = 0), 1 intact cohesive bond, 2 broken bond",
        CONTACT_STATES,
    ),
    "contact_fn": ("N", "normal contact force, compression positive"),
    "contact_fs": ("N", "shear contact force"),
    "contact_rest_overlap": ("m", "rest overlap of the bond (stress-free at t = 0); 0 for frictional contacts"),
    # VP fields and network
    "pore_coords": ("m", "VP centroids (x, y), one row per VP"),
    "pore_triangle": ("1", "the three corner nodes of each VP triangle (rows of node_coords)"),
    "node_coords": ("m", "Delaunay nodes (x, y) the VP triangles refer to"),
    "pore_volume": ("m^3", "VP void volume"),
    "throat_conns": ("1", "the two VPs of each channel (rows of pore_coords)"),
    "throat_aperture": ("m", "channel aperture h"),
    "throat_reynolds": ("1", "channel Reynolds number rho v 2h / mu of the steady liquid flow, from the VP pressures"),
    "saturation": ("1", "liquid fraction s of each VP"),
    "saturated": ("1", "1 where the VP is saturated (s >= flow.s_wet)", BOOL_FLAG),
    "high_pressure": (
        "1",
        "1 where the VP is in the high hydraulic pressure zone (p >= capillary.high_pressure or the inlet pressure)",
        BOOL_FLAG,
    ),
    "pressure_Pa": ("Pa", "VP pressure (absolute)"),
    "capillary_pressure_Pa": ("Pa", "capillary pressure of the VP's menisci (0 where it holds none)"),
    "maps/time_s": ("s", "simulated time of the map"),
    # permeability
    "sweep/ch": ("1", "channel aperture factor ch"),
    "sweep/permeability_m2": ("m^2", "Darcy permeability kappa = Q mu L / (A dP), A = width x t_z"),
    "sweep/flow_rate_m3_per_s": ("m^3/s", "steady volumetric flow rate through the outlet"),
}

_SUFFIX_UNITS = (
    ("_m3_per_s", "m^3/s"),
    ("_m2", "m^2"),
    ("_m3", "m^3"),
    ("_Pa", "Pa"),
    ("_kg_s", "kg/s"),
    ("_m", "m"),
    ("_s", "s"),
)


def dataset_meta(path: str) -> dict:
    """{"units", "description", ...} of a dataset path such as ``snapshots/03_final/contact_state``.

    The most specific entry wins: ``<top group>/<name>``, then ``<name>``. A name not in the
    table gets the unit its suffix says (``_Pa``, ``_m``, ...) and no description.
    """
    parts = path.strip("/").split("/")
    name, top = parts[-1], parts[0]
    for key in (f"{top}/{name}", name):
        if key in DATASETS:
            units, desc, *extra = DATASETS[key]
            return {"units": units, "description": desc, **(extra[0] if extra else {})}
    units = next((u for suffix, u in _SUFFIX_UNITS if name.endswith(suffix)), "")
    return {"units": units} if units else {}


def group_description(path: str) -> str:
    """The description of a group path (``maps/t_1`` -> the map at t = 1 s)."""
    parts = path.strip("/").split("/")
    if len(parts) == 1:
        return GROUPS.get(parts[0], "")
    top, sub = parts[0], parts[-1]
    if top == "maps" and sub.startswith("t_"):
        return f"per-VP fields at t = {sub[2:]} s"
    if top == "fields" and sub.startswith("ch_"):
        return f"steady Darcy fields at ch = {sub[3:]}"
    if top == "snapshots":
        m = re.fullmatch(r"(\d+)_(.*)", sub)
        return f"DEM state {int(m[1])} ({m[2]})" if m else "DEM state"
    return ""


def annotate(f):
    """Write the attributes of every group and dataset of an open h5py File."""
    import h5py  # h5py: only when annotating a file (the names and units above need none)

    f.attrs["conventions"] = CONVENTIONS

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            for k, v in dataset_meta(name).items():
                obj.attrs[k] = v
        else:
            desc = group_description(name)
            if desc:
                obj.attrs["description"] = desc

    f.visititems(visit)
