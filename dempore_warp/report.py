"""report.md of a suite: every number next to the paper's (docs/validation.md), with the figures.

A band is "yes" when the number lands inside it, "no" otherwise; where the model misses a band,
the row says what was measured, not a forced value, and a line under the table says why
(docs/validation.md gives the measurements behind each reason).
"""

from __future__ import annotations

import math
from pathlib import Path

from . import __version__
from .output import atomic_path

# why a band is missed (docs/validation.md), printed under the table for every target that has a "no";
# the fields in braces are filled from the run's own numbers (``why``)
WHY = {
    "T1": "one seed's peak scatters by +-10 % between seeds and follows the CPU's OpenBLAS kernels (its packing), so "
    "the rows are seed means where the suite's uniaxial cases have `seeds` (configs/paper.yaml); a mean outside "
    "the band is a miss of the DEM calibration (docs/validation.md, DEM calibration).",
    "T2": "one seed's peak is chaotic (+-10 % between seeds); the band is on the mean of >= 10 seeds, which the row "
    "gives where the uniaxial cases have `seeds: 1-10` (configs/paper.yaml; docs/validation.md).",
    "T4": "the growth of kappa with ch follows from how many contacts stay closed (network.virtual_overlap) in "
    "series with the open gaps; {t4_growth}with network.hydraulic_geometry midplane the open gaps do not "
    "percolate and kappa hardly grows.",
    "T5": "{t5_growth}in the layer reading the loose p = 20 % packing keeps almost no closed contact, so every channel "
    "is open and kappa grows as ch^3, where the paper's ~1000x needs closed contacts in series; at ch = 20 its "
    "channels are far from laminar (max Reynolds number {t5_re}); permeability.laminar_cap narrows them to "
    "the laminar limit and then kappa(20) falls below the band.",
    "T6": "the calibrated ch gives the chosen kappa on the calibration seed; another packing moves kappa by "
    "+-15 % (docs/validation.md).",
    "T9": "the ITZ's channels are wider and its VPs store more water (20 % porosity), so it draws water at least as "
    "fast as the mortar: its lower suction does not outweigh its conductance in this network.",
    "T10": "P_c,max = pc_prefactor ({pc_prefactor}) x the capillary law over the narrowest channel holding a meniscus; "
    "with stress-free contacts the narrowest channels are open gaps of ~0.4 um (gamma ch (offset - "
    "virtual_overlap)), where the paper's 3.6 MPa is a meniscus at ~40 nm: a contact compressed to h_inf.",
    "T12": "a vertical load closes the contacts that carry horizontal flow, so flow along the load is faster.",
    "T14": "at 4 MPa the flow is hydraulic and follows kappa and storage; see T9.",
}


def why(target, results):
    """The reason under the table for a missed ``target``, with this run's numbers filled in."""
    facts = {"t5_growth": "", "t4_growth": "", "t5_re": "n/a"}
    prefactors = sorted({cfg.flow.pc_prefactor for cfg, _ in results if cfg.test in ("capillary", "sorptivity")})
    facts["pc_prefactor"] = " / ".join(f"{x:g}" for x in prefactors) or "as configured"
    for cfg, s in results:
        if cfg.test == "permeability" and round(cfg.specimen.porosity, 2) in (0.05, 0.2):
            p = round(cfg.specimen.porosity, 2)
            ks = {r["ch"]: r["permeability_m2"] for r in s.get("permeability_m2", [])}
            lo = ks.get(1.0)
            if lo and lo > 0:
                parts = [f"{ks[ch] / lo:.2g}x to ch = {ch:g}" for ch in (6.0, 20.0) if ks.get(ch, 0) > 0]
                if parts:
                    facts["t5_growth" if p == 0.2 else "t4_growth"] = (
                        "kappa grows " + " and ".join(parts) + f" from ch = 1 at p = {p:g}; "
                    )
            if p == 0.2:
                re20 = [r.get("max_reynolds") for r in s.get("runs", []) if r.get("ch") == 20.0]
                if re20 and re20[0] is not None:
                    facts["t5_re"] = f"{re20[0]:.3g}"
    return WHY[target].format(**facts)


SCENE_METRICS = (
    "time_to_full_saturation_s",
    "time_to_gas_replaced_s",
    "absorbed_final_mm",
    "saturated_fraction_final",
    "saturated_height_final_mm",
    "mean_saturation_final",
)


def _fmt(v, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.4g}{unit}"
    return f"{v}{unit}"


def _yes(ok):
    return "n/a" if ok is None else ("yes" if ok else "no")


def scene_rows(sc, runs):
    return [{"label": label, **{k: summary.get(k) for k in SCENE_METRICS}} for label, _, summary in runs]


def scene_check(sc, runs):
    """(metric, values in the expected order, met?) of a scene's ``expect`` (increasing along its labels)."""
    exp = sc.get("expect")
    if not exp:
        return None
    by = {label: s.get(exp["metric"]) for label, _, s in runs}
    vals = [by.get(lab) for lab in exp["increasing"]]
    if any(v is None for v in vals):
        return exp["metric"], vals, None
    return exp["metric"], vals, all(a < b for a, b in zip(vals, vals[1:]))


