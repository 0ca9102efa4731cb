"""Capillary flow test (paper section 5; docs/model.md §7, §8): a partly saturated specimen draws liquid
from one face, every other face sealed, in a specimen whose apertures come from the DEM contact
state (after a held plate load, if any) and, with ``mechanics.mode`` quasi_static or dynamic,
follow the skeleton as the pressures push it.

Outputs per sample (time series): absorbed liquid i(t) = stored liquid gain / rho0 / inflow area,
the wet front and the height of the full saturation zone (farthest VP with s >= s_wet), the mean
and saturated fractions, the largest capillary pressure of a meniscus and the largest pressure.
Maps at ``map_times`` (the four panels of the paper's Figs. 2-4):
  (a) capillary pressure of a VP: the largest pc_coef / h of its channels that
      hold a meniscus (one side wet, the other not), 0 elsewhere [C];
  (b) liquid fraction s;  (c) saturated: s >= s_wet;
  (d) the high hydraulic pressure zone: p >= ``capillary.high_pressure`` (default: the inlet's).
Time to full saturation [C]: the trapped gas cannot leave a sealed specimen, so "full" is as full
as it gets: the first time the absorbed liquid reaches ``uptake_complete`` of its final value
(null if the uptake was still rising over the last tenth of the run). Gas pressed above a
reservoir's entry pressure leaves through the inlet face, so the uptake can creep on for
minutes; the time to replace ``gas_replaced_fraction`` of the initial gas volume (from the
volume-mean saturation) is a filling time that exists all the same.
Hall's sorptivity S: with ``sorptivity_test`` the sorptivity test (sorptivity.py, dry start, gas
vented on the opposite face) runs first on the same specimen and network; its S is the summary's.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from ..checkpoint import Checkpointer
from ..config import config_to_dict
from ..coupling.coupled import CoupledFlow, SkeletonLost
from ..coupling.skeleton import Skeleton
from ..network import SIDE_NAMES
from ..output import json_text
from ..progress import Progress, RunInterrupted, stage
from ..vtk_out import VtkSeries
from ..scene import flow_params, itz_discs, make_network, network_params, run_depth, sealed_groups
from .case import Case, CaseResult, fmt_optional
from .flowcase import SchemeRunner, Timer, check_state, max_reynolds
from .sorptivity import OPPOSITE_SIDE, active_menisci, front_position, menisci, network_group, run_sorptivity

TURNED_SIDE = {"bottom": "left", "top": "right", "left": "bottom", "right": "top"}


def load_frame(packing, direction, inlet):
    """(packing, inlet side) in the frame where the plates load vertically: a horizontal load
    turns the specimen (x <-> y, a mirror that keeps every distance) and its water face."""
    if direction == "vertical":
        return packing, inlet
    turned = dataclasses.replace(
        packing, x=packing.y.copy(), y=packing.x.copy(), width=packing.height, height=packing.width
    )
    return turned, TURNED_SIDE[inlet]


def vp_capillary_pressure(m, net, sat):
    """(np,) Pa: the largest capillary pressure of the menisci at each VP (map (a))."""
    pc = np.zeros(net.n_pores)
    throats, faces, coef = menisci(m, net, sat)
    for side in (0, 1):
        np.maximum.at(pc, net.throat_conns[throats, side], coef / net.throat_aperture[throats])
    np.maximum.at(pc, net.boundary_pore[faces], coef / net.boundary_aperture[faces])
    return pc


def uptake_time(t, absorbed, fraction):
    """First time absorbed >= fraction x final (linear between the two samples around the
    crossing), or None if the uptake had not levelled off."""
    t, a = np.asarray(t), np.asarray(absorbed)
    if len(a) < 4 or a[-1] <= 0:
        return None
    late = t >= 0.9 * t[-1]
    late[-3:] = True  # at least the last three samples
    if a[late].min() < 0.999 * a[-1]:  # still rising over the last tenth: not complete
        return None
    return first_crossing(t, a, fraction * a[-1])


def gas_replaced(mean_saturation):
    """Fraction of the initial gas volume replaced by liquid along a curve of the volume-mean
    saturation: (s(t) - s(0)) / (1 - s(0)); zeros where the specimen starts full."""
    s = np.asarray(mean_saturation, dtype=np.float64)
    gas0 = 1.0 - s[0] if len(s) else 0.0
    return (s - s[0]) / gas0 if gas0 > 0.0 else np.zeros_like(s)


def first_crossing(t, y, level):
    """First time y reaches level, linear between the samples around the crossing; None if never."""
    t, y = np.asarray(t, dtype=np.float64), np.asarray(y, dtype=np.float64)
    hit = y >= level
    if not hit.any():
        return None
    k = int(np.argmax(hit))
    if k == 0 or y[k] == y[k - 1]:
        return float(t[k])
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - y[k - 1]) / (y[k] - y[k - 1]))


def sorptivity_stage_config(cfg):
    """The config the sorptivity stage of a capillary case runs (``run_sorptivity``): the
    capillary test's inlet, vented on the opposite face, flow.dt_max = capillary.sorptivity_dt_max.
    configs/sorptivity_<kind>.yaml are these for the paper's specimens (tests/workflows/test_suite_split.py)."""
    return dataclasses.replace(
        cfg,
        network=dataclasses.replace(
            cfg.network, inlet_side=cfg.capillary.inlet_side, outlet_side=OPPOSITE_SIDE[cfg.capillary.inlet_side]
        ),
        flow=dataclasses.replace(cfg.flow, dt_max=cfg.capillary.sorptivity_dt_max),
    )


