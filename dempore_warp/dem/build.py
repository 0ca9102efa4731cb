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
from .contacts import build_contacts
from .types import CONTACT_BONDED, N_ERRORS, DemModel, DemState


@dataclass
class DemParams:
    """Contact-law and integration settings (SI); mirrors the ``dem`` config section."""

    young_modulus: float = 16.8e9
    stiffness_ratio: float = 0.20
    cohesion: float = 180e6
    tensile_strength: float = 28e6
    friction_angle_deg: float = 18.0
    density: float = 2600.0
    damping: float = 0.20
    dt: float | None = 5e-8
    dt_safety: float = 0.3
    depth: float | None = None
    depth_rule: str = "mean_diameter"
    bond_range: float = 1.0
    rest_overlap_memory: bool = True
    contact_moments: bool = False
    rolling_stiffness_ratio: float = 2.0
    rolling_strength_ratio: float = 0.0
    skin: float = 0.1
    max_contacts_per_sphere: int = 16
    max_speed: float = 100.0

    @classmethod
    def from_config(cls, dem_cfg) -> "DemParams":
        names = cls.__dataclass_fields__
        return cls(**{k: getattr(dem_cfg, k) for k in names if hasattr(dem_cfg, k)})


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


def worst_case_dt(r, mass, young, partners=MAX_CLOSE_PARTNERS):
    """Stability bound for any later state: each sphere pressed by ``partners`` much larger ones
    (K_n -> 2 E r each) and a plate. A crushed specimen packs small spheres like this, so the
    initial-bond bound alone lets a collapse go unstable."""
    return float(np.min(2.0 * np.sqrt(mass / ((partners + 1) * 2.0 * young * r))))


