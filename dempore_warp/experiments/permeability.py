"""Darcy permeability test (docs/model.md §7): a saturated specimen between two liquid reservoirs.

Liquid at ``permeability.inlet_pressure`` on ``network.inlet_side`` and ``outlet_pressure`` on
``network.outlet_side``, the other sides sealed, every VP saturated at the outlet pressure. The
flow runs to steady state; then, per depth t_z,
    kappa = mu Q L / (A dP),  A = (side length) x t_z,  L = distance between the two sides,
Q = steady volumetric outflow (the outlet's mass rate / rho_l at the outlet pressure). One run
per value of ``network.ch`` (a number or a sweep list). Steady: the inflow and outflow rates
agree to ``steady_tol`` and changed by less than that since the last check. The rates are those
the steps applied (their conservative mass update's, at Newton's converged state), not fluxes
re-evaluated at the state after the step: across the wide channels of a large ch (h ~ 0.1 mm at
p = 20 %, ch = 20) the latter carry Newton's residual times a huge conductance, more than the
whole flow, and such a run would never get steady (docs/numerics.md §7).
"""

from __future__ import annotations

import numpy as np

import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from ..flow.build import initial_state
from ..flow.laws import liquid_density_np
from ..scene import flow_params, make_network
from ..flow import build_flow
from ..network import SIDE_NAMES, hydraulic_conductance
from ..network_union import union_networks
from .case import Case, CaseResult
from .flowcase import SchemeRunner, Timer, check_state


def steady_guess(net, m, faces, picard=3):
    """Steady saturated pressure (absolute, Pa) of the conductance Laplacian with upwind liquid
    densities (a few Picard passes): the starting state of the transient run, which then only
    has to confirm steady state. faces: {side index: absolute pressure}."""
    n = net.n_pores
    c = net.throat_conns
    G, Gf = hydraulic_conductance(net, m.mu_l)
    bp, bs = net.boundary_pore, net.boundary_side
    open_ = np.isin(bs, list(faces))
    fp = bp[open_]
    Gf = Gf[open_]
    pf = np.array([faces[int(s)] for s in bs[open_]])
    p = np.full(n, float(pf.mean()))
    eps = 1e-30 * (G.max() if len(G) else 1.0)  # ties isolated VPs to the mean pressure
    for _ in range(picard):
        w = liquid_density_np(m, np.maximum(p[c[:, 0]], p[c[:, 1]]) - m.p0) * G
        wf = liquid_density_np(m, np.maximum(p[fp], pf) - m.p0) * Gf
        rows = np.r_[c[:, 0], c[:, 1], c[:, 0], c[:, 1], fp, np.arange(n)]
        cols = np.r_[c[:, 0], c[:, 1], c[:, 1], c[:, 0], fp, np.arange(n)]
        A = sp.csr_matrix((np.r_[w, w, -w, -w, wf, np.full(n, eps)], (rows, cols)), shape=(n, n))
        p = spsolve(A.tocsc(), np.bincount(fp, weights=wf * pf, minlength=n) + eps * float(pf.mean()))
    return p


def channel_reynolds(net, m, pressure):
    """Reynolds number rho v 2h / mu of each channel's liquid, v = h^2 |dp| / (12 mu L) from the VP
    pressures (Pa) of a saturated network: Re = rho h^3 |dp| / (6 mu^2 L)."""
    c = net.throat_conns
    dp = np.abs(pressure[c[:, 0]] - pressure[c[:, 1]])
    rho = liquid_density_np(m, np.maximum(pressure[c[:, 0]], pressure[c[:, 1]]) - m.p0)
    return rho * net.throat_aperture**3 * dp / (6.0 * m.mu_l**2 * net.throat_length)


CAP_MARGIN = 0.95  # laminar_cap narrows to this fraction of the Reynolds limit