CURVE_KEYS = (
    "time_s",
    "absorbed_m",
    "front_m",
    "saturated_height_m",
    "mean_saturation",
    "saturated_fraction",
    "pc_max_active_Pa",
    "pressure_max_Pa",
    "steps",
    "wall_s",
)


def sorptivity_stage(cfg, packing, log):
    """(summary, arrays) of the sorptivity test run first on the same specimen
    (``capillary.sorptivity_test``); an interrupt there stops the whole run
    (progress.RunInterrupted, with that stage's results)."""
    stage(log, "sorptivity stage", "Hall's sorptivity on the same specimen (dry start, vented)")
    summary, arrays, _ = run_sorptivity(sorptivity_stage_config(cfg), packing, log=log)
    if summary["status"] == "interrupted":
        raise RunInterrupted(
            f"interrupted in the sorptivity stage at t = {summary['simulated_time_s']:.4g} s "
            f"of {cfg.sorptivity.duration:g} s",
            ({"sorptivity_mm_per_sqrt_min": None, "sorptivity_test": summary}, {"sorptivity_curve": arrays["curve"]}),
        )
    return summary, arrays


def make_skeleton(cfg, frame, log):
    """The DEM skeleton the flow runs in (preloaded, its plates driven), or None where the
    apertures stay those of the packing (no mechanics, no load)."""
    mc, load = cfg.mechanics, cfg.load
    if mc.mode == "none" and load.stress <= 0 and load.flow_strain_rate <= 0:
        return None
    skel = Skeleton(cfg, frame, chunk=mc.coupling_interval if mc.mode == "dynamic" else 100)
    if load.stress > 0:
        skel.preload(load.stress, load.strain_rate, log=log)
    if load.flow_strain_rate > 0:
        if mc.mode != "dynamic":
            raise ValueError(
                f"config key 'load.flow_strain_rate': {load.flow_strain_rate:g} 1/s needs "
                f"mechanics.mode: dynamic (the plates move in the DEM's time), got {mc.mode!r}"
            )
        skel.drive(load.flow_strain_rate)
    return skel


def make_coupled_flow(cfg, frame, inlet, depth, skel):
    """The started coupled flow of the capillary test (t_z ``depth``, m): liquid at the inlet,
    every other face sealed."""
    cc, mc = cfg.capillary, cfg.mechanics
    params = flow_params(cfg, {inlet: (cc.inlet_pressure, 1.0)}, cc.initial_pressure, cc.initial_saturation)
    # dynamic: the DEM's coupling interval cuts the flow steps short, by design (no collapse watch)
    horizon = None if mc.mode == "dynamic" else cc.duration

    def make_runner(fm, fd, dt_init=None):
        return SchemeRunner(cfg, fm, fd, liquid_bound=True, dt_init=dt_init, horizon=horizon)

    cf = CoupledFlow(
        cfg,
        network_params(cfg),
        frame,
        depth,
        params,
        make_runner,
        skeleton=skel,
        sealed_groups=sealed_groups(cfg, frame),
        itz_discs=itz_discs(frame),
    )
    cf.start(net=None if skel is not None else make_network(cfg, frame))
    if not (cf.fm.face_side.numpy() == SIDE_NAMES.index(inlet)).any():
        raise ValueError(f"capillary: the network has no boundary face on the inlet side ({inlet})")
    return cf


