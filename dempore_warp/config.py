"""Run configuration: one typed schema, loaded from YAML, checked before any work starts.

The schema is a tree of dataclasses. Each field carries its doc, SI unit and validation rules in
``field(metadata=...)`` (built by :func:`opt`), so one generic checker validates every value and
:func:`describe` can list every key for help text. A bad value stops the run with a
:class:`ConfigError` that names the dotted key, the value given and what is allowed::

    config key 'dem.damping': got -0.1, allowed: a number in [0, 1)

All quantities are SI (Pa, m, s, kg/m^3); strings with units such as ``"4 MPa"`` are refused.
"""

import copy
import dataclasses
import difflib
import math
import operator
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .flow.newton_common import PRECONDITIONERS, PREDICTORS

TESTS = ("uniaxial", "permeability", "sorptivity", "capillary")
MECHANICS_MODES = ("none", "quasi_static", "dynamic")
LOAD_DIRECTIONS = ("vertical", "horizontal")
FLOW_SCHEMES = ("implicit", "explicit")
LINEAR_SOLVERS = ("auto", "direct", "iterative")
# PRECONDITIONERS, PREDICTORS: the flow's own choices (flow/newton_common.py)
AMG_PRECISIONS = ("float64", "float32")
SPECIMEN_KINDS = ("mortar", "aggregate", "itz", "concrete")
SPECIMEN_GENERATORS = ("auto", "exact", "scalable")
GRADING_CURVES = ("fuller",)
PRECISIONS = ("float32", "float64")
MOVING_PLATES = ("top", "both")
DEPTH_RULES = ("mean_diameter", "mean_radius")
SIGMA_MODES = ("rest", "geometric")
SIDES = ("bottom", "top", "left", "right")
FIGURE_FORMATS = ("png", "pdf", "svg")

# The calibrated pore network: the schema's defaults of these ``network`` keys, so that a config
# that leaves them out gets the calibrated model (the shipped configs state the same values; a
# test checks that they agree). The paper's raw values stay in each key's doc (PAPER_NETWORK).
CALIBRATED_NETWORK = {
    "ch": 2.5946,  # kappa = 4e-16 m^2 on the p = 5 % mortar packing (T6)
    "itz_ch": 2.8855,  # kappa = 4e-15 m^2 on the p = 20 % packing, the ITZ's (T6)
    "hydraulic_geometry": "layer",  # docs/model.md §5, N8
    "hydraulic_offset": 80.0e-6,  # with virtual_overlap: kappa(p = 5 %) at ch = 1 and 20 (T4)
    "virtual_overlap": 68.0e-6,
}
# The calibrated capillary law (``flow`` keys), likewise: S(mortar) = 0.405 mm/min^0.5 (T7).
CALIBRATED_FLOW = {
    "capillary_law": "slit",
    "pc_prefactor": 0.50,
}

_RULES = {"gt", "ge", "lt", "le", "choices", "pattern", "allowed", "exists", "listable"}
_BOUNDS = {"gt": operator.gt, "ge": operator.ge, "lt": operator.lt, "le": operator.le}


class ConfigError(ValueError):
    """A bad configuration: says which key, what was given and what is allowed."""


def opt(default, doc, unit="", **rules):
    """A schema field. Rules: bounds ``gt ge lt le``; ``choices`` (a tuple); ``pattern`` (a regex
    the whole string must match) with ``allowed`` (its description); ``exists`` (a file path);
    ``listable`` (a number may also be given as a non-empty list of such numbers: a sweep)."""
    unknown = set(rules) - _RULES
    if unknown:
        raise TypeError(f"unknown schema rule(s) {sorted(unknown)}; known: {sorted(_RULES)}")
    meta = {"doc": doc, "unit": unit, **rules}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={**meta, "default": list(default)})
    return field(default=default, metadata=meta)


def net_opt(name, paper, doc, unit="", table=None, **rules):
    """A ``network`` field whose default is ``CALIBRATED_NETWORK[name]`` when calibrated, else the
    paper's value ``paper``; the doc names the paper's value where the two differ. ``table``:
    another section's calibrated values (``CALIBRATED_FLOW``)."""
    table = CALIBRATED_NETWORK if table is None else table
    default = table.get(name, paper)
    if default != paper:
        which = "CALIBRATED_NETWORK" if table is CALIBRATED_NETWORK else "CALIBRATED_FLOW"
        doc += f"; default: the calibrated model (config.{which}), the paper's value is {paper!r}"
    return opt(default, doc, unit, **rules)


def section(cls, doc):
    """A nested section of the schema, defaulting to all of its own defaults."""
    return field(default_factory=cls, metadata={"doc": doc, "unit": ""})