def _band(v, lo, hi):
    return None if v is None else lo <= v <= hi


ROW_KEYS = ("target", "quantity", "paper", "band", "measured", "met")


def _seed_mean(s):
    """(peak, how many seeds, text) of a uniaxial case: the mean of its ``seed_sweep`` when it
    has one (a suite case with ``seeds``), else its own seed's peak."""
    sw = s.get("seed_sweep")
    if sw and sw.get("peak_stress_mean_Pa") is not None:
        mean, sd = sw["peak_stress_mean_Pa"], sw.get("peak_stress_std_Pa")
        n = sum(p is not None and math.isfinite(p) for p in sw["peak_stress_Pa"])
        one = s.get("peak_stress_Pa")
        text = (
            f"{mean / 1e6:.1f} ± {(sd or 0.0) / 1e6:.1f} MPa (mean ± std of seeds {sw['seeds'][0]}–"
            f"{sw['seeds'][-1]}; seed {s.get('seed', '?')}: {_fmt(one and one / 1e6, ' MPa')})"
        )
        return mean, n, text
    p = s.get("peak_stress_Pa")
    return p, 1, _fmt(p and p / 1e6, " MPa")


def strength_rows(uni):
    """T1 per specimen and T2 over the three: on the seed means where the cases ran a seed sweep
    (the bands are on the mean of >= 10 seeds), else on each case's own seed."""
    rows, means = [], {}
    for kind, s in uni.items():
        p, n, text = _seed_mean(s)
        means[kind] = (p, n)
        what = f"peak stress, {kind}" + (f" ({n} seeds)" if n > 1 else "")
        rows.append(("T1", what, "52-62 MPa", "45-70 MPa", text, _yes(_band(p, 45e6, 70e6))))
    if {"mortar", "aggregate", "itz"} <= set(uni):
        pk = {k: means[k][0] for k in uni}
        n = min(means[k][1] for k in ("mortar", "aggregate", "itz"))
        what = (
            f"strength order (mean of {n} seeds)" if n > 1 else "strength order (one seed; the band is on a seed mean)"
        )
        ok = (
            None
            if any(pk[k] is None for k in ("mortar", "aggregate", "itz"))
            else pk["aggregate"] > pk["mortar"] > pk["itz"]
        )
        order = " > ".join(sorted((k for k in pk if pk[k] is not None), key=pk.get, reverse=True))
        rows.append(("T2", what, "aggregate > mortar > ITZ", "same order (seed mean)", order, _yes(ok)))
    return rows