def sample_schedule(cc):
    """(sample times, map times) s: the samples quadratic in time up to ``duration``, with the
    map times among them."""
    times = cc.duration * (np.arange(1, cc.samples + 1) / cc.samples) ** 2
    map_times = sorted({min(float(t), cc.duration) for t in cc.map_times})
    return np.unique(np.concatenate([times, map_times])), map_times


class Recorder:
    """The capillary test's records: a row of the curve per sample (``record``), the maps at the
    map times, the largest capillary pressure and Reynolds number so far (``stats``, with the
    sorptivity stage's results under "hall"), the VTK steps. ``ml0``: the initial liquid mass, kg."""

    def __init__(self, cfg, cf, inlet, sample_times, map_times, timer, vtk, hall):
        self.cfg, self.cf, self.inlet, self.timer, self.vtk = cfg, cf, inlet, timer, vtk
        self.sample_times, self.map_times = sample_times, map_times
        net = cf.net
        self.area = (net.width if inlet in ("bottom", "top") else net.height) * net.depth
        cc = cfg.capillary
        self.p_high = cc.high_pressure if cc.high_pressure is not None else cc.inlet_pressure
        self.ml0 = cf.fd.stored_mass()[0]
        self.curve = {k: [] for k in CURVE_KEYS}
        self.maps, self.stats = {}, {"pc_max": 0.0, "re_max": 0.0, "hall": hall}

    def restore(self, checkpoint):
        """Take the records of a checkpoint (its state goes into the coupled flow); the sample to go on from."""
        k0, self.curve, self.maps, self.stats, self.ml0 = checkpoint.restore(self.cf)
        return k0

    def save(self, checkpoint, k):
        checkpoint.save(self.cf, k, self.curve, self.maps, self.stats, self.ml0)

    def record(self, k):
        """The row of sample k (0: the initial state, or the state an interrupt left); the maps
        where sample k is a map time."""
        cfg, cf, stats = self.cfg, self.cf, self.stats
        m, fd, net = cf.fm, cf.fd, cf.net
        sat = fd.vp_saturation.numpy().astype(np.float64)
        q = fd.vp_pressure.numpy().astype(np.float64)
        tl, tg = cf.runner.applied_throat_rates()  # as stepped (flowcase.SchemeRunner.step_rates)
        pcs = active_menisci(m, net, sat)
        pc_now = float(pcs.max()) if len(pcs) else 0.0
        stats["pc_max"] = max(stats["pc_max"], pc_now)
        re_now = max_reynolds(m, tl)
        stats["re_max"] = max(stats["re_max"], re_now)
        if re_now > cfg.flow.reynolds_limit and cfg.flow.reynolds_stop:
            ch = int(np.argmax(np.abs(tl)))
            raise RuntimeError(
                f"capillary flow diverged at step {cf.steps}, t = {fd.time:.4g} s: the Reynolds number "
                f"of channel {ch} (VPs {net.throat_conns[ch, 0]}-{net.throat_conns[ch, 1]}) is "
                f"{re_now:.3g} > flow.reynolds_limit = {cfg.flow.reynolds_limit:g} (not laminar)"
            )
        vol = fd.vp_volume.numpy().astype(np.float64)
        inlet = self.inlet
        row = (
            float(fd.time),
            (fd.stored_mass()[0] - self.ml0) / m.rho0 / self.area,
            front_position(net, sat, inlet),
            front_position(net, sat, inlet, threshold=m.s_wet),
            float(np.sum(sat * vol) / vol.sum()),
            float(np.mean(sat >= m.s_wet)),
            pc_now,
            float(q.max() + m.p0),
            int(cf.steps),
            self.timer(),
        )
        for key, v in zip(CURVE_KEYS, row):
            self.curve[key].append(v)
        t = self.sample_times[k - 1] if k > 0 else 0.0
        if k > 0 and any(abs(t - mt) <= 1e-9 * max(mt, 1.0) for mt in self.map_times):
            self.maps[f"t_{t:.6g}"] = mp = {
                "time_s": float(fd.time),
                "saturation": sat,
                "pressure_Pa": q + m.p0,
                "capillary_pressure_Pa": vp_capillary_pressure(m, net, sat),
                "saturated": (sat >= m.s_wet).astype(np.int8),
                "high_pressure": (q + m.p0 >= self.p_high).astype(np.int8),
                "pore_coords": net.pore_coords,
                "pore_triangle": net.pore_triangle,
                "node_coords": net.node_coords,
            }
            if self.vtk is not None:
                _vtk(self.vtk, cf, mp, tl, tg)


