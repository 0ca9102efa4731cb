"""Small DEM scenes for the oracle tests: build, step one at a time, read back."""

import dataclasses
import math

import numpy as np

from dempore_warp.config import DemConfig
from dempore_warp.dem.build import DemParams, build_dem, sphere_mass
from dempore_warp.dem.compensated import set_plates
from dempore_warp.dem.snapshot import contact_pairs
from dempore_warp.dem.step import DemRunner


def dem_params(**params):
    """DemParams of the config schema's defaults (as the CLI builds them), with ``params``."""
    return dataclasses.replace(DemParams.from_config(DemConfig()), **params)


def scene(x, y, r, clump=None, plates=(-1.0, 1.0), box=1e-2, precision="float64", phase=None, **params):
    clump = np.full(len(r), -1) if clump is None else clump
    m, d = build_dem(x, y, r, clump, box, box, dem_params(**params), precision=precision, phase=phase)
    set_plates(d, np.asarray(plates, float))  # far away unless a test wants them
    return m, d, DemRunner(m, d, chunk=1, capture=False)


def set_velocity(d, v):
    d.v.assign(np.asarray(v, float).reshape(-1, 2))


def first_contact(m, d):
    c = contact_pairs(m, d)
    return {k: v[0] for k, v in c.items()} if len(c["i"]) else None


def kn_pair(E, ra, rb):
    return 2.0 * E * ra * E * rb / (E * ra + E * rb)


def mass(r, density=2600.0):
    return float(sphere_mass(r, density))


def period(kn, ma, mb):
    mu = ma * mb / (ma + mb)
    return 2.0 * math.pi * math.sqrt(mu / kn)
