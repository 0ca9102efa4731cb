"""Sorptivity test (docs/model.md §7): a dry specimen draws liquid from a reservoir along one side.

Every VP starts at ``sorptivity.initial_pressure`` with ``initial_saturation`` (0: dry, gas
only); liquid at ``inlet_pressure`` on ``network.inlet_side``, gas at ``outlet_pressure`` on
``network.outlet_side`` (gas escapes there), the other sides sealed. Outputs:
- i(t) = absorbed liquid volume / inflow area = (stored liquid mass - initial) / rho0 /
  (side length x t_z), sampled evenly in sqrt(t);
- the sorptivity S (mm/min^0.5): least-squares slope of i against sqrt(t) over
  t >= ``fit_start`` until the wet front (highest VP centroid with s >= 0.5, measured from
  the inlet) reaches ``fit_front_fraction`` of the specimen (the linear part of the paper);
- pc_max_Pa: the largest capillary pressure pc_coef / h of a channel
  that held a meniscus (one side wet, the other not) at a sample time;
- maps of liquid fraction and pressure at ``map_times``; the mass balance per phase and the
  liquid mass that entered and left through each side (``inflow_by_side_kg``, ``outflow_by_side_kg``).
"""

from __future__ import annotations


import numpy as np

from ..scene import flow_params, make_network
from ..flow import boundary_by_side, build_flow
from ..network import SIDE_NAMES
from ..progress import Progress
from .case import Case, CaseResult
from .flowcase import SchemeRunner, Timer, check_state, max_reynolds


OPPOSITE_SIDE = {"bottom": "top", "top": "bottom", "left": "right", "right": "left"}


def front_position(net, sat, inlet, threshold=0.5):
    """Distance from the inlet side of the farthest VP centroid with s >= threshold (m; 0 if none)."""
    x, y = net.pore_coords[:, 0], net.pore_coords[:, 1]
    dist = {"bottom": y, "top": net.height - y, "left": x, "right": net.width - x}[inlet]
    wet = sat >= threshold
    return float(dist[wet].max()) if wet.any() else 0.0


def fit_sorptivity(t, i, front, length, fit_start, front_fraction):
    """(S mm/min^0.5, intercept mm, mask of the fitted samples) of i (m) against sqrt(t) (s)."""
    t, i, front = map(np.asarray, (t, i, front))
    reached = front >= front_fraction * length
    t_end = t[np.argmax(reached)] if reached.any() else np.inf
    sel = (t >= fit_start) & (t < t_end) & (t > 0)
    if sel.sum() < 3:
        sel = t > 0
    if sel.sum() < 2:
        return float("nan"), float("nan"), sel
    slope, icpt = np.polyfit(np.sqrt(t[sel] / 60.0), i[sel] * 1e3, 1)
    return float(slope), float(icpt), sel


def menisci(m, net, sat):
    """(throat mask, face mask, capillary pressure coefficient Pa m): the channels holding a
    meniscus now (one side wet, the other holding gas) and the faces where a liquid reservoir
    meets a VP that is not wet; P_c = coefficient / h."""
    c = net.throat_conns
    wet = sat >= m.s_wet
    throats = wet[c[:, 0]] ^ wet[c[:, 1]]
    res_wet = (m.face_open.numpy() != 0) & (m.face_liquid_fraction.numpy() >= m.s_wet)
    return throats, res_wet & ~wet[net.boundary_pore], m.pc_coef


def active_menisci(m, net, sat):
    """Capillary pressure (Pa) of every meniscus now (``menisci``); an empty array if none."""
    throats, faces, coef = menisci(m, net, sat)
    return coef / np.concatenate([net.throat_aperture[throats], net.boundary_aperture[faces]])


