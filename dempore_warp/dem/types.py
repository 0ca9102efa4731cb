"""State of the bonded-sphere DEM as plain dataclasses of Warp arrays.

``DemModel`` holds what does not change during a run (per-sphere properties, constants, clump
layout, sizes); ``DemState`` holds what evolves (kinematics, forces, the contact table with its
history, plates). Arrays are 1D; the contact table has ``n * max_contacts`` slots and lists the
partners ``j > i`` of sphere ``i``, packed from ``k = 0``, partner ``k`` in slot ``k * n + i``
(slot-major: the threads of consecutive spheres read consecutive slots, for 2.2x the DEM's
throughput on a GPU against rows of ``max_contacts`` slots; docs/performance.md).

Contact slot states (``contact_state``):
  CONTACT_FRICTIONAL  a frictional contact made after t = 0 (rest overlap 0), or an empty slot
  CONTACT_BONDED      an intact cohesive bond created at t = 0 (rest overlap recorded)
  CONTACT_BROKEN      a bond that broke: frictional only, keeps its rest overlap

Compensated positions (``DemModel.compensated``, on in float32): a sphere's position is the sum
``x + x_lo`` of two float32 vectors, ``x_lo`` holding what ``x`` cannot (its rounding error), and
the same for the plates (``plate_y + plate_lo``) and the clumps. The kernels move them with an
error-free sum, so a plate's step of 3e-10 m at a 1 cm coordinate (float32's resolution there:
9e-10 m) is kept, and contact vectors are ``(x_j - x_i) + (x_lo_j - x_lo_i)``: about 48 bits
of position for the price of one more vector per sphere. In float64 it is off and ``x_lo`` stays 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

CONTACT_FRICTIONAL = 0
CONTACT_BONDED = 1
CONTACT_BROKEN = 2

# error flag slots in DemState.errors
ERR_TABLE_OVERFLOW = 0  # a sphere had more partners than max_contacts
ERR_LOST_BOND = 1  # an intact bond left the neighbour range without breaking
ERR_NONFINITE = 2  # a position or velocity is NaN or infinite (value: 1 + sphere index)
N_ERRORS = 3


@dataclass
class DemModel:
    """Static description of a DEM run (SI units)."""

    device: str
    precision: object  # wp_runtime.Precision
    n: int  # spheres
    max_contacts: int  # slots per sphere row
    dt: float  # s
    depth: float  # t_z, m: turns plate force into stress
    width: float  # specimen box, m
    height: float
    # per sphere
    radius: object  # (n,) m
    mass: object  # (n,) kg, 3D sphere mass
    inv_mass: object  # (n,) 1/kg, 0 for clump members (moved by their clump)
    inv_inertia: object  # (n,) 1/(kg m^2), 0 for clump members
    young: object  # (n,) Pa, E of the contact law
    tensile: object  # (n,) Pa, T_c of the sphere's phase (a bond takes the min of its two spheres')
    cohesion: object  # (n,) Pa, C_c of the sphere's phase (likewise)
    clump_of: object  # (n,) int32, -1 = free sphere
    # contact law constants
    stiffness_ratio: float  # K_s / K_n
    tan_friction: float
    damping: float  # local non-viscous alpha_d
    rest_overlap_memory: int  # 1: a broken bond keeps u_rest
    rolling_stiffness: float  # k_r = rolling_stiffness * K_s * R_min^2 (0: no contact moments)
    rolling_strength: float  # bond breaks when |M| > rolling_strength * R_min * T_c R_min^2 (0: no limit)
    skin: float  # m, neighbour-list margin
    max_speed: float  # m/s, above it the run is declared diverged
    bond_range: float  # >= 1, bonding distance factor at t = 0
    query_radius: float  # m, hash-grid query radius (covers any partner within range)
    r_max: float
    compensated: int  # 1: positions are x + x_lo (float32), 0: x alone (float64)
    # clumps (rigid aggregates)
    n_clumps: int
    clump_start: object  # (n_clumps + 1,) int32 offsets into clump_members
    clump_members: object  # (m,) int32 sphere ids
    clump_offset: object  # (m,) vec2, member centre in the clump's body frame, m
    clump_mass: object  # (n_clumps,) kg
    clump_inertia: object  # (n_clumps,) kg m^2 about z
    # batched specimens ("worlds"): spheres of world k are world_start[k]:world_start[k+1], shifted
    # by world_offset[k]; contacts never join two worlds; plates 2k (bottom) and 2k+1 (top) are theirs
    n_worlds: int = 1
    world: object = None  # (n,) int32 world of each sphere
    world_start: object = None  # (n_worlds + 1,) host ints
    world_offset: object = None  # (n_worlds, 2) host, m
    world_depth: object = None  # (n_worlds,) host t_z, m
    world_width: object = None  # (n_worlds,) host, m
    world_height: object = None  # (n_worlds,) host, m


@dataclass
class DemState:
    """Evolving DEM state. Velocities are leap-frog mid-step values."""

    x: object  # (n,) vec2 position, m (its high part when compensated)
    x_lo: object  # (n,) vec2 the position's low part (compensated; else 0)
    v: object  # (n,) vec2 velocity, m/s
    theta: object  # (n,) rotation about z, rad
    omega: object  # (n,) angular velocity, rad/s
    force: object  # (n,) vec2, N (reset each step)
    torque: object  # (n,) N m
    x_at_build: object  # (n,) vec2 positions when the neighbour table was built
    grid_points: object  # (n,) vec3, HashGrid input
    # contact table (n * max_contacts slots, partner k of sphere i in slot k * n + i) and its
    # double buffer for rebuilds
    contact_j: object
    contact_state: object
    contact_rest: object  # rest overlap u_rest, m
    contact_fs: object  # shear force along the contact tangent, N
    contact_fn: object  # normal force of the last step (+ compression), N
    contact_moment: object  # rolling (bending) moment on j, N m (contact moments option)
    next_j: object
    next_state: object
    next_rest: object
    next_fs: object
    next_moment: object
    # clumps
    clump_x: object  # (n_clumps,) vec2 centre of mass
    clump_x_lo: object  # (n_clumps,) vec2 its low part
    clump_v: object
    clump_theta: object
    clump_omega: object
    # plates: index 2k bottom, 2k+1 top of world k; position of the plate face, velocity, force on it
    plate_y: object  # (2 n_worlds,) m
    plate_lo: object  # (2 n_worlds,) m, its low part
    plate_v: object  # (2 n_worlds,) m/s
    plate_force: object  # (2 n_worlds,) N, compressive force the spheres exert on each plate (>= 0)
    plate_force_sum: object  # (2 n_worlds,) N, plate_force summed over steps since the caller last zeroed it
    errors: object  # (N_ERRORS,) int32 flags
    max_disp: object  # (2,) scalar: max displacement since the last build (m), max speed (m/s)
    grid: object = None  # wp.HashGrid
    step: int = 0
    time: float = 0.0
    counters: dict = field(default_factory=dict)
