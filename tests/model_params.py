"""Physics parameters for the tests, built from the config schema's defaults through
scene.py, as a run of the CLI builds them: a parameter a test does not name has the CLI's value.

The calibrated model (config.CALIBRATED_NETWORK, CALIBRATED_FLOW) replaces a few of the paper's
constants; a test written against the paper's network or capillary law names them
(``paper_network_params``, ``paper_flow_params``)."""

import dataclasses

from dempore_warp import scene
from dempore_warp.config import Config

# the paper's values of the keys whose schema default is the calibrated model's
PAPER_NETWORK = {"ch": 1.0, "itz_ch": None, "hydraulic_geometry": "midplane", "hydraulic_offset": 0.0,
                 "virtual_overlap": 0.0}
PAPER_FLOW = {"capillary_law": "tube", "pc_prefactor": 1.0}


def network_params(**overrides):
    """NetworkParams of the schema's defaults, with ``overrides`` (field names)."""
    return dataclasses.replace(scene.network_params(Config()), **overrides)


def flow_params(boundary=None, initial_pressure=None, initial_saturation=1.0, **overrides):
    """FlowParams of the schema's defaults: ``boundary`` ({side: (Pa, s)}, default none open),
    the initial state (pressure default: the reference pressure), and ``overrides``."""
    cfg = Config()
    p = scene.flow_params(cfg, {} if boundary is None else boundary,
                          cfg.fluid.reference_pressure if initial_pressure is None else initial_pressure,
                          initial_saturation)
    return dataclasses.replace(p, **overrides)


def paper_network_params(**overrides):
    """network_params with the paper's channel law and midplane geometry (PAPER_NETWORK)."""
    return network_params(**{**PAPER_NETWORK, **overrides})


def paper_flow_params(boundary=None, initial_pressure=None, initial_saturation=1.0, **overrides):
    """flow_params with the paper's capillary law (PAPER_FLOW)."""
    return flow_params(boundary, initial_pressure, initial_saturation, **{**PAPER_FLOW, **overrides})