def laminar_cap(net, m, faces, limit, max_iter=100):
    """Narrow, in place, the channels whose steady liquid flow would exceed the Reynolds number
    ``limit`` to the aperture that carries it at ``limit`` (Re ~ h^3 at a given pressure drop), by
    fixed-point passes over the steady pressures (``steady_guess``) until every channel's Re is
    within 0.1 % of 0.95 x the limit: the purpose of the paper's aperture reduction factor, a laminar
    primary flow, as the test's pressure difference sets it. Returns the number of narrowed channels."""
    capped = np.zeros(net.n_throats, dtype=bool)
    target = CAP_MARGIN * limit  # the transient run's rates differ from this steady estimate by ~3 %
    for _ in range(max_iter):
        re = channel_reynolds(net, m, steady_guess(net, m, faces, picard=1))
        over = re > target * (1.0 + 1e-3)
        if not over.any():
            break
        capped |= over
        net.throat_aperture = np.where(
            over, net.throat_aperture * (target / np.where(over, re, 1.0)) ** (1.0 / 3.0), net.throat_aperture
        )
    return int(capped.sum())


def steady_permeability(cfg, packing, ch, log=print):
    """One steady Darcy run at aperture factor ch: a result dict and the final (net, m, d)."""
    res, _, (net, m, d) = steady_permeability_batch([cfg], [packing], [ch], log=log)
    return res[0], (net, m, d)


# the keys whose values the worlds of one batch share (FlowModel scalars, boundary conditions,
# solver options); only the specimen and network geometry may differ (network_union.py)
SHARED_SECTIONS = ("device", "precision", "fluid", "flow", "permeability", "network.inlet_side", "network.outlet_side")


def _check_shared(cfgs):
    def get(cfg, dotted):
        node = cfg
        for k in dotted.split("."):
            node = getattr(node, k)
        return node

    for key in SHARED_SECTIONS:
        first = get(cfgs[0], key)
        for k, c in enumerate(cfgs[1:], 1):
            if get(c, key) != first:
                raise ValueError(
                    f"config key {key!r}: the specimens of one batched flow run share it, but "
                    f"specimen {k} has {get(c, key)!r} and specimen 0 {first!r}"
                )


