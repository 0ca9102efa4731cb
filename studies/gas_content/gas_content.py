"""Why 3 % initial gas fills more slowly than 10 % in the mortar capillary test (T13).

    OPENBLAS_NUM_THREADS=1 python studies/gas_content/gas_content.py run [--only TAG ...] [--out DIR]
    OPENBLAS_NUM_THREADS=1 python studies/gas_content/gas_content.py analyse [--out DIR]
    python studies/gas_content/gas_content.py --list

``run`` runs each variant of the gas content scene (configs/paper.yaml, scene gas_content: the
mortar capillary test for 60 s, the scene's overrides) in this process through ``dw.run`` and, at
every sample of the run (t = 0 and each of ``capillary.samples``), stores the per-VP state (liquid
fraction s, absolute pressure p, gas and liquid mass, volume) and the cumulative boundary masses
(FlowState.boundary_mass: per phase and side, in and out) in ``<out>/runs/<tag>/diag.npz``, next to
the run's own results.h5 and summary.json. The hook wraps ``capillary.CoupledFlow.start`` (t = 0)
and ``capillary.check_state`` (called once after each sample's advance); it reads the state and
changes nothing, so the run's summary is the scene's (checked by ``analyse`` against
``--expect``).

Variants (``--list``): the scene's three (3 / 10 / 30 % gas) and controls of the 3 % and 10 %
starts:
- ``mu``: the gas viscosity scaled so that the gas mobility (1 - s) / mu_g of the start equals
  that of the other start (3 % gas with mu_g x 0.3, 10 % gas with mu_g x 10 / 3): tests whether
  the gas's relative permeability (linear, k_rg = 1 - s, docs/model.md §6) decides the order;
- ``noescape``: ``flow.gas_entry_factor`` 1e6, so no gas crosses a meniscus (in particular none
  leaves through the inlet's liquid reservoir): the gas can only move between gas-holding VPs and
  be compressed.

``analyse`` reads every diag.npz and writes ``<out>/gas_content.md`` (the tables) and
``<out>/gas_content.json`` and ``<out>/gas_content.png``. Per sample: the gas volume
V_g = sum (1 - s) V, the gas mass, the mean gas pressure p_g = m_g R T / (M V_g) (the gas-mass
weighted harmonic mean: exact for the ideal gas), the gas mass that left through the inlet face,
and the split of the replaced gas volume V_g0 - V_g into
    compression  m_g0 R T / M (1 / p_0 - 1 / p_g)   (the initial gas, pressed to p_g in place)
    escape       (m_g0 - m_g) R T / (M p_g)          (the volume the escaped gas held at p_g)
which add up to V_g0 - V_g exactly. Where the gas sits: the gas-holding VPs (s < s_wet) form
clusters through channels whose two sides hold gas (two-phase flow between them, k_rg = 1 - s);
a cluster with an open inlet face is "connected" (its gas may leave through the inlet above the
entry pressure), any other is "trapped" (it leaves only by invading a wet VP, p_g - p_wet > P_c).
Metrics per variant: the scene's time_to_gas_replaced_s (half the initial gas volume replaced)
and alternatives: the mean liquid fraction reaching 0.99, the saturated VPs reaching 90 %, the
absorbed volume reaching 1 % and 2 % of the total pore volume, and the time when the gas left in
inlet-connected clusters falls below 5 % of the initial gas volume (the liquid-accessible pores
full: what is left is trapped).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
HERE = Path(__file__).resolve().parent

CONFIG = ROOT / "configs" / "capillary_mortar.yaml"
SCENE = {
    "capillary.sorptivity_test": False,
    "capillary.duration": 60.0,
    "capillary.samples": 30,
    "capillary.map_times": [60.0],
    "output.vtk": False,
    "output.figures": False,
}
MU_G = 1.8e-5  # Pa s, fluid.gas_viscosity's default (docs/model.md §4)
NO_ESCAPE = 1.0e6  # flow.gas_entry_factor: no gas crosses a meniscus
VARIANTS = {
    "s097": {"capillary.initial_saturation": 0.97},
    "s090": {"capillary.initial_saturation": 0.90},
    "s070": {"capillary.initial_saturation": 0.70},
    "s097_mu": {"capillary.initial_saturation": 0.97, "fluid.gas_viscosity": MU_G * 0.03 / 0.10},
    "s090_mu": {"capillary.initial_saturation": 0.90, "fluid.gas_viscosity": MU_G * 0.10 / 0.03},
    "s097_noescape": {"capillary.initial_saturation": 0.97, "flow.gas_entry_factor": NO_ESCAPE},
    "s090_noescape": {"capillary.initial_saturation": 0.90, "flow.gas_entry_factor": NO_ESCAPE},
}
LABELS = {
    "s097": "3 % gas",
    "s090": "10 % gas",
    "s070": "30 % gas",
    "s097_mu": "3 % gas, mu_g x 0.3",
    "s090_mu": "10 % gas, mu_g x 3.33",
    "s097_noescape": "3 % gas, no gas across menisci",
    "s090_noescape": "10 % gas, no gas across menisci",
}
# the scene's time_to_gas_replaced_s in the report (docs/validation.md): a rerun through the hook gives the same
FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.45, 0.48, 0.5, 0.55, 0.6)
EXPECT = {"s097": 13.56, "s090": 10.59, "s070": 32.54}


# ----------------------------------------------------------------------------- run


class Recorder:
    """Per-sample copies of the flow state of the run in progress."""

    def __init__(self):
        self.cf, self.rows = None, []

    def snap(self):
        m, d = self.cf.fm, self.cf.fd
        f = lambda a: a.numpy().astype(np.float64)  # noqa: E731
        self.rows.append(
            {
                "time": float(d.time),
                "s": f(d.vp_saturation),
                "p": f(d.vp_pressure) + m.p0,
                "mg": f(d.vp_gas_mass),
                "ml": f(d.vp_liquid_mass),
                "V": f(d.vp_volume),
                "bm": d.boundary_mass.numpy().astype(np.float64).copy(),
            }
        )

    def save(self, path):
        m, net = self.cf.fm, self.cf.net
        stacked = {k: np.stack([r[k] for r in self.rows]) for k in self.rows[0]}
        np.savez_compressed(
            path,
            **stacked,
            throat_i=m.throat_i.numpy(),
            throat_j=m.throat_j.numpy(),
            throat_aperture=m.throat_aperture.numpy().astype(np.float64),
            face_pore=m.face_pore.numpy(),
            face_side=m.face_side.numpy(),
            face_open=m.face_open.numpy(),
            face_aperture=m.face_aperture.numpy().astype(np.float64),
            pore_coords=np.asarray(net.pore_coords),
            height=float(net.height),
            width=float(net.width),
            depth=float(m.depth),
            pc_coef=float(m.pc_coef),
            s_wet=float(m.s_wet),
            rt_over_m=float(m.rt_over_m),
            mu_g=float(m.mu_g),
            mu_l=float(m.mu_l),
            rho0=float(m.rho0),
            p0=float(m.p0),
            inlet_pressure=float(m.p0 + m.face_pressure.numpy()[m.face_open.numpy() == 1][0]),
        )


def run_variant(tag, out):
    import dempore_warp as dw
    from dempore_warp.experiments import capillary as cap

    rec = Recorder()
    base_flow, base_check = cap.CoupledFlow, cap.check_state

    class Watched(base_flow):
        def start(self, net=None):
            super().start(net)
            rec.cf = self
            rec.snap()

    def check(m, d, where):
        base_check(m, d, where)
        rec.snap()

    cap.CoupledFlow, cap.check_state = Watched, check
    try:
        cfg = dw.load_config(CONFIG, set={**SCENE, **VARIANTS[tag]})
        folder = Path(out) / "runs" / tag
        res = dw.run(cfg, out=folder, quiet=True)
    finally:
        cap.CoupledFlow, cap.check_state = base_flow, base_check
    rec.save(folder / "diag.npz")
    s = res.summary
    print(
        f"{tag}: time_to_gas_replaced_s {s['time_to_gas_replaced_s']}, absorbed {s['absorbed_final_mm']:.4f} mm, "
        f"steps {s['steps']}, wall {s['wall_time_s']:.0f} s",
        flush=True,
    )


# ----------------------------------------------------------------------------- analyse


def clusters(gas, ti, tj, n):
    """Labels of the gas-holding VPs' clusters through channels with gas on both sides (-1: wet VP)."""
    parent = np.arange(n)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in zip(ti[gas[ti] & gas[tj]], tj[gas[ti] & gas[tj]]):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    lab = np.array([find(a) for a in range(n)])
    lab[~gas] = -1
    return lab