@dataclass
class GradingConfig:
    """The aggregates' sieve curve of a concrete specimen (specimen.kind: concrete; grading.py)."""

    curve: str = opt("fuller", "sieve curve: area share passing P(d) = (d / d_max)^exponent", choices=GRADING_CURVES)
    exponent: float = opt(0.5, "exponent of the Fuller curve", "1", gt=0)
    d_min: float = opt(2e-3, "smallest aggregate size (Feret diameter)", "m", gt=0)
    d_max: float = opt(16e-3, "largest aggregate size (Feret diameter)", "m", gt=0)
    fraction: float = opt(0.45, "aggregate area fraction of the box", "1", gt=0, lt=0.75)

    def cross_check(self, where):
        if self.d_min >= self.d_max:
            raise _error(f"{where}.d_min", self.d_min, f"a number < {where}.d_max = {self.d_max!r}")


@dataclass
class SpecimenConfig:
    """The specimen: generated packing (or one read from a CSV file) and its geometry."""

    kind: str = opt("mortar", "specimen type", choices=SPECIMEN_KINDS)
    file: str | None = opt(None, "CSV packing (x,y,r,phase,clump) used instead of generating one", exists=True)
    seed: int = opt(1, "random seed of the packing generator", ge=0)
    width: float = opt(0.01, "specimen width", "m", gt=0)
    height: float = opt(0.01, "specimen height", "m", gt=0)
    n_spheres: int = opt(400, "number of spheres to generate", ge=4)
    d_min: float = opt(0.25e-3, "smallest sphere diameter", "m", gt=0)
    d_max: float = opt(0.75e-3, "largest sphere diameter", "m", gt=0)
    porosity: float = opt(0.05, "target porosity of the packing", "1", gt=0, lt=1)
    aggregate_spheres: int = opt(12, "spheres per aggregate clump", ge=1)
    aggregate_size: float = opt(3.0e-3, "aggregate size", "m", gt=0)
    itz_layers: int = opt(3, "sphere layers in the interfacial transition zone", ge=1)
    itz_d: float = opt(0.25e-3, "sphere diameter in the ITZ", "m", gt=0)
    itz_porosity: float = opt(0.20, "porosity of the ITZ", "1", gt=0, lt=1)
    generator: str = opt(
        "auto",
        "packing algorithm: exact (the shipped packings), scalable (linear in the "
        "sphere count), auto = exact up to 2000 spheres; concrete is always scalable",
        choices=SPECIMEN_GENERATORS,
    )
    grading: GradingConfig = section(GradingConfig, "aggregate grading of a concrete specimen")

    def cross_check(self, where):
        if self.d_min >= self.d_max:
            raise _error(f"{where}.d_min", self.d_min, f"a number < {where}.d_max = {self.d_max!r}")


@dataclass
class DemConfig:
    """Bonded-particle contact law and time integration."""

    young_modulus: float = opt(16.8e9, "contact Young's modulus E_c", "Pa", gt=0)
    stiffness_ratio: float = opt(0.20, "nu_c = K_s/K_n, shear to normal stiffness", "1", ge=0)
    cohesion: float = opt(180e6, "bond shear cohesion C_c", "Pa", ge=0)
    tensile_strength: float = opt(28e6, "bond tensile strength T_c", "Pa", ge=0)
    friction_angle_deg: float = opt(18.0, "contact friction angle", "deg", ge=0, lt=90)
    density: float = opt(2600.0, "sphere density", "kg/m^3", gt=0)
    damping: float = opt(0.20, "alpha_d, local non-viscous damping", "1", ge=0, lt=1)
    dt: float | None = opt(5e-8, "time step; null = dt_safety x the worst-case stability bound", "s", gt=0)
    dt_safety: float = opt(0.5, "safety factor on the worst-case critical time step when dt is null", "1", gt=0, le=1)
    max_speed: float = opt(100.0, "a sphere faster than this means the run diverged: stop with a message", "m/s", gt=0)
    depth: float | None = opt(None, "out-of-plane thickness t_z (stress depth); null = from depth_rule", "m", gt=0)
    depth_rule: str = opt(
        "mean_diameter", "t_z when depth is null, from the mortar (phase 0) spheres", choices=DEPTH_RULES
    )
    bond_range: float = opt(1.0, "pairs closer than bond_range*(Ra+Rb) at t=0 get a bond", "1", ge=1)
    aggregate_strength_ratio: float = opt(
        1.0,
        "T_c and C_c of the aggregate (phase 1) spheres' bonds as a fraction "
        "of the mortar's; a pair takes the min of its two spheres' (YADE), so this "
        "sets the aggregate-mortar interface",
        "1",
        gt=0,
    )
    itz_strength_ratio: float = opt(
        1.0,
        "T_c and C_c of the ITZ (phase 2) spheres' bonds as a fraction of the "
        "mortar's; a pair takes the min of its two spheres'",
        "1",
        gt=0,
    )
    contact_moments: bool = opt(False, "bending moments at intact bonds (YADE's cohesive moment law)")
    rolling_stiffness_ratio: float = opt(
        2.0, "alpha_r: rolling stiffness k_r = alpha_r K_s R_min^2 (YADE alphaKr)", "1", ge=0
    )
    rolling_strength_ratio: float = opt(
        0.0, "eta: a bond also breaks when |M| > eta R_min T_c R_min^2; 0 = no limit", "1", ge=0
    )
    rest_overlap_memory: bool = opt(True, "a broken bond keeps its rest overlap (docs/model.md §3)")
    skin: float = opt(0.1, "neighbour-list skin as a fraction of the mean radius", "1", gt=0)
    max_contacts_per_sphere: int = opt(16, "contact slots per sphere", ge=4)


