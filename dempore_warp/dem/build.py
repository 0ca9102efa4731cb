"""Turn a packing and the DEM settings into a ``DemModel`` and an initial ``DemState``.

Refuses what it cannot simulate (overlapping clump ids, a time step above the stability
limit, a packing with non-finite values) before any kernel runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .. import wp_runtime
from .compensated import split
from .contacts import build_contacts
from .types import CONTACT_BONDED, N_ERRORS, DemModel, DemState


@dataclass
class DemParams:
    """Contact-law and integration settings (SI); mirrors the ``dem`` config section, whose
    schema holds the defaults: build one with ``from_config`` (tests: from the schema's
    defaults, ``DemParams.from_config(DemConfig())``)."""

    young_modulus: float
    stiffness_ratio: float
    cohesion: float
    tensile_strength: float
    friction_angle_deg: float
    density: float
    damping: float
    dt: float | None
    dt_safety: float
    depth: float | None
    depth_rule: str
    bond_range: float
    aggregate_strength_ratio: float
    itz_strength_ratio: float
    rest_overlap_memory: bool
    contact_moments: bool
    rolling_stiffness_ratio: float
    rolling_strength_ratio: float
    skin: float
    max_contacts_per_sphere: int
    max_speed: float

    @classmethod
    def from_config(cls, dem_cfg) -> "DemParams":
        """The ``dem`` config section's values (every field is a key of it)."""
        return cls(**{k: getattr(dem_cfg, k) for k in cls.__dataclass_fields__})


MAX_CLOSE_PARTNERS = 6  # discs touching one disc in 2D (hexagonal ring)


def sphere_mass(r, density):
    return density * 4.0 / 3.0 * math.pi * np.asarray(r) ** 3


def critical_dt(r, mass, pairs, young):
    """Leap-frog stability bound min_i 2 sqrt(m_i / sum_j K_n,ij) (plate stiffness included)."""
    k_sum = 2.0 * young * r  # a plate contact
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        kn = 2.0 * young * r[a] * young * r[b] / (young * r[a] + young * r[b])
        k_sum = k_sum + np.bincount(a, kn, len(r)) + np.bincount(b, kn, len(r))
    return float(np.min(2.0 * np.sqrt(mass / k_sum)))


def default_depth(r, phase=None, rule="mean_diameter"):
    """t_z when ``dem.depth`` is null: the mean diameter (or radius) of the mortar (phase 0)
    spheres, so that the three specimens share one stress depth whatever their aggregate or ITZ
    spheres are."""
    r = np.asarray(r, float)
    if phase is not None and np.any(np.asarray(phase) == 0):
        r = r[np.asarray(phase) == 0]
    factors = {"mean_diameter": 2.0, "mean_radius": 1.0}
    if rule not in factors:
        raise ValueError(f"config key 'dem.depth_rule': got {rule!r}, allowed: {sorted(factors)}")
    return float(np.mean(factors[rule] * r))


PHASE_AGGREGATE, PHASE_ITZ = 1, 2  # specimen.py's phase codes (0 = mortar)


def sphere_strength_factor(n, phase, params):
    """(n,) factor on T_c and C_c of each sphere's bonds: ``aggregate_strength_ratio`` on the
    aggregate spheres, ``itz_strength_ratio`` on the ITZ spheres, 1 on the mortar. The contact law
    takes the min of a pair's two spheres' strengths (YADE's rule), so a ratio below 1 sets the
    strength of every bond that phase takes part in (aggregate-mortar: the interface) and one above
    1 raises only the bonds within the phase (ITZ-ITZ; a clump's own spheres are never bonded)."""
    factor = np.ones(n)
    if phase is None:
        return factor
    phase = np.asarray(phase)
    if phase.shape != (n,):
        raise ValueError(f"packing column 'phase' has {phase.size} values for {n} spheres")
    factor[phase == PHASE_AGGREGATE] = params.aggregate_strength_ratio
    factor[phase == PHASE_ITZ] = params.itz_strength_ratio
    return factor


