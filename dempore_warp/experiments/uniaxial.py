"""Uniaxial compression between smooth rigid plates (docs/model.md §3), the DEM calibration test.

The top plate (or both plates) moves at a constant strain rate; stress = plate force averaged
over each record interval and over both plates / (width * t_z); strain = plate approach /
initial height. The peak is the largest stress of a record in which both plates agree within
``balance_tolerance`` (equilibrium), so that fragments hitting a plate in a collapse do not count. The run stops once the stress has
fallen below ``stop_post_peak`` times the peak, or at ``max_strain``.
"""

from __future__ import annotations

import time

import numpy as np

from ..config import ConfigError
from ..dem.compensated import plate_positions
from ..dem.build import DemParams, SpecimenInput, build_dem_batch
from ..dem.snapshot import snapshots as take_snapshots
from ..dem.snapshot import world_bond_counts
from ..dem.step import DemRunner
from ..progress import Progress
from ..vtk_out import write_sphere_series
from .case import Case, CaseResult


def youngs_modulus(strain, stress, peak_index, lo=0.1, hi=0.5):
    # the fit uses only the pre-peak branch, so post-peak spikes cannot bias it
    """Initial slope: least-squares line through the pre-peak points with stress in [lo, hi] x peak."""
    s, e = np.asarray(stress[: peak_index + 1]), np.asarray(strain[: peak_index + 1])
    peak = s.max() if len(s) else 0.0
    sel = (s >= lo * peak) & (s <= hi * peak)
    if sel.sum() < 2:
        return float("nan")
    return float(np.polyfit(e[sel], s[sel], 1)[0])


# uniaxial settings a batch shares (one plate schedule, one record interval)
SHARED_UNIAXIAL = ("strain_rate", "max_strain", "record_every", "moving_plate", "settle_steps")


class _WorldRecord:
    """The stress-strain record, peak and stop rule of one specimen of a batch."""

    KEYS = ("step", "time", "strain", "stress", "stress_top", "stress_bottom", "broken_bonds", "balanced")

    def __init__(self, uc, area, h0):
        self.uc, self.area, self.h0 = uc, area, h0
        self.rec = {k: [] for k in self.KEYS}
        self.peak, self.i_peak = -np.inf, 0
        self.done = False  # past the peak by stop_post_peak: its plates stop
        self.after_peak = None  # snapshot at the first record past the latest peak
        self.snaps, self.next_snap = [], uc.max_strain / max(uc.snapshots, 1)

    def add(self, step, time_, gap, fb, ft, broken):
        strain = (self.h0 - gap) / self.h0
        stress = 0.5 * (fb + ft) / self.area
        if not np.isfinite(stress):
            raise FloatingPointError(f"step {step}: plate stress is not finite ({stress})")
        # quasi-static: both plates carry the same load; a record where they disagree (fragments
        # hitting a plate during a collapse) is kept in the curve but cannot be the peak
        balanced = abs(ft - fb) <= self.uc.balance_tolerance * max(0.5 * (fb + ft), 1e-300)
        for k, val in zip(self.KEYS, (step, time_, strain, stress, ft / self.area, fb / self.area, broken, balanced)):
            self.rec[k].append(val)
        new_peak = balanced and stress > self.peak
        if new_peak:
            self.peak, self.i_peak = stress, len(self.rec["stress"]) - 1
        n = len(self.rec["stress"])
        if self.i_peak < n - 1 and stress < self.uc.stop_post_peak * self.peak and self.peak > 0:
            self.done = True
        return strain, stress, new_peak


def run_uniaxial(cfg, packing, log=print):
    """Run the test; return (summary dict, arrays for the HDF5 file, snapshots, final model/state)."""
    [(summary, curve, snaps)], md = run_uniaxial_batch([cfg], [packing], log=log)
    return summary, curve, snaps, md


class UniaxialResult(CaseResult):
    """The uniaxial case's outputs: the stress-strain curve and the bond snapshots."""

    def __init__(self, summary, curve, snapshots, packing, ctx):
        super().__init__(
            summary,
            {"curve": curve, "snapshots": {f"{k:02d}_{name}": snap for k, (name, snap) in enumerate(snapshots)}},
        )
        self.curve, self.snapshots, self.packing, self.ctx = curve, snapshots, packing, ctx

    def figures(self, cfg, folder):
        from ..plots import (
            plot_cracks,
            plot_specimen,
            plot_stress_strain,
            save_options,
        )  # matplotlib: only with figures

        save, packing = save_options(cfg.output), self.packing
        pr = ", ".join(f"{k.split('_')[1]} {v:.3f}" for k, v in self.ctx.region_porosity.items())
        plot_specimen(
            folder / "specimen.png",
            packing,
            f"{cfg.name}: specimen ({packing.n} spheres, p = {self.ctx.porosity:.3f}{'; ' + pr if pr else ''})",
            save=save,
        )
        plot_stress_strain(folder / "stress_strain.png", self.curve, f"{cfg.name}: uniaxial compression", save=save)
        plot_cracks(
            folder / "cracks.png",
            packing,
            self.snapshots[-1][1],
            packing.width,
            packing.height,
            f"{cfg.name}: broken bonds at the end",
            save=save,
        )

    def write_vtk(self, folder):
        write_sphere_series(folder / "vtk", self.packing, self.snapshots)

    def result_lines(self):
        s = self.summary
        if s["peak_stress_Pa"] is None:
            return [
                f"no load path: the plates met no resistance (peak stress none), {s['steps']} steps in "
                f"{s['wall_time_s']:.1f} s"
            ]
        return [
            f"peak {s['peak_stress_Pa'] / 1e6:.2f} MPa at strain {s['strain_at_peak']:.4%}, "
            f"E {s['youngs_modulus_Pa'] / 1e9:.2f} GPa, {s['steps']} steps in {s['wall_time_s']:.1f} s"
        ]


