"""Sensitivity of the uniaxial peak to the documented DEM choices (strain rate, damping, stress
depth, bond range, contact moments), over specimens and seeds. Prints one JSON line per run and a
summary table of seed means; used to pick and document the calibration (docs/validation.md).

    python studies/uniaxial_study/uniaxial_study.py --kinds mortar,aggregate,itz --seeds 1,2,3 \
        --variant base: --variant slow:uniaxial.strain_rate=0.5 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))


def one(job):
    config, kind, seed, name, sets = job
    from dempore_warp.config import load_config
    from dempore_warp.driver import make_packing
    from dempore_warp.experiments.uniaxial import run_uniaxial

    cfg = load_config(config, [f"specimen.kind={kind}", f"specimen.seed={seed}", *sets])
    try:
        s, *_ = run_uniaxial(cfg, make_packing(cfg.specimen), log=lambda *a: None)
    except (FloatingPointError, RuntimeError) as e:
        return {"variant": name, "kind": kind, "seed": seed, "error": str(e), "sets": sets}
    return {
        "variant": name,
        "kind": kind,
        "seed": seed,
        "peak_MPa": s["peak_stress_Pa"] / 1e6,
        "E_GPa": s["youngs_modulus_Pa"] / 1e9,
        "strain_at_peak": s["strain_at_peak"],
        "broken_at_peak": s["broken_bonds_at_peak"],
        "bonds": s["bonds_initial"],
        "depth_m": s["depth_m"],
        "wall_s": s["wall_time_s"],
        "sets": sets,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/uniaxial_mortar.yaml")
    ap.add_argument("--kinds", default="mortar,aggregate,itz")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--variant", action="append", default=[], help="NAME:key=val,key=val (empty: the config)")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    variants = [
        (v.split(":", 1)[0], [s for s in v.split(":", 1)[1].split(",") if s]) for v in args.variant or ["base:"]
    ]
    jobs = [
        (args.config, k, int(s), name, sets)
        for name, sets in variants
        for k in args.kinds.split(",")
        for s in args.seeds.split(",")
    ]
    rows = []
    with ProcessPoolExecutor(args.jobs) as ex:
        for row in ex.map(one, jobs):
            print(json.dumps(row), flush=True)
            rows.append(row)
    print(f"\n{'variant':18} {'kind':10} {'peak MPa (seeds)':34} {'mean':>6} {'E GPa':>6} {'eps_pk %':>8}")
    for name, _ in variants:
        for k in args.kinds.split(","):
            sel = [r for r in rows if r["variant"] == name and r["kind"] == k and "error" not in r]
            if not sel:
                continue
            peaks = [r["peak_MPa"] for r in sel]
            mean = sum(peaks) / len(peaks)
            e = sum(r["E_GPa"] for r in sel) / len(sel)
            eps = sum(r["strain_at_peak"] for r in sel) / len(sel) * 100
            print(f"{name:18} {k:10} {' '.join(f'{p:6.1f}' for p in peaks):34} {mean:6.1f} {e:6.1f} {eps:8.3f}")


if __name__ == "__main__":
    main()
