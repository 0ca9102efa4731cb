"""State of the pore-network flow as plain dataclasses of Warp arrays.

``FlowModel`` holds what does not change during a flow run (network geometry, boundary faces,
fluid constants); ``FlowState`` holds what evolves (phase masses, volume, pressure, saturation,
work arrays of the last step, cumulative boundary masses). Pressures are stored as gauge values
relative to ``FlowModel.p0`` (1e5 Pa by default) so that round-off of the absolute pressure does
not swamp small pressure differences; the absolute pressure is ``p0 + pressure``.

Sign conventions: a throat flux is positive from ``throat_i`` to ``throat_j``; a face flux is
positive out of the VP into the reservoir.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# slots of FlowState.boundary_mass (float64, kg, cumulative since the state was made): the
# totals over all faces, then the same four of each side (0 bottom, 1 top, 2 left, 3 right)
IN_LIQUID, IN_GAS, OUT_LIQUID, OUT_GAS = 0, 1, 2, 3
BOUNDARY_SLOTS = 4 + 4 * 4


def side_slot(side, slot):
    """Index in FlowState.boundary_mass of ``slot`` (IN_LIQUID, ...) of the faces on ``side`` (0-3)."""
    return 4 + 4 * int(side) + int(slot)


@dataclass
class FlowModel:
    """Static description of a flow run (SI units)."""

    device: str
    precision: object  # wp_runtime.Precision
    n_pores: int
    n_throats: int
    n_faces: int
    depth: float  # t_z, m
    # channels
    throat_i: object  # (nt,) int32 VP id
    throat_j: object  # (nt,) int32 VP id
    throat_aperture: object  # (nt,) h, m
    throat_length: object  # (nt,) L, m
    # boundary faces: VP -> reservoir of its side
    face_pore: object  # (nb,) int32
    face_side: object  # (nb,) int32, 0 bottom, 1 top, 2 left, 3 right
    face_aperture: object  # (nb,) m
    face_length: object  # (nb,) m
    face_open: object  # (nb,) int32, 1 = reservoir, 0 = sealed
    face_pressure: object  # (nb,) reservoir gauge pressure, Pa (relative to p0)
    face_liquid_fraction: object  # (nb,) reservoir liquid fraction in [0, 1]
    # fluid constants
    rho0: float  # kg/m^3 at p0
    c_l: float  # 1/Pa, liquid compressibility
    p0: float  # Pa, reference pressure (gauge zero)
    mu_l: float  # Pa s
    mu_g: float  # Pa s
    molar_mass: float  # kg/mol, gas
    gas_constant: float  # J/(mol K)
    temperature: float  # K
    sigma: float  # N/m
    cos_theta: float
    pc_prefactor: float
    capillary_factor: float  # 4 (tube) or 2 (slit): P_c = pc_coef / h
    s_wet: float
    gas_entry_factor: float  # gas enters a wet VP when p_gas - p_wet > gas_entry_factor * P_c
    eos_tol: float  # Newton stops at |V_l + V_g - V| <= eos_tol * V
    eos_max_iter: int
    vacuum_floor: float  # Pa absolute, lowest pressure of a VP holding gas
    safety: float  # stable_dt safety factor
    boundary: dict = field(default_factory=dict)  # {side name: (pressure Pa, liquid fraction)}

    @property
    def pc_coef(self) -> float:
        """Pa m: the capillary law P_c = pc_coef / h of a meniscus in a channel of aperture h,
        pc_prefactor x capillary_factor x sigma cos(theta) (docs/model.md §6: 4 for a tube of radius
        h / 2, 2 for a slit); the flow and every reported capillary pressure use this one coefficient."""
        return self.pc_prefactor * self.capillary_factor * self.sigma * self.cos_theta

    @property
    def rt_over_m(self) -> float:
        return self.gas_constant * self.temperature / self.molar_mass


@dataclass
class FlowState:
    """Evolving flow state (kg, m^3, Pa gauge) and the work arrays of the last step."""

    vp_liquid_mass: object  # (np,) kg
    vp_gas_mass: object  # (np,) kg
    vp_volume: object  # (np,) m^3
    vp_pressure: object  # (np,) Pa, gauge relative to FlowModel.p0
    vp_saturation: object  # (np,) V_l / V clipped to [0, 1] (reporting and the flow rules)
    # work arrays (last step)
    rate_liquid: object  # (np,) kg/s net into each VP
    rate_gas: object
    out_liquid: object  # (np,) kg/s, unlimited outgoing sums per VP
    out_gas: object
    alpha_liquid: object  # (np,) outflow limiter factor in [0, 1]
    alpha_gas: object
    throat_flux_liquid: object  # (nt,) kg/s, i -> j, as applied (limited)
    throat_flux_gas: object
    face_flux_liquid: object  # (nb,) kg/s, VP -> reservoir, as applied (limited)
    face_flux_gas: object
    boundary_mass: object  # (BOUNDARY_SLOTS,) float64 kg: IN_LIQUID, ..., OUT_GAS, then by side (side_slot)
    clipped_mass: object  # (2,) float64 kg added by clamping round-off negatives to 0 (l, g)
    initial_mass: tuple = (0.0, 0.0)  # stored (liquid, gas) kg when the balance was last reset
    step: int = 0
    time: float = 0.0

    def flux_rates(self):
        """(throat liquid, throat gas, face liquid, face gas) kg/s held in the flux arrays (host float64)."""
        return tuple(
            a.numpy().astype(np.float64)
            for a in (self.throat_flux_liquid, self.throat_flux_gas, self.face_flux_liquid, self.face_flux_gas)
        )

    def stored_mass(self):
        """(liquid, gas) kg stored in the VPs, summed in float64."""
        return (
            float(np.sum(self.vp_liquid_mass.numpy().astype(np.float64))),
            float(np.sum(self.vp_gas_mass.numpy().astype(np.float64))),
        )
