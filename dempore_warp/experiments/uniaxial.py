"""Uniaxial compression between smooth rigid plates (MODEL.md §2), the DEM calibration test.

The top plate (or both plates) moves at a constant strain rate; stress = plate force averaged
over each record interval and over both plates / (width * t_z); strain = plate approach /
initial height. The peak is the largest stress of a record in which both plates agree within
``balance_tolerance`` (equilibrium), so that fragments hitting a plate in a collapse do not count. The run stops once the stress has
fallen below ``stop_post_peak`` times the peak, or at ``max_strain``.
"""

from __future__ import annotations

import time

import numpy as np

from ..dem.build import DemParams, build_dem
from ..dem.snapshot import bond_counts, snapshot
from ..dem.step import DemRunner
from ..progress import Progress


def youngs_modulus(strain, stress, peak_index, lo=0.1, hi=0.5):
    # the fit uses only the pre-peak branch, so post-peak spikes cannot bias it
    """Initial slope: least-squares line through the pre-peak points with stress in [lo, hi] x peak."""
    s, e = np.asarray(stress[: peak_index + 1]), np.asarray(strain[: peak_index + 1])
    peak = s.max() if len(s) else 0.0
    sel = (s >= lo * peak) & (s <= hi * peak)
    if sel.sum() < 2:
        return float("nan")
    return float(np.polyfit(e[sel], s[sel], 1)[0])


def run_uniaxial(cfg, packing, log=print):
    """Run the test; return (summary dict, arrays for the HDF5 file, final model/state)."""
    uc = cfg.uniaxial
    params = DemParams.from_config(cfg.dem)
    t_start = time.perf_counter()
    m, d = build_dem(packing.x, packing.y, packing.r, packing.clump, packing.width, packing.height, params,
                     device=cfg.device, precision=cfg.precision, phase=packing.phase)
    chunk = int(uc.record_every)
    runner = DemRunner(m, d, chunk=chunk, capture=True)
    if uc.settle_steps:  # plates held still: lets a packing loaded from a file come to rest
        runner.advance(max(1, uc.settle_steps // chunk))
    y_bot, y_top = d.plate_y.numpy().astype(float)
    h0 = y_top - y_bot
    speed = uc.strain_rate * h0
    v = np.array([0.0, -speed]) if uc.moving_plate == "top" else np.array([0.5 * speed, -0.5 * speed])
    resolution = float(np.spacing(m.precision.np_dtype(max(abs(y_top), abs(y_bot)))))
    if speed * m.dt < 64.0 * resolution:
        raise ValueError(
            f"config key 'precision': {m.precision.name} cannot resolve the plate's step of {speed * m.dt:.2g} m "
            f"per time step at coordinates of {y_top:.3g} m (resolution {resolution:.2g} m): the plates and "
            f"spheres would not move; use precision: float64"
        )
    d.plate_v.assign(v.astype(m.precision.np_dtype))
    d.plate_force_sum.zero_()
    step0 = d.step
    area = m.width * m.depth
    steps_max = step0 + int(np.ceil(uc.max_strain / (uc.strain_rate * m.dt)))
    log(f"uniaxial: {m.n} spheres, {d.counters['bonds_initial']} bonds, dt={m.dt:.3g} s "
        f"(limit {d.counters['dt_critical']:.3g}), t_z={m.depth:.3g} m, up to {steps_max} steps")

    rec = {k: [] for k in ("step", "time", "strain", "stress", "stress_top", "stress_bottom", "broken_bonds",
                           "balanced")}
    snapshots = [("initial", snapshot(m, d))]
    snap_every = uc.max_strain / max(uc.snapshots, 1)
    next_snap = snap_every
    peak, i_peak, peak_snap = -np.inf, 0, None
    status = "completed"
    progress = Progress(total_steps=steps_max, log=log)
    try:
        while d.step < steps_max:
            runner.advance(1)
            yb, yt = d.plate_y.numpy().astype(float)
            fb, ft = d.plate_force_sum.numpy().astype(float) / chunk  # mean over the record interval
            d.plate_force_sum.zero_()
            strain = (h0 - (yt - yb)) / h0
            stress = 0.5 * (fb + ft) / area
            if not np.isfinite(stress):
                raise FloatingPointError(f"step {d.step}: plate stress is not finite ({stress})")
            # quasi-static: both plates carry the same load; a record where they disagree (fragments
            # hitting a plate during a collapse) is kept in the curve but cannot be the peak
            balanced = abs(ft - fb) <= uc.balance_tolerance * max(0.5 * (fb + ft), 1e-300)
            _, broken = bond_counts(m, d)
            for k, val in zip(rec, (d.step, d.time, strain, stress, ft / area, fb / area, broken, balanced)):
                rec[k].append(val)
            if balanced and stress > peak:
                peak, i_peak = stress, len(rec["stress"]) - 1
                peak_snap = None  # taken lazily: only when the peak stops moving
            elif peak_snap is None:
                peak_snap = snapshot(m, d)
            if strain >= next_snap:
                snapshots.append((f"strain_{strain:.5f}", snapshot(m, d)))
                next_snap += snap_every
            progress.update(d.step, f"strain {strain:.4%} stress {stress / 1e6:7.2f} MPa broken {broken}", d.time)
            if i_peak < len(rec["stress"]) - 1 and stress < uc.stop_post_peak * peak and peak > 0:
                break
    except KeyboardInterrupt:
        status = "interrupted"
        log(f"interrupted at step {d.step}; writing what was computed")
    wall = time.perf_counter() - t_start
    if peak_snap is not None:
        snapshots.append(("after_peak", peak_snap))
    snapshots.append(("final", snapshot(m, d)))
    snapshots.sort(key=lambda item: item[1]["step"])  # stable: "after_peak" before a later strain snapshot
    curve = {k: np.asarray(v) for k, v in rec.items()}
    e_mod = youngs_modulus(curve["strain"], curve["stress"], i_peak) if len(curve["stress"]) else float("nan")
    _, broken_end = bond_counts(m, d)
    summary = {
        "case": cfg.name,
        "test": "uniaxial",
        "status": status,
        "device": m.device,
        "precision": m.precision.name,
        "seed": cfg.specimen.seed,
        "n_spheres": m.n,
        "peak_stress_Pa": float(peak) if np.isfinite(peak) else None,
        "strain_at_peak": float(curve["strain"][i_peak]) if len(curve["strain"]) else None,
        "youngs_modulus_Pa": e_mod,
        "broken_bonds_at_peak": int(curve["broken_bonds"][i_peak]) if len(curve["strain"]) else 0,
        "broken_bonds_end": broken_end,
        "bonds_initial": d.counters["bonds_initial"],
        "steps": d.step,
        "dt_s": m.dt,
        "dt_stability_limit_initial_s": d.counters["dt_critical"],
        "dt_stability_limit_worst_case_s": d.counters["dt_worst_case"],
        "depth_m": m.depth,
        "strain_rate_per_s": uc.strain_rate,
        "wall_time_s": wall,
        "particle_steps_per_s": m.n * d.step / wall if wall > 0 else None,
        "neighbour_rebuilds": d.counters.get("rebuilds", 0),
        "late_neighbour_searches": d.counters.get("late_neighbour_searches", 0),
    }
    return summary, curve, snapshots, (m, d)