def target_rows(results, scene_results):
    """The report's table: (target, quantity, paper, band, measured, met) per row, met as
    "yes" / "no" / "n/a"."""
    rows = []

    uni = {cfg.specimen.kind: s for cfg, s in results if cfg.test == "uniaxial"}
    rows += strength_rows(uni)
    for cfg, s in results:
        if cfg.test != "permeability":
            continue
        ks = {r["ch"]: r["permeability_m2"] for r in s["permeability_m2"]}
        # a run still unsteady at permeability.max_time: its kappa (from the outflow) is no result
        unsteady = {r["ch"]: r for r in s.get("runs", []) if not r.get("steady", True)}
        p = round(cfg.specimen.porosity, 2)
        ends = {0.05: ("T4", 2e-17, 3.8e-14), 0.2: ("T5", 2e-16, 2e-13)}.get(p)
        if ends:
            for ch, ref in ((1.0, ends[1]), (20.0, ends[2])):
                if ch in ks:
                    text = _fmt(ks[ch], " m²")
                    if ch in unsteady:
                        u = unsteady[ch]
                        text += (
                            f" (not steady at {_fmt(u.get('simulated_time_s'))} s: inflow "
                            f"{_fmt(u.get('inflow_kg_per_s'))}, outflow {_fmt(u.get('outflow_kg_per_s'))} kg/s)"
                        )
                    rows.append(
                        (
                            ends[0],
                            f"kappa, p = {p:g}, ch = {ch:g}",
                            f"{ref:g} m²",
                            "x3",
                            text,
                            _yes(ref / 3 <= ks[ch] <= 3 * ref and ch not in unsteady),
                        )
                    )
        chosen = float(cfg.permeability.chosen_ch or 1.0)
        if chosen in ks and p in (0.05, 0.2):
            ref, what = (4e-16, "mortar") if p == 0.05 else (4e-15, "ITZ")
            rows.append(
                (
                    "T6",
                    f"kappa chosen for {what} (calibrated ch = {chosen:g})",
                    f"{ref:g} m²",
                    "10 %",
                    _fmt(ks[chosen], " m²"),
                    _yes(abs(ks[chosen] - ref) <= 0.1 * ref),
                )
            )
    cap = {cfg.specimen.kind: s for cfg, s in results if cfg.test == "capillary"}
    # a sorptivity case on a specimen stands in for the sorptivity stage its capillary case skipped
    # (configs/paper.yaml runs them side by side): Hall's S and the stage's share of P_c,max
    sorp = {cfg.specimen.kind: s for cfg, s in results if cfg.test == "sorptivity"}

    def hall(kind):
        s = cap.get(kind, {}).get("sorptivity_mm_per_sqrt_min")
        return sorp.get(kind, {}).get("sorptivity_mm_per_sqrt_min") if s is None else s

    s7 = sorp.get("mortar", cap.get("mortar", {})).get("sorptivity_mm_per_sqrt_min")
    if s7 is not None:
        rows.append(("T7", "sorptivity, mortar (calibration)", "0.405", "5 %", _fmt(s7), _yes(_band(s7, 0.385, 0.425))))
    s_m = hall("mortar")
    if "aggregate" in cap:
        s = hall("aggregate")
        ok = None if s is None or s_m is None else (0.341 <= s <= 0.461 and s < s_m)
        rows.append(
            (
                "T8",
                "sorptivity, mortar + aggregate",
                "0.401, below mortar",
                "15 %, below mortar",
                f"{_fmt(s)} (mortar {_fmt(s_m)})",
                _yes(ok),
            )
        )
    if "itz" in cap:
        s = hall("itz")
        others = [hall(k) for k in cap if k not in ("itz", "mortar")] + [s_m]
        ok = None if s is None else (0.2208 <= s <= 0.3312 and all(o is None or s < o for o in others))
        rows.append(
            ("T9", "sorptivity, mortar + aggregate + ITZ", "0.276, the lowest", "20 %, the lowest", _fmt(s), _yes(ok))
        )
    for kind, s in cap.items():
        p = s.get("pc_max_Pa")
        if s.get("sorptivity_test") is None and kind in sorp and p is not None:
            p = max(p, sorp[kind].get("pc_max_Pa") or 0.0)
        rows.append(
            (
                "T10",
                f"maximum capillary pressure, {kind}",
                "3.6 MPa",
                "15 %",
                _fmt(p and p / 1e6, " MPa"),
                _yes(_band(p, 3.06e6, 4.14e6)),
            )
        )
    for sc, runs in scene_results:
        chk = scene_check(sc, runs)
        if chk:
            metric, vals, ok = chk
            rows.append(
                (
                    sc.get("target", ""),
                    f"{sc['name']}: {metric} along " + " < ".join(sc["expect"]["increasing"]),
                    sc.get("paper", ""),
                    "same order",
                    ", ".join(_fmt(v) for v in vals),
                    _yes(ok),
                )
            )
    return rows


def write_report(path, results, scene_results, wall, rows=None):
    """report.md: the table of ``target_rows`` (``rows``, if the caller has them), the cases, the
    figures and the scenes."""
    rows = target_rows(results, scene_results) if rows is None else rows
    lines = [
        f"# dempore_warp report ({len(results)} cases, {len(scene_results)} scenes, {wall:.0f} s, "
        f"version {__version__})",
        "",
        "Every number next to the paper's. 'no' rows are findings: docs/validation.md explains them.",
        "",
        "| target | quantity | paper | band | measured | met? |",
        "|---|---|---|---|---|---|",
    ]
    lines += [f"| {' | '.join(r)} |" for r in rows]
    missed = sorted({r[0] for r in rows if r[5] == "no"}, key=lambda t: int(t[1:]) if t[1:].isdigit() else 99)
    if missed:
        lines += ["", "Why the 'no' rows miss their band:", ""]
        lines += [f"- **{t}**: {why(t, results)}" for t in missed if t in WHY]
    lines += [
        "",
        "## Cases",
        "",
        "| case | test | wall time (s) | status | specimen (fingerprint, source) |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {cfg.name} | {cfg.test} | {_fmt(s.get('wall_time_s'))} | {s.get('status', 'completed')} | "
        f"{s.get('specimen_fingerprint', '')}, {s.get('specimen_source', '')} |"
        for cfg, s in results
    ]
    blas = sorted({s.get("specimen_blas") for _, s in results if s.get("specimen_blas")})
    if blas:  # a generated packing follows these (docs/reproducibility.md)
        lines += ["", "Generated packings relaxed with: " + " / ".join(blas) + "."]
    base = Path(path).parent
    lines += ["", "## Figures", ""]
    for cfg, s in results:
        folder = Path(cfg.output.dir)
        for png in sorted(folder.glob("*.png")):
            lines.append(f"![{cfg.name}: {png.stem}]({png.relative_to(base)})")
    for sc, runs in scene_results:
        lines += [
            "",
            f"## Scene {sc['name']} ({sc.get('target', '')})",
            "",
            sc.get("description", ""),
            "",
            "| variant | " + " | ".join(SCENE_METRICS) + " |",
            "|---" * (len(SCENE_METRICS) + 1) + "|",
        ]
        lines += [
            f"| {r['label']} | " + " | ".join(_fmt(r[k]) for k in SCENE_METRICS) + " |" for r in scene_rows(sc, runs)
        ]
        lines += ["", f"![{sc['name']}]({sc['name']}/comparison.png)"]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return Path(path)
