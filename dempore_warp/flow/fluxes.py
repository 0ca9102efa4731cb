"""Channel and boundary-face mass rates (docs/model.md §6) and their scatter into per-VP rates.

Per channel of aperture h, length L (Poiseuille between plates, times the depth t_z):
    M_phase = rho_phase * k / mu_phase * dP,   k = h^3 t_z / (12 L)   (kg/s)
with these rules (a, b: the two sides; a VP or a reservoir; s = clipped saturation):
- wet side: s >= s_wet. A reservoir has s = its liquid fraction, p = its pressure.
- both wet: liquid only, dP = p_a - p_b, density and liquid content s of the upstream side
  (s >= s_wet here: a factor >= 0.999; 1 in a saturated network) [C].
- meniscus (exactly one side wet): P_c = pc_prefactor * 2 sigma cos(theta) / (h / 2).
  D = p_wet - p_gas + P_c. D > 0: liquid flows wet -> gas side, driven by D, upstream (wet)
  liquid density, times the wet side's s. Otherwise gas enters the wet side only when p_gas -
  p_wet > gas_entry_factor * P_c, driven by the excess (p_gas - p_wet - gas_entry_factor * P_c),
  gas density of the gas side, times its gas fraction 1 - s. Else pinned (no flow). With
  gas_entry_factor = 1 (default) the two thresholds coincide (docs/model.md §6); > 1
  opens a pinned band. [C] The donor's content factors (s of a wet side, >= s_wet, 1 for a
  liquid reservoir; 1 - s of a gas side; s of the upstream side between two wet VPs) make every
  outflow vanish as its donor empties, as the two-phase rule below does: the implicit scheme then
  needs no limiter (implicit.py), even where a VP it keeps wet for a step (frozen wet flags)
  empties within it; with a factor 1 between two wet VPs such a VP (a tiny one at the volume
  floor) would keep draining at s = 0.
  Boundary faces [C]: a liquid reservoir draws into a gas-holding VP with P_c (imbibition), and
  gas from a gas reservoir enters a wet VP only above the entry pressure, but a wet VP at a gas
  reservoir (the specimen's outer surface) loses liquid only by p_wet - p_res > 0: no capillary
  pull out of the specimen.
- neither wet: both phases, upwinded: up = the side of higher pressure; M_l = rho_l(up) k
  s_up / mu_l dP, M_g = rho_g(up) k (1 - s_up) / mu_g dP.
Gas densities are taken at max(p, vacuum_floor), as the EOS takes them (eos.py).
The laws themselves (densities, conductance, P_c, the content factors, upwinding and the
branches above, with their partials for the Newton) are laws.py's; this module launches them.
Outflow limiting (explicit.py): pass 1 stores the raw fluxes and sums each VP's outgoing rate
per phase; the limiter alpha = min(1, m / (dt * out)) of the *donor* VP then scales that
channel's flux of that phase (pass 2, scatter). Reservoirs are never limited.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .laws import RATE, FlowLaws, channel_rates, conductance, conductance_np, make_flow_laws

wp.set_module_options({"enable_backward": False})


@wp.func
def wet_flag(s: Any, s_wet: Any):
    """1 where a side (a VP or a reservoir) of liquid fraction s is wet (s >= s_wet), else 0."""
    w = int(0)
    if s >= s_wet:
        w = 1
    return w


@wp.kernel
def zero_rates(
    # Data out:
    rate_l: wp.array(dtype=Any),
    rate_g: wp.array(dtype=Any),
    out_l: wp.array(dtype=Any),
    out_g: wp.array(dtype=Any),
):
    i = wp.tid()
    z = type(rate_l[i])(0.0)
    rate_l[i] = z
    rate_g[i] = z
    out_l[i] = z
    out_g[i] = z


@wp.kernel
def throat_fluxes(
    # Model:
    throat_i: wp.array(dtype=wp.int32),
    throat_j: wp.array(dtype=wp.int32),
    aperture: wp.array(dtype=Any),
    length: wp.array(dtype=Any),
    tz: Any,
    c: FlowLaws,
    # Data in:
    pressure: wp.array(dtype=Any),  # gauge, Pa
    saturation: wp.array(dtype=Any),
    # Data out:
    flux_l: wp.array(dtype=Any),
    flux_g: wp.array(dtype=Any),
    out_l: wp.array(dtype=Any),
    out_g: wp.array(dtype=Any),
):
    """Raw (unlimited) mass rates i -> j of throat t; each donor's outgoing sums (out_l, out_g)."""
    t = wp.tid()
    i = int(throat_i[t])
    j = int(throat_j[t])
    h = aperture[t]
    s_wet = type(h)(c.s_wet)
    fl, fg = channel_rates(
        pressure[i],
        saturation[i],
        pressure[j],
        saturation[j],
        wet_flag(saturation[i], s_wet),
        wet_flag(saturation[j], s_wet),
        h,
        conductance(h, length[t], tz),
        0,
        c,
    )
    ml = fl[RATE]
    mg = fg[RATE]
    flux_l[t] = ml
    flux_g[t] = mg
    zero = type(ml)(0.0)
    if ml > zero:
        wp.atomic_add(out_l, i, ml)
    elif ml < zero:
        wp.atomic_add(out_l, j, -ml)
    if mg > zero:
        wp.atomic_add(out_g, i, mg)
    elif mg < zero:
        wp.atomic_add(out_g, j, -mg)