@dataclass
class UniaxialConfig:
    """Uniaxial compression between two plates at constant strain rate."""

    strain_rate: float = opt(1.0, "plate strain rate", "1/s", gt=0)
    max_strain: float = opt(0.02, "stop at this axial strain", "1", gt=0, lt=0.5)
    stop_post_peak: float = opt(0.5, "after the peak, stop when stress < stop_post_peak*peak", "1", gt=0, le=1)
    record_every: int = opt(200, "steps between stress-strain samples", ge=1)
    snapshots: int = opt(8, "number of state snapshots stored", ge=1)
    moving_plate: str = opt("top", "which plate moves", choices=MOVING_PLATES)
    settle_steps: int = opt(0, "relaxation steps before loading", ge=0)
    balance_tolerance: float = opt(
        0.1, "a record counts for the peak only if |F_top - F_bottom| <= this x mean", "1", gt=0
    )


@dataclass
class OutputConfig:
    """What is written and where."""

    dir: str | None = opt(None, "output folder; null = runs/<name>")
    figures: bool = opt(True, "write figures")
    figure_format: list = opt(
        ["png"], "figure file formats (one file per format)", allowed="a list of " + ", ".join(FIGURE_FORMATS)
    )
    dpi: int = opt(200, "resolution of raster figures (png)", "1/inch", ge=50, le=1200)
    vtk: bool = opt(False, "write VTK snapshots")

    def cross_check(self, where):
        formats = [self.figure_format] if isinstance(self.figure_format, str) else self.figure_format
        if (
            not isinstance(formats, (list, tuple))
            or not formats
            or not all(isinstance(f, str) and f in FIGURE_FORMATS for f in formats)
        ):
            raise _error(
                f"{where}.figure_format", self.figure_format, "a non-empty list of " + ", ".join(FIGURE_FORMATS)
            )
        self.figure_format = list(dict.fromkeys(formats))


@dataclass
class NetworkConfig:
    """Pore network: Delaunay virtual pores and parallel-plate channels (docs/model.md §5)."""

    ch: float | list = net_opt(
        "ch",
        1.0,
        "channel aperture factor: multiplies both gamma and beta; a list = a sweep (permeability)",
        "1",
        gt=0,
        listable=True,
    )
    gamma: float = net_opt("gamma", 0.012, "actual channels: h = gamma * ch * gap", "1", gt=0)
    beta: float = net_opt(
        "beta", 1.0, "virtual channels: h = h_inf + (h0 - h_inf) exp(-beta ch sigma_e)", "1/MPa", ge=0
    )
    h_inf: float = net_opt("h_inf", 4.5e-8, "virtual-channel aperture at infinite contact stress", "m", gt=0)
    h0: float = net_opt("h0", 3.25e-6, "virtual-channel aperture at zero contact stress", "m", gt=0)
    contact_gap: float = net_opt(
        "contact_gap", 0.0, "discs with a gap up to this are in contact (virtual channel)", "m", ge=0
    )
    v_min_fraction: float = opt(0.01, "VP volume floor as a fraction of the mean VP volume", "1", gt=0, lt=1)
    sigma_mode: str = net_opt(
        "sigma_mode",
        "rest",
        "contact stress of virtual channels: rest (stress-free bonds) or geometric (K_n x overlap)",
        choices=SIGMA_MODES,
    )
    wall_sigma_e: float = opt(0.0, "contact stress of discs touching a wall", "Pa", ge=0)
    itz_h0: float | None = opt(
        None, "h0 of channels with an ITZ disc (calibrated on the p = 20 % permeability); null = h0", "m", gt=0
    )
    itz_contact_gap: float | None = opt(None, "contact_gap of channels with an ITZ disc; null = contact_gap", "m", ge=0)
    itz_ch: float | None = net_opt(
        "itz_ch",
        None,
        "channel aperture factor of channels with an ITZ disc (calibrated on the p = 20 % permeability); null = ch",
        "1",
        gt=0,
    )
    hydraulic_geometry: str = net_opt(
        "hydraulic_geometry",
        "midplane",
        "geometry of the channels: midplane (the discs' mid-plane gaps) or layer "
        "(the discs read as a layer of spheres: gaps widened by hydraulic_offset, contacts "
        "virtual where the overlap reaches virtual_overlap)",
        choices=("midplane", "layer"),
    )
    hydraulic_offset: float = net_opt(
        "hydraulic_offset",
        0.0,
        "layer: hydraulic gap of two discs = their mid-plane gap + this (a disc and a wall: half of it)",
        "m",
        ge=0,
    )
    virtual_overlap: float = net_opt(
        "virtual_overlap",
        0.0,
        "layer: a contact is a virtual channel when the discs' overlap is at least this (at most hydraulic_offset)",
        "m",
        ge=0,
    )
    aggregate: str = opt(
        "sealed",
        "channels between the discs of a rigid aggregate: sealed (a barrier, the paper) or porous (like mortar)",
        choices=("sealed", "porous"),
    )
    inlet_side: str = opt("bottom", "side of the inlet reservoir (export)", choices=SIDES)
    outlet_side: str = opt("top", "side of the outlet reservoir (export)", choices=SIDES)

    def cross_check(self, where):
        if self.h_inf >= self.h0:
            raise _error(f"{where}.h_inf", self.h_inf, f"less than {where}.h0 = {self.h0}")
        if self.hydraulic_geometry == "layer" and self.virtual_overlap > self.hydraulic_offset:
            raise _error(
                f"{where}.virtual_overlap",
                self.virtual_overlap,
                f"at most {where}.hydraulic_offset = {self.hydraulic_offset}",
            )
        if self.inlet_side == self.outlet_side:
            raise _error(f"{where}.outlet_side", self.outlet_side, f"a side other than the inlet ({self.inlet_side})")


