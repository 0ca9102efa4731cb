"""Reported quantities at system level against references that share no code with the run.

- Uniaxial test on a regular "diamond" lattice (equal discs bonded along +-45 deg between the
  plates): Young's modulus and peak stress against the lattice's closed forms (below).
- P_c,max of a sorptivity run against a numpy computation from the exported channel and face
  apertures and the saturation at every sample.
- Fluid -> solids: a pressurised pore between three bonded discs pushes them apart by the
  closed-form amount.
- Solids -> fluid: the effective stress of a virtual channel is the contact stress minus the
  mean pressure of its two pores.
- Pressure-driven filling (the inlet-pressure scene's mechanism): sooner through wider channels
  and at a higher inlet pressure, the time as 1 / (inlet - initial pressure).
"""

import math

import numpy as np
import pytest

from dempore_warp.config import config_from_dict
from dempore_warp.specimen import Packing

QUIET = dict(log=lambda *a, **k: None)

# the diamond lattice: radius R, bond length a = 2R, rows of discs a / sqrt(2) apart
R = 0.25e-3
A = 2.0 * R
E_C, NU_C, COHESION, FRICTION_DEG, DEPTH = 16.8e9, 0.2, 10e6, 18.0, 0.5e-3


def diamond_lattice(n_cols=5, n_rows=7):
    """Odd rows (the first and last, touching the plates) hold n_cols - 1 discs at x = k p,
    k = 1..n_cols-1, even rows n_cols discs at x = (k + 1/2) p, p = a sqrt(2); every disc has its
    neighbours at +-45 and +-135 deg at distance a, nothing else within 1.01 a. Box width n_cols p."""
    p = A * math.sqrt(2.0)
    xs, ys = [], []
    for row in range(n_rows):
        y = R + row * A / math.sqrt(2.0)
        cols = [k * p for k in range(1, n_cols)] if row % 2 == 0 else [(k + 0.5) * p for k in range(n_cols)]
        xs += cols
        ys += [y] * len(cols)
    n = len(xs)
    height = 2.0 * R + (n_rows - 1) * A / math.sqrt(2.0)
    return (
        Packing(
            np.array(xs),
            np.array(ys),
            np.full(n, R),
            np.zeros(n, np.int32),
            np.full(n, -1, np.int32),
            n_cols * p,
            height,
        ),
        n_cols,
        height,
    )


def lattice_closed_form(n_cols, height):
    """(E, peak) of the plate stress against the plate strain, as the run reports them.

    Equal discs: K_n = E_c R, K_s = nu_c K_n. Under a vertical lattice strain -e with the sides
    free (sigma_xx = 0) the deformation is affine and every bond has the same compressive force
    F_n and shear force F_s: minimising the energy per disc K_n eps_n^2 + K_s gamma^2 over eps_xx
    gives F_n = F_s = a e K, K = K_n K_s / (K_n + K_s), and a stress per unit depth
    2 K e (area a^2 per disc). A top disc takes the vertical parts of two bond forces,
    2 (F_n + F_s) / sqrt(2), and n_cols - 1 of them carry the plate over the box width
    n_cols a sqrt(2); the plate contacts (stiffness 2 E_c R each) add their compliance to the
    plate gap. Every bond fails in shear at once when F_s = C R^2 + F_n tan(phi)."""
    kn = E_C * R
    ks = NU_C * kn
    K = kn * ks / (kn + ks)
    width = n_cols * A * math.sqrt(2.0)
    h_lattice = height - 2.0 * R
    per_bond = A * K  # F_n = F_s = per_bond x e
    # plate force through one top disc (two bonds): 2 F_v, F_v = vertical part of one bond force
    # = (F_n + F_s) / sqrt(2) = sqrt(2) per_bond e; stress = (n_cols - 1) 2 F_v / (width depth)
    f_disc = 2.0 * math.sqrt(2.0) * per_bond  # x e
    stress_per_e = (n_cols - 1) * f_disc / (width * DEPTH)
    plate_gap_per_e = 2.0 * f_disc / (2.0 * E_C * R)  # both plates' contacts, x e
    strain_per_e = (h_lattice + plate_gap_per_e) / height
    e_fail = COHESION * R * R / (per_bond * (1.0 - math.tan(math.radians(FRICTION_DEG))))
    return stress_per_e / strain_per_e, stress_per_e * e_fail


def test_diamond_lattice_energy_route_agrees_with_the_force_route():
    """The closed form's stress per strain from the bond forces equals the energy route
    2 K_n K_s / (K_n + K_s) / t_z per unit width of bulk lattice (the two derivations agree)."""
    kn = E_C * R
    ks = NU_C * kn
    e2d = 2.0 * kn * ks / (kn + ks)
    # bulk: one period p = a sqrt(2) of width carries one disc's two bonds
    f_disc = 2.0 * math.sqrt(2.0) * A * kn * ks / (kn + ks)
    assert f_disc / (A * math.sqrt(2.0)) == pytest.approx(e2d, rel=1e-12)