def build_dem(x, y, r, clump, width, height, params: DemParams, device="cpu", precision="float64", phase=None):
    """Allocate the model and state on ``device`` and create the bonds (t = 0, stress-free)."""
    wp_runtime.init_warp()
    prec = wp_runtime.precision(precision)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    r = np.asarray(r, float)
    clump = np.asarray(clump, np.int32)
    n = len(r)
    for name, arr in (("x", x), ("y", y), ("r", r)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"packing column '{name}' has non-finite values")
    if np.any(r <= 0):
        raise ValueError(f"packing column 'r' must be > 0 (min {r.min():g})")
    mass = sphere_mass(r, params.density)
    inertia = 0.4 * mass * r**2
    inv_mass = 1.0 / mass
    inv_inertia = 1.0 / inertia

    # clumps: rigid bodies; members are moved by their clump
    clump_ids = np.unique(clump[clump >= 0])
    if len(clump_ids) and not np.array_equal(clump_ids, np.arange(len(clump_ids))):
        raise ValueError(f"clump ids must be 0..k-1, got {clump_ids.tolist()}")
    members = np.concatenate([np.flatnonzero(clump == c) for c in clump_ids]) if len(clump_ids) else np.zeros(0, int)
    start = np.zeros(len(clump_ids) + 1, np.int32)
    offset = np.zeros((len(members), 2))
    c_x = np.zeros((len(clump_ids), 2))
    c_mass = np.zeros(len(clump_ids))
    c_inertia = np.zeros(len(clump_ids))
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

    depth = params.depth if params.depth is not None else default_depth(r, phase, params.depth_rule)
    r_mean = float(np.mean(r))
    skin = params.skin * r_mean
    query_radius = 2.0 * r.max() * params.bond_range + skin

    # time step against the stability bound of the initial bonded network
    from scipy.spatial import cKDTree

    pairs = cKDTree(np.stack([x, y], 1)).query_pairs(2.0 * r.max() * params.bond_range, output_type="ndarray")
    if len(pairs):
        dist = np.hypot(x[pairs[:, 0]] - x[pairs[:, 1]], y[pairs[:, 0]] - y[pairs[:, 1]])
        pairs = pairs[dist < params.bond_range * (r[pairs[:, 0]] + r[pairs[:, 1]])]
    # clump members are as heavy as their clump for stability purposes
    m_eff = mass.copy()
    for c in clump_ids:
        m_eff[clump == c] = c_mass[c]
    dt_crit = critical_dt(r, m_eff, pairs, params.young_modulus)
    dt_worst = worst_case_dt(r, m_eff, params.young_modulus)
    dt = params.dt if params.dt is not None else params.dt_safety * dt_worst
    if dt > dt_crit:
        raise ValueError(
            f"config key 'dem.dt': {dt:g} s exceeds the leap-frog stability limit {dt_crit:.3g} s "
            f"of this packing (2 sqrt(m/sum K_n)); use dem.dt <= {params.dt_safety * dt_crit:.3g} or dem.dt: null"
        )

    def sc(a):
        return wp.array(np.asarray(a, prec.np_dtype), dtype=prec.scalar, device=device)

    def v2(a):
        return wp.array(np.asarray(a, prec.np_dtype).reshape(-1, 2), dtype=prec.vec2, device=device)

    def i32(a):
        return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)

    full = lambda v: sc(np.full(n, v))
    m = DemModel(
        device=device, precision=prec, n=n, max_contacts=int(params.max_contacts_per_sphere), dt=float(dt),
        depth=float(depth), width=float(width), height=float(height),
        radius=sc(r), mass=sc(mass), inv_mass=sc(inv_mass), inv_inertia=sc(inv_inertia),
        young=full(params.young_modulus), tensile=full(params.tensile_strength), cohesion=full(params.cohesion),
        clump_of=i32(clump), stiffness_ratio=params.stiffness_ratio,
        tan_friction=math.tan(math.radians(params.friction_angle_deg)), damping=params.damping,
        rest_overlap_memory=int(bool(params.rest_overlap_memory)),
        rolling_stiffness=params.rolling_stiffness_ratio if params.contact_moments else 0.0,
        rolling_strength=params.rolling_strength_ratio, max_speed=params.max_speed, skin=skin, bond_range=params.bond_range,
        query_radius=query_radius, r_max=float(r.max()), n_clumps=len(clump_ids), clump_start=i32(start),
        clump_members=i32(members), clump_offset=v2(offset), clump_mass=sc(c_mass), clump_inertia=sc(c_inertia),
    )
    slots = n * m.max_contacts
    zeros_i = lambda: wp.zeros(slots, dtype=wp.int32, device=device)
    zeros_s = lambda k: wp.zeros(k, dtype=prec.scalar, device=device)
    d = DemState(
        x=v2(np.stack([x, y], 1)), v=wp.zeros(n, dtype=prec.vec2, device=device), theta=zeros_s(n),
        omega=zeros_s(n), force=wp.zeros(n, dtype=prec.vec2, device=device), torque=zeros_s(n),
        x_at_build=wp.zeros(n, dtype=prec.vec2, device=device), grid_points=wp.zeros(n, dtype=prec.vec3, device=device),
        contact_j=i32(np.full(slots, -1)), contact_state=zeros_i(), contact_rest=zeros_s(slots),
        contact_fs=zeros_s(slots), contact_fn=zeros_s(slots), contact_moment=zeros_s(slots), next_j=zeros_i(),
        next_state=zeros_i(), next_rest=zeros_s(slots), next_fs=zeros_s(slots), next_moment=zeros_s(slots),
        clump_x=v2(c_x), clump_v=wp.zeros(len(clump_ids), dtype=prec.vec2, device=device),
        clump_theta=zeros_s(len(clump_ids)), clump_omega=zeros_s(len(clump_ids)),
        plate_y=sc([float(np.min(y - r)), float(np.max(y + r))]), plate_v=zeros_s(2), plate_force=zeros_s(2),
        plate_force_sum=zeros_s(2),
        errors=wp.zeros(N_ERRORS, dtype=wp.int32, device=device), max_disp=zeros_s(2),
    )
    cell = max(query_radius, 1e-12)
    dims = max(8, min(128, int(math.ceil(max(width, height) / cell)) + 2))
    d.grid = wp.HashGrid(dims, dims, 1, device=device, dtype=prec.scalar)
    d.grid.reserve(n)
    build_contacts(m, d, initial=True)
    check_errors(m, d)
    d.counters["bonds_initial"] = int(np.sum(d.contact_state.numpy() == CONTACT_BONDED))
    d.counters["dt_critical"] = dt_crit
    d.counters["dt_worst_case"] = dt_worst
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