def run_sorptivity(cfg, packing, log=print):
    """(summary, arrays for HDF5, (net, m, d))."""
    sc = cfg.sorptivity
    inlet, outlet = cfg.network.inlet_side, cfg.network.outlet_side
    net = make_network(cfg, packing)
    bc = {inlet: (sc.inlet_pressure, 1.0), outlet: (sc.outlet_pressure, 0.0)}
    m, d = build_flow(
        net,
        flow_params(cfg, bc, sc.initial_pressure, sc.initial_saturation),
        device=cfg.device,
        precision=cfg.precision,
    )
    side = m.face_side.numpy()
    if not (side == SIDE_NAMES.index(inlet)).any():
        raise ValueError(f"sorptivity: the network has no boundary face on the inlet side ({inlet})")
    runner = SchemeRunner(cfg, m, d, liquid_bound=True, horizon=sc.duration)
    across = net.width if inlet in ("bottom", "top") else net.height
    length = net.height if inlet in ("bottom", "top") else net.width
    area = across * net.depth
    ml0 = d.stored_mass()[0]
    times = sc.duration * (np.arange(1, sc.samples + 1) / sc.samples) ** 2
    map_times = sorted({min(float(t), sc.duration) for t in sc.map_times})
    sample_times = np.unique(np.concatenate([times, map_times]))
    timer = Timer()
    prog = Progress(len(sample_times), log=log, unit="sample", t_end=float(sample_times[-1]))
    curve = {k: [] for k in ("time_s", "absorbed_m", "front_m", "mean_saturation", "steps", "pc_max_active_Pa")}
    maps, pc_max, re_max, status = {}, 0.0, 0.0, "completed"
    curve["time_s"].append(0.0), curve["absorbed_m"].append(0.0), curve["front_m"].append(0.0)
    curve["mean_saturation"].append(float(d.vp_saturation.numpy().mean())), curve["steps"].append(0)
    curve["pc_max_active_Pa"].append(0.0)

    def sample():
        """Append the state now to the curve; (saturation, absorbed depth)."""
        nonlocal pc_max, re_max
        sat = d.vp_saturation.numpy().astype(np.float64)
        tl, _ = runner.applied_throat_rates()  # as stepped (flowcase.SchemeRunner.step_rates)
        pcs = active_menisci(m, net, sat)
        pc_now = float(pcs.max()) if len(pcs) else 0.0
        pc_max = max(pc_max, pc_now)
        re_max = max(re_max, max_reynolds(m, tl))
        absorbed = (d.stored_mass()[0] - ml0) / m.rho0 / area
        curve["time_s"].append(float(d.time)), curve["absorbed_m"].append(absorbed)
        curve["front_m"].append(front_position(net, sat, inlet)), curve["mean_saturation"].append(float(sat.mean()))
        curve["steps"].append(int(runner.steps)), curve["pc_max_active_Pa"].append(pc_now)
        return sat, absorbed

    try:
        for k, t in enumerate(sample_times):
            runner.advance_to(
                float(t),
                callback=lambda: prog.update(  # progress within long intervals
                    k, f"{runner.steps} steps, {runner.retries} retries, dt {runner.dt:.3g} s", sim_time=d.time
                ),
            )
            check_state(m, d, f"sorptivity, t = {d.time:.4g} s, step {runner.steps}")
            sat, absorbed = sample()
            if any(abs(t - mt) <= 1e-9 * max(mt, 1.0) for mt in map_times):
                maps[f"t_{t:.6g}"] = {
                    "time_s": float(d.time),
                    "saturation": sat,
                    "pressure_Pa": d.vp_pressure.numpy().astype(np.float64) + m.p0,
                }
            prog.update(
                k + 1,
                f"i = {absorbed * 1e3:.3f} mm, front {curve['front_m'][-1] * 1e3:.2f} mm, dt {runner.dt:.3g} s",
                sim_time=d.time,
            )
    except KeyboardInterrupt:
        status = "interrupted"
        log(f"interrupted at t = {d.time:.4g} s: writing what was computed")
        if d.time > curve["time_s"][-1]:  # the summary's final values are those of the state reached
            sample()
    arrays = {"curve": {k: np.asarray(v) for k, v in curve.items()}, "maps": maps}
    S, icpt, sel = fit_sorptivity(
        curve["time_s"], curve["absorbed_m"], curve["front_m"], length, sc.fit_start, sc.fit_front_fraction
    )
    arrays["curve"]["fitted"] = np.asarray(sel, dtype=np.int8)
    bal = runner.mass_balance()
    sides = boundary_by_side(d, SIDE_NAMES)["liquid"]
    if re_max > cfg.flow.reynolds_limit:
        log(
            f"warning: channel Reynolds number {re_max:.3g} exceeds flow.reynolds_limit = "
            f"{cfg.flow.reynolds_limit:g} (not laminar)"
        )
    summary = {
        "test": "sorptivity",
        "status": status,
        "scheme": cfg.flow.scheme,
        "sorptivity_mm_per_sqrt_min": S,
        "fit_intercept_mm": icpt,
        "fit_samples": int(np.sum(sel)),
        "absorbed_final_mm": float(curve["absorbed_m"][-1] * 1e3),
        "front_final_mm": float(curve["front_m"][-1] * 1e3),
        "mean_saturation_final": curve["mean_saturation"][-1],
        "pc_max_Pa": pc_max,
        "pc_max_network_Pa": float(m.pc_coef / net.throat_aperture.min()),
        "mass_balance_rel_error": max(abs(bal["liquid"]["relative_error"]), abs(bal["gas"]["relative_error"])),
        "mass_balance": bal,
        "inflow_by_side_kg": {k: v["inflow"] for k, v in sides.items()},
        "outflow_by_side_kg": {k: v["outflow"] for k, v in sides.items()},
        "simulated_time_s": float(d.time),
        "steps": int(runner.steps),
        "retries": int(runner.retries),
        "max_reynolds": re_max,
        "depth_m": float(net.depth),
        "n_pores": net.n_pores,
        "wall_time_s": timer(),
    }
    return summary, arrays, (net, m, d)


