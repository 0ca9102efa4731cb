"""Contact laws: the cohesive-frictional brittle bond (YADE CohFrictMat semantics, docs/model.md §3)
and smooth rigid plates. Forces are scattered to both spheres with atomics.

Sign conventions: ``n`` points from sphere i to sphere j, ``t = z x n``; the normal force ``fn``
is positive in compression (it pushes j along +n), the shear force ``fs`` acts on j along +t.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .types import CONTACT_BONDED, CONTACT_BROKEN

wp.set_module_options({"enable_backward": False})


@wp.func
def cross2(a: Any, b: Any):
    return a[0] * b[1] - a[1] * b[0]


@wp.kernel
def zero_forces(
    # Data out:
    force: wp.array(dtype=Any),
    torque: wp.array(dtype=Any),
    plate_force: wp.array(dtype=Any),
):
    i = wp.tid()
    force[i] = force[i] * type(torque[i])(0.0)
    torque[i] = type(torque[i])(0.0)
    if i < plate_force.shape[0]:
        plate_force[i] = type(torque[i])(0.0)


@wp.func
def contact_law(
    s: int,
    ri: Any,
    rj: Any,
    ei: Any,
    ej: Any,
    tensile_i: Any,
    tensile_j: Any,
    cohesion_i: Any,
    cohesion_j: Any,
    dx: Any,
    dv: Any,
    omega_i: Any,
    omega_j: Any,
    stiffness_ratio: Any,
    tan_friction: Any,
    rest_overlap_memory: int,
    rolling_stiffness: Any,
    rolling_strength: Any,
    dt: Any,
    contact_state: wp.array(dtype=wp.int32),
    contact_rest: wp.array(dtype=Any),
    contact_fs: wp.array(dtype=Any),
    contact_moment: wp.array(dtype=Any),
    contact_fn: wp.array(dtype=Any),
):
    """The bond / frictional law of table slot ``s`` between sphere i and its partner j
    (``dx = x_j - x_i``, ``dv = v_j - v_i``): updates the slot's state, shear force, normal force
    and moment, and returns (force on j, torque on i, torque on j); the force on i is its
    negative."""
    zero = type(ri)(0.0)
    dist = wp.length(dx)
    n = dx / dist
    t = type(dx)(-n[1], n[0])
    un = ri + rj - dist  # geometric overlap, > 0 in compression
    li = ri - type(ri)(0.5) * un  # lever arms to the contact point
    lj = rj - type(ri)(0.5) * un
    kn = type(ri)(2.0) * ei * ri * ej * rj / (ei * ri + ej * rj)
    ks = stiffness_ratio * kn
    state = contact_state[s]
    u_rest = contact_rest[s]
    vt = wp.dot(dv, t) - omega_i * li - omega_j * lj
    fn = kn * (un - u_rest)
    fs = contact_fs[s] - ks * vt * dt
    r_min = wp.min(ri, rj)
    moment = zero
    if state == CONTACT_BONDED and rolling_stiffness > zero:
        moment = contact_moment[s] - rolling_stiffness * ks * r_min * r_min * (omega_j - omega_i) * dt
    if state == CONTACT_BONDED:
        t_lim = wp.min(tensile_i, tensile_j) * r_min * r_min
        c_lim = wp.min(cohesion_i, cohesion_j) * r_min * r_min
        bent = rolling_strength > zero and wp.abs(moment) > rolling_strength * r_min * t_lim
        if -fn > t_lim or wp.abs(fs) > c_lim + fn * tan_friction or bent:
            state = CONTACT_BROKEN
            contact_state[s] = CONTACT_BROKEN
            if rest_overlap_memory == 0:
                u_rest = zero
                contact_rest[s] = zero
                fn = kn * un
    if state != CONTACT_BONDED:
        moment = zero  # YADE's default: no moment once the cohesion is gone
        if fn <= zero:
            fn = zero
            fs = zero
        else:
            f_max = fn * tan_friction
            if wp.abs(fs) > f_max:
                fs = wp.sign(fs) * f_max
    contact_fs[s] = fs
    contact_fn[s] = fn
    contact_moment[s] = moment
    return n * fn + t * fs, -li * fs - moment, -lj * fs + moment


@wp.kernel
def contact_forces(
    # Model:
    radius: wp.array(dtype=Any),
    young: wp.array(dtype=Any),
    tensile: wp.array(dtype=Any),
    cohesion: wp.array(dtype=Any),
    max_contacts: int,
    stiffness_ratio: Any,
    tan_friction: Any,
    rest_overlap_memory: int,
    rolling_stiffness: Any,
    rolling_strength: Any,
    dt: Any,
    compensated: int,
    # Data in:
    x: wp.array(dtype=Any),
    x_lo: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    omega: wp.array(dtype=Any),
    contact_j: wp.array(dtype=wp.int32),
    # Data in/out (contact history):
    contact_state: wp.array(dtype=wp.int32),
    contact_rest: wp.array(dtype=Any),
    contact_fs: wp.array(dtype=Any),
    contact_moment: wp.array(dtype=Any),
    # Data out:
    contact_fn: wp.array(dtype=Any),
    force: wp.array(dtype=Any),
    torque: wp.array(dtype=Any),
):
    """One thread per sphere i over its partners (j > i, packed from k = 0, -1 after the last:
    contacts.py), partner k in slot k * n + i, so a warp's threads read consecutive slots, and
    sphere i's data is read once (a thread per slot would leave most lanes idle: a sphere has ~3
    partners of max_contacts slots). Each contact adds its force and torques to both spheres with
    atomics, in the order of the contacts: on the CPU, which runs the threads one after the other,
    every sum is taken in the same order whatever the layout (sums in another order move a peak
    stress by several %: docs/reproducibility.md)."""
    i = wp.tid()
    n = radius.shape[0]
    ri = radius[i]
    ei = young[i]
    tensile_i = tensile[i]
    cohesion_i = cohesion[i]
    xi = x[i]
    vi = v[i]
    omega_i = omega[i]
    for k in range(max_contacts):
        s = k * n + i
        j = contact_j[s]
        if j < 0:
            break
        dx = x[j] - xi
        if compensated == 1:
            dx = dx + (x_lo[j] - x_lo[i])
        f, tq_i, tq_j = contact_law(
            s,
            ri,
            radius[j],
            ei,
            young[j],
            tensile_i,
            tensile[j],
            cohesion_i,
            cohesion[j],
            dx,
            v[j] - vi,
            omega_i,
            omega[j],
            stiffness_ratio,
            tan_friction,
            rest_overlap_memory,
            rolling_stiffness,
            rolling_strength,
            dt,
            contact_state,
            contact_rest,
            contact_fs,
            contact_moment,
            contact_fn,
        )
        wp.atomic_add(force, j, f)
        wp.atomic_sub(force, i, f)
        wp.atomic_add(torque, i, tq_i)
        wp.atomic_add(torque, j, tq_j)


@wp.kernel
def plate_forces(
    # Model:
    radius: wp.array(dtype=Any),
    young: wp.array(dtype=Any),
    world: wp.array(dtype=wp.int32),
    compensated: int,
    # Data in:
    x: wp.array(dtype=Any),
    x_lo: wp.array(dtype=Any),
    plate_y: wp.array(dtype=Any),
    plate_lo: wp.array(dtype=Any),
    # Data out:
    force: wp.array(dtype=Any),
    plate_force: wp.array(dtype=Any),
    plate_force_sum: wp.array(dtype=Any),
):
    """Smooth rigid plates: normal force only, stiffness 2 E r (a sphere on a rigid wall).
    ``plate_force_sum`` accumulates over steps, for time-averaged stresses. A sphere meets the
    plates of its own world only."""
    i = wp.tid()
    bot = 2 * world[i]
    top = bot + 1
    r = radius[i]
    k = type(r)(2.0) * young[i] * r
    y = x[i][1]
    f = force[i] * type(r)(0.0)
    under = r - (y - plate_y[bot])
    over = y + r - plate_y[top]
    if compensated == 1:
        under = under - (x_lo[i][1] - plate_lo[bot])
        over = over + (x_lo[i][1] - plate_lo[top])
    if under > type(r)(0.0):
        f = type(f)(type(r)(0.0), k * under)
        wp.atomic_add(plate_force, bot, k * under)
        wp.atomic_add(plate_force_sum, bot, k * under)
    if over > type(r)(0.0):
        f = f + type(f)(type(r)(0.0), -k * over)
        wp.atomic_add(plate_force, top, k * over)
        wp.atomic_add(plate_force_sum, top, k * over)
    wp.atomic_add(force, i, f)


def compute_forces(m, d):
    wp.launch(zero_forces, m.n, outputs=[d.force, d.torque, d.plate_force], device=m.device)
    launch_contact_forces(m, d)
    wp.launch(
        plate_forces,
        m.n,
        inputs=[m.radius, m.young, m.world, m.compensated, d.x, d.x_lo, d.plate_y, d.plate_lo],
        outputs=[d.force, d.plate_force, d.plate_force_sum],
        device=m.device,
    )


def launch_contact_forces(m, d):
    """The bond and contact law over every sphere's contacts (the DEM's heaviest kernel)."""
    p = m.precision
    wp.launch(
        contact_forces,
        m.n,
        inputs=[
            m.radius,
            m.young,
            m.tensile,
            m.cohesion,
            m.max_contacts,
            p.s(m.stiffness_ratio),
            p.s(m.tan_friction),
            m.rest_overlap_memory,
            p.s(m.rolling_stiffness),
            p.s(m.rolling_strength),
            p.s(m.dt),
            m.compensated,
            d.x,
            d.x_lo,
            d.v,
            d.omega,
            d.contact_j,
            d.contact_state,
            d.contact_rest,
            d.contact_fs,
            d.contact_moment,
        ],
        outputs=[d.contact_fn, d.force, d.torque],
        device=m.device,
    )