@dataclass
class FluidConfig:
    """Liquid and gas properties (docs/model.md §4)."""

    liquid_viscosity: float = opt(10.02e-4, "dynamic viscosity of water", "Pa s", gt=0)
    gas_viscosity: float = opt(1.8e-5, "dynamic viscosity of air", "Pa s", gt=0)
    liquid_density: float = opt(998.321, "water density at the reference pressure", "kg/m^3", gt=0)
    liquid_compressibility: float = opt(1e-10, "c_l in rho_l = rho0 exp(c_l (p - P0))", "1/Pa", gt=0)
    reference_pressure: float = opt(1e5, "P0: gauge zero and the reference of rho0", "Pa", gt=0)
    temperature: float = opt(293.16, "temperature of the (isothermal) gas", "K", gt=0)
    gas_molar_mass: float = opt(0.02897, "molar mass of air", "kg/mol", gt=0)
    surface_tension: float = opt(0.0728, "water-air surface tension", "N/m", gt=0)
    contact_angle_deg: float = opt(0.0, "contact angle of water on the solid", "deg", ge=0, lt=90)


@dataclass
class FlowConfig:
    """Time integration and capillary rules of the pore-network flow (docs/model.md §6, docs/numerics.md)."""

    scheme: str = opt(
        "implicit",
        "implicit (backward Euler in pressure) or explicit (forward Euler, the reference)",
        choices=FLOW_SCHEMES,
    )
    ds_max: float = opt(0.05, "implicit: largest change of saturation per step (x V / mean V)", "1", gt=0, le=1)
    dt_max: float = opt(1.0, "implicit: largest time step", "s", gt=0)
    dt_init: float = opt(1e-6, "implicit: first time step", "s", gt=0)
    linear_solver: str = opt(
        "auto",
        "implicit: Newton's linear solve: direct (host sparse LU), iterative (Newton on "
        "the device, BiCGSTAB + flow.preconditioner) or auto (iterative from 20000 VPs, "
        "else direct)",
        choices=LINEAR_SOLVERS,
    )
    preconditioner: str = opt(
        "amg",
        "implicit, iterative: BiCGSTAB's preconditioner: amg (aggregation multigrid "
        "V-cycle, ~5 iterations a Newton iteration), cpr (AMG V-cycle on the decoupled pressure "
        "equations, then block Gauss-Seidel: fewer iterations than amg at a wetting front) or "
        "jacobi (2 x 2 block Jacobi, ~70)",
        choices=PRECONDITIONERS,
    )
    amg_precision: str = opt(
        "float32",
        "implicit, iterative, amg: precision of the fine level's blocks in the V-cycle "
        "(float32: half its matrix traffic; the Krylov solve and Newton stay float64)",
        choices=AMG_PRECISIONS,
    )
    predictor: str = opt(
        "auto",
        "implicit: Newton's first pressure: linear (extrapolated in time from the last "
        "step, where the VP's wet flag held), none (the state at the step's start) or auto (linear "
        "with the iterative solver, none with the direct one)",
        choices=PREDICTORS,
    )
    linear_tol: float = opt(1e-6, "implicit, iterative: relative residual of the linear solve", "1", gt=0, lt=1)
    liquid_solve: bool = opt(
        True,
        "implicit: where the network holds no gas (every VP saturated and wet, no open "
        "gas face), Newton's linear solve (host LU or device BiCGSTAB) is the liquid rows' alone "
        "(one unknown a VP instead of two: the same update, a quarter of the matrix)",
    )
    linear_maxiter: int = opt(
        500,
        "implicit, iterative: most BiCGSTAB iterations per Newton iteration (then the host LU solves that iteration)",
        gt=0,
    )
    max_newton: int = opt(
        25,
        "implicit: Newton iterations of a step before it is retried at dt / 2 (the kinks of "
        "the capillary laws can take 10-30)",
        gt=0,
    )
    explicit_safety: float = opt(0.5, "explicit: dt = this x the stability bound c V / sum G", "1", gt=0, le=1)
    s_wet: float = opt(0.999, "a VP is wet (liquid-filled) at saturation >= s_wet", "1", gt=0, le=1)
    gas_entry_factor: float = opt(1.0, "gas enters a wet VP when p_gas - p_wet > factor x P_c", "1", ge=0)
    pc_prefactor: float = net_opt(
        "pc_prefactor", 1.0, "P_c = prefactor x (the capillary_law's P_c)", "1", table=CALIBRATED_FLOW, gt=0
    )
    capillary_law: str = net_opt(
        "capillary_law",
        "tube",
        "meniscus of a channel of aperture h: tube (P_c = 2 sigma cos(theta) / r_t, "
        "r_t = h / 2) or slit (between plates: P_c = 2 sigma cos(theta) / h)",
        table=CALIBRATED_FLOW,
        choices=("tube", "slit"),
    )
    reynolds_limit: float = opt(10.0, "warn when a channel's Reynolds number rho v 2h / mu exceeds it", "1", gt=0)
    reynolds_stop: bool = opt(False, "stop the run (instead of warning) when the Reynolds limit is exceeded")