def network_group(net):
    """results.h5's "network" group of a flow case: the VPs' centroids, triangles and volumes."""
    return {
        "pore_coords": net.pore_coords,
        "pore_triangle": net.pore_triangle,
        "node_coords": net.node_coords,
        "pore_volume": net.pore_volume,
    }


class SorptivityResult(CaseResult):
    """The sorptivity case's outputs: i(t), the fit and the liquid fraction maps."""

    def __init__(self, summary, arrays, net):
        super().__init__(summary, {**arrays, "network": network_group(net)})
        self.arrays, self.net = arrays, net

    def figures(self, cfg, folder):
        from ..plots import save_options  # matplotlib: only with figures
        from ..plots_flow import plot_sorptivity, plot_vp_maps

        save, summary, arrays = save_options(cfg.output), self.summary, self.arrays
        plot_sorptivity(
            folder / "sorptivity.png",
            arrays["curve"],
            summary["sorptivity_mm_per_sqrt_min"],
            summary["fit_intercept_mm"],
            f"{cfg.name}: sorptivity ({cfg.flow.scheme})",
            save=save,
        )
        panels = [(f"t = {v['time_s']:.3g} s", v["saturation"]) for v in arrays["maps"].values()]
        if panels:
            plot_vp_maps(
                folder / "liquid_fraction.png",
                self.net,
                panels,
                "liquid fraction s (–)",
                vmin=0.0,
                vmax=1.0,
                title=f"{cfg.name}: liquid fraction",
                save=save,
            )

    def result_lines(self):
        s = self.summary
        return [
            f"S = {s['sorptivity_mm_per_sqrt_min']:.4g} mm/min^0.5, P_c,max {s['pc_max_Pa'] / 1e6:.3g} MPa, "
            f"mass balance {s['mass_balance_rel_error']:.1e}, {s['steps']} steps in {s['wall_time_s']:.1f} s"
        ]


def sorptivity_case(cfg, packing, ctx):
    """The sorptivity test as a case (experiments.case)."""
    summary, arrays, (net, _, _) = run_sorptivity(cfg, packing, log=ctx.log)
    return SorptivityResult(summary, arrays, net)


CASE = Case(sorptivity_case)
