"""Host-side views of the DEM state (for output and checks; each call syncs with the device)."""

from __future__ import annotations

import numpy as np

from .types import CONTACT_BONDED, CONTACT_BROKEN


def contact_pairs(m, d):
    """Occupied contact slots as arrays: i, j, state, rest overlap, fn, fs."""
    j = d.contact_j.numpy()
    s = np.flatnonzero(j >= 0)
    return {
        "i": (s // m.max_contacts).astype(np.int32),
        "j": j[s].astype(np.int32),
        "state": d.contact_state.numpy()[s].astype(np.int8),
        "rest_overlap": d.contact_rest.numpy()[s].astype(np.float64),
        "fn": d.contact_fn.numpy()[s].astype(np.float64),
        "fs": d.contact_fs.numpy()[s].astype(np.float64),
    }


def bond_counts(m, d):
    """(intact, broken) bonds created at t = 0."""
    st = d.contact_state.numpy()
    return int(np.sum(st == CONTACT_BONDED)), int(np.sum(st == CONTACT_BROKEN))


def snapshot(m, d):
    x = d.x.numpy().astype(np.float64)
    snap = {
        "x": x[:, 0].copy(),
        "y": x[:, 1].copy(),
        "theta": d.theta.numpy().astype(np.float64),
        "vx": d.v.numpy()[:, 0].astype(np.float64),
        "vy": d.v.numpy()[:, 1].astype(np.float64),
        "plate_y": d.plate_y.numpy().astype(np.float64),
        "step": d.step,
        "time": d.time,
    }
    snap.update({"contact_" + k: v for k, v in contact_pairs(m, d).items()})
    return snap