@dataclass
class PermeabilityConfig:
    """Darcy test: saturated specimen between two liquid reservoirs, the other sides sealed."""

    inlet_pressure: float = opt(4.0e6, "liquid reservoir pressure at the inlet (absolute)", "Pa", gt=0)
    outlet_pressure: float = opt(1.0e6, "liquid reservoir pressure at the outlet (absolute)", "Pa", gt=0)
    steady_tol: float = opt(
        1e-4, "steady when |Q_in - Q_out| / Q_out and the change of Q per check are below this", "1", gt=0, lt=1
    )
    max_time: float = opt(10.0, "stop (with an error) if not steady after this simulated time", "s", gt=0)
    laminar_cap: bool = opt(
        False,
        "narrow each channel whose steady flow would exceed flow.reynolds_limit to the "
        "aperture that carries it at the limit (a laminar primary flow at this pressure "
        "difference)",
    )
    chosen_ch: float | None = opt(
        None,
        "the aperture factor calibrated on this specimen's chosen permeability "
        "(the report's T6 row reads kappa there; it must be one of network.ch); "
        "null = 1",
        "1",
        gt=0,
    )

    def cross_check(self, where):
        if self.inlet_pressure <= self.outlet_pressure:
            raise _error(
                f"{where}.outlet_pressure",
                self.outlet_pressure,
                f"a number < {where}.inlet_pressure = {self.inlet_pressure!r}",
            )


@dataclass
class SorptivityConfig:
    """Sorptivity test: dry specimen, liquid reservoir at the inlet, gas reservoir at the outlet."""

    initial_pressure: float = opt(1e5, "initial pressure of every VP (absolute)", "Pa", gt=0)
    initial_saturation: float = opt(0.0, "initial liquid saturation of every VP", "1", ge=0, le=1)
    inlet_pressure: float = opt(1.4e5, "liquid reservoir pressure (absolute)", "Pa", gt=0)
    outlet_pressure: float = opt(1.0e5, "gas reservoir pressure (absolute)", "Pa", gt=0)
    duration: float = opt(90.0, "simulated time", "s", gt=0)
    samples: int = opt(60, "samples of i(t), evenly spaced in sqrt(t)", ge=4)
    map_times: list = opt(
        [5.0, 20.0, 45.0, 90.0], "times of the liquid-fraction maps (clipped to duration)", "s", gt=0, listable=True
    )
    fit_start: float = opt(1.0, "the sorptivity fit starts at this time", "s", ge=0)
    fit_front_fraction: float = opt(
        0.9, "the fit ends when the wet front reaches this fraction of the height", "1", gt=0, le=1
    )


@dataclass
class CapillaryConfig:
    """Capillary flow test (paper section 5): a partly saturated specimen draws liquid from one face,
    every other face sealed."""

    initial_pressure: float = opt(1e5, "initial pressure of every VP (absolute)", "Pa", gt=0)
    initial_saturation: float = opt(0.97, "initial liquid fraction of every VP", "1", ge=0, le=1)
    inlet_pressure: float = opt(1.4e5, "liquid reservoir pressure on the inlet face (absolute)", "Pa", gt=0)
    inlet_side: str = opt("bottom", "the face in contact with the water (the others are sealed)", choices=SIDES)
    duration: float = opt(90.0, "simulated time", "s", gt=0)
    samples: int = opt(60, "samples of the time series, evenly spaced in sqrt(t)", ge=4)
    map_times: list = opt(
        [1.0, 10.0, 90.0], "times of the four-panel maps (clipped to duration)", "s", gt=0, listable=True
    )
    high_pressure: float | None = opt(
        None,
        "VPs at or above this absolute pressure form the high hydraulic pressure zone; null = the inlet pressure",
        "Pa",
        gt=0,
    )
    gas_replaced_fraction: float = opt(
        0.5,
        "time to replace this fraction of the initial gas volume by liquid "
        "(time_to_gas_replaced_s): a filling time that exists while trapped gas "
        "still creeps out",
        "1",
        gt=0,
        le=1,
    )
    uptake_complete: float = opt(
        0.99,
        "time to full saturation: the absorbed liquid reaches this fraction of "
        "its final value (the trapped gas bounds it)",
        "1",
        gt=0,
        lt=1,
    )
    sorptivity_dt_max: float = opt(
        1.0,
        "flow.dt_max of the sorptivity stage: its S does not depend on it "
        "(studies/tradeoff), and a small one costs Newton retries in the dry front",
        "s",
        gt=0,
    )
    sorptivity_test: bool = opt(
        True,
        "also run the sorptivity test (dry start, gas vented on the opposite "
        "face, the sorptivity section) on the same specimen: Hall's S of the summary",
    )
    checkpoint_minutes: float = opt(
        5.0,
        "write checkpoint.h5 (--resume) at the first sample after this much wall time, and after the sorptivity stage",
        "min",
        gt=0,
    )


