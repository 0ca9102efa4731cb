"""Shared test helpers, given to the tests as fixtures (session scope: plain functions and values,
no state).

- ``paper_network_params`` / ``paper_flow_params``: builders of the physics parameters from the
  config schema's defaults through scene.py, as a run of the CLI builds them (a parameter a test
  does not name has the CLI's value), with the paper's channel law and capillary law. The
  calibrated model (config.CALIBRATED_NETWORK, CALIBRATED_FLOW) replaces a few of the paper's
  constants; a test written against the paper's network or capillary law names them.
- ``dem``: small DEM scenes for the oracle tests: build, step one at a time, read back.
- ``small_uniaxial``: the CLI's uniaxial run on a small specimen (its ``--set`` overrides and a
  runner).
- ``tiny_capillary``: the capillary case on a tiny specimen (its ``--set`` overrides and its
  config).
"""

import dataclasses
import math
import os
from types import SimpleNamespace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dempore_warp import scene as config_scene  # noqa: E402
from dempore_warp.cli import main  # noqa: E402
from dempore_warp.config import Config, DemConfig, load_config  # noqa: E402
from dempore_warp.dem.build import DemParams, build_dem, sphere_mass  # noqa: E402
from dempore_warp.dem.compensated import set_plates  # noqa: E402
from dempore_warp.dem.snapshot import contact_pairs  # noqa: E402
from dempore_warp.dem.step import DemRunner  # noqa: E402

# ----------------------------------------------------------------------------- physics parameters
# the paper's values of the keys whose schema default is the calibrated model's
PAPER_NETWORK = {
    "ch": 1.0,
    "itz_ch": None,
    "hydraulic_geometry": "midplane",
    "hydraulic_offset": 0.0,
    "virtual_overlap": 0.0,
}
PAPER_FLOW = {"capillary_law": "tube", "pc_prefactor": 1.0}


def network_params(**overrides):
    """NetworkParams of the schema's defaults, with ``overrides`` (field names)."""
    return dataclasses.replace(config_scene.network_params(Config()), **overrides)


def flow_params(boundary=None, initial_pressure=None, initial_saturation=1.0, **overrides):
    """FlowParams of the schema's defaults: ``boundary`` ({side: (Pa, s)}, default none open),
    the initial state (pressure default: the reference pressure), and ``overrides``."""
    cfg = Config()
    p = config_scene.flow_params(
        cfg,
        {} if boundary is None else boundary,
        cfg.fluid.reference_pressure if initial_pressure is None else initial_pressure,
        initial_saturation,
    )
    return dataclasses.replace(p, **overrides)


def _paper_network_params(**overrides):
    """network_params with the paper's channel law and midplane geometry (PAPER_NETWORK)."""
    return network_params(**{**PAPER_NETWORK, **overrides})


def _paper_flow_params(boundary=None, initial_pressure=None, initial_saturation=1.0, **overrides):
    """flow_params with the paper's capillary law (PAPER_FLOW)."""
    return flow_params(boundary, initial_pressure, initial_saturation, **{**PAPER_FLOW, **overrides})


@pytest.fixture(scope="session")
def schema_flow_params():
    """The builder of FlowParams of the schema's defaults (the calibrated model):
    ``schema_flow_params(boundary, initial_pressure, initial_saturation, **overrides)``."""
    return flow_params


@pytest.fixture(scope="session")
def paper_network_params():
    """The builder of NetworkParams with the paper's channel law: ``paper_network_params(**overrides)``."""
    return _paper_network_params


@pytest.fixture(scope="session")
def paper_flow_params():
    """The builder of FlowParams with the paper's capillary law:
    ``paper_flow_params(boundary, initial_pressure, initial_saturation, **overrides)``."""
    return _paper_flow_params


# ----------------------------------------------------------------------------- DEM scenes
def dem_params(**params):
    """DemParams of the config schema's defaults (as the CLI builds them), with ``params``."""
    return dataclasses.replace(DemParams.from_config(DemConfig()), **params)


def dem_scene(x, y, r, clump=None, plates=(-1.0, 1.0), box=1e-2, precision="float64", phase=None, **params):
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


@pytest.fixture(scope="session")
def dem():
    """The DEM scene helpers: ``dem.scene(x, y, r, ...)`` -> (model, data, runner) with the schema's
    DemParams and ``params``; ``dem.set_velocity``, ``dem.first_contact``; the closed forms
    ``dem.kn_pair`` (contact stiffness), ``dem.mass`` (disc mass), ``dem.period`` (oscillation
    period of two masses on a spring)."""
    return SimpleNamespace(
        params=dem_params,
        scene=dem_scene,
        set_velocity=set_velocity,
        first_contact=first_contact,
        kn_pair=kn_pair,
        mass=mass,
        period=period,
    )


# ----------------------------------------------------------------------------- the CLI
SMALL_UNIAXIAL = [
    "specimen.width=0.004",
    "specimen.height=0.004",
    "specimen.n_spheres=64",
    "uniaxial.strain_rate=2.0",
    "uniaxial.record_every=100",
]


def run_small_uniaxial(tmp_path, name, extra=()):
    """``dempore_warp run configs/uniaxial_mortar.yaml`` with SMALL_UNIAXIAL and ``extra``
    overrides into ``tmp_path / name``; the run folder."""
    out = tmp_path / name
    args = ["run", "configs/uniaxial_mortar.yaml", "--quiet", "--out", str(out)]
    for s in SMALL_UNIAXIAL + list(extra):
        args += ["--set", s]
    assert main(args) == 0
    return out


@pytest.fixture(scope="session")
def small_uniaxial():
    """The small uniaxial run of the CLI: ``small_uniaxial.overrides`` (its ``--set`` values) and
    ``small_uniaxial.run(tmp_path, name, extra=())`` (the run folder)."""
    return SimpleNamespace(overrides=SMALL_UNIAXIAL, run=run_small_uniaxial)


# ----------------------------------------------------------------------------- tiny capillary case
TINY_CAPILLARY = [
    "specimen.n_spheres=80",
    "specimen.width=4e-3",
    "specimen.height=4e-3",
    "capillary.sorptivity_test=false",
    "capillary.duration=1",
    "capillary.samples=4",
    "capillary.map_times=[1]",
    "output.vtk=false",
    "output.figures=false",
]


@pytest.fixture(scope="session")
def tiny_capillary():
    """configs/capillary_mortar.yaml on 80 discs in a 4 mm box for 1 s, without its sorptivity
    stage, VTK or figures: ``tiny_capillary.overrides`` (the ``--set`` values) and
    ``tiny_capillary.config(extra=())`` (the config with them and ``extra``)."""
    return SimpleNamespace(
        overrides=TINY_CAPILLARY,
        config=lambda extra=(): load_config("configs/capillary_mortar.yaml", TINY_CAPILLARY + list(extra)),
    )