def first_crossing(t, y, level):
    from dempore_warp.experiments.capillary import first_crossing as fc

    return fc(t, y, level)


def first_below(t, y, level):
    return first_crossing(t, -np.asarray(y), -level)


def analyse_variant(folder):
    z = np.load(folder / "diag.npz")
    summary = json.loads((folder / "summary.json").read_text())
    t, s, p, mg, V = z["time"], z["s"], z["p"], z["mg"], z["V"]
    rt, s_wet, ti, tj = float(z["rt_over_m"]), float(z["s_wet"]), z["throat_i"], z["throat_j"]
    n = s.shape[1]
    open_face = z["face_open"] == 1
    inlet_side = int(z["face_side"][open_face][0])
    inlet_vp = np.zeros(n, bool)
    inlet_vp[z["face_pore"][open_face]] = True
    inlet_pc = np.full(n, np.inf)
    np.minimum.at(inlet_pc, z["face_pore"][open_face], z["pc_coef"] / z["face_aperture"][open_face])
    y = z["pore_coords"][:, 1]
    vg = (1.0 - s) * V  # m^3 per VP
    Vg = vg.sum(1)
    Mg = mg.sum(1)
    pg = Mg * rt / Vg  # Pa, the ideal gas's mean pressure
    Vg0, Mg0, p0 = Vg[0], Mg[0], pg[0]
    slot = 4 + 4 * inlet_side
    gas_out = z["bm"][:, slot + 3]  # kg through the inlet faces
    gas_out_all = z["bm"][:, 3]
    comp = Mg0 * rt * (1.0 / p0 - 1.0 / pg)
    esc = (Mg0 - Mg) * rt / pg
    replaced = Vg0 - Vg
    absorbed = (z["ml"].sum(1) - z["ml"][0].sum()) / float(z["rho0"])  # m^3 (the summary's i x area)
    pore_volume = V[0].sum()
    connected, trapped, n_trapped, krg_gas = [], [], [], []
    for k in range(len(t)):
        gas = s[k] < s_wet
        lab = clusters(gas, ti, tj, n)
        conn_labels = np.unique(lab[inlet_vp & gas])
        conn = np.isin(lab, conn_labels) & gas
        connected.append(vg[k][conn].sum())
        trapped.append(vg[k][gas & ~conn].sum())
        n_trapped.append(len(np.setdiff1d(np.unique(lab[gas]), conn_labels)))
        w = vg[k][gas]
        krg_gas.append(float(np.sum((1.0 - s[k][gas]) * w) / w.sum()) if w.sum() > 0 else 0.0)
    connected, trapped = np.array(connected), np.array(trapped)
    sat_fraction = np.mean(s >= s_wet, axis=1)
    mean_s = (s * V).sum(1) / V.sum(1)
    # the gas pressure at the inlet faces against its escape threshold p_in + P_c (face)
    gas_in = s[-1] < s_wet
    esc_thr = float(z["inlet_pressure"]) + inlet_pc
    at_inlet = inlet_vp & gas_in
    height = float(z["height"])
    bands = np.linspace(0.0, height, 6)
    dist = y if inlet_side == 0 else height - y
    band_vg = [float(vg[-1][(dist >= a) & (dist < b)].sum() / Vg0) for a, b in zip(bands[:-1], bands[1:])]
    metrics = {
        "time_to_gas_replaced_s": summary["time_to_gas_replaced_s"],
        "t_gas_replaced_0.5_s": first_crossing(t, replaced / Vg0, 0.5),
        "t_gas_replaced_0.25_s": first_crossing(t, replaced / Vg0, 0.25),
        "t_mean_saturation_0.99_s": first_crossing(t, mean_s, 0.99),
        "t_saturated_fraction_0.9_s": first_crossing(t, sat_fraction, 0.9),
        "t_absorbed_1pct_pore_volume_s": first_crossing(t, absorbed / pore_volume, 0.01),
        "t_absorbed_2pct_pore_volume_s": first_crossing(t, absorbed / pore_volume, 0.02),
        "t_connected_gas_below_5pct_s": first_below(t, connected / Vg0, 0.05),
    }
    sweep = {f"{f:.2f}": first_crossing(t, replaced / Vg0, f) for f in FRACTIONS}
    face_pc = z["pc_coef"] / z["face_aperture"][open_face]
    return {
        "summary": {
            k: summary[k]
            for k in (
                "time_to_gas_replaced_s",
                "time_to_full_saturation_s",
                "absorbed_final_mm",
                "gas_replaced_final",
                "saturated_fraction_final",
                "mean_saturation_final",
                "steps",
                "wall_time_s",
                "mass_balance_rel_error",
            )
        },
        "metrics": metrics,
        "replaced_fraction_times_s": sweep,
        "plateau": {
            "inlet_face_pc_median_Pa": float(np.median(face_pc)),
            "inlet_face_pc_quartiles_Pa": [float(q) for q in np.percentile(face_pc, [25, 75])],
            "compression_limit": float(1.0 - p0 / (float(z["inlet_pressure"]) + np.median(face_pc))),
            "compression_max": float(comp.max() / Vg0),
            "t_compression_max_s": float(t[np.argmax(comp)]),
            "gas_pressure_max_Pa": float(pg.max()),
        },
        "initial": {
            "gas_volume_m3": Vg0,
            "gas_mass_kg": Mg0,
            "pore_volume_m3": pore_volume,
            "mobility_gas_over_liquid": float((1 - s[0].mean()) / z["mu_g"] / (s[0].mean() / z["mu_l"])),
        },
        "curve": {
            "time_s": t,
            "gas_volume_rel": Vg / Vg0,
            "gas_mass_rel": Mg / Mg0,
            "gas_pressure_Pa": pg,
            "gas_out_inlet_rel": gas_out / Mg0,
            "gas_out_all_rel": gas_out_all / Mg0,
            "replaced_rel": replaced / Vg0,
            "compression_rel": comp / Vg0,
            "escape_rel": esc / Vg0,
            "connected_gas_rel": connected / Vg0,
            "trapped_gas_rel": trapped / Vg0,
            "trapped_clusters": np.array(n_trapped),
            "krg_mean": np.array(krg_gas),
            "saturated_fraction": sat_fraction,
            "mean_saturation": mean_s,
            "absorbed_rel_pore_volume": absorbed / pore_volume,
            "max_gas_pressure_Pa": np.array(
                [p[k][s[k] < s_wet].max() if (s[k] < s_wet).any() else np.nan for k in range(len(t))]
            ),
        },
        "final": {
            "gas_by_distance_fifths_rel": band_vg,
            "inlet_gas_vps": int(at_inlet.sum()),
            "inlet_gas_pressure_mean_Pa": float(p[-1][at_inlet].mean()) if at_inlet.any() else None,
            "inlet_escape_threshold_mean_Pa": float(esc_thr[at_inlet].mean()) if at_inlet.any() else None,
            "gas_vp_pressure_quartiles_Pa": [float(q) for q in np.percentile(p[-1][gas_in], [25, 50, 75])]
            if gas_in.any()
            else None,
        },
    }


