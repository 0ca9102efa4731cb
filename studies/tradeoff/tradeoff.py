"""Speed against accuracy: the knobs that trade wall time for error, on the sorptivity case and the
capillary mortar case, each point against a reference run (the finest settings, float64).

    python studies/tradeoff/tradeoff.py                      # full specimens (10 x 10 mm, 400 discs): 9 min on one core
    python studies/tradeoff/tradeoff.py --quick              # 120 discs in a 5.5 x 5.5 mm box, shorter windows: 2.5 min
    python studies/tradeoff/tradeoff.py --quick --out /tmp/to --jobs 2 --only sorptivity
    python studies/tradeoff/tradeoff.py --list               # print the plan (groups, points, overrides) and stop

What it measures. A one-at-a-time sweep from the case's shipped config (configs/sorptivity_mortar.yaml,
configs/capillary_mortar.yaml), grouped by simulated window; every group has its own reference, run
on the same window (column ``window``):
- ``full``  (both cases, rigid skeleton; sorptivity 50 s, capillary 10 s, quick 20 s / 4 s):
  flow.ds_max, flow.dt_max, precision (float32).
- ``explicit`` (both cases, 5e-5 s, quick 5e-4 s): flow.scheme = explicit. With a stiff liquid
  (c_l = 1e-10 1/Pa) its stable dt is ~1e-9 s on these networks (51k steps for 5e-5 s), so it
  cannot run the whole case; its reference is the implicit scheme at the finest settings
  (ds_max 0.025, dt_max = window / 50) on the same window.
- ``mech`` (capillary, 6e-4 s, quick 1e-3 s): mechanics.mode none / quasi_static / dynamic; under
  dynamic mechanics.coupling_interval, the remesh rule (mechanics.rebuild_on_break,
  mechanics.rebuild_displacement), dem.dt and precision; under quasi_static dem.dt and
  rebuild_displacement; and the rigid run at the reference's flow step (flow.dt_max = window /
  1000), which splits the effect of the skeleton from that of the flow step. quasi_static and
  dynamic cost ~3e4 DEM steps per ms, so this group runs on a window of a millisecond. Its
  reference is dynamic at the smallest coupling interval (20) and rebuild displacement (0.05), the
  paper's fully coupled scheme, with dem.dt at its config value (null: 0.5 x the bound).
References of the full windows: sorptivity ds_max 0.05 (quick 0.025) and dt_max 0.25; capillary
ds_max 0.01 and dt_max = window / 200.
The capillary points run with ``capillary.sorptivity_test: false`` (Hall's S is the sorptivity
case's column); maps are taken only at the end of the window.

Per run: wall time and CPU time of this process (s; the run function in-process: specimen,
network, flow, DEM; the Warp kernels are compiled by an untimed warm-up first), steps (flow steps),
and errors against the group's reference:
- ``S_err``: relative error of the sorptivity ``sorptivity_mm_per_sqrt_min`` (on short windows
  the fit uses every sample: fit_start = 0);
- ``t_err``: relative error of a time: capillary ``time_to_full_saturation_s`` (its definition,
  the absorbed depth reaches ``uptake_complete`` of its final value, interpolated linearly between
  the samples: the summary's value sits on the sample grid, which made every error 0 or a whole
  sample spacing); sorptivity: the summary has no time key, so the time the mean liquid fraction
  reaches SAT_LEVEL = 0.8, interpolated (the wet front, ``front_m``, jumps from VP to VP and gave
  the same sample for every setting; its 0.9-height time is kept in the JSON as ``t_front``);
- ``i_err``: relative error of the absorbed depth at the end of the window (``absorbed_final_mm``);
- ``L1``: mean |S - S_ref| of the final liquid-fraction map over the area: exactly, weighted by
  triangle area, when the two runs share the mesh; otherwise (remeshing under mechanics) on a
  common raster of --raster x --raster cell centres located in the triangles (matplotlib's
  trifinder), which is area-weighted by construction.
A setting that raises records its error text instead of numbers. Outputs in --out (default
studies/tradeoff/results): tradeoff.md (table, Pareto fronts, recommended defaults), tradeoff.json
(every row, the plan and the summaries' key numbers), tradeoff.png (error against wall time, log-log,
one panel per case and error measure, the Pareto front of each window group connected).
Recommended defaults: for every knob, the cheapest of its settings whose errors are all within
--tol (1 %; L1 within --tol as an absolute saturation) of the reference; the knob's default is kept
unless the other setting is at least MIN_GAIN (10 %) cheaper (wall times are noisy).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, ROOT)

CONFIGS = {
    "sorptivity": os.path.join(ROOT, "configs", "sorptivity_mortar.yaml"),
    "capillary": os.path.join(ROOT, "configs", "capillary_mortar.yaml"),
}
MIN_GAIN = 0.1  # a setting replaces the knob's default only when >= 10 % cheaper (wall-time noise)
REF_TIMEOUT_FACTOR = 2.5  # a reference may run this many times --point-timeout
SAT_LEVEL = 0.8  # sorptivity time: the mean liquid fraction reaches this (a continuous measure)
ERRORS = (("S_err", "sorptivity"), ("t_err", "time"), ("i_err", "absorbed"), ("L1", "L1 map"))


# ---------------------------------------------------------------------------------------------- plan
def scales(quick):
    """Specimen and windows (s): full = 400 discs in 10 mm, quick = 120 discs in 10 sqrt(0.3) mm."""
    if quick:
        n, side = 120, 0.01 * math.sqrt(120 / 400)
        return dict(
            specimen=[f"specimen.n_spheres={n}", f"specimen.width={side:.6g}", f"specimen.height={side:.6g}"],
            sorp_T=20.0,
            sorp_samples=30,
            cap_T=4.0,
            cap_samples=20,
            expl_T=5e-4,
            mech_T=1e-3,
            point_timeout=120.0,
        )
    return dict(
        specimen=[],
        sorp_T=50.0,
        sorp_samples=40,
        cap_T=10.0,
        cap_samples=25,
        expl_T=5e-5,
        mech_T=6e-4,
        point_timeout=200.0,
    )


def window_sets(case, T, samples, fit_start=None):
    if case == "sorptivity":
        s = [f"sorptivity.duration={T:g}", f"sorptivity.samples={samples}", f"sorptivity.map_times=[{T:g}]"]
        return s + ([f"sorptivity.fit_start={fit_start:g}"] if fit_start is not None else [])
    return [
        f"capillary.duration={T:g}",
        f"capillary.samples={samples}",
        f"capillary.map_times=[{T:g}]",
        "capillary.sorptivity_test=false",
    ]


def plan(quick):
    """[group dict]: case, window, sets (every run of the group), ref (sets of the reference),
    points [(knob, setting, sets, base)]; 'default' is the shipped config on the group's window.
    ``base``: for a knob tried on top of another setting (e.g. coupling_interval under dynamic),
    the setting label of that base point and the knob's own default there, else None."""
    sc = scales(quick)
    base = ["output.figures=false", "output.vtk=false", *sc["specimen"]]
    groups = []
    T, ns = sc["sorp_T"], sc["sorp_samples"]
    ref_ds = 0.025 if quick else 0.05  # full: 0.05 is within 0.1 % of 0.025 (quick run) at half the cost
    groups.append(
        dict(
            case="sorptivity",
            window=f"full {T:g} s",
            sets=base + window_sets("sorptivity", T, ns),
            ref=[f"flow.ds_max={ref_ds:g}", "flow.dt_max=0.25"],
            points=[("default", "shipped", [], None)]
            + [
                ("flow.ds_max", f"{v:g}", [f"flow.ds_max={v:g}"], None)
                for v in ((0.05,) if quick else ()) + (0.1, 0.4, 0.8)
            ]
            + [("flow.dt_max", f"{v:g}", [f"flow.dt_max={v:g}"], None) for v in (0.25, 5.0)]
            + [("precision", "float32", ["precision=float32"], None)],
        )
    )
    T, ns = sc["cap_T"], sc["cap_samples"]
    groups.append(
        dict(
            case="capillary",
            window=f"full {T:g} s",
            sets=base + window_sets("capillary", T, ns),
            ref=["flow.ds_max=0.01", f"flow.dt_max={T / 200:g}"],
            points=[("default", "shipped", [], None)]
            + [("flow.ds_max", f"{v:g}", [f"flow.ds_max={v:g}"], None) for v in (0.01, 0.05, 0.8)]
            + [("flow.dt_max", f"{v:g}", [f"flow.dt_max={v:g}"], None) for v in (T / 200, T / 80, T / 20, 5.0)]
            + [("precision", "float32", ["precision=float32"], None)],
        )
    )
    for case in ("sorptivity", "capillary"):
        T = sc["expl_T"]
        groups.append(
            dict(
                case=case,
                window=f"explicit {T:g} s",
                sets=base + window_sets(case, T, 6, fit_start=0.0),
                ref=["flow.ds_max=0.025", f"flow.dt_max={T / 50:g}"],
                points=[
                    ("default", "shipped", [], None),
                    ("flow.scheme", "explicit", ["flow.scheme=explicit"], None),
                    ("flow.scheme", "explicit+float32", ["flow.scheme=explicit", "precision=float32"], None),
                ],
            )
        )
    T = sc["mech_T"]
    dyn, qs = ["mechanics.mode=dynamic"], ["mechanics.mode=quasi_static"]
    groups.append(
        dict(
            case="capillary",
            window=f"mech {T:g} s",
            sets=base + window_sets("capillary", T, 6),
            ref=dyn + ["mechanics.coupling_interval=20", "mechanics.rebuild_displacement=0.05"],
            points=[
                ("default", "shipped (none)", [], None),
                # rigid, but the reference's flow step (20 x dem.dt ~ 6e-7 s): splits physics from step size
                ("flow.dt_max", f"{T / 1000:g} (none)", [f"flow.dt_max={T / 1000:g}"], None),
                ("mechanics.mode", "quasi_static", qs, None),
                ("mechanics.mode", "dynamic", dyn, None),
                (
                    "mechanics.coupling_interval",
                    "50 (dynamic)",
                    dyn + ["mechanics.coupling_interval=50"],
                    ("dynamic", "100"),
                ),
                (
                    "mechanics.coupling_interval",
                    "500 (dynamic)",
                    dyn + ["mechanics.coupling_interval=500"],
                    ("dynamic", "100"),
                ),
                (
                    "mechanics.rebuild_on_break",
                    "false (dynamic)",
                    dyn + ["mechanics.rebuild_on_break=false"],
                    ("dynamic", "true"),
                ),
                (
                    "mechanics.rebuild_displacement",
                    "0.05 (dynamic)",
                    dyn + ["mechanics.rebuild_displacement=0.05"],
                    ("dynamic", "0.2"),
                ),
                (
                    "mechanics.rebuild_displacement",
                    "1.0 (dynamic)",
                    dyn + ["mechanics.rebuild_displacement=1.0"],
                    ("dynamic", "0.2"),
                ),
                ("dem.dt", "1.5e-8 (dynamic)", dyn + ["dem.dt=1.5e-8"], ("dynamic", "null")),
                ("dem.dt", "5e-8 (dynamic)", dyn + ["dem.dt=5e-8"], ("dynamic", "null")),
                ("dem.dt", "5e-8 (quasi_static)", qs + ["dem.dt=5e-8"], ("quasi_static", "null")),
                (
                    "mechanics.rebuild_displacement",
                    "0.05 (quasi_static)",
                    qs + ["mechanics.rebuild_displacement=0.05"],
                    ("quasi_static", "0.2"),
                ),
                ("precision", "float32 (dynamic)", dyn + ["precision=float32"], ("dynamic", "float64")),
            ],
        )
    )
    return groups