@dataclass
class MechanicsConfig:
    """How the skeleton takes part in a flow test (docs/model.md §8)."""

    mode: str = opt(
        "none",
        "none (rigid skeleton), quasi_static (relax the DEM after each flow step) or "
        "dynamic (DEM steps with the flow sub-cycled)",
        choices=MECHANICS_MODES,
    )
    relax_max_steps: int = opt(2000, "quasi_static: DEM steps per relaxation at most", ge=1)
    relax_speed: float = opt(1e-5, "quasi_static: relaxed when the fastest sphere is slower", "m/s", gt=0)
    coupling_interval: int = opt(100, "dynamic: DEM steps between two flow updates", ge=1)
    rebuild_on_break: bool = opt(True, "remesh (new Delaunay triangulation) when a bond breaks")
    rebuild_displacement: float = opt(
        0.2, "remesh when a sphere moved this fraction of the mean radius since the last mesh", "1", gt=0
    )


@dataclass
class LoadConfig:
    """An external mechanical load held by the plates during a flow test."""

    stress: float = opt(0.0, "compressive plate stress applied before the flow and then held (0: none)", "Pa", ge=0)
    direction: str = opt(
        "vertical",
        "load direction; horizontal = the specimen turned by 90 degrees under "
        "the plates (the water face turns with it)",
        choices=LOAD_DIRECTIONS,
    )
    strain_rate: float = opt(1.0, "plate strain rate while loading", "1/s", gt=0)
    flow_strain_rate: float = opt(
        0.0,
        "plate strain rate kept during the flow (mechanics.mode: dynamic): the "
        "specimen is crushed while the liquid flows, the plates stop once it has failed "
        "(stress < half its peak); 0 = plates held",
        "1/s",
        ge=0,
    )


@dataclass
class Config:
    """A whole run."""

    name: str = opt(
        "run",
        "run name: output goes to runs/<name>/",
        pattern=r"[\w.-]+",
        allowed="a folder name of letters, digits, '_', '.' or '-'",
    )
    test: str = opt("uniaxial", "which test to simulate", choices=TESTS)
    device: str = opt("cpu", "Warp device", pattern=r"cpu|cuda(:\d+)?", allowed="'cpu', 'cuda' or 'cuda:N'")
    precision: str = opt("float64", "floating-point precision of the simulation", choices=PRECISIONS)
    specimen: SpecimenConfig = section(SpecimenConfig, "specimen geometry and packing")
    dem: DemConfig = section(DemConfig, "DEM contact law and integration")
    uniaxial: UniaxialConfig = section(UniaxialConfig, "uniaxial compression test")
    network: NetworkConfig = section(NetworkConfig, "pore network")
    fluid: FluidConfig = section(FluidConfig, "fluid properties")
    flow: FlowConfig = section(FlowConfig, "pore-network flow integration")
    permeability: PermeabilityConfig = section(PermeabilityConfig, "Darcy permeability test")
    sorptivity: SorptivityConfig = section(SorptivityConfig, "sorptivity test")
    capillary: CapillaryConfig = section(CapillaryConfig, "capillary flow test")
    mechanics: MechanicsConfig = section(MechanicsConfig, "skeleton mechanics during flow")
    load: LoadConfig = section(LoadConfig, "mechanical load held during flow")
    output: OutputConfig = section(OutputConfig, "output files")
    allow_long: bool = opt(
        False,
        "run even when the predicted cost is absurd (more than an hour at best: "
        "docs/checks.md); otherwise such a run stops up front naming the keys to change",
    )
    scheduler: str | None = opt(
        None,
        "where sweep, calibrate and suites run their tasks: none (this process, "
        "or --jobs local processes), 'local' (a Dask LocalCluster) or a Dask scheduler's "
        "address tcp://host:port; --scheduler overrides it",
        pattern=r"local|(tcp|tls|inproc|ucx|ws|wss)://\S+",
        allowed="'local' or a Dask address such as tcp://host:8786",
    )

    def run_dir(self) -> Path:
        """Folder the run writes to: ``output.dir`` or ``runs/<name>``."""
        return Path(self.output.dir) if self.output.dir else Path("runs") / self.name


SECTIONS = {f.name: f.type for f in dataclasses.fields(Config) if dataclasses.is_dataclass(f.type)}


