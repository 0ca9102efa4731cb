"""Warp start-up and precision handling shared by every kernel module.

Kernels are written once with ``typing.Any`` argument types; Warp builds one overload per
precision at first launch. This module maps the run's ``precision`` to the scalar and vector
types used to allocate arrays, and initialises Warp quietly and once.
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

_initialised = False


_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


def _init_without_driver_warning(wp):
    """``wp.init()`` with the native library's missing-CUDA-driver warning left out of stderr
    (a CPU run needs no driver); every other line it prints is kept."""
    fd = 2  # the native library writes to the process's fd 2, whatever sys.stderr is
    try:
        os.fstat(fd)
    except OSError:  # no fd 2 at all
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            wp.init()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", errors="replace")
    kept = "".join(line for line in text.splitlines(True) if _NO_DRIVER not in line)
    if kept:
        sys.stderr.write(kept)
        sys.stderr.flush()


def init_warp(device=None):
    """Import and initialise Warp once (quiet, no backward kernels); return the module.

    For ``device`` cpu (or not yet known) the warning that no CUDA driver was found is not
    printed; for a CUDA device it is, and :func:`resolve_device` says what to do.
    """
    global _initialised
    import warp as wp  # here: its log level is set before its first message

    if not _initialised:
        wp.config.log_level = wp.LOG_WARNING
        if os.environ.get("DEMPORE_WARP_DEBUG"):
            wp.config.mode = "debug"
        if device is None or str(device).startswith("cpu"):
            _init_without_driver_warning(wp)
        else:
            wp.init()
        _initialised = True
    return wp


@dataclass(frozen=True)
class Precision:
    """Types that arrays of one run are allocated with."""

    name: str
    np_dtype: type
    scalar: type  # wp.float32 or wp.float64
    vec2: type  # wp.vec2f or wp.vec2d
    vec3: type  # for wp.HashGrid points

    def s(self, value: float):
        """A typed Warp scalar for a kernel argument declared ``Any``."""
        return self.scalar(value)


def precision(name: str) -> Precision:
    wp = init_warp()
    if name == "float64":
        return Precision("float64", np.float64, wp.float64, wp.vec2d, wp.vec3d)
    if name == "float32":
        return Precision("float32", np.float32, wp.float32, wp.vec2f, wp.vec3f)
    raise ValueError(f"precision must be 'float32' or 'float64', got {name!r}")


def resolve_device(name: str) -> str:
    """Check that the requested Warp device exists; raise a clear error otherwise."""
    wp = init_warp(name)
    names = [str(d) for d in wp.get_devices()]
    if name == "cuda":
        name = "cuda:0"
    if name not in names:
        raise RuntimeError(
            f"config key 'device': {name!r} is not available on this machine (Warp sees {names}); use --set device={names[0] if names else 'cpu'}"
        )
    return name