def steady_permeability_batch(cfgs, packings, chs, log=print):
    """Steady Darcy runs of many specimens in one flow model (the disjoint union of their networks,
    network_union.py): one result dict per specimen, the union, and the final (union net, m, d).
    ``chs``: each specimen's aperture factor. The run goes on until every specimen is steady."""
    _check_shared(cfgs)
    cfg = cfgs[0]
    pc = cfg.permeability
    inlet, outlet = cfg.network.inlet_side, cfg.network.outlet_side
    un = union_networks([make_network(c, pk, ch=ch) for c, pk, ch in zip(cfgs, packings, chs)])
    net, W = un.net, un.n_worlds
    bc = {inlet: (pc.inlet_pressure, 1.0), outlet: (pc.outlet_pressure, 1.0)}
    m, d = build_flow(net, flow_params(cfg, bc, pc.outlet_pressure, 1.0), device=cfg.device, precision=cfg.precision)
    i_in, i_out = SIDE_NAMES.index(inlet), SIDE_NAMES.index(outlet)
    if pc.laminar_cap:
        n_capped = laminar_cap(net, m, {i_in: pc.inlet_pressure, i_out: pc.outlet_pressure}, cfg.flow.reynolds_limit)
        log(f"  laminar cap: {n_capped} channels narrowed to Reynolds number {cfg.flow.reynolds_limit:g}")
        m, d = build_flow(
            net, flow_params(cfg, bc, pc.outlet_pressure, 1.0), device=cfg.device, precision=cfg.precision
        )
    side = m.face_side.numpy()
    on_in, on_out = un.per_world(side == i_in, "face"), un.per_world(side == i_out, "face")
    if not (on_in.all() and on_out.all()):
        k = int(np.flatnonzero((on_in == 0) | (on_out == 0))[0])
        raise ValueError(
            f"permeability: the network{f' of specimen {k}' if W > 1 else ''} has no boundary face "
            f"on the {inlet} or {outlet} side"
        )
    initial_state(m, d, steady_guess(net, m, {i_in: pc.inlet_pressure, i_out: pc.outlet_pressure}), 1.0)
    runner = SchemeRunner(cfg, m, d, liquid_bound=True, max_newton=30)
    # time scale: the slowest pressure diffusion over a specimen ~ c_l V_total / G_eff (the quickest one's)
    tau = min(
        cfg.fluid.liquid_compressibility
        * float(w.pore_volume.sum())
        / max(float(np.median(hydraulic_conductance(w, cfg.fluid.liquid_viscosity)[0])), 1e-300)
        for w in un.worlds
    )
    t_check = max(min(tau, pc.max_time / 100.0), 1e-12)
    timer = Timer()
    prev = None
    steady = np.ones(W, dtype=bool)
    while True:
        runner.advance_to(d.time + t_check)
        check_state(m, d, f"permeability ch={chs[0] if W == 1 else list(chs)}, t = {d.time:.4g} s")
        _, _, fl, _ = runner.step_rates()  # the fluxes the steps applied (not those re-evaluated at the state)
        q_out = un.per_world(fl, "face", mask=side == i_out)
        q_in = -un.per_world(fl, "face", mask=side == i_in)
        rel = np.abs(q_in - q_out) / np.maximum(np.abs(q_out), 1e-300)
        change = np.abs(q_out - prev) / np.maximum(np.abs(q_out), 1e-300) if prev is not None else np.full(W, np.inf)
        done = (q_out > 0) & (rel < pc.steady_tol) & (change < pc.steady_tol)
        if done.all():
            break
        if d.time >= pc.max_time:
            for k in np.flatnonzero(~done):
                log(
                    f"warning: permeability ch={chs[k]:g}{f' (specimen {k})' if W > 1 else ''}: not steady after "
                    f"{d.time:.4g} s (permeability.max_time): inflow {q_in[k]:.4g} vs outflow {q_out[k]:.4g} kg/s; "
                    f"kappa from the outflow, flagged steady = false"
                )
            steady = done
            break
        prev = q_out
        t_check = min(2.0 * t_check, pc.max_time / 20.0)
    rho_out = float(liquid_density_np(m, pc.outlet_pressure - m.p0))
    tl = runner.step_rates()[0]
    bal = runner.mass_balance()
    wall = timer()
    results = []
    for k, w in enumerate(un.worlds):
        Q = q_out[k] / rho_out
        along = w.height if inlet in ("bottom", "top") else w.width
        across = w.width if inlet in ("bottom", "top") else w.height
        kappa = cfg.fluid.liquid_viscosity * Q * along / (across * w.depth * (pc.inlet_pressure - pc.outlet_pressure))
        mine = un.throat_world == k
        re = float(np.max(2.0 * np.abs(tl[mine]) / (m.mu_l * w.depth))) if mine.any() else 0.0
        res = {
            "ch": float(chs[k]),
            "permeability_m2": float(kappa),
            "flow_rate_m3_per_s": float(Q),
            "inflow_kg_per_s": float(q_in[k]),
            "outflow_kg_per_s": float(q_out[k]),
            "steady_mismatch": float(rel[k]),
            "steady": bool(steady[k]),
            "simulated_time_s": float(d.time),
            "steps": int(runner.steps),
            "retries": int(runner.retries),
            "max_reynolds": re,
            "mass_balance_rel_error": float(bal["liquid"]["relative_error"]),
            "wall_time_s": wall,
            "n_actual_channels": int((~w.throat_virtual).sum()),
            "n_virtual_channels": int(w.throat_virtual.sum()),
        }
        if W > 1:  # the mass balance and the wall time are the batch's
            res["batch_specimens"] = W
        results.append(res)
        log(
            f"  ch = {chs[k]:g}{f' (specimen {k})' if W > 1 else ''}: kappa = {kappa:.4g} m^2, Q = {Q:.4g} m^3/s, "
            f"{res['steps']} steps, t = {d.time:.3g} s, mass balance {res['mass_balance_rel_error']:.1e}, "
            f"{wall:.1f} s"
        )
    return results, un, (net, m, d)