def at(curve, key, times):
    t = curve["time_s"]
    return [float(np.interp(x, t, curve[key])) for x in times]


def fmt(v, spec="{:.2f}"):
    return "n/a" if v is None else spec.format(v)


def analyse(out):
    out = Path(out)
    res = {tag: analyse_variant(out / "runs" / tag) for tag in VARIANTS if (out / "runs" / tag / "diag.npz").exists()}
    lines = [
        "# Gas content (T13): the measured tables",
        "",
        "Written by `studies/gas_content/gas_content.py analyse` from the runs in `runs/`.",
        "",
    ]
    lines += [
        "## Metrics (s)",
        "",
        "| variant | half the gas replaced (scene) | 25 % replaced | mean s 0.99 | 90 % VPs saturated | "
        "absorbed 1 % of V_pore | absorbed 2 % of V_pore | inlet-connected gas < 5 % | absorbed 60 s (mm) | "
        "replaced at 60 s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for tag, r in res.items():
        mt, sm = r["metrics"], r["summary"]
        lines.append(
            f"| {LABELS[tag]} | {fmt(mt['time_to_gas_replaced_s'])} | {fmt(mt['t_gas_replaced_0.25_s'])} | "
            f"{fmt(mt['t_mean_saturation_0.99_s'])} | {fmt(mt['t_saturated_fraction_0.9_s'])} | "
            f"{fmt(mt['t_absorbed_1pct_pore_volume_s'])} | {fmt(mt['t_absorbed_2pct_pore_volume_s'])} | "
            f"{fmt(mt['t_connected_gas_below_5pct_s'])} | {sm['absorbed_final_mm']:.4f} | "
            f"{sm['gas_replaced_final']:.3f} |"
        )
    lines += [
        "",
        "## Time (s) to replace a fraction of the initial gas volume",
        "",
        "| variant | " + " | ".join(f"{f:g}" for f in FRACTIONS) + " |",
        "|---|" + "---|" * len(FRACTIONS),
    ]
    for tag, r in res.items():
        lines.append(
            f"| {LABELS[tag]} | "
            + " | ".join(fmt(r["replaced_fraction_times_s"][f"{f:.2f}"]) for f in FRACTIONS)
            + " |"
        )
    lines += [
        "",
        "## The compression plateau",
        "",
        "Closed form for gas that stays: p_g -> p_in + P_c (the inlet faces' entry pressure), replaced "
        "fraction 1 - p_0 / (p_in + P_c) (tests/flow/test_flow_trapped_gas.py).",
        "",
        "| variant | inlet faces' P_c median (quartiles) (MPa) | closed-form limit | compression part, max "
        "(at t) | mean gas pressure, max (MPa) |",
        "|---|---|---|---|---|",
    ]
    for tag, r in res.items():
        pl = r["plateau"]
        lines.append(
            f"| {LABELS[tag]} | {pl['inlet_face_pc_median_Pa'] / 1e6:.4f} ({pl['inlet_face_pc_quartiles_Pa'][0] / 1e6:.4f}"
            f"-{pl['inlet_face_pc_quartiles_Pa'][1] / 1e6:.4f}) | {pl['compression_limit']:.3f} | "
            f"{pl['compression_max']:.3f} ({pl['t_compression_max_s']:.2f} s) | {pl['gas_pressure_max_Pa'] / 1e6:.4f} |"
        )
    times = [1.0, 3.0, 10.0, 30.0, 60.0]
    lines += [
        "",
        "## The gas over time",
        "",
        "Fractions of the initial gas volume V_g0 (replaced = compression + escape) or mass m_g0 "
        "(out through the inlet); p_g the mean gas pressure (MPa); k_rg the gas-volume mean of 1 - s "
        "over the gas-holding VPs; trapped: gas in clusters with no inlet face.",
        "",
        "| variant | t (s) | replaced | compression | escape | gas mass out (inlet) | p_g (MPa) | "
        "max p_gas (MPa) | k_rg | connected gas | trapped gas | trapped clusters | saturated VPs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for tag, r in res.items():
        c = r["curve"]
        cols = [
            at(c, k, times)
            for k in (
                "replaced_rel",
                "compression_rel",
                "escape_rel",
                "gas_out_inlet_rel",
                "gas_pressure_Pa",
                "max_gas_pressure_Pa",
                "krg_mean",
                "connected_gas_rel",
                "trapped_gas_rel",
                "trapped_clusters",
                "saturated_fraction",
            )
        ]
        for i, x in enumerate(times):
            v = [col[i] for col in cols]
            lines.append(
                f"| {LABELS[tag]} | {x:g} | {v[0]:.3f} | {v[1]:.3f} | {v[2]:.3f} | {v[3]:.3f} | "
                f"{v[4] / 1e6:.4f} | {v[5] / 1e6:.4f} | {v[6]:.3f} | {v[7]:.3f} | {v[8]:.3f} | "
                f"{v[9]:.0f} | {v[10]:.3f} |"
            )
    lines += [
        "",
        "## Where the gas sits at 60 s",
        "",
        "| variant | gas by distance from the inlet, fifths of the height (fraction of V_g0) | gas VPs at the "
        "inlet | their mean p (MPa) | their escape threshold p_in + P_c (MPa) | gas VP pressure quartiles (MPa) |",
        "|---|---|---|---|---|---|",
    ]
    for tag, r in res.items():
        f = r["final"]
        q = f["gas_vp_pressure_quartiles_Pa"]
        lines.append(
            f"| {LABELS[tag]} | {' / '.join(f'{b:.3f}' for b in f['gas_by_distance_fifths_rel'])} | "
            f"{f['inlet_gas_vps']} | {fmt(f['inlet_gas_pressure_mean_Pa'] and f['inlet_gas_pressure_mean_Pa'] / 1e6, '{:.4f}')} | "
            f"{fmt(f['inlet_escape_threshold_mean_Pa'] and f['inlet_escape_threshold_mean_Pa'] / 1e6, '{:.4f}')} | "
            f"{' / '.join(f'{x / 1e6:.4f}' for x in q) if q else 'n/a'} |"
        )
    lines += [
        "",
        "## Initial state and run checks",
        "",
        "| variant | V_g0 (m^3) | gas / liquid mobility at the start | steps | wall (s) | mass balance |",
        "|---|---|---|---|---|---|",
    ]
    for tag, r in res.items():
        i, sm = r["initial"], r["summary"]
        lines.append(
            f"| {LABELS[tag]} | {i['gas_volume_m3']:.4g} | {i['mobility_gas_over_liquid']:.3f} | "
            f"{sm['steps']} | {sm['wall_time_s']:.0f} | {sm['mass_balance_rel_error']:.1e} |"
        )
    bad = [
        f"{tag}: {res[tag]['summary']['time_to_gas_replaced_s']} s, the report's {v} s"
        for tag, v in EXPECT.items()
        if tag in res
        and res[tag]["summary"]["time_to_gas_replaced_s"] is not None
        and abs(res[tag]["summary"]["time_to_gas_replaced_s"] - v) > 0.01
    ]
    lines += [
        "",
        "Scene check: "
        + (
            "every scene variant reproduces the report's time_to_gas_replaced_s."
            if not bad
            else "differs from the report: " + "; ".join(bad)
        ),
    ]
    (out / "gas_content.md").write_text("\n".join(lines) + "\n")
    js = {tag: {**r, "curve": {k: np.asarray(v).tolist() for k, v in r["curve"].items()}} for tag, r in res.items()}
    (out / "gas_content.json").write_text(json.dumps(js, indent=1, default=float))
    plot(res, out / "gas_content.png")
    print("\n".join(lines))


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (
        ("replaced_rel", "gas volume replaced / V_g0"),
        ("escape_rel", "escape part / V_g0"),
        ("compression_rel", "compression part / V_g0"),
        ("gas_pressure_Pa", "mean gas pressure (Pa)"),
        ("connected_gas_rel", "inlet-connected gas / V_g0"),
        ("trapped_gas_rel", "trapped gas / V_g0"),
    )
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (k, title) in zip(axes.flat, keys):
        for tag, r in res.items():
            ax.plot(r["curve"]["time_s"], r["curve"][k], "--" if "_" in tag else "-", label=LABELS[tag])
        ax.set_title(title)
        ax.set_xlabel("t (s)")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", nargs="?", choices=("run", "analyse"), default="run")
    ap.add_argument("--only", nargs="*", help="variant tags (default: all)")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args()
    if a.list:
        for tag, sets in VARIANTS.items():
            print(f"{tag:15s} {LABELS[tag]:32s} {sets}")
        return
    if a.what == "run":
        for tag in a.only or VARIANTS:
            run_variant(tag, a.out)
    else:
        analyse(a.out)


if __name__ == "__main__":
    main()