def jobs_of(groups):
    """Flat list of runs: (gid, idx, case, knob, setting, sets, is_ref, timeout)."""
    jobs = []
    for g, grp in enumerate(groups):
        jobs.append((g, 0, grp["case"], "reference", "finest", grp["sets"] + grp["ref"], True))
        for k, (knob, setting, sets, _) in enumerate(grp["points"], 1):
            jobs.append((g, k, grp["case"], knob, setting, grp["sets"] + sets, False))
    return jobs


# ---------------------------------------------------------------------------------------------- one run
class PointTimeout(Exception):
    pass


def _alarm(signum, frame):
    raise PointTimeout("stopped: the point ran past --point-timeout")


def front_time(t, front, level):
    """First time the front curve reaches ``level``, linearly interpolated; None if never."""
    t, f = np.asarray(t, float), np.asarray(front, float)
    hit = np.nonzero(f >= level)[0]
    if not len(hit):
        return None
    k = int(hit[0])
    if k == 0 or f[k] == f[k - 1]:
        return float(t[k])
    return float(t[k - 1] + (level - f[k - 1]) * (t[k] - t[k - 1]) / (f[k] - f[k - 1]))


def run_one(job, timeout=0.0):
    """One run in this process: the row (numbers, final map) or the error text."""
    gid, idx, case, knob, setting, sets, is_ref = job
    from dempore_warp.config import load_config
    from dempore_warp.driver import make_packing

    row = {"gid": gid, "idx": idx, "case": case, "knob": knob, "setting": setting, "is_ref": is_ref, "sets": list(sets)}
    old = signal.signal(signal.SIGALRM, _alarm) if timeout else None
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = load_config(CONFIGS[case], list(sets) + [f"output.dir={tmp}"])
            if timeout:
                signal.setitimer(signal.ITIMER_REAL, timeout)
            packing = make_packing(cfg.specimen)
            if case == "sorptivity":
                from dempore_warp.experiments.sorptivity import run_sorptivity

                summary, arrays, (net, _, _) = run_sorptivity(cfg, packing, log=lambda *a: None)
                last = max(arrays["maps"].values(), key=lambda v: v["time_s"])
                tri, nodes = net.pore_triangle, net.node_coords
                length = net.height if cfg.network.inlet_side in ("bottom", "top") else net.width
                c = arrays["curve"]
                row["t"] = front_time(c["time_s"], c["mean_saturation"], SAT_LEVEL)
                row["t_key"] = f"mean saturation reaches {SAT_LEVEL:g} (interpolated)"
                row["t_front"] = front_time(c["time_s"], c["front_m"], cfg.sorptivity.fit_front_fraction * length)
            else:
                from dempore_warp.experiments.capillary import run_capillary

                summary, arrays, cf = run_capillary(cfg, packing, log=lambda *a: None)
                last = max(arrays["maps"].values(), key=lambda v: v["time_s"])
                tri, nodes, net = last["pore_triangle"], last["node_coords"], cf.net
                row["t_summary"] = summary["time_to_full_saturation_s"]
                c = arrays["curve"]
                a = np.asarray(c["absorbed_m"], float)
                row["t"] = (
                    None
                    if row["t_summary"] is None
                    else front_time(c["time_s"], a, cfg.capillary.uptake_complete * a[-1])
                )
                row["t_key"] = "time_to_full_saturation_s, interpolated between samples"
            if timeout:
                signal.setitimer(signal.ITIMER_REAL, 0)
        row.update(
            wall_s=time.perf_counter() - t0,
            cpu_s=time.process_time() - c0,
            steps=summary["steps"],
            status=summary["status"],
            S=summary["sorptivity_mm_per_sqrt_min"],
            i_mm=summary["absorbed_final_mm"],
            sim_s=summary["simulated_time_s"],
            mass_balance=summary["mass_balance_rel_error"],
            coupling=summary.get("coupling"),
            n_pores=summary["n_pores"],
            map={
                "sat": np.asarray(last["saturation"], float),
                "tri": np.asarray(tri),
                "nodes": np.asarray(nodes, float),
                "box": (float(net.width), float(net.height)),
            },
        )
    except Exception as exc:  # noqa: BLE001 -- a failing setting is a result
        if timeout:
            signal.setitimer(signal.ITIMER_REAL, 0)
        msg = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        row.update(wall_s=time.perf_counter() - t0, error=msg[:400], trace=traceback.format_exc()[-1500:])
    finally:
        if old is not None:
            signal.signal(signal.SIGALRM, old)
    return row