def worst_case_dt(r, mass, young, partners=MAX_CLOSE_PARTNERS):
    """Stability bound for any later state: each sphere pressed by ``partners`` much larger ones
    (K_n -> 2 E r each) and a plate. A crushed specimen packs small spheres like this, so the
    initial-bond bound alone lets a collapse go unstable."""
    return float(np.min(2.0 * np.sqrt(mass / ((partners + 1) * 2.0 * young * r))))


# DemParams fields a batch may vary from one specimen to the next (they become per-sphere arrays or
# host-side numbers); every other field is one kernel constant shared by the whole batch
PER_SPECIMEN_PARAMS = (
    "young_modulus",
    "tensile_strength",
    "cohesion",
    "density",
    "depth",
    "depth_rule",
    "dt",
    "aggregate_strength_ratio",
    "itz_strength_ratio",
)
# the numeric ones a sweep or a batched calibration may set per specimen (not dt: the batch steps
# at the smallest of its specimens' dt)
SWEEPABLE_PARAMS = (
    "young_modulus",
    "tensile_strength",
    "cohesion",
    "density",
    "depth",
    "aggregate_strength_ratio",
    "itz_strength_ratio",
)


@dataclass
class SpecimenInput:
    """One specimen of a batch: sphere centres, radii, clump ids (-1 = free), its box and phases."""

    x: object
    y: object
    r: object
    clump: object
    width: float
    height: float
    phase: object = None