def advance_samples(cfg, rec, k0, checkpoint, log, save_first=False):
    """Advance the coupled flow through the samples from k0 on, recording each and saving a
    checkpoint every ``checkpoint_minutes`` (``save_first``: one before the first sample too);
    (status, stop reason): "completed", "interrupted" (an interrupt: the state reached is the
    last row) or "skeleton_lost"."""
    cf, cc, sample_times = rec.cf, cfg.capillary, rec.sample_times
    prog = Progress(len(sample_times), log=log, unit="sample", t_end=float(sample_times[-1]))
    last_ckpt = time.perf_counter()
    try:
        if checkpoint is not None and save_first:
            rec.save(checkpoint, 0)
        for k in range(k0, len(sample_times)):
            t = float(sample_times[k])
            cf.advance_to(
                t, callback=lambda: prog.update(k, f"{cf.steps} steps, dt {cf.runner.dt:.3g} s", sim_time=cf.fd.time)
            )
            check_state(cf.fm, cf.fd, f"capillary, t = {cf.fd.time:.4g} s, step {cf.steps}")
            rec.record(k + 1)
            prog.update(
                k + 1,
                f"i = {rec.curve['absorbed_m'][-1] * 1e3:.4f} mm, saturated zone "
                f"{rec.curve['saturated_height_m'][-1] * 1e3:.2f} mm",
                sim_time=cf.fd.time,
            )
            if checkpoint is not None and time.perf_counter() - last_ckpt >= 60.0 * cc.checkpoint_minutes:
                rec.save(checkpoint, k + 1)
                last_ckpt = time.perf_counter()
    except KeyboardInterrupt:
        log(f"interrupted at t = {cf.fd.time:.4g} s: writing what was computed")
        if rec.curve["time_s"] and cf.fd.time > rec.curve["time_s"][-1]:  # the final values: the state reached
            rec.record(0)  # a row without maps
        return "interrupted", f"interrupted at t = {cf.fd.time:.4g} s of {cc.duration:g} s"
    except SkeletonLost as e:
        log(f"the run ends: {e}; writing what was computed")
        return "skeleton_lost", str(e)
    return "completed", None