def uniaxial_case(cfg, packing, ctx):
    """The uniaxial test as a case (experiments.case)."""
    summary, curve, snapshots, _ = run_uniaxial(cfg, packing, log=ctx.log)
    return UniaxialResult(summary, curve, snapshots, packing, ctx)


CASE = Case(uniaxial_case)


def run_uniaxial_batch(cfgs, packings, log=print, keep_snapshots=True):
    """Run the test on many specimens at once (one batched model, every launch advances all of
    them; they differ in packing and in the per-specimen DEM parameters). Each specimen stops
    loading when its own post-peak rule is met; the run ends when all have, or at max_strain.
    Returns ([(summary, curve, snapshots)] per specimen, (model, state))."""
    uc = cfgs[0].uniaxial
    for k, c in enumerate(cfgs[1:], 1):
        for key in SHARED_UNIAXIAL:
            if getattr(c.uniaxial, key) != getattr(uc, key):
                raise ValueError(
                    f"config key 'uniaxial.{key}': specimen {k} has {getattr(c.uniaxial, key)!r}, "
                    f"specimen 0 {getattr(uc, key)!r}; a batch shares it"
                )
        if c.device != cfgs[0].device or c.precision != cfgs[0].precision:
            raise ValueError(
                f"config key 'device'/'precision': specimen {k} differs from specimen 0; a batch shares them"
            )
    t_start = time.perf_counter()
    specs = [SpecimenInput(p.x, p.y, p.r, p.clump, p.width, p.height, p.phase) for p in packings]
    m, d = build_dem_batch(
        specs, [DemParams.from_config(c.dem) for c in cfgs], device=cfgs[0].device, precision=cfgs[0].precision
    )
    W = m.n_worlds
    chunk = int(uc.record_every)
    runner = DemRunner(m, d, chunk=chunk, capture=True)
    if uc.settle_steps:  # plates held still: lets a packing loaded from a file come to rest
        runner.advance(max(1, uc.settle_steps // chunk))
    plates = plate_positions(d).reshape(W, 2)
    h0 = plates[:, 1] - plates[:, 0]
    speed = uc.strain_rate * h0
    v = np.stack([np.zeros(W), -speed], 1) if uc.moving_plate == "top" else np.stack([0.5 * speed, -0.5 * speed], 1)
    resolution = float(np.spacing(m.precision.np_dtype(np.abs(plates).max())))
    if m.compensated:  # hi + lo (dem/compensated.py): the low part resolves hi's rounding
        resolution = float(np.spacing(m.precision.np_dtype(resolution)))
    if speed.min() * m.dt < 64.0 * resolution:
        fix = (
            "use precision: float64"
            if m.precision.name != "float64"
            else f"raise dem.dt (null: the stable step, {d.counters['dt_critical']:.3g} s limit) or uniaxial.strain_rate"
            if cfgs[0].dem.dt is not None
            else "raise uniaxial.strain_rate"
        )
        raise ConfigError(
            f"config key '{'precision' if m.precision.name != 'float64' else 'dem.dt'}': {m.precision.name} cannot "
            f"resolve the plate's step of {speed.min() * m.dt:.2g} m per time step (dt = {m.dt:.3g} s) at coordinates "
            f"of {np.abs(plates).max():.3g} m (resolution {resolution:.2g} m): the plates and spheres would not "
            f"move; {fix}"
        )
    d.plate_v.assign(v.reshape(-1).astype(m.precision.np_dtype))
    d.plate_force_sum.zero_()
    step0 = d.step
    steps_max = step0 + int(np.ceil(uc.max_strain / (uc.strain_rate * m.dt)))
    what = f"{W} specimens, " if W > 1 else ""
    log(
        f"uniaxial: {what}{m.n} spheres, {d.counters['bonds_initial']} bonds, dt={m.dt:.3g} s "
        f"(limit {d.counters['dt_critical']:.3g}), t_z={m.depth:.3g} m, up to {steps_max} steps"
    )
    bonds0 = world_bond_counts(m, d)[:, 0]
    worlds = [_WorldRecord(uc, m.world_width[k] * m.world_depth[k], h0[k]) for k in range(W)]
    if keep_snapshots:
        for w, snap in zip(worlds, take_snapshots(m, d)):
            w.snaps.append(("initial", snap))
    status = "completed"
    progress = Progress(total_steps=steps_max, log=log, note="to uniaxial.max_strain; it stops earlier past the peak")
    try:
        while d.step < steps_max and not all(w.done for w in worlds):
            runner.advance(1)
            plates = plate_positions(d).reshape(W, 2)
            forces = d.plate_force_sum.numpy().astype(float).reshape(W, 2) / chunk  # mean over the record
            d.plate_force_sum.zero_()
            broken = bonds0 - world_bond_counts(m, d)[:, 0]  # a broken bond may leave the table
            want_snap, stopped = [], []
            for k, w in enumerate(worlds):
                if w.done:
                    continue
                strain, stress, new_peak = w.add(
                    d.step, d.time, plates[k, 1] - plates[k, 0], forces[k, 0], forces[k, 1], int(broken[k])
                )
                if keep_snapshots:
                    # after the peak: the state at the first record past the (last) peak
                    if new_peak:
                        w.after_peak = None
                    elif w.after_peak is None:
                        want_snap.append((k, "after_peak"))
                    if strain >= w.next_snap:
                        want_snap.append((k, f"strain_{strain:.5f}"))
                        w.next_snap += uc.max_strain / max(uc.snapshots, 1)
                if w.done:
                    stopped.append(k)
            if want_snap:
                ks = sorted({k for k, _ in want_snap})
                taken = dict(zip(ks, take_snapshots(m, d, ks)))
                for k, name in want_snap:
                    if name == "after_peak":
                        worlds[k].after_peak = taken[k]
                    else:
                        worlds[k].snaps.append((name, taken[k]))
            if stopped:  # a finished specimen's plates stop; it keeps its state to the end
                v = d.plate_v.numpy().reshape(W, 2)
                v[stopped] = 0.0
                d.plate_v.assign(v.reshape(-1))
            w0 = worlds[0]
            text = (
                f"strain {w0.rec['strain'][-1]:.4%} stress {w0.rec['stress'][-1] / 1e6:7.2f} MPa "
                f"broken {w0.rec['broken_bonds'][-1]}"
                if W == 1
                else f"{sum(w.done for w in worlds)}/{W} specimens past their peak"
            )
            progress.update(d.step, text, d.time)
    except KeyboardInterrupt:
        status = "interrupted"
        log(f"interrupted at step {d.step}; writing what was computed")
    wall = time.perf_counter() - t_start
    finals = take_snapshots(m, d) if keep_snapshots else [None] * W
    counts = world_bond_counts(m, d)
    out = []
    for k, (cfg, w) in enumerate(zip(cfgs, worlds)):
        snaps = []
        if keep_snapshots:
            snaps = (
                w.snaps + ([("after_peak", w.after_peak)] if w.after_peak is not None else []) + [("final", finals[k])]
            )
            snaps.sort(key=lambda item: item[1]["step"])  # stable: "after_peak" before a later strain snapshot
        curve = {key: np.asarray(val) for key, val in w.rec.items()}
        has = len(curve["stress"]) > 0
        peak, i_peak = w.peak, w.i_peak
        n_k = int(m.world_start[k + 1] - m.world_start[k])
        summary = {
            "case": cfg.name,
            "test": "uniaxial",
            "status": status,
            "device": m.device,
            "precision": m.precision.name,
            "seed": cfg.specimen.seed,
            "n_spheres": n_k,
            "peak_stress_Pa": float(peak) if np.isfinite(peak) else None,
            "strain_at_peak": float(curve["strain"][i_peak]) if has else None,
            "youngs_modulus_Pa": youngs_modulus(curve["strain"], curve["stress"], i_peak) if has else float("nan"),
            "broken_bonds_at_peak": int(curve["broken_bonds"][i_peak]) if has else 0,
            "broken_bonds_end": int(bonds0[k] - counts[k, 0]),
            "bonds_initial": int(bonds0[k]),
            "steps": int(curve["step"][-1]) if has else d.step,
            "dt_s": m.dt,
            "dt_stability_limit_initial_s": d.counters["world_dt_critical"][k],
            "dt_stability_limit_worst_case_s": d.counters["dt_worst_case"],
            "depth_m": float(m.world_depth[k]),
            "strain_rate_per_s": uc.strain_rate,
            "wall_time_s": wall,
            "particle_steps_per_s": m.n * d.step / wall if wall > 0 else None,
            "neighbour_rebuilds": d.counters.get("rebuilds", 0),
            "late_neighbour_searches": d.counters.get("late_neighbour_searches", 0),
        }
        if W > 1:
            summary["batch"] = {"specimens": W, "index": k, "spheres_total": m.n, "steps_total": d.step}
        out.append((summary, curve, snaps))
    return out, (m, d)
