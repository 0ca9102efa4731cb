"""Host-side views of the DEM state (for output and checks; each call syncs with the device)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .compensated import plate_positions, positions
from .types import CONTACT_BONDED, CONTACT_BROKEN

wp.set_module_options({"enable_backward": False})


@wp.kernel
def count_bonds_per_world(
    # Model:
    world: wp.array(dtype=wp.int32),
    # Data in:
    contact_j: wp.array(dtype=wp.int32),
    contact_state: wp.array(dtype=wp.int32),
    # Data out:
    counts: wp.array2d(dtype=wp.int32),
):
    s = wp.tid()
    if contact_j[s] < 0:
        return
    w = world[s % world.shape[0]]  # slot k * n + i (types.py)
    state = contact_state[s]
    if state == CONTACT_BONDED:
        wp.atomic_add(counts, w, 0, 1)
    elif state == CONTACT_BROKEN:
        wp.atomic_add(counts, w, 1, 1)


def contact_pairs(m, d):
    """Occupied contact slots as arrays: i, j, state, rest overlap, fn, fs; sphere by sphere,
    each sphere's partners in slot order."""
    j = d.contact_j.numpy()
    i, k = np.nonzero(j.reshape(m.max_contacts, m.n).T >= 0)  # slot k * n + i (types.py)
    s = k * m.n + i
    return {
        "i": i.astype(np.int32),
        "j": j[s].astype(np.int32),
        "state": d.contact_state.numpy()[s].astype(np.int8),
        "rest_overlap": d.contact_rest.numpy()[s].astype(np.float64),
        "fn": d.contact_fn.numpy()[s].astype(np.float64),
        "fs": d.contact_fs.numpy()[s].astype(np.float64),
    }


def world_bond_counts(m, d):
    """(n_worlds, 2) int array: intact and broken bonds of each world, counted on the device."""
    counts = wp.zeros((m.n_worlds, 2), dtype=wp.int32, device=m.device)
    wp.launch(
        count_bonds_per_world,
        m.n * m.max_contacts,
        inputs=[m.world, d.contact_j, d.contact_state],
        outputs=[counts],
        device=m.device,
    )
    return counts.numpy().astype(np.int64)


def snapshots(m, d, worlds=None):
    """One snapshot per world in ``worlds`` (default all), in each world's own coordinates and
    sphere numbering, from a single copy of the state."""
    x = positions(d)
    theta = d.theta.numpy().astype(np.float64)
    v = d.v.numpy().astype(np.float64)
    plates = plate_positions(d)
    pairs = contact_pairs(m, d)
    out = []
    for k in range(m.n_worlds) if worlds is None else worlds:
        a, b = int(m.world_start[k]), int(m.world_start[k + 1])
        ox, oy = m.world_offset[k]
        sel = (pairs["i"] >= a) & (pairs["i"] < b)
        snap = {
            "x": x[a:b, 0] - ox,
            "y": x[a:b, 1] - oy,
            "theta": theta[a:b].copy(),
            "vx": v[a:b, 0].copy(),
            "vy": v[a:b, 1].copy(),
            "plate_y": plates[2 * k : 2 * k + 2] - oy,
            "step": d.step,
            "time": d.time,
        }
        for key, val in pairs.items():
            snap["contact_" + key] = val[sel] - a if key in ("i", "j") else val[sel]
        out.append(snap)
    return out


def snapshot(m, d):
    """The state of a one-specimen model (world 0) as host arrays."""
    return snapshots(m, d, [0])[0]