def warm_up(quick_sets):
    """Compile (or load) the Warp kernels of every scheme, precision and the DEM, untimed."""
    for prec in ("float64", "float32"):
        for scheme in ("implicit", "explicit"):
            run_one(
                (
                    -1,
                    0,
                    "sorptivity",
                    "warmup",
                    "",
                    quick_sets
                    + window_sets("sorptivity", 1e-7, 4, 0.0)
                    + [f"precision={prec}", f"flow.scheme={scheme}"],
                    False,
                )
            )
        run_one(
            (
                -1,
                0,
                "capillary",
                "warmup",
                "",
                quick_sets
                + window_sets("capillary", 1e-6, 4)
                + [f"precision={prec}", "mechanics.mode=dynamic", "mechanics.coupling_interval=10"],
                False,
            )
        )


# ---------------------------------------------------------------------------------------------- errors
def _tri_areas(nodes, tri):
    p = nodes[tri]
    return 0.5 * np.abs(
        (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1])
    )


def _locate(mp, px, py):
    import matplotlib.tri as mtri

    t = mtri.Triangulation(mp["nodes"][:, 0], mp["nodes"][:, 1], mp["tri"])
    return t.get_trifinder()(px, py)


def map_l1(a, b, raster=64):
    """(mean |S_a - S_b| over the area, method): exact on a shared mesh, else on a raster."""
    if (
        a["tri"].shape == b["tri"].shape
        and np.array_equal(a["tri"], b["tri"])
        and a["nodes"].shape == b["nodes"].shape
        and np.allclose(a["nodes"], b["nodes"], rtol=0, atol=1e-6 * max(b["box"]))
    ):
        w = _tri_areas(b["nodes"], b["tri"])
        return float(np.sum(w * np.abs(a["sat"] - b["sat"])) / np.sum(w)), "exact"
    W, H = b["box"]
    gx, gy = np.meshgrid((np.arange(raster) + 0.5) * W / raster, (np.arange(raster) + 0.5) * H / raster)
    px, py = gx.ravel(), gy.ravel()
    ia, ib = _locate(a, px, py), _locate(b, px, py)
    ok = (ia >= 0) & (ib >= 0)
    if not ok.any():
        return float("nan"), "raster (no common point)"
    return float(np.mean(np.abs(a["sat"][ia[ok]] - b["sat"][ib[ok]]))), f"raster {raster}x{raster}"