def test_uniaxial_modulus_and_peak_of_a_regular_lattice_match_closed_forms():
    from dempore_warp.experiments.uniaxial import run_uniaxial

    packing, n_cols, height = diamond_lattice()
    cfg = config_from_dict(
        {
            "test": "uniaxial",
            "dem": {
                "young_modulus": E_C,
                "stiffness_ratio": NU_C,
                "cohesion": COHESION,
                "tensile_strength": 1e9,
                "friction_angle_deg": FRICTION_DEG,
                "damping": 0.2,
                "dt": 2e-8,
                "depth": DEPTH,
                "bond_range": 1.01,
            },
            "uniaxial": {"strain_rate": 5.0, "max_strain": 0.006, "record_every": 10, "snapshots": 1},
            "output": {"figures": False},
        }
    )
    summary, curve, _, _ = run_uniaxial(cfg, packing, **QUIET)
    E_ref, peak_ref = lattice_closed_form(n_cols, height)
    assert summary["bonds_initial"] == 2 * (n_cols - 1) * (len(set(packing.y.round(12))) - 1)
    assert summary["youngs_modulus_Pa"] == pytest.approx(E_ref, rel=0.02)
    assert summary["peak_stress_Pa"] == pytest.approx(peak_ref, rel=0.02)
    # the bonds go at the peak and the stress falls
    assert summary["broken_bonds_end"] > 0
    assert curve["stress"][-1] < 0.6 * summary["peak_stress_Pa"]


# ----------------------------------------------------------------------------- P_c,max
def test_reported_pc_max_is_the_capillary_law_over_the_exported_apertures():
    """P_c,max of a short sorptivity run (a map at every sample) against numpy: at each sample,
    the channels with exactly one wet VP (s >= s_wet) and the inlet faces of VPs that are not
    wet hold a meniscus of P_c = prefactor x 2 sigma cos(theta) / r (r = h / 2 in a tube, h in a
    slit: flow.capillary_law); the largest over all
    samples, from the config's fluid constants and the network's apertures."""
    from dempore_warp.config import load_config
    from dempore_warp.driver import make_packing
    from dempore_warp.experiments.sorptivity import run_sorptivity
    from dempore_warp.network import SIDE_NAMES

    duration, samples = 0.3, 5
    times = [duration * (k / samples) ** 2 for k in range(1, samples + 1)]
    cfg = load_config(
        "configs/sorptivity_mortar.yaml",
        [
            "specimen.n_spheres=40",
            "specimen.width=3e-3",
            "specimen.height=3e-3",
            f"sorptivity.duration={duration}",
            f"sorptivity.samples={samples}",
            f"sorptivity.map_times={times!r}",
            "sorptivity.fit_start=0.0",
            "output.figures=false",
        ],
    )
    summary, arrays, (net, m, d) = run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)
    maps = arrays["maps"]
    assert len(maps) == samples
    coef = cfg.flow.pc_prefactor * 2.0 * cfg.fluid.surface_tension * math.cos(math.radians(cfg.fluid.contact_angle_deg))
    radius = {"tube": 0.5, "slit": 1.0}[cfg.flow.capillary_law]  # r = h / 2 in a tube, h between plates
    inlet = net.boundary_side == SIDE_NAMES.index(cfg.network.inlet_side)
    ref, menisci = 0.0, 0
    for mp in maps.values():
        wet = mp["saturation"] >= cfg.flow.s_wet
        a, b = net.throat_conns[:, 0], net.throat_conns[:, 1]
        h = np.concatenate(
            [net.throat_aperture[wet[a] != wet[b]], net.boundary_aperture[inlet & ~wet[net.boundary_pore]]]
        )
        menisci += len(h)
        if len(h):
            ref = max(ref, float(np.max(coef / (radius * h))))
    assert menisci > 0 and ref > 0
    assert summary["pc_max_Pa"] == pytest.approx(ref, rel=1e-12)
    assert summary["pc_max_network_Pa"] == pytest.approx(coef / (radius * net.throat_aperture.min()), rel=1e-12)


# ----------------------------------------------------------------------------- fluid -> solids
def test_pressurised_pore_pushes_three_bonded_discs_apart_by_the_closed_form(dem):
    """Three equal discs bonded in a triangle around one pore at gauge pressure p (no other
    pore, plates far away): the arc of each disc inside the pore takes p t_z R (its chord is
    R, at 60 deg), pointing out of the pore; at equilibrium each bond carries p t_z R / sqrt(3)
    in tension and every centre distance grows by p t_z / (sqrt(3) E_c) (K_n = E_c R)."""

    from dempore_warp.coupling.pressure_forces import PressureLoad
    from dempore_warp.dem.compensated import positions
    from dempore_warp.dem.step import DemRunner

    h = A * math.sqrt(3.0) / 2.0
    x = np.array([3e-3, 3e-3 + A, 3e-3 + 0.5 * A])
    y = np.array([3e-3, 3e-3, 3e-3 + h])
    m, d, _ = dem.scene(
        x,
        y,
        np.full(3, R),
        young_modulus=E_C,
        depth=DEPTH,
        damping=0.7,
        dt=2e-8,
        bond_range=1.01,
        tensile_strength=1e9,
        cohesion=1e9,
    )
    p = 2.0e6
    load = PressureLoad(m, np.stack([x, y], 1), np.array([[0, 1, 2]]), np.array([p]))
    runner = DemRunner(m, d, chunk=500, capture=False, external=load)
    runner.advance(6)
    P = positions(d)
    dist = np.hypot(*(P[[0, 1, 2]] - P[[1, 2, 0]]).T)
    expected = p * DEPTH / (math.sqrt(3.0) * E_C)
    assert expected > 1e-4 * R  # well above round-off
    np.testing.assert_allclose(dist - A, expected, rtol=1e-3)
    assert np.abs(d.v.numpy()).max() < 1e-6  # at rest


