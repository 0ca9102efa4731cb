"""Oracle: a gas pocket that cannot leave is compressed isothermally by the imbibing liquid
(docs/model.md §4 and §6; the mechanism of the gas content scene, studies/gas_content).

A dead-end VP at liquid fraction s0, gas at P0, draws liquid from a reservoir at p_res through
one boundary face of aperture h. The liquid enters while p_res - p + P_c > 0 (P_c = pc_coef / h);
the gas could leave only above p_res + P_c, which the pressure approaches from below and never
passes, so the gas mass stays and the pocket ends at p_eq = p_res + P_c with the ideal gas's
volume V_g = V_g0 P0 / p_eq: the replaced fraction 1 - P0 / p_eq of the initial gas volume does
not depend on how much gas the VP started with."""

import pytest

from dempore_warp.flow import ImplicitRunner, build_flow

H, L, V = 1.3e-6, 1e-4, 1e-13
P_RES = 1.4e5


@pytest.mark.parametrize("s0", [0.97, 0.90, 0.70])
def test_trapped_gas_is_compressed_isothermally_to_the_entry_pressure(s0, schema_flow_params, flow):
    net = flow.make_net([V], faces=[(0, flow.BOTTOM, H, L)])
    m, d = build_flow(
        net, schema_flow_params(boundary={"bottom": (P_RES, 1.0)}, initial_pressure=flow.P0, initial_saturation=s0)
    )
    g0 = float(d.vp_gas_mass.numpy()[0])
    r = ImplicitRunner(m, d, dt_max=1e-3)
    r.advance(0.05)
    p_eq = P_RES + m.pc_coef / H  # ~1.96e5 Pa with the calibrated slit law
    p = flow.P0 + float(d.vp_pressure.numpy()[0])
    s = float(d.vp_saturation.numpy()[0])
    assert float(d.vp_gas_mass.numpy()[0]) == pytest.approx(g0, rel=1e-5)  # the gas stays (Newton's overshoot aside)
    assert p == pytest.approx(p_eq, rel=1e-6)
    assert 1.0 - s == pytest.approx((1.0 - s0) * flow.P0 / p_eq, rel=1e-4)  # V_g = V_g0 P0 / p (Boyle)
    replaced = (s - s0) / (1.0 - s0)
    assert replaced == pytest.approx(1.0 - flow.P0 / p_eq, abs=1e-4)  # ~0.49, whatever s0
    bal = r.mass_balance()
    assert bal["gas"]["outflow"] < 1e-5 * g0 and bal["liquid"]["inflow"] > 0.0
    assert abs(bal["liquid"]["relative_error"]) < 1e-10 and abs(bal["gas"]["relative_error"]) < 1e-10
