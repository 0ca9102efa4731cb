"""The config -> physics mapping that the cases share: a config's specimen, its pore network and
the parameters of the network and the flow.

This is the one place a ``Config`` becomes physics inputs (``NetworkParams``, ``FlowParams``,
the t_z depth, the sealed groups and ITZ discs of build_network). The physics classes have no
defaults of their own, so every run, case and test takes its values from the config schema
through here. The driver and every case (experiments/) import it; it imports no case.
"""

from __future__ import annotations

import math

from .dem.build import default_depth
from .flow.build import EOS_MAX_ITER, GAS_CONSTANT, VACUUM_FLOOR, FlowParams
from .network import NetworkParams, build_network
from .specimen import check_geometry, generate_specimen, load_csv


def make_packing(sc, log=None):
    """The specimen of a ``specimen`` config section: loaded from ``file`` or generated, then
    checked (``specimen.check_geometry``: every test gets the same checks). ``log``: progress
    lines of a long generation."""
    if sc.file:
        packing = load_csv(sc.file, width=sc.width, height=sc.height)
        check_geometry(packing, f"specimen.file '{sc.file}'")
        return packing
    packing = generate_specimen(
        sc.kind,
        seed=sc.seed,
        width=sc.width,
        height=sc.height,
        n_spheres=sc.n_spheres,
        d_min=sc.d_min,
        d_max=sc.d_max,
        porosity=sc.porosity,
        aggregate_spheres=sc.aggregate_spheres,
        aggregate_size=sc.aggregate_size,
        itz_layers=sc.itz_layers,
        itz_d=sc.itz_d,
        itz_porosity=sc.itz_porosity,
        log=log,
        generator=sc.generator,
        grading=sc.grading,
    )
    check_geometry(packing, f"specimen (generated {sc.kind}, seed {sc.seed})")
    return packing


def single_ch(cfg, ch=None):
    """The one aperture factor a run uses: ``ch`` if given, else ``network.ch`` (not a sweep)."""
    if ch is not None:
        return float(ch)
    if isinstance(cfg.network.ch, list):
        if len(cfg.network.ch) != 1:
            raise ValueError(
                f"config key 'network.ch': got the sweep {cfg.network.ch}, but this needs one "
                f"number (pick one with --set network.ch={cfg.network.ch[0]:g})"
            )
        return float(cfg.network.ch[0])
    return float(cfg.network.ch)


def run_depth(cfg, packing):
    """t_z: ``dem.depth`` or ``dem.depth_rule`` (fluid volumes and DEM stresses use one depth)."""
    return cfg.dem.depth if cfg.dem.depth is not None else default_depth(packing.r, packing.phase, cfg.dem.depth_rule)


def network_params(cfg, ch=None) -> NetworkParams:
    """NetworkParams from the config's ``network`` section (and E_c of ``dem``, for sigma_mode
    geometric); ``ch`` overrides ``network.ch`` (one value of a sweep)."""
    nc = cfg.network
    return NetworkParams(
        ch=single_ch(cfg, ch),
        gamma=nc.gamma,
        beta=nc.beta,
        h_inf=nc.h_inf,
        h0=nc.h0,
        contact_gap=nc.contact_gap,
        v_min_fraction=nc.v_min_fraction,
        sigma_mode=nc.sigma_mode,
        young_modulus=cfg.dem.young_modulus,
        wall_sigma_e=nc.wall_sigma_e,
        itz_h0=nc.itz_h0,
        itz_contact_gap=nc.itz_contact_gap,
        itz_ch=nc.itz_ch,
        hydraulic_geometry=nc.hydraulic_geometry,
        hydraulic_offset=nc.hydraulic_offset,
        virtual_overlap=nc.virtual_overlap,
    )


def flow_params(cfg, boundary, initial_pressure, initial_saturation) -> FlowParams:
    """FlowParams from the config's ``fluid`` and ``flow`` sections (SI), with the case's
    boundary conditions and initial state; the EOS's solver settings and the gas constant are
    the flow's own (flow/build.py)."""
    f, fl = cfg.fluid, cfg.flow
    return FlowParams(
        rho0=f.liquid_density,
        c_l=f.liquid_compressibility,
        p0=f.reference_pressure,
        mu_l=f.liquid_viscosity,
        mu_g=f.gas_viscosity,
        molar_mass=f.gas_molar_mass,
        gas_constant=GAS_CONSTANT,
        temperature=f.temperature,
        sigma=f.surface_tension,
        theta=math.radians(f.contact_angle_deg),
        pc_prefactor=fl.pc_prefactor,
        capillary_law=fl.capillary_law,
        s_wet=fl.s_wet,
        gas_entry_factor=fl.gas_entry_factor,
        boundary=boundary,
        initial_pressure=initial_pressure,
        initial_saturation=initial_saturation,
        safety=fl.explicit_safety,
        eos_tol=None,
        eos_max_iter=EOS_MAX_ITER,
        vacuum_floor=VACUUM_FLOOR,
    )


def itz_discs(packing):
    """(n,) bool: the ITZ discs (phase 2), or None when there are none."""
    return packing.phase == 2 if (packing.phase == 2).any() else None


def sealed_groups(cfg, packing):
    """The clump ids when ``network.aggregate`` is sealed (docs/model.md §5, N6), else None."""
    return packing.clump if cfg.network.aggregate == "sealed" and (packing.clump >= 0).any() else None


def make_network(cfg, packing, ch=None):
    """The pore network of a config's specimen at rest (stress-free bonds: no contact forces).

    t_z is the run's stress depth (``run_depth``). ``ch`` overrides ``network.ch`` (one value
    of a sweep).
    """
    return build_network(
        packing.x,
        packing.y,
        packing.r,
        packing.width,
        packing.height,
        run_depth(cfg, packing),
        network_params(cfg, ch),
        sealed_groups=sealed_groups(cfg, packing),
        itz_discs=itz_discs(packing),
    )