# ----------------------------------------------------------------------------- solids -> fluid
def test_effective_stress_is_the_contact_stress_minus_the_mean_pore_pressure():
    """skeleton_network with given contact forces F and VP gauge pressures q: every virtual
    channel between two spheres takes sigma_e = max(F / (pi R_min^2) - (q_a + q_b) / 2, 0) and
    the aperture law's h at it (network.virtual_aperture, the law's public form)."""
    from dempore_warp.config import load_config
    from dempore_warp.coupling.geometry import ContactTable, skeleton_network
    from dempore_warp.scene import make_packing, network_params, run_depth
    from dempore_warp.network import virtual_aperture

    cfg = load_config(
        "configs/capillary_mortar.yaml", ["specimen.n_spheres=60", "specimen.width=4e-3", "specimen.height=4e-3"]
    )
    pk = make_packing(cfg.specimen)
    params, depth, n = network_params(cfg), run_depth(cfg, pk), pk.n
    empty = ContactTable(np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0, bool), n)
    net0 = skeleton_network(params, pk, depth, pk.x, pk.y, empty)
    sel = net0.throat_virtual & (net0.throat_spheres < n).all(1)
    ta, tb = np.sort(net0.throat_spheres[sel], axis=1).T
    rng = np.random.default_rng(7)
    rmin = np.minimum(pk.r[ta], pk.r[tb])
    force = rng.uniform(0.0, 4e6, len(ta)) * np.pi * rmin**2  # contact stresses 0..4 MPa
    table = ContactTable(ta, tb, force, np.zeros(len(ta), bool), n)
    q = rng.uniform(0.0, 2e6, net0.n_pores)
    net = skeleton_network(
        params, pk, depth, pk.x, pk.y, table, gauge_pressure=q, triangulation=(net0.pore_triangle, net0.pore_neighbors)
    )
    assert np.array_equal(net.throat_spheres, net0.throat_spheres)
    a, b = net.throat_conns[sel, 0], net.throat_conns[sel, 1]
    sigma = np.maximum(force / (np.pi * rmin**2) - 0.5 * (q[a] + q[b]), 0.0)
    assert 0.2 < np.mean(sigma > 0) < 0.95  # both sides of the floor
    np.testing.assert_allclose(net.throat_sigma_e[sel], sigma, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(
        net.throat_aperture[sel], virtual_aperture(sigma, params, net.throat_h0[sel]), rtol=1e-12
    )


def test_pressure_driven_filling_is_faster_through_wider_channels_and_at_higher_pressure():
    """The mechanism of the inlet-pressure scene (T14, high pressure): where the inlet pressure
    dominates the capillary pull, filling is Darcy flow, so a network of wider channels
    (conductance ~ h^3) and a higher inlet pressure each fill the specimen sooner, the time going
    as 1 / (inlet - initial pressure). Checked on a tiny mortar through the whole capillary case."""
    from dempore_warp.config import load_config
    from dempore_warp.driver import run_case

    base = [
        "specimen.n_spheres=80",
        "specimen.width=4e-3",
        "specimen.height=4e-3",
        "capillary.sorptivity_test=false",
        "capillary.duration=0.4",
        "capillary.samples=40",
        "capillary.map_times=[0.4]",
        "output.vtk=false",
        "output.figures=false",
    ]

    def t_full(tmp, *sets):
        cfg = load_config("configs/capillary_mortar.yaml", base + list(sets) + [f"output.dir={tmp}"])
        s = run_case(cfg, **QUIET)
        assert s["mass_balance_rel_error"] < 1e-12
        return s["time_to_gas_replaced_s"]

    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        narrow = t_full(f"{tmp}/a", "capillary.inlet_pressure=4e6", "network.ch=2.5946")
        wide = t_full(f"{tmp}/b", "capillary.inlet_pressure=4e6", "network.ch=5.0")
        low = t_full(f"{tmp}/c", "capillary.inlet_pressure=2e6", "network.ch=2.5946")
    assert narrow is not None and wide is not None and low is not None
    assert wide < narrow < low
    # Darcy: the filling time goes as 1 / (inlet - initial pressure), (4 - 0.1) / (2 - 0.1) MPa
    assert low / narrow == pytest.approx(3.9 / 1.9, rel=0.1)
