"""Flow model and initial state from a PoreNetwork (docs/model.md §4-6)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..network import SIDE_NAMES
from ..wp_runtime import init_warp, precision as _precision
from .eos import update_pressure
from .explicit import reset_balance
from .laws import gas_density_np, liquid_density_np
from .types import BOUNDARY_SLOTS, FlowModel, FlowState


# The flow's own constants (no config key): FlowParams' values of them in every run (scene.flow_params)
GAS_CONSTANT = 8.314462618  # J/(mol K)
EOS_MAX_ITER = 100  # Newton iterations of the EOS solve (eos.py)
VACUUM_FLOOR = 2339.0  # Pa absolute: gas density at max(p, floor) (eos.py; water's vapour pressure, 20 C)


@dataclass
class FlowParams:
    """Fluid constants, boundary conditions and the initial state (SI). No defaults: the values
    come from the config schema (scene.flow_params), so a run and a test use the same ones."""

    rho0: float  # kg/m^3 at p0
    c_l: float  # 1/Pa
    p0: float  # Pa
    mu_l: float  # Pa s
    mu_g: float  # Pa s
    molar_mass: float  # kg/mol
    gas_constant: float  # J/(mol K)
    temperature: float  # K
    sigma: float  # N/m
    theta: float  # contact angle, rad
    pc_prefactor: float
    capillary_law: str  # "tube": P_c = 4 sigma cos(theta) / h; "slit": 2 sigma cos(theta) / h
    s_wet: float
    gas_entry_factor: float  # gas enters a wet side when p_gas - p_wet > factor * P_c
    # {side ("bottom"/"top"/"left"/"right" or 0..3): (absolute pressure Pa, liquid fraction)}
    boundary: dict
    initial_pressure: float  # Pa, absolute
    initial_saturation: float
    safety: float  # stable_dt
    eos_tol: float | None  # None: 1e-13 (float64), 1e-6 (float32)
    eos_max_iter: int
    vacuum_floor: float  # Pa absolute: gas density at max(p, floor) (eos.py)

    def __post_init__(self):
        for k in ("rho0", "c_l", "p0", "mu_l", "mu_g", "molar_mass", "gas_constant", "temperature", "safety"):
            if not getattr(self, k) > 0.0:
                raise ValueError(f"FlowParams.{k} must be > 0, got {getattr(self, k)!r}")
        if self.capillary_law not in CAPILLARY_FACTOR:
            raise ValueError(f"FlowParams.capillary_law: got {self.capillary_law!r}, allowed {tuple(CAPILLARY_FACTOR)}")
        if not 0.0 < self.s_wet <= 1.0:
            raise ValueError(f"FlowParams.s_wet must be in (0, 1], got {self.s_wet!r}")
        if not 0.0 <= self.initial_saturation <= 1.0:
            raise ValueError(f"FlowParams.initial_saturation must be in [0, 1], got {self.initial_saturation!r}")


# P_c = factor * sigma cos(theta) / h: a tube of radius h / 2, or the slit between two plates h apart
CAPILLARY_FACTOR = {"tube": 4.0, "slit": 2.0}


def _side_index(side):
    if isinstance(side, str):
        if side not in SIDE_NAMES:
            raise ValueError(f"boundary side {side!r}: allowed {SIDE_NAMES}")
        return SIDE_NAMES.index(side)
    if int(side) not in (0, 1, 2, 3):
        raise ValueError(f"boundary side {side!r}: allowed 0..3 or {SIDE_NAMES}")
    return int(side)


def build_flow(net, params: FlowParams, device: str = "cpu", precision: str = "float64"):
    """(FlowModel, FlowState) for a PoreNetwork-like object (the arrays named in network.py)."""
    wp = init_warp()
    p = params
    prec = _precision(precision)
    dt_ = prec.np_dtype
    npo = int(np.asarray(net.pore_volume).shape[0])
    conns = np.asarray(net.throat_conns, dtype=np.int64).reshape(-1, 2)
    bpore = np.asarray(net.boundary_pore, dtype=np.int64).reshape(-1)
    bside = np.asarray(net.boundary_side, dtype=np.int64).reshape(-1)
    nb = len(bpore)
    open_ = np.zeros(nb, dtype=np.int32)
    bp = np.zeros(nb)
    bf = np.zeros(nb)
    named = {}
    for side, (pres, frac) in p.boundary.items():
        k = _side_index(side)
        if not 0.0 <= frac <= 1.0:
            raise ValueError(f"boundary {side!r}: liquid fraction must be in [0, 1], got {frac!r}")
        if not pres > 0.0:
            raise ValueError(f"boundary {side!r}: pressure must be > 0 Pa (absolute), got {pres!r}")
        sel = bside == k
        open_[sel], bp[sel], bf[sel] = 1, pres - p.p0, frac
        named[SIDE_NAMES[k]] = (float(pres), float(frac))
    tol = p.eos_tol if p.eos_tol is not None else (1e-13 if precision == "float64" else 1e-6)

    def arr(a, dtype=None):
        return wp.array(
            np.ascontiguousarray(a, dtype=dtype or dt_), dtype=None if dtype else prec.scalar, device=device
        )

    def iarr(a):
        return wp.array(np.ascontiguousarray(a, dtype=np.int32), dtype=wp.int32, device=device)

    m = FlowModel(
        device=device,
        precision=prec,
        n_pores=npo,
        n_throats=len(conns),
        n_faces=nb,
        depth=float(net.depth),
        throat_i=iarr(conns[:, 0]),
        throat_j=iarr(conns[:, 1]),
        throat_aperture=arr(np.asarray(net.throat_aperture).reshape(-1)),
        throat_length=arr(np.asarray(net.throat_length).reshape(-1)),
        face_pore=iarr(bpore),
        face_side=iarr(bside),
        face_aperture=arr(np.asarray(net.boundary_aperture).reshape(-1)),
        face_length=arr(np.asarray(net.boundary_length).reshape(-1)),
        face_open=iarr(open_),
        face_pressure=arr(bp),
        face_liquid_fraction=arr(bf),
        rho0=p.rho0,
        c_l=p.c_l,
        p0=p.p0,
        mu_l=p.mu_l,
        mu_g=p.mu_g,
        molar_mass=p.molar_mass,
        gas_constant=p.gas_constant,
        temperature=p.temperature,
        sigma=p.sigma,
        cos_theta=math.cos(p.theta),
        pc_prefactor=p.pc_prefactor,
        capillary_factor=CAPILLARY_FACTOR[p.capillary_law],
        s_wet=p.s_wet,
        gas_entry_factor=p.gas_entry_factor,
        eos_tol=tol,
        eos_max_iter=int(p.eos_max_iter),
        vacuum_floor=float(p.vacuum_floor),
        safety=p.safety,
        boundary=named,
    )

    def zeros(n, dtype=None):
        return wp.zeros(n, dtype=dtype or prec.scalar, device=device)

    d = FlowState(
        vp_liquid_mass=zeros(npo),
        vp_gas_mass=zeros(npo),
        vp_volume=arr(np.asarray(net.pore_volume).reshape(-1)),
        vp_pressure=zeros(npo),
        vp_saturation=zeros(npo),
        rate_liquid=zeros(npo),
        rate_gas=zeros(npo),
        out_liquid=zeros(npo),
        out_gas=zeros(npo),
        alpha_liquid=zeros(npo),
        alpha_gas=zeros(npo),
        throat_flux_liquid=zeros(len(conns)),
        throat_flux_gas=zeros(len(conns)),
        face_flux_liquid=zeros(nb),
        face_flux_gas=zeros(nb),
        boundary_mass=zeros(BOUNDARY_SLOTS, wp.float64),
        clipped_mass=zeros(2, wp.float64),
    )
    initial_state(m, d, p.initial_pressure, p.initial_saturation)
    return m, d


def initial_state(m, d, pressure, saturation):
    """Set masses from absolute pressure(s) and saturation(s) (scalars or (np,) arrays), solve the
    EOS, and reset the mass balance. m_l = s V rho_l(q), m_g = (1 - s) V rho_g(q), q = p - p0 (laws.py)."""
    V = d.vp_volume.numpy().astype(np.float64)
    pa = np.broadcast_to(np.asarray(pressure, dtype=np.float64), V.shape)
    s = np.broadcast_to(np.asarray(saturation, dtype=np.float64), V.shape)
    q = pa - m.p0
    set_masses(m, d, s * V * liquid_density_np(m, q), (1.0 - s) * V * gas_density_np(m, q), guess=pa)


def set_masses(m, d, liquid, gas, guess=None):
    """Set the phase masses (kg), solve the EOS, reset the mass balance and the clock."""
    dt_ = m.precision.np_dtype
    d.vp_liquid_mass.assign(np.asarray(liquid, dtype=np.float64).astype(dt_))
    d.vp_gas_mass.assign(np.asarray(gas, dtype=np.float64).astype(dt_))
    if guess is not None:
        d.vp_pressure.assign((np.broadcast_to(guess, (m.n_pores,)) - m.p0).astype(dt_))
    update_pressure(m, d)
    reset_balance(d)
    d.step, d.time = 0, 0.0
