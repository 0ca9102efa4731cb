"""Contact detection: rebuild the per-sphere contact table from a ``wp.HashGrid`` query.

The table is persistent: a rebuild finds every partner ``j > i`` within ``r_i + r_j + skin``
(or an intact bond, which is kept at any distance) and carries each pair's history (state, rest
overlap, shear force) over from the previous table. Bonds are created only by the initial build
(``initial = 1``): pairs closer than ``bond_range * (r_i + r_j)`` get a bond whose rest overlap is
the overlap at t = 0, so the specimen starts stress-free. Later contacts are never cohesive.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .types import CONTACT_BONDED, CONTACT_FRICTIONAL, ERR_LOST_BOND, ERR_NONFINITE, ERR_TABLE_OVERFLOW

wp.set_module_options({"enable_backward": False})


@wp.kernel
def copy_to_grid_points(
    # Data in:
    x: wp.array(dtype=Any),
    # Data out:
    points: wp.array(dtype=Any),
    x_at_build: wp.array(dtype=Any),
):
    i = wp.tid()
    p = x[i]
    points[i] = type(points[i])(p[0], p[1], type(p[0])(0.0))
    x_at_build[i] = p


@wp.kernel
def rebuild_contact_table(
    # Model:
    grid: wp.uint64,
    radius: wp.array(dtype=Any),
    clump_of: wp.array(dtype=wp.int32),
    world: wp.array(dtype=wp.int32),
    max_contacts: int,
    skin: Any,
    bond_range: Any,
    query_radius: Any,
    initial: int,
    compensated: int,
    # Data in:
    x: wp.array(dtype=Any),
    x_lo: wp.array(dtype=Any),
    points: wp.array(dtype=Any),
    old_j: wp.array(dtype=wp.int32),
    old_state: wp.array(dtype=wp.int32),
    old_rest: wp.array(dtype=Any),
    old_fs: wp.array(dtype=Any),
    old_moment: wp.array(dtype=Any),
    # Data out:
    new_j: wp.array(dtype=wp.int32),
    new_state: wp.array(dtype=wp.int32),
    new_rest: wp.array(dtype=Any),
    new_fs: wp.array(dtype=Any),
    new_moment: wp.array(dtype=Any),
    errors: wp.array(dtype=wp.int32),
):
    # spheres in the grid's cell order: neighbouring threads read neighbouring spheres (each
    # sphere's slots are its own thread's, so the table does not depend on the order)
    i = wp.hash_grid_point_id(grid, wp.tid())
    n = radius.shape[0]  # slot of partner k: k * n + i (types.py)
    ri = radius[i]
    zero = ri * type(ri)(0.0)
    count = int(0)
    kept_bonds = int(0)
    for j in wp.hash_grid_query(grid, points[i], query_radius):
        if j > i and world[j] == world[i] and not (clump_of[i] >= 0 and clump_of[i] == clump_of[j]):
            dx = x[j] - x[i]
            if compensated == 1:  # the rest overlap of a bond as the contact law will see it
                dx = dx + (x_lo[j] - x_lo[i])
            d = wp.length(dx)
            reach = ri + radius[j]
            # history of this pair in the old table (its partners fill slots 0, 1, ... then -1);
            # a pair beyond the query radius is not looked up: it is no contact, and a bond that
            # far has left the neighbour range (ERR_LOST_BOND below)
            old_slot = int(-1)
            if initial == 0 and d < query_radius:
                for k in range(max_contacts):
                    jk = old_j[k * n + i]
                    if jk == j:
                        old_slot = k * n + i
                    if jk == j or jk < 0:
                        break
            bonded_before = False
            if old_slot >= 0:
                bonded_before = old_state[old_slot] == CONTACT_BONDED
            make_bond = initial == 1 and d < bond_range * reach
            if d < reach + skin or bonded_before or make_bond:
                if count < max_contacts:
                    s = count * n + i
                    new_j[s] = j
                    if make_bond:
                        new_state[s] = CONTACT_BONDED
                        new_rest[s] = reach - d
                        new_fs[s] = zero
                        new_moment[s] = zero
                    elif old_slot >= 0:
                        new_state[s] = old_state[old_slot]
                        new_rest[s] = old_rest[old_slot]
                        new_fs[s] = old_fs[old_slot]
                        new_moment[s] = old_moment[old_slot]
                    else:
                        new_state[s] = CONTACT_FRICTIONAL
                        new_rest[s] = zero
                        new_fs[s] = zero
                        new_moment[s] = zero
                    if new_state[s] == CONTACT_BONDED:
                        kept_bonds += 1
                else:
                    wp.atomic_max(errors, ERR_TABLE_OVERFLOW, 1)
                count += 1
    for k in range(count, max_contacts):
        e = k * n + i
        new_j[e] = -1
        new_state[e] = CONTACT_FRICTIONAL
        new_rest[e] = zero
        new_fs[e] = zero
        new_moment[e] = zero
    if initial == 0:
        had_bonds = int(0)
        for k in range(max_contacts):
            if old_j[k * n + i] >= 0 and old_state[k * n + i] == CONTACT_BONDED:
                had_bonds += 1
        if had_bonds > kept_bonds:
            wp.atomic_max(errors, ERR_LOST_BOND, 1)


@wp.kernel
def motion_check(
    # Data in:
    x: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    x_at_build: wp.array(dtype=Any),
    # Data out:
    max_disp: wp.array(dtype=Any),
    errors: wp.array(dtype=wp.int32),
):
    """Max displacement since the last build and max speed; flags the first non-finite sphere."""
    i = wp.tid()
    dx = wp.length(x[i] - x_at_build[i])
    speed = wp.length(v[i])
    if wp.isfinite(dx) and wp.isfinite(speed):
        wp.atomic_max(max_disp, 0, dx)
        wp.atomic_max(max_disp, 1, speed)
    else:
        wp.atomic_cas(errors, ERR_NONFINITE, 0, i + 1)


def build_contacts(m, d, initial: bool = False):
    """Rebuild the contact table of ``d`` (history kept); the initial build creates the bonds."""
    p = m.precision
    wp.launch(copy_to_grid_points, m.n, inputs=[d.x], outputs=[d.grid_points, d.x_at_build], device=m.device)
    d.grid.build(d.grid_points, m.query_radius)
    wp.launch(
        rebuild_contact_table,
        m.n,
        inputs=[
            wp.uint64(d.grid.id),
            m.radius,
            m.clump_of,
            m.world,
            m.max_contacts,
            p.s(m.skin),
            p.s(m.bond_range),
            p.s(m.query_radius),
            int(initial),
            m.compensated,
            d.x,
            d.x_lo,
            d.grid_points,
            d.contact_j,
            d.contact_state,
            d.contact_rest,
            d.contact_fs,
            d.contact_moment,
        ],
        outputs=[d.next_j, d.next_state, d.next_rest, d.next_fs, d.next_moment, d.errors],
        device=m.device,
    )
    # copy (not swap) so that captured graphs keep pointing at the live arrays
    wp.copy(d.contact_j, d.next_j)
    wp.copy(d.contact_state, d.next_state)
    wp.copy(d.contact_rest, d.next_rest)
    wp.copy(d.contact_fs, d.next_fs)
    wp.copy(d.contact_moment, d.next_moment)
    d.counters["rebuilds"] = d.counters.get("rebuilds", 0) + 1


def check_motion(m, d):
    """(max displacement since the last build, max speed); one host sync."""
    d.max_disp.zero_()
    wp.launch(motion_check, m.n, inputs=[d.x, d.v, d.x_at_build], outputs=[d.max_disp, d.errors], device=m.device)
    disp, speed = d.max_disp.numpy().astype(float)
    return disp, speed