@wp.kernel
def face_fluxes(
    # Model:
    face_pore: wp.array(dtype=wp.int32),
    face_open: wp.array(dtype=wp.int32),
    aperture: wp.array(dtype=Any),
    length: wp.array(dtype=Any),
    res_pressure: wp.array(dtype=Any),  # the reservoir's, gauge Pa
    res_fraction: wp.array(dtype=Any),
    tz: Any,
    c: FlowLaws,
    # Data in:
    pressure: wp.array(dtype=Any),  # gauge, Pa
    saturation: wp.array(dtype=Any),
    # Data out:
    flux_l: wp.array(dtype=Any),
    flux_g: wp.array(dtype=Any),
    out_l: wp.array(dtype=Any),
    out_g: wp.array(dtype=Any),
):
    """Raw mass rates out of the VP through face f into its reservoir (0 where sealed)."""
    f = wp.tid()
    i = int(face_pore[f])
    zero = type(tz)(0.0)
    ml = zero
    mg = zero
    if face_open[f] != 0:
        h = aperture[f]
        s_wet = type(h)(c.s_wet)
        fl, fg = channel_rates(
            pressure[i],
            saturation[i],
            res_pressure[f],
            res_fraction[f],
            wet_flag(saturation[i], s_wet),
            wet_flag(res_fraction[f], s_wet),
            h,
            conductance(h, length[f], tz),
            1,
            c,
        )
        ml = fl[RATE]
        mg = fg[RATE]
    flux_l[f] = ml
    flux_g[f] = mg
    if ml > zero:
        wp.atomic_add(out_l, i, ml)
    if mg > zero:
        wp.atomic_add(out_g, i, mg)


@wp.kernel
def scatter_throats(
    # Model:
    throat_i: wp.array(dtype=wp.int32),
    throat_j: wp.array(dtype=wp.int32),
    # Data in:
    alpha_l: wp.array(dtype=Any),
    alpha_g: wp.array(dtype=Any),
    # Data in/out (raw -> limited fluxes):
    flux_l: wp.array(dtype=Any),
    flux_g: wp.array(dtype=Any),
    # Data out:
    rate_l: wp.array(dtype=Any),
    rate_g: wp.array(dtype=Any),
):
    t = wp.tid()
    i = int(throat_i[t])
    j = int(throat_j[t])
    ml = flux_l[t]
    mg = flux_g[t]
    zero = type(ml)(0.0)
    if ml > zero:
        ml = ml * alpha_l[i]
    else:
        ml = ml * alpha_l[j]
    if mg > zero:
        mg = mg * alpha_g[i]
    else:
        mg = mg * alpha_g[j]
    flux_l[t] = ml
    flux_g[t] = mg
    wp.atomic_sub(rate_l, i, ml)
    wp.atomic_add(rate_l, j, ml)
    wp.atomic_sub(rate_g, i, mg)
    wp.atomic_add(rate_g, j, mg)


