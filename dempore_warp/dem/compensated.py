"""Compensated positions (``DemModel.compensated``): a position is ``hi + lo``, two numbers of the
run's precision, moved by an error-free sum (Knuth's two-sum) so that steps far below ``hi``'s
resolution add up. Device functions for the kernels, and the host's split and join."""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def two_sum(a: Any, b: Any):
    """(s, e) with s = fl(a + b) and s + e = a + b exactly (any magnitudes, componentwise for vectors)."""
    s = a + b
    bb = s - a
    e = (a - (s - bb)) + (b - bb)
    return s, e


@wp.func
def advance(hi: Any, lo: Any, step: Any):
    """hi + lo moved by ``step``: the new (hi, lo)."""
    return two_sum(hi, lo + step)


def split(values, np_dtype):
    """Host float64 values as (hi, lo) in ``np_dtype``: hi the rounded value, lo what it missed."""
    v = np.asarray(values, dtype=np.float64)
    hi = v.astype(np_dtype)
    return hi, (v - hi.astype(np.float64)).astype(np_dtype)


def join(hi, lo):
    """hi + lo as float64 host values (Warp arrays or numpy)."""
    as_np = lambda a: a.numpy() if hasattr(a, "numpy") else np.asarray(a)
    return as_np(hi).astype(np.float64) + as_np(lo).astype(np.float64)


def positions(d):
    """(n, 2) float64 sphere positions of a DemState."""
    return join(d.x, d.x_lo)


def plate_positions(d):
    """(2 n_worlds,) float64 plate faces of a DemState."""
    return join(d.plate_y, d.plate_lo)


def set_positions(d, xy):
    """Move the spheres of a DemState to the float64 positions ``xy`` (n, 2)."""
    hi, lo = split(xy, d.x.numpy().dtype)
    d.x.assign(hi.reshape(-1, 2))
    d.x_lo.assign(lo.reshape(-1, 2))


def set_plates(d, y):
    """Move the plate faces of a DemState to the float64 values ``y`` (2 n_worlds,)."""
    hi, lo = split(y, d.plate_y.numpy().dtype)
    d.plate_y.assign(hi)
    d.plate_lo.assign(lo)
