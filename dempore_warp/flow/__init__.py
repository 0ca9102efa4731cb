"""Two-phase (water / air) flow on a fixed pore network (docs/model.md §4-6, docs/numerics.md §2-4).

build:    FlowParams, build_flow(net, params, device, precision) -> (FlowModel, FlowState)
laws:     each flow law once (densities, conductance, P_c, content factors, channel rates) with its partials
eos:      shared VP pressure from (m_l, m_g, V); saturation for reporting
fluxes:   channel and boundary-face mass rates with the capillary rules of docs/model.md §6
explicit: forward Euler on masses with outflow limiting, stable_dt, FlowRunner, mass balance
implicit: backward Euler in pressure + sparse host solve + conservative mass update, ImplicitRunner
"""

from .build import FlowParams, build_flow, initial_state, set_masses
from .explicit import FlowRunner, boundary_by_side, explicit_step, mass_balance, reset_balance, stable_dt
from .implicit import ImplicitRunner, ImplicitSystem, implicit_step
from .types import FlowModel, FlowState

__all__ = [
    "FlowParams",
    "build_flow",
    "initial_state",
    "set_masses",
    "FlowRunner",
    "explicit_step",
    "boundary_by_side",
    "mass_balance",
    "reset_balance",
    "stable_dt",
    "FlowModel",
    "FlowState",
    "ImplicitRunner",
    "ImplicitSystem",
    "implicit_step",
]