@wp.kernel
def scatter_faces(
    # Model:
    face_pore: wp.array(dtype=wp.int32),
    face_side: wp.array(dtype=wp.int32),
    dt: Any,
    # Data in:
    alpha_l: wp.array(dtype=Any),
    alpha_g: wp.array(dtype=Any),
    # Data in/out (raw -> limited fluxes):
    flux_l: wp.array(dtype=Any),
    flux_g: wp.array(dtype=Any),
    # Data out:
    rate_l: wp.array(dtype=Any),
    rate_g: wp.array(dtype=Any),
    boundary_mass: wp.array(dtype=wp.float64),
):
    """Face fluxes into the VP rates; ``boundary_mass`` += dt * |flux| in its totals (slots
    IN_LIQUID, IN_GAS, OUT_LIQUID, OUT_GAS) and in the face's side's (``types.side_slot``)."""
    f = wp.tid()
    i = int(face_pore[f])
    b = 4 + 4 * int(face_side[f])
    ml = flux_l[f]
    mg = flux_g[f]
    zero = type(ml)(0.0)
    if ml > zero:
        ml = ml * alpha_l[i]
        wp.atomic_add(boundary_mass, 2, wp.float64(dt) * wp.float64(ml))
        wp.atomic_add(boundary_mass, b + 2, wp.float64(dt) * wp.float64(ml))
    elif ml < zero:
        wp.atomic_add(boundary_mass, 0, -wp.float64(dt) * wp.float64(ml))
        wp.atomic_add(boundary_mass, b, -wp.float64(dt) * wp.float64(ml))
    if mg > zero:
        mg = mg * alpha_g[i]
        wp.atomic_add(boundary_mass, 3, wp.float64(dt) * wp.float64(mg))
        wp.atomic_add(boundary_mass, b + 3, wp.float64(dt) * wp.float64(mg))
    elif mg < zero:
        wp.atomic_add(boundary_mass, 1, -wp.float64(dt) * wp.float64(mg))
        wp.atomic_add(boundary_mass, b + 1, -wp.float64(dt) * wp.float64(mg))
    flux_l[f] = ml
    flux_g[f] = mg
    wp.atomic_sub(rate_l, i, ml)
    wp.atomic_sub(rate_g, i, mg)


def host_conductances(m):
    """k = h^3 t_z / (12 L) (m^3, times 1/mu a conductance; laws.conductance_np) of the throats
    and of the faces (sealed faces 0), float64 on the host."""

    def k(h, L):
        return conductance_np(h.numpy(), L.numpy(), m.depth)

    return (k(m.throat_aperture, m.throat_length), k(m.face_aperture, m.face_length) * (m.face_open.numpy() != 0))


def raw_fluxes(m, d):
    """Pass 1: zero the VP sums, unlimited channel / face fluxes and outgoing sums per VP."""
    wp.launch(zero_rates, m.n_pores, outputs=[d.rate_liquid, d.rate_gas, d.out_liquid, d.out_gas], device=m.device)
    c = [m.precision.s(m.depth), make_flow_laws(m)]
    if m.n_throats:
        wp.launch(
            throat_fluxes,
            m.n_throats,
            inputs=[m.throat_i, m.throat_j, m.throat_aperture, m.throat_length, *c, d.vp_pressure, d.vp_saturation],
            outputs=[d.throat_flux_liquid, d.throat_flux_gas, d.out_liquid, d.out_gas],
            device=m.device,
        )
    if m.n_faces:
        wp.launch(
            face_fluxes,
            m.n_faces,
            inputs=[
                m.face_pore,
                m.face_open,
                m.face_aperture,
                m.face_length,
                m.face_pressure,
                m.face_liquid_fraction,
                *c,
                d.vp_pressure,
                d.vp_saturation,
            ],
            outputs=[d.face_flux_liquid, d.face_flux_gas, d.out_liquid, d.out_gas],
            device=m.device,
        )


def scatter_fluxes(m, d, dt):
    """Pass 2: limit by the donor's alpha, scatter into the VP rates, count boundary masses."""
    if m.n_throats:
        wp.launch(
            scatter_throats,
            m.n_throats,
            inputs=[m.throat_i, m.throat_j, d.alpha_liquid, d.alpha_gas],
            outputs=[d.throat_flux_liquid, d.throat_flux_gas, d.rate_liquid, d.rate_gas],
            device=m.device,
        )
    if m.n_faces:
        wp.launch(
            scatter_faces,
            m.n_faces,
            inputs=[m.face_pore, m.face_side, m.precision.s(dt), d.alpha_liquid, d.alpha_gas],
            outputs=[d.face_flux_liquid, d.face_flux_gas, d.rate_liquid, d.rate_gas, d.boundary_mass],
            device=m.device,
        )