def _prepare(s: SpecimenInput, params: DemParams, index: int):
    """Host-side arrays and limits of one specimen (its own coordinates, clump ids 0..k-1)."""
    where = f"specimen {index}: " if index else ""
    x, y, r = (np.asarray(a, float) for a in (s.x, s.y, s.r))
    clump = np.asarray(s.clump, np.int32)
    for name, arr in (("x", x), ("y", y), ("r", r)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{where}packing column '{name}' has non-finite values")
    if np.any(r <= 0):
        raise ValueError(f"{where}packing column 'r' must be > 0 (min {r.min():g})")
    mass = sphere_mass(r, params.density)
    inertia = 0.4 * mass * r**2
    inv_mass, inv_inertia = 1.0 / mass, 1.0 / inertia

    # clumps: rigid bodies; members are moved by their clump
    clump_ids = np.unique(clump[clump >= 0])
    if len(clump_ids) and not np.array_equal(clump_ids, np.arange(len(clump_ids))):
        raise ValueError(f"{where}clump ids must be 0..k-1, got {clump_ids.tolist()}")
    members = np.concatenate([np.flatnonzero(clump == c) for c in clump_ids]) if len(clump_ids) else np.zeros(0, int)
    start = np.zeros(len(clump_ids) + 1, np.int64)
    offset = np.zeros((len(members), 2))
    c_x, c_mass, c_inertia = np.zeros((len(clump_ids), 2)), np.zeros(len(clump_ids)), np.zeros(len(clump_ids))
    k = 0
    for c in clump_ids:
        idx = np.flatnonzero(clump == c)
        mc = mass[idx].sum()  # member masses summed (their overlaps counted twice: a documented simplification)
        com = np.array([np.dot(mass[idx], x[idx]), np.dot(mass[idx], y[idx])]) / mc
        arm = np.stack([x[idx] - com[0], y[idx] - com[1]], axis=1)
        c_x[c], c_mass[c] = com, mc
        c_inertia[c] = np.sum(inertia[idx] + mass[idx] * np.sum(arm**2, axis=1))
        offset[k : k + len(idx)] = arm
        k += len(idx)
        start[c + 1] = k
    inv_mass[members] = 0.0
    inv_inertia[members] = 0.0

    # time step against the stability bound of the initial bonded network
    from scipy.spatial import cKDTree

    pairs = cKDTree(np.stack([x, y], 1)).query_pairs(2.0 * r.max() * params.bond_range, output_type="ndarray")
    if len(pairs):
        dist = np.hypot(x[pairs[:, 0]] - x[pairs[:, 1]], y[pairs[:, 0]] - y[pairs[:, 1]])
        pairs = pairs[dist < params.bond_range * (r[pairs[:, 0]] + r[pairs[:, 1]])]
    m_eff = mass.copy()  # clump members are as heavy as their clump for stability purposes
    for c in clump_ids:
        m_eff[clump == c] = c_mass[c]
    dt_crit = critical_dt(r, m_eff, pairs, params.young_modulus)
    dt_worst = worst_case_dt(r, m_eff, params.young_modulus)
    dt = params.dt if params.dt is not None else params.dt_safety * dt_worst
    if dt > dt_crit:
        raise ValueError(
            f"config key 'dem.dt': {where}{dt:g} s exceeds the leap-frog stability limit {dt_crit:.3g} s "
            f"of this packing (2 sqrt(m/sum K_n)); use dem.dt <= {params.dt_safety * dt_crit:.3g} or dem.dt: null"
        )
    n = len(r)
    strength = sphere_strength_factor(n, s.phase, params)
    return {
        "x": x,
        "y": y,
        "r": r,
        "clump": clump,
        "mass": mass,
        "inv_mass": inv_mass,
        "inv_inertia": inv_inertia,
        "young": np.full(n, params.young_modulus),
        "tensile": params.tensile_strength * strength,
        "cohesion": params.cohesion * strength,
        "clump_start": start,
        "clump_members": members,
        "clump_offset": offset,
        "clump_x": c_x,
        "clump_mass": c_mass,
        "clump_inertia": c_inertia,
        "n_clumps": len(clump_ids),
        "dt": dt,
        "dt_crit": dt_crit,
        "dt_worst": dt_worst,
        "depth": params.depth if params.depth is not None else default_depth(r, s.phase, params.depth_rule),
        "skin": params.skin * float(np.mean(r)),
        "plate_y": (float(np.min(y - r)), float(np.max(y + r))),
    }


def _shared_params(params_list):
    """The one DemParams whose kernel constants the batch uses; refuses a batch that varies one."""
    base = params_list[0]
    for k, p in enumerate(params_list[1:], 1):
        for name in DemParams.__dataclass_fields__:
            if name not in PER_SPECIMEN_PARAMS and getattr(p, name) != getattr(base, name):
                raise ValueError(
                    f"config key 'dem.{name}': specimen {k} has {getattr(p, name)!r}, specimen 0 "
                    f"{getattr(base, name)!r}; a batch shares it (batchable: {', '.join(PER_SPECIMEN_PARAMS)})"
                )
    return base


def world_layout(widths, heights, gap):
    """Offsets of the specimens of a batch, tiled in a square-ish grid ``gap`` apart, so that the
    hash grid keeps them apart; row-major from the origin."""
    cols = int(math.ceil(math.sqrt(len(widths))))
    pitch_x, pitch_y = max(widths) + gap, max(heights) + gap
    k = np.arange(len(widths))
    return np.stack([(k % cols) * pitch_x, (k // cols) * pitch_y], axis=1).astype(float)


def build_dem(x, y, r, clump, width, height, params: DemParams, device="cpu", precision="float64", phase=None):
    """Allocate the model and state of one specimen on ``device`` and create its bonds (t = 0,
    stress-free)."""
    return build_dem_batch([SpecimenInput(x, y, r, clump, width, height, phase)], [params], device, precision)


def build_dem_batch(specimens, params_list, device="cpu", precision="float64"):
    """Many independent specimens in one model: each is a *world* (``DemModel.world``) with its own
    plates; contacts never join two worlds, and every kernel launch advances all of them.

    The specimens are tiled apart in the plane (``DemModel.world_offset``). Per specimen may vary:
    the packing (seed, kind, size) and ``PER_SPECIMEN_PARAMS``; the time step is the smallest of
    the specimens' (each checked against its own stability limit)."""
    wp_runtime.init_warp()
    prec = wp_runtime.precision(precision)
    if len(specimens) != len(params_list) or not specimens:
        raise ValueError("build_dem_batch: one DemParams per specimen, at least one specimen")
    params = _shared_params(params_list)
    hosts = [_prepare(s, p, k) for k, (s, p) in enumerate(zip(specimens, params_list))]
    n_worlds = len(hosts)
    widths = np.array([float(s.width) for s in specimens])
    heights = np.array([float(s.height) for s in specimens])
    r_max = max(float(h["r"].max()) for h in hosts)
    skin = min(h["skin"] for h in hosts)
    query_radius = 2.0 * r_max * params.bond_range + skin
    gap = 0.0 if n_worlds == 1 else max(4.0 * query_radius, 0.25 * float(max(widths.max(), heights.max())))
    offsets = world_layout(widths, heights, gap)
    counts = np.array([len(h["r"]) for h in hosts])
    world_start = np.concatenate([[0], np.cumsum(counts)])
    n = int(world_start[-1])
    cat = lambda key: np.concatenate([h[key] for h in hosts])
    x = np.concatenate([h["x"] + o[0] for h, o in zip(hosts, offsets)])
    y = np.concatenate([h["y"] + o[1] for h, o in zip(hosts, offsets)])
    # clumps: ids, member lists and starts shifted by the earlier specimens' clumps and spheres
    clump_base = np.concatenate([[0], np.cumsum([h["n_clumps"] for h in hosts])])
    member_base = np.concatenate([[0], np.cumsum([len(h["clump_members"]) for h in hosts])])
    clump = np.concatenate([np.where(h["clump"] >= 0, h["clump"] + clump_base[k], -1) for k, h in enumerate(hosts)])
    members = np.concatenate([h["clump_members"] + world_start[k] for k, h in enumerate(hosts)])
    start = np.concatenate([[0]] + [h["clump_start"][1:] + member_base[k] for k, h in enumerate(hosts)])
    c_x = np.concatenate([h["clump_x"] + o for h, o in zip(hosts, offsets)]).reshape(-1, 2)
    plate_y = np.concatenate([np.array(h["plate_y"]) + o[1] for h, o in zip(hosts, offsets)])
    dt = min(h["dt"] for h in hosts)

    def sc(a):
        return wp.array(np.asarray(a, prec.np_dtype), dtype=prec.scalar, device=device)

    def v2(a):
        return wp.array(np.asarray(a, prec.np_dtype).reshape(-1, 2), dtype=prec.vec2, device=device)

    # float32 positions are compensated (compensated.py), from the packing's float64 coordinates
    # (in float64 the low parts are 0)
    compensated = int(prec.np_dtype == np.float32)

    def split2(a):
        return tuple(v2(part) for part in split(a, prec.np_dtype))

    def i32(a):
        return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)

    n_clumps = int(clump_base[-1])
    m = DemModel(
        device=device,
        precision=prec,
        n=n,
        max_contacts=int(params.max_contacts_per_sphere),
        dt=float(dt),
        depth=float(hosts[0]["depth"]),
        width=float(widths[0]),
        height=float(heights[0]),
        radius=sc(cat("r")),
        mass=sc(cat("mass")),
        inv_mass=sc(cat("inv_mass")),
        inv_inertia=sc(cat("inv_inertia")),
        young=sc(cat("young")),
        tensile=sc(cat("tensile")),
        cohesion=sc(cat("cohesion")),
        clump_of=i32(clump),
        stiffness_ratio=params.stiffness_ratio,
        tan_friction=math.tan(math.radians(params.friction_angle_deg)),
        damping=params.damping,
        rest_overlap_memory=int(bool(params.rest_overlap_memory)),
        rolling_stiffness=params.rolling_stiffness_ratio if params.contact_moments else 0.0,
        rolling_strength=params.rolling_strength_ratio,
        max_speed=params.max_speed,
        skin=skin,
        bond_range=params.bond_range,
        query_radius=query_radius,
        r_max=r_max,
        compensated=compensated,
        n_clumps=n_clumps,
        clump_start=i32(start),
        clump_members=i32(members),
        clump_offset=v2(cat("clump_offset")),
        clump_mass=sc(cat("clump_mass")),
        clump_inertia=sc(cat("clump_inertia")),
        n_worlds=n_worlds,
        world=i32(np.repeat(np.arange(n_worlds), counts)),
        world_start=world_start,
        world_offset=offsets,
        world_depth=np.array([h["depth"] for h in hosts]),
        world_width=widths,
        world_height=heights,
    )
    slots = n * m.max_contacts
    zeros_i = lambda: wp.zeros(slots, dtype=wp.int32, device=device)
    zeros_s = lambda k: wp.zeros(k, dtype=prec.scalar, device=device)
    x_hi, x_lo = split2(np.stack([x, y], 1))
    c_hi, c_lo = split2(c_x)
    p_hi, p_lo = split(plate_y, prec.np_dtype)
    d = DemState(
        x=x_hi,
        x_lo=x_lo,
        v=wp.zeros(n, dtype=prec.vec2, device=device),
        theta=zeros_s(n),
        omega=zeros_s(n),
        force=wp.zeros(n, dtype=prec.vec2, device=device),
        torque=zeros_s(n),
        x_at_build=wp.zeros(n, dtype=prec.vec2, device=device),
        grid_points=wp.zeros(n, dtype=prec.vec3, device=device),
        contact_j=i32(np.full(slots, -1)),
        contact_state=zeros_i(),
        contact_rest=zeros_s(slots),
        contact_fs=zeros_s(slots),
        contact_fn=zeros_s(slots),
        contact_moment=zeros_s(slots),
        next_j=zeros_i(),
        next_state=zeros_i(),
        next_rest=zeros_s(slots),
        next_fs=zeros_s(slots),
        next_moment=zeros_s(slots),
        clump_x=c_hi,
        clump_x_lo=c_lo,
        clump_v=wp.zeros(n_clumps, dtype=prec.vec2, device=device),
        clump_theta=zeros_s(n_clumps),
        clump_omega=zeros_s(n_clumps),
        plate_y=sc(p_hi),
        plate_lo=sc(p_lo),
        plate_v=zeros_s(2 * n_worlds),
        plate_force=zeros_s(2 * n_worlds),
        plate_force_sum=zeros_s(2 * n_worlds),
        errors=wp.zeros(N_ERRORS, dtype=wp.int32, device=device),
        max_disp=zeros_s(2),
    )
    # hash cells of about one query radius over the tiled extent (the grid hashes, so a cap only
    # puts more spheres in a cell)
    cell = max(query_radius, 1e-12)
    extent = float(max(offsets[:, 0].max() + widths.max(), offsets[:, 1].max() + heights.max()))
    dims = max(8, min(2048, int(math.ceil(extent / cell)) + 2))
    d.grid = wp.HashGrid(dims, dims, 1, device=device, dtype=prec.scalar)
    d.grid.reserve(n)
    build_contacts(m, d, initial=True)
    check_errors(m, d)
    d.counters["bonds_initial"] = int(np.sum(d.contact_state.numpy() == CONTACT_BONDED))
    d.counters["dt_critical"] = min(h["dt_crit"] for h in hosts)
    d.counters["dt_worst_case"] = min(h["dt_worst"] for h in hosts)
    d.counters["world_dt_critical"] = [h["dt_crit"] for h in hosts]
    return m, d


def check_errors(m, d):
    """Raise on any device-side error flag (table overflow, an intact bond lost)."""
    err = d.errors.numpy()
    if err[0]:
        raise RuntimeError(
            f"step {d.step}: a sphere has more than dem.max_contacts_per_sphere={m.max_contacts} "
            "neighbours in range; raise dem.max_contacts_per_sphere or lower dem.skin"
        )
    if err[1]:
        raise RuntimeError(f"step {d.step}: an intact bond left the neighbour range without breaking (raise dem.skin)")
    if err[2]:
        raise FloatingPointError(
            f"step {d.step}: sphere {err[2] - 1} has a non-finite position or velocity: the DEM diverged "
            f"(dem.dt = {m.dt:.3g} s; try dem.dt: null)"
        )