def capillary_summary(cfg, rec, hall, status, stop_reason, log):
    """The capillary test's summary (summary.json) from its records."""
    cc, mc, cf, curve, stats = cfg.capillary, cfg.mechanics, rec.cf, rec.curve, rec.stats
    bal = cf.runner.mass_balance()
    t_full = uptake_time(curve["time_s"], curve["absorbed_m"], cc.uptake_complete) if status == "completed" else None
    replaced = gas_replaced(curve["mean_saturation"])
    t_replaced = first_crossing(curve["time_s"], replaced, cc.gas_replaced_fraction)
    if stats["re_max"] > cfg.flow.reynolds_limit:
        log(
            f"warning: channel Reynolds number {stats['re_max']:.3g} exceeds flow.reynolds_limit = "
            f"{cfg.flow.reynolds_limit:g} (not laminar)"
        )
    return {
        "test": "capillary",
        "status": status,
        "stop_reason": stop_reason,
        "scheme": cfg.flow.scheme,
        "mechanics": mc.mode,
        "load_flow_strain_rate_per_s": cfg.load.flow_strain_rate,
        "load_stress_Pa": cfg.load.stress,
        "load_direction": cfg.load.direction,
        "inlet_side": cc.inlet_side,
        "initial_saturation": cc.initial_saturation,
        "inlet_pressure_Pa": cc.inlet_pressure,
        "sorptivity_mm_per_sqrt_min": hall[0]["sorptivity_mm_per_sqrt_min"] if hall else None,
        "sorptivity_test": hall[0] if hall else None,
        "pc_max_Pa": max(stats["pc_max"], hall[0]["pc_max_Pa"] if hall else 0.0),
        "pc_max_capillary_test_Pa": stats["pc_max"],
        "time_to_full_saturation_s": t_full,
        "gas_replaced_final": float(replaced[-1]) if len(replaced) else 0.0,
        "time_to_gas_replaced_s": t_replaced,
        "absorbed_final_mm": float(curve["absorbed_m"][-1] * 1e3),
        "saturated_height_final_mm": float(curve["saturated_height_m"][-1] * 1e3),
        "saturated_fraction_final": curve["saturated_fraction"][-1],
        "mean_saturation_final": curve["mean_saturation"][-1],
        "pressure_max_final_Pa": curve["pressure_max_Pa"][-1],
        "mass_balance_rel_error": max(abs(bal["liquid"]["relative_error"]), abs(bal["gas"]["relative_error"])),
        "mass_balance": bal,
        "simulated_time_s": float(cf.fd.time),
        "steps": int(cf.steps),
        "retries": int(cf.retries),
        "max_reynolds": stats["re_max"],
        "depth_m": float(cf.net.depth),
        "n_pores": cf.net.n_pores,
        "coupling": cf.counters,
        "wall_time_s": rec.timer(),
    }


def run_capillary(cfg, packing, log=print, checkpoint=None, folder=None):
    """(summary, arrays for HDF5, coupled flow). ``checkpoint``: a checkpoint.Checkpointer;
    ``folder``: where the VTK series goes (default the run folder). An interrupt in the
    sorptivity stage stops the whole run (progress.RunInterrupted, with that stage's results)."""
    cc = cfg.capillary
    resumed = checkpoint is not None and checkpoint.resumed
    timer = Timer()
    hall = sorptivity_stage(cfg, packing, log) if cc.sorptivity_test and not resumed else None
    frame, inlet = load_frame(packing, cfg.load.direction, cc.inlet_side)
    depth = run_depth(cfg, frame)
    cf = make_coupled_flow(cfg, frame, inlet, depth, make_skeleton(cfg, frame, log))
    sample_times, map_times = sample_schedule(cc)
    vtk = None
    if cfg.output.vtk:  # a resumed run writes a new series: the first one stays valid
        vtk = VtkSeries(Path(folder or cfg.run_dir()) / "vtk", prefix=cfg.name + ("_resumed" if resumed else ""))
    rec = Recorder(cfg, cf, inlet, sample_times, map_times, timer, vtk, hall)
    k0 = 0
    if resumed:
        k0 = rec.restore(checkpoint)
        hall = rec.stats.get("hall")  # the sorptivity stage ran before the checkpoint
        log(f"capillary: resumed at t = {cf.fd.time:.4g} s (sample {k0})")
    else:
        rec.record(0)
    stage(log, "capillary test", f"{len(sample_times)} samples to t = {sample_times[-1]:g} s, {cf.net.n_pores} VPs")
    # a checkpoint after the sorptivity stage: --resume skips it
    status, stop_reason = advance_samples(cfg, rec, k0, checkpoint, log, save_first=hall is not None and not resumed)
    summary = capillary_summary(cfg, rec, hall, status, stop_reason, log)
    arrays = {"curve": {k: np.asarray(v) for k, v in rec.curve.items()}, "maps": rec.maps}
    if hall:
        arrays["sorptivity_curve"] = hall[1]["curve"]
    return summary, arrays, cf


def _vtk(vtk, cf, mp, tl, tg):
    """One saved step for ParaView: the spheres where the skeleton has them, the VPs and channels
    (tl, tg: the sample's channel rates, kg/s)."""
    x, y = cf.skel.centres() if cf.skel is not None else (cf.packing.x, cf.packing.y)
    vtk.add(
        mp["time_s"],
        cf.net,
        pore_fields={
            k: mp[k] for k in ("saturation", "pressure_Pa", "capillary_pressure_Pa", "saturated", "high_pressure")
        },
        channel_fields={"liquid_rate_kg_s": tl, "gas_rate_kg_s": tg},
        spheres={"x": x, "y": y, "r": cf.packing.r, "phase": cf.packing.phase},
    )