def rel(x, ref):
    if x is None or ref is None or not np.isfinite(x) or not np.isfinite(ref) or ref == 0:
        return None
    return abs(x - ref) / abs(ref)


def add_errors(rows, raster):
    refs = {r["gid"]: r for r in rows if r["is_ref"]}
    for r in rows:
        ref = refs.get(r["gid"])
        r["ref_failed"] = ref is None or "error" in ref
        if "error" in r or r["ref_failed"]:
            continue
        r["S_err"] = rel(r["S"], ref["S"])
        r["t_err"] = rel(r["t"], ref["t"])
        r["i_err"] = rel(r["i_mm"], ref["i_mm"])
        r["L1"], r["L1_method"] = map_l1(r["map"], ref["map"], raster)
        r["speedup"] = ref["wall_s"] / r["wall_s"] if r["wall_s"] > 0 else None


def pareto(points):
    """Indices of the non-dominated (wall, err) points: no other is <= in both and < in one."""
    keep = []
    for i, (w, e) in enumerate(points):
        if not any((w2 <= w and e2 <= e) and (w2 < w or e2 < e) for j, (w2, e2) in enumerate(points) if j != i):
            keep.append(i)
    return sorted(keep, key=lambda i: points[i][0])


# ---------------------------------------------------------------------------------------------- report
def _f(x, fmt="{:.3g}"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def _pct(x):
    return "n/a" if x is None else (f"{100 * x:.2g} %" if x >= 1e-4 else f"{x:.1e}")


def table_md(groups, rows):
    head = (
        "| case | window | knob | setting | wall (s) | cpu (s) | steps | S (mm/min^0.5) | S err | time (s) | t err "
        "| i end (mm) | i err | L1 map | note |"
    )
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in sorted(rows, key=lambda r: (r["gid"], r["idx"])):
        g = groups[r["gid"]]
        name = "**reference**" if r["is_ref"] else r["knob"]
        setting = ", ".join(s for s in g["ref"]) if r["is_ref"] else r["setting"]
        if "error" in r:
            out.append(
                f"| {r['case']} | {g['window']} | {name} | {setting} | {r['wall_s']:.1f} | | | | | | | | | | "
                f"failed: {r['error'][:200].replace('|', '/')} |"
            )
            continue
        note = []
        if r.get("L1_method", "exact") != "exact" and not r["is_ref"]:
            note.append(r["L1_method"])
        if r.get("coupling") and r["coupling"].get("geometry_updates"):
            cp = r["coupling"]
            note.append(
                f"{cp['remeshes']} remeshes, {cp['geometry_updates']} geometry updates, {cp['dem_steps']} DEM steps"
            )
        if r.get("status") != "completed":
            note.append(r.get("status", ""))
        L1 = "0 (ref)" if r["is_ref"] else _f(r.get("L1"), "{:.2e}")
        out.append(
            f"| {r['case']} | {g['window']} | {name} | {setting} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['steps']} | "
            f"{_f(r['S'], '{:.4g}')} | {'' if r['is_ref'] else _pct(r.get('S_err'))} | {_f(r['t'], '{:.4g}')} | "
            f"{'' if r['is_ref'] else _pct(r.get('t_err'))} | {_f(r['i_mm'], '{:.4g}')} | "
            f"{'' if r['is_ref'] else _pct(r.get('i_err'))} | {L1} | {'; '.join(note)} |"
        )
    return "\n".join(out)


def fronts(groups, rows):
    """{(gid, err key): [row, ...]} Pareto fronts (non-reference points with a finite error)."""
    res = {}
    for g in range(len(groups)):
        for key, _ in ERRORS:
            pts = [
                r
                for r in rows
                if r["gid"] == g and not r["is_ref"] and r.get(key) is not None and math.isfinite(r[key])
            ]
            if pts:
                idx = pareto([(r["wall_s"], r[key]) for r in pts])
                res[(g, key)] = [pts[i] for i in idx]
    return res


def candidates(groups, rows, g):
    """{(knob, base): [row, ...]}: the settings of each knob of group g, plus the point that holds
    the knob at its default (the shipped run, or the base mode's run), labelled as such."""
    mine = {r["idx"]: r for r in rows if r["gid"] == g}
    out = {}
    for idx, (knob, setting, _, base) in enumerate(groups[g]["points"], 1):
        if knob == "default" or idx not in mine:
            continue
        key = (knob, base[0] if base else None)
        if key not in out:
            if base:
                b = next((r for r in mine.values() if r["knob"] == "mechanics.mode" and r["setting"] == base[0]), None)
                label = f"{base[1]} ({base[0]}, its default)"
            else:
                b = next((r for r in mine.values() if r["knob"] == "default"), None)
                label = "shipped default"
            out[key] = [dict(b, setting=label, is_base=True)] if b is not None else []
        out[key].append(mine[idx])
    return out


def _within(r, tol):
    return "error" not in r and all(r.get(k) is None or r[k] <= tol for k, _ in ERRORS)


def recommend(groups, rows, tol):
    """Per group and knob: the cheapest setting whose every error is within tol."""
    lines = []
    for g, grp in enumerate(groups):
        ref = next((r for r in rows if r["gid"] == g and r["is_ref"]), None)
        where = f"{grp['case']}, {grp['window']}"
        if ref is None or "error" in ref:
            lines.append(f"- {where}: the reference failed, no recommendation.")
            continue
        for (knob, base), cands in candidates(groups, rows, g).items():
            name = f"`{knob}`" + (f" (under {base})" if base else "")
            failed = [r["setting"] for r in cands if "error" in r]
            fail_txt = f" (failed: {', '.join(failed)})" if failed else ""
            done = [r for r in cands if "error" not in r]
            ok = [r for r in done if _within(r, tol)]
            if not done:
                lines.append(f"- {where}, {name}: no completed setting{fail_txt}.")
            elif not ok:
                best = min(done, key=lambda r: max((r.get(k) or 0) for k, _ in ERRORS))
                lines.append(
                    f"- {where}, {name}: no setting within {100 * tol:g} %; the closest is {best['setting']} "
                    f"({_errs(best)}, {best['wall_s']:.1f} s; reference {ref['wall_s']:.1f} s){fail_txt}."
                )
            else:
                best = min(ok, key=lambda r: r["wall_s"])
                base_row = next((r for r in ok if r.get("is_base")), None)
                if base_row is not None and best["wall_s"] > (1.0 - MIN_GAIN) * base_row["wall_s"]:
                    best = base_row  # not cheaper beyond the timing noise: keep the default
                lines.append(
                    f"- {where}, {name}: **{best['setting']}**: {best['wall_s']:.1f} s against "
                    f"{ref['wall_s']:.1f} s for the reference ({ref['wall_s'] / best['wall_s']:.2g}x), "
                    f"{_errs(best)}{fail_txt}."
                )
    return lines


def combined(groups, rows, tol):
    """Per knob over every group that tried it: the settings within tol everywhere, the one with the
    least summed wall time (the knob's default point counts as one of its settings)."""
    per = {}
    for g, grp in enumerate(groups):
        ref = next((r for r in rows if r["gid"] == g and r["is_ref"]), None)
        if ref is None or "error" in ref:
            continue
        for (knob, base), cands in candidates(groups, rows, g).items():
            d = per.setdefault((knob, base), {"groups": [], "settings": {}})
            d["groups"].append(g)
            for r in cands:
                label = "default" if r.get("is_base") else r["setting"]
                d["settings"].setdefault(label, []).append((_within(r, tol), r.get("wall_s", math.inf)))
    lines = []
    for (knob, base), d in per.items():
        n = len(d["groups"])
        ok = {k: sum(w for _, w in v) for k, v in d["settings"].items() if len(v) == n and all(a for a, _ in v)}
        where = ", ".join(f"{groups[g]['case']} {groups[g]['window']}" for g in d["groups"])
        name = f"`{knob}`" + (f" (under {base})" if base else "")
        if ok:
            best = min(ok, key=ok.get)
            if "default" in ok and ok[best] > (1.0 - MIN_GAIN) * ok["default"]:
                best = "default"  # not cheaper beyond the timing noise
            lines.append(
                f"- {name}: **{best}** ({ok[best]:.1f} s summed over {where}; within {100 * tol:g} % "
                f"everywhere: {', '.join(sorted(ok, key=ok.get))})"
            )
        else:
            lines.append(f"- {name}: no setting within {100 * tol:g} % in every window ({where})")
    return lines


def _errs(r):
    return ", ".join(
        f"{lab} {_pct(r.get(k)) if k != 'L1' else _f(r.get(k), '{:.1e}')}" for k, lab in ERRORS if r.get(k) is not None
    )


def plot(path, groups, rows, fr):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(g["case"] for g in groups))
    panels = {
        c: [
            (k, lab)
            for k, lab in ERRORS
            if any(r.get(k) is not None and groups[r["gid"]]["case"] == c and not r["is_ref"] for r in rows)
        ]
        for c in cases
    }
    ncol = max(1, max(len(v) for v in panels.values()))
    fig, axes = plt.subplots(len(cases), ncol, figsize=(5.6 * ncol, 4.8 * len(cases)), squeeze=False)
    for ci, case in enumerate(cases):
        for ei in range(len(panels[case]), ncol):
            axes[ci][ei].axis("off")
    markers, colors = "osD^v<>", plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ci, case in enumerate(cases):
        gids = [g for g, grp in enumerate(groups) if grp["case"] == case]
        for ei, (key, label) in enumerate(panels[case]):
            ax = axes[ci][ei]
            any_pt = False
            for n, g in enumerate(gids):
                pts = [r for r in rows if r["gid"] == g and not r["is_ref"] and r.get(key) is not None]
                floor = 1e-12
                for r in pts:
                    any_pt = True
                    e = max(r[key], floor)
                    ax.loglog(r["wall_s"], e, markers[n % 7], color=colors[n % len(colors)], ms=6, alpha=0.8)
                    ax.annotate(
                        r["setting"] if r["knob"] == "default" else f"{r['knob'].split('.')[-1]}={r['setting']}",
                        (r["wall_s"], e),
                        fontsize=6.5,
                        xytext=(3, 3),
                        textcoords="offset points",
                    )
                front = fr.get((g, key), [])
                if front:
                    ax.loglog(
                        [r["wall_s"] for r in front],
                        [max(r[key], floor) for r in front],
                        "-",
                        color=colors[n % len(colors)],
                        lw=1.5,
                        label=f"{groups[g]['window']} (Pareto)",
                    )
                    ax.loglog(
                        [r["wall_s"] for r in front],
                        [max(r[key], floor) for r in front],
                        markers[n % 7],
                        mfc="none",
                        mec="k",
                        ms=10,
                    )
                ref = next((r for r in rows if r["gid"] == g and r["is_ref"] and "error" not in r), None)
                if ref is not None and pts:
                    ax.axvline(ref["wall_s"], color=colors[n % len(colors)], ls=":", lw=1)
            ax.set_title(f"{case}: {label} error" + (" (abs.)" if key == "L1" else " (rel.)"), fontsize=10)
            ax.set_xlabel("wall time (s)  [dotted: the window's reference]")
            ax.set_ylabel("|S - S_ref| mean" if key == "L1" else "relative error")
            if any_pt:
                ax.legend(fontsize=7, loc="best")
            ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small specimen, short windows (a few minutes)")
    ap.add_argument(
        "--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results"), help="output folder"
    )
    ap.add_argument("--jobs", type=int, default=1, help="processes (timings are then contended; default 1)")
    ap.add_argument(
        "--only",
        default="",
        help="comma list of cases or window kinds to run (sorptivity, capillary, full, explicit, mech)",
    )
    ap.add_argument("--tol", type=float, default=0.01, help="error tolerance of the recommendation (default 0.01)")
    ap.add_argument("--raster", type=int, default=64, help="raster of the L1 map when meshes differ")
    ap.add_argument(
        "--point-timeout",
        type=float,
        default=None,
        help="stop a point after this many s (recorded as failed); default 120 quick, 200 full",
    )
    ap.add_argument("--list", action="store_true", help="print the plan and stop")
    args = ap.parse_args()
    sc = scales(args.quick)
    groups = plan(args.quick)
    if args.only:
        want = set(args.only.split(","))
        groups = [g for g in groups if g["case"] in want or g["window"].split()[0] in want]
    jobs = jobs_of(groups)
    if args.list:
        for j in jobs:
            print(f"{groups[j[0]]['case']:10} {groups[j[0]]['window']:18} {j[3]:30} {j[4]:22} {' '.join(j[5])}")
        return
    timeout = args.point_timeout if args.point_timeout is not None else sc["point_timeout"]
    os.makedirs(args.out, exist_ok=True)
    t_start = time.perf_counter()
    print(
        f"tradeoff: {len(jobs)} runs in {len(groups)} groups ({'quick' if args.quick else 'full'}), "
        f"jobs {args.jobs}, point timeout {timeout:g} s -> {args.out}",
        flush=True,
    )
    tiny = ["specimen.n_spheres=30", "specimen.width=0.003", "specimen.height=0.003"]
    warm_up(["output.figures=false", "output.vtk=false"] + tiny)
    print(f"warm-up (kernel compile/load) {time.perf_counter() - t_start:.1f} s", flush=True)
    rows = []

    def show(r):
        g = groups[r["gid"]]
        txt = (
            f"failed: {r['error'][:160]}"
            if "error" in r
            else f"{r['wall_s']:7.1f} s, {r['steps']:6d} steps, S {_f(r['S'], '{:.4g}')}, t {_f(r['t'], '{:.4g}')}, "
            f"i {_f(r['i_mm'], '{:.5g}')} mm"
        )
        print(
            f"[{len(rows):2d}/{len(jobs)}] {r['case']:10} {g['window']:16} {r['knob']:30} {r['setting']:20} {txt}",
            flush=True,
        )

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            for r in ex.map(run_one, jobs, [timeout * (REF_TIMEOUT_FACTOR if j[6] else 1.0) for j in jobs]):
                rows.append(r)
                show(r)
    else:
        for j in jobs:
            rows.append(run_one(j, timeout * (REF_TIMEOUT_FACTOR if j[6] else 1.0)))
            show(rows[-1])
    add_errors(rows, args.raster)
    fr = fronts(groups, rows)
    rec = recommend(groups, rows, args.tol)
    comb = combined(groups, rows, args.tol)
    total = time.perf_counter() - t_start
    md = table_md(groups, rows)
    front_lines = []
    for (g, key), pts in fr.items():
        lab = dict(ERRORS)[key]
        front_lines.append(
            f"- {groups[g]['case']}, {groups[g]['window']}, {lab}: "
            + " -> ".join(
                f"{p['knob'] if p['knob'] != 'default' else 'default'}={p['setting']} ({p['wall_s']:.1f} s, "
                f"{_pct(p[key]) if key != 'L1' else _f(p[key], '{:.1e}')})"
                for p in pts
            )
        )
    mode = "--quick" if args.quick else "full"
    text = (
        f"# Speed against accuracy ({mode}, studies/tradeoff/tradeoff.py)\n\n"
        f"{len(jobs)} runs, total wall {total:.0f} s (one process x {args.jobs}). Errors against each window's "
        f"reference (first row of each window). Time: sorptivity = the mean liquid fraction reaches {SAT_LEVEL:g} "
        f"(interpolated; the summary has no time key), capillary = time_to_full_saturation_s (interpolated "
        f"between samples). Precision: the implicit Newton runs on the host in float64 whatever `precision`; "
        f"float32 changes only the stored state, the explicit kernels and the DEM. "
        f"Wall times are noisy (+-20 %: a shared 2-core machine); cpu = this process's CPU time. L1 = mean |S - S_ref| of the final liquid fraction over the "
        f"area (exact on a shared mesh, raster otherwise, see note).\n\n{md}\n\n## Pareto fronts (wall time, error)\n\n"
        + "\n".join(front_lines)
        + f"\n\n## Recommended defaults (cheapest within {100 * args.tol:g} %)\n\n"
        + "\n".join(rec)
        + "\n\nOver every window a knob was tried in:\n\n"
        + "\n".join(comb)
        + "\n"
    )
    with open(os.path.join(args.out, "tradeoff.md"), "w") as f:
        f.write(text)
    clean = [
        {k: v for k, v in r.items() if k not in ("map", "trace")} | ({"trace": r["trace"]} if "trace" in r else {})
        for r in rows
    ]
    for r in clean:
        r["window"] = groups[r["gid"]]["window"]
    with open(os.path.join(args.out, "tradeoff.json"), "w") as f:
        json.dump(
            {
                "mode": mode,
                "total_wall_s": total,
                "groups": groups,
                "rows": clean,
                "tol": args.tol,
                "pareto": {
                    f"{groups[g]['case']}|{groups[g]['window']}|{k}": [(p["knob"], p["setting"]) for p in v]
                    for (g, k), v in fr.items()
                },
                "recommended": rec,
                "recommended_combined": comb,
            },
            f,
            indent=1,
            default=str,
        )
    plot(os.path.join(args.out, "tradeoff.png"), groups, rows, fr)
    print("\n" + md + "\n\nPareto fronts:\n" + "\n".join(front_lines))
    print(f"\nRecommended defaults (cheapest setting of each knob within {100 * args.tol:g} % of the reference):")
    print("\n".join(rec))
    print("Over every window a knob was tried in:\n" + "\n".join(comb))
    print(f"\ntotal wall {total:.0f} s; wrote {args.out}/tradeoff.md, tradeoff.json, tradeoff.png")


if __name__ == "__main__":
    main()