def run_permeability(cfg, packing, log=print):
    """The sweep over network.ch: (summary, arrays for HDF5, last (net, m, d))."""
    chs = cfg.network.ch if isinstance(cfg.network.ch, list) else [cfg.network.ch]
    timer = Timer()
    rows, last, fields = [], None, {}
    for ch in chs:
        res, last = steady_permeability(cfg, packing, ch, log=log)
        rows.append(res)
        net, m, d = last
        p = d.vp_pressure.numpy().astype(np.float64) + m.p0
        fields[f"ch_{ch:g}"] = {
            "pressure_Pa": p,
            "pore_coords": net.pore_coords,
            "throat_aperture": net.throat_aperture,
            "throat_reynolds": channel_reynolds(net, m, p),
        }
    limit = cfg.flow.reynolds_limit
    re_max = max(r["max_reynolds"] for r in rows)
    if re_max > limit:
        log(f"warning: channel Reynolds number {re_max:.3g} exceeds flow.reynolds_limit = {limit:g} (not laminar)")
    summary = {
        "test": "permeability",
        "status": "completed",
        "all_steady": all(r["steady"] for r in rows),
        "permeability_m2": [{k: r[k] for k in ("ch", "permeability_m2", "flow_rate_m3_per_s")} for r in rows],
        "runs": rows,
        "inlet_pressure_Pa": cfg.permeability.inlet_pressure,
        "outlet_pressure_Pa": cfg.permeability.outlet_pressure,
        "depth_m": float(last[0].depth),
        "max_reynolds": re_max,
        "reynolds_limit": limit,
        "mass_balance_rel_error": max(abs(r["mass_balance_rel_error"]) for r in rows),
        "wall_time_s": timer(),
    }
    arrays = {
        "sweep": {
            "ch": np.array([r["ch"] for r in rows]),
            "permeability_m2": np.array([r["permeability_m2"] for r in rows]),
            "flow_rate_m3_per_s": np.array([r["flow_rate_m3_per_s"] for r in rows]),
        },
        "fields": fields,
    }
    return summary, arrays, last


# the paper's permeability at ch = 1 and ch = 20 (docs/validation.md, T4 and T5), by specimen porosity
PAPER_KAPPA_RANGE = {0.05: (2e-17, 3.8e-14), 0.2: (2e-16, 2e-13)}


class PermeabilityResult(CaseResult):
    """The permeability case's outputs: kappa per ch."""

    def __init__(self, summary, arrays, ctx):
        super().__init__(summary, arrays)
        self.ctx = ctx

    def figures(self, cfg, folder):
        from ..plots import save_options  # matplotlib: only with figures
        from ..plots_flow import plot_permeability

        plot_permeability(
            folder / "permeability.png",
            self.summary["permeability_m2"],
            f"{cfg.name}: Darcy permeability (p = {self.ctx.porosity:.3f})",
            paper_range=PAPER_KAPPA_RANGE.get(round(cfg.specimen.porosity, 2)),
            save=save_options(cfg.output),
        )

    def result_lines(self):
        return [f"ch {r['ch']:g}: kappa {r['permeability_m2']:.4g} m^2" for r in self.summary["permeability_m2"]]


def permeability_case(cfg, packing, ctx):
    """The permeability test as a case (experiments.case)."""
    summary, arrays, _ = run_permeability(cfg, packing, log=ctx.log)
    return PermeabilityResult(summary, arrays, ctx)


CASE = Case(permeability_case)