CHECKPOINT = "checkpoint.h5"


def checkpoint_config_text(cfg):
    """The config a checkpoint is compared with on resume: the resolved config less
    ``output.dir`` (a run folder may be moved and resumed from its new place)."""
    d = config_to_dict(cfg)
    d["output"] = {k: v for k, v in d["output"].items() if k != "dir"}
    return json_text(d)


def interrupted_before_checkpoint(folder):
    """Whether the run folder's summary says its capillary run was interrupted."""
    try:
        s = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(s, dict) and s.get("test") == "capillary" and s.get("status") == "interrupted"


class CapillaryResult(CaseResult):
    """The capillary case's outputs: the uptake curve, the maps, the network they are drawn on;
    ``checkpoint`` is dropped once a completed run is published."""

    def __init__(self, summary, arrays, cf, checkpoint, keep_old):
        net = cf.net
        super().__init__(
            summary,
            {
                **arrays,
                "network": {
                    **network_group(net),
                    "throat_conns": net.throat_conns,
                    "throat_aperture": net.throat_aperture,
                },
            },
            keep_old=keep_old,
        )
        self.arrays, self.cf, self.checkpoint = arrays, cf, checkpoint

    def figures(self, cfg, folder):
        if not self.arrays["maps"]:
            return
        from ..plots import save_options  # matplotlib: only with figures
        from ..plots_flow import plot_capillary_maps, plot_uptake

        save, arrays, net, fr, cc = save_options(cfg.output), self.arrays, self.cf.net, self.cf.packing, cfg.capillary
        plot_capillary_maps(
            folder / "capillary_maps.png",
            arrays["maps"],
            net.width,
            net.height,
            f"{cfg.name}: capillary flow ({cfg.specimen.kind}, s0 = {cc.initial_saturation:g}, "
            f"inlet {cc.inlet_pressure / 1e6:g} MPa, mechanics {cfg.mechanics.mode})",
            spheres=(fr.x, fr.y, fr.r, fr.phase),
            save=save,
        )
        plot_uptake(
            folder / "uptake.png",
            [("capillary test", arrays["curve"])],
            f"{cfg.name}: absorbed liquid",
            sorptivity=arrays.get("sorptivity_curve"),
            save=save,
        )

    def published(self):
        if self.summary["status"] == "completed":
            self.checkpoint.finish()

    def result_lines(self):
        s = self.summary
        return [
            f"S = {fmt_optional(s['sorptivity_mm_per_sqrt_min'])} mm/min^0.5, P_c,max {s['pc_max_Pa'] / 1e6:.3g} "
            f"MPa, full saturation at {fmt_optional(s['time_to_full_saturation_s'])} s, saturated zone "
            f"{s['saturated_height_final_mm']:.2f} mm, mass balance {s['mass_balance_rel_error']:.1e}, "
            f"{s['steps']} steps in {s['wall_time_s']:.1f} s"
        ]


def capillary_case(cfg, packing, ctx):
    """The capillary test as a case (experiments.case), checkpointed into the run folder: with
    ``ctx.resume`` it continues from the checkpoint there, or starts again where the run was
    interrupted before writing one. The VTK series is written while the run goes."""
    resume, out = ctx.resume, ctx.run_folder
    if resume and not (out / CHECKPOINT).exists() and interrupted_before_checkpoint(out):
        ctx.log(f"--resume: the run in {out} stopped before its first checkpoint; starting from the beginning")
        resume = False
    ckpt = Checkpointer(
        out / CHECKPOINT, checkpoint_config_text(cfg), resume=resume, log=ctx.log, packing=ctx.specimen_fingerprint
    )
    summary, arrays, cf = run_capillary(cfg, packing, log=ctx.log, checkpoint=ckpt, folder=ctx.folder)
    return CapillaryResult(summary, arrays, cf, ckpt, keep_old=resume)


CASE = Case(capillary_case, resumable=True)