_TYPE_WORDS = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
_PREFIXES = {"G": 1e9, "M": 1e6, "k": 1e3, "c": 1e-2, "m": 1e-3, "u": 1e-6, "µ": 1e-6, "n": 1e-9}
_UNITS = {"Pa": 1.0, "m": 1.0, "s": 1.0, "N": 1.0, "kg/m^3": 1.0, "kg/m3": 1.0, "1/s": 1.0, "/s": 1.0, "%": 0.01}
_NUMBER_WITH_UNIT = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S.*?)\s*")


def _error(key, value, allowed, hint=""):
    return ConfigError(f"config key '{key}': got {value!r}, allowed: {allowed}" + (f" ({hint})" if hint else ""))


def _unknown(where, key, fields):
    dotted = f"{where}.{key}" if where else str(key)
    close = difflib.get_close_matches(str(key), list(fields), n=1)
    maybe = f" (did you mean '{close[0]}'?)" if close else ""
    level = f"in section '{where}'" if where else "at the top level"
    return ConfigError(f"config key '{dotted}': unknown key{maybe}; allowed keys {level}: {', '.join(fields)}")


def _unwrap_optional(tp):
    """(base type, whether None is allowed) of a field annotation such as ``float | None``."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
        return next(a for a in args if a is not type(None)), True
    return tp, False


def _fmt(x):
    return repr(x) if isinstance(x, str) else f"{x:g}"


def _short(x):
    """A number as a user would type it: 4000000.0 -> '4.0e6', 0.05 -> '0.05'."""
    if 1e-3 <= abs(x) < 1e3:
        return f"{x:g}"
    mantissa, exponent = f"{x:.6e}".split("e")
    mantissa = mantissa.rstrip("0")
    return f"{mantissa}{'0' if mantissa.endswith('.') else ''}e{int(exponent)}"


def _allowed(f):
    """What a field accepts, in words: 'a number in [0, 1)', 'one of 'top', 'both''..."""
    base, optional = _unwrap_optional(f.type)
    m = f.metadata
    if "allowed" in m:
        text = m["allowed"]
    elif "choices" in m:
        text = "one of " + ", ".join(_fmt(c) for c in m["choices"])
    elif m.get("exists"):
        text = "the path of an existing file"
    else:
        text = _TYPE_WORDS.get(float if m.get("listable") else base, getattr(base, "__name__", str(base)))
        lo = next(((k, m[k]) for k in ("gt", "ge") if k in m), None)
        hi = next(((k, m[k]) for k in ("lt", "le") if k in m), None)
        if lo and hi:
            text += f" in {'(' if lo[0] == 'gt' else '['}{_fmt(lo[1])}, {_fmt(hi[1])}{')' if hi[0] == 'lt' else ']'}"
        elif lo or hi:
            k, v = lo or hi
            text += f" {dict(gt='>', ge='>=', lt='<', le='<=')[k]} {_fmt(v)}"
    if m.get("listable"):
        text += ", or a list of them"
    return text + (" or null" if optional else "")


def _parse_number(value, want_int):
    """int/float from a number or numeric string (PyYAML reads '5e-8' as a string); else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            return None
    if not isinstance(value, (int, float)):
        return None
    if want_int:
        return int(value) if isinstance(value, int) or value.is_integer() else None
    return float(value) if math.isfinite(value) else None


def _unit_hint(text):
    """For '4 MPa' the hint 'SI units only: write 4.0e6'; '' when text is not number + unit."""
    match = _NUMBER_WITH_UNIT.fullmatch(text)
    if not match:
        return ""
    number, unit = float(match[1]), match[2]
    scale = _UNITS.get(unit)
    if scale is None and unit[1:] in _UNITS and unit[0] in _PREFIXES:
        scale = _PREFIXES[unit[0]] * _UNITS[unit[1:]]
    if scale is None:
        return "SI units only: write a plain number in SI units"
    return f"SI units only: write {_short(number * scale)}"


def _resolve_file(value, key, base_dir):
    """Absolute path of an existing file: relative paths try the YAML's folder, then the cwd."""
    path = Path(value).expanduser()
    if path.is_absolute():
        tried = [path]
    else:
        tried = ([Path(base_dir) / path] if base_dir is not None else []) + [Path.cwd() / path]
    for candidate in tried:
        if candidate.is_file():
            return str(candidate.resolve())
    raise _error(key, value, "the path of an existing file", "tried: " + ", ".join(str(p) for p in tried))


def _check_value(f, given, key, base_dir):
    """The validated (and converted) value of one field, or a ConfigError."""
    base, optional = _unwrap_optional(f.type)
    m = f.metadata
    if given is None:
        if optional:
            return None
        raise _error(key, given, _allowed(f))
    if m.get("listable"):  # a number, or a non-empty list of numbers (a sweep)
        if isinstance(given, (list, tuple)):
            if not given:
                raise _error(key, given, _allowed(f))
            return [_check_scalar(f, float, v, f"{key}[{k}]", base_dir) for k, v in enumerate(given)]
        value = _check_scalar(f, float, given, key, base_dir)
        return [value] if base is list else value
    return _check_scalar(f, base, given, key, base_dir)


def _check_scalar(f, base, given, key, base_dir):
    m = f.metadata
    value = given
    if base in (int, float):
        value = _parse_number(given, base is int)
        if value is None:
            hint = _unit_hint(given) if isinstance(given, str) else ""
            raise _error(key, given, _allowed(f), hint)
    elif base in (bool, str) and not isinstance(given, base):
        scalar = isinstance(given, (int, float))
        hint = "quote it to make it a string" if base is str and scalar else ""
        raise _error(key, given, _allowed(f), hint)
    obeys = (
        all(op(value, m[k]) for k, op in _BOUNDS.items() if k in m)
        and value in m.get("choices", (value,))
        and ("pattern" not in m or re.fullmatch(m["pattern"], value))
    )
    if not obeys:
        raise _error(key, given, _allowed(f))
    if m.get("exists"):
        value = _resolve_file(value, key, base_dir)
    return value


def _build(cls, data, where, base_dir):
    """An instance of schema class ``cls`` from a mapping, every key and value checked."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise _error(
            where or "<top level>", data, "a mapping with keys " + ", ".join(f.name for f in dataclasses.fields(cls))
        )
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name in data:
        if name not in fields:
            raise _unknown(where, name, fields)
    values = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(f.type):
            values[name] = _build(f.type, data.get(name), key, base_dir)
        elif name in data:
            values[name] = _check_value(f, data[name], key, base_dir)
    obj = cls(**values)
    if hasattr(obj, "cross_check"):
        obj.cross_check(where)
    return obj


def apply_override(d, item):
    """Set ``"a.b.c=value"`` in the raw config dict ``d``; value is read as a YAML scalar/list."""
    path, sep, text = item.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. specimen.seed=7")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"override {item!r}: the value is not valid YAML ({exc})") from None
    names = path.split(".")
    cls, node = Config, d
    for i, name in enumerate(names):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            raise _unknown(".".join(names[:i]), name, fields)
        if i == len(names) - 1:
            node[name] = value
            return
        cls = fields[name].type
        if not dataclasses.is_dataclass(cls):
            raise ConfigError(
                f"override {item!r}: config key '{'.'.join(names[: i + 1])}' "
                f"is a value, not a section, so it has no key '{names[i + 1]}'"
            )
        if not isinstance(node.get(name), dict):
            node[name] = {}
        node = node[name]


def config_from_dict(d, overrides=(), base_dir=None):
    """A validated :class:`Config` from a raw dict plus ``KEY=VALUE`` overrides.

    ``base_dir`` is where relative file paths are looked for first (the YAML file's folder).
    """
    if isinstance(overrides, str):
        overrides = [overrides]
    data = copy.deepcopy(d) if d is not None else {}
    if not isinstance(data, dict):
        raise _error("<top level>", data, "a mapping of config keys")
    for item in overrides:
        apply_override(data, item)
    return _build(Config, data, "", base_dir)


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last)."""


def _mapping_without_duplicates(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        line = key_node.start_mark.line + 1
        try:
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice (lines {seen[key]} and {line})", key_node.start_mark
                )
            seen[key] = line
        except TypeError:  # an unhashable key: the base constructor names it
            continue
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def read_yaml(path, what="config file"):
    """The mapping of a YAML file, or a ConfigError naming the file and what is wrong with it:
    unreadable, a folder, not UTF-8, invalid YAML, a key given twice, empty, or not a mapping."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} '{path}': is a folder, not a YAML file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{what} '{path}': cannot be read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{what} '{path}': not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line}); save it as UTF-8"
        ) from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{what} '{path}': invalid YAML{where}: {problem}") from None
    if data is None:
        raise ConfigError(f"{what} '{path}': is empty (no keys); a config needs at least 'test' (see configs/*.yaml)")
    if not isinstance(data, dict):
        raise ConfigError(f"{what} '{path}': the top level must be a mapping of keys, got {type(data).__name__}")
    return data


def load_config(path, overrides=()):
    """A validated :class:`Config` from a YAML file plus ``KEY=VALUE`` overrides."""
    path = Path(path)
    return config_from_dict(read_yaml(path), overrides, base_dir=path.parent)


def config_to_dict(cfg):
    """The full resolved config as plain Python types (YAML/JSON-serialisable)."""
    return dataclasses.asdict(cfg)


def describe(cls=Config, prefix=""):
    """Every key of a schema class: dicts of key, type, default, unit, doc and allowed values."""
    rows = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(f.type):
            rows += describe(f.type, key + ".")
            continue
        base, optional = _unwrap_optional(f.type)
        tname = "float | list" if f.metadata.get("listable") else getattr(base, "__name__", str(base))
        rows.append(
            {
                "key": key,
                "type": tname + (" | None" if optional else ""),
                "default": f.metadata.get("default", f.default),
                "unit": f.metadata.get("unit", ""),
                "doc": f.metadata["doc"],
                "allowed": _allowed(f),
            }
        )
    return rows
