"""Packing generation time: ``generate_specimen`` (mortar, the paper's 5 % porosity and diameter
range) at growing sphere counts, the box grown with the count so the sphere size stays the same.

    python bench/specimen.py                  # 400 and 1e4 spheres
    python bench/specimen.py --n 400 10000 100000 --json
    python bench/specimen.py --n 10000 100000 1000000 --generator scalable
    python bench/specimen.py --kind concrete --size 0.1   # graded concrete, 100 x 100 mm

Per count: the wall time, the relaxations and L-BFGS-B iterations it took, the porosity reached
and the time per sphere and per sphere-iteration (the relaxation scales if these stay flat).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from dempore_warp.specimen import generate_specimen  # noqa: E402


def run(n, seed=1, porosity=0.05, generator="auto"):
    side = 0.01 * math.sqrt(n / 400.0)  # the paper's 400 spheres in 1 cm x 1 cm
    t0 = time.perf_counter()
    p = generate_specimen(
        "mortar",
        seed=seed,
        width=side,
        height=side,
        n_spheres=n,
        porosity=porosity,
        generator=generator,
        log=lambda *a: print(*a, flush=True),
    )
    wall = time.perf_counter() - t0
    it = p.info["relax_iterations"]
    return {
        "n_spheres": p.n,
        "box_m": side,
        "wall_s": wall,
        "relaxations": p.info["relaxations"],
        "relax_iterations": it,
        "porosity": p.info["porosity_estimate"],
        "s_per_sphere": wall / p.n,
        "s_per_sphere_iteration": wall / (p.n * max(it, 1)),
        "generator": p.info.get("generator", "exact"),
    }


def run_concrete(size, seed=1):
    """The graded concrete specimen (kind concrete, default grading) in a size x size box."""
    t0 = time.perf_counter()
    p = generate_specimen("concrete", seed=seed, width=size, height=size, log=lambda *a: print(*a, flush=True))
    i = p.info
    return {
        "box_m": size,
        "wall_s": time.perf_counter() - t0,
        "n_spheres": p.n,
        "n_mortar": i["n_mortar"],
        "n_itz": i["n_itz"],
        "n_aggregate_discs": i["n_aggregate"],
        "aggregates": i["aggregates"],
        "aggregate_fraction": i["aggregate_fraction"],
        "grading_ks": i["grading_ks"],
        "porosity": i["porosity_estimate"],
        "itz_porosity": i["itz_porosity_estimate"],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[400, 10000])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--generator", default="auto", choices=("auto", "exact", "scalable"))
    ap.add_argument("--kind", default="mortar", choices=("mortar", "concrete"))
    ap.add_argument("--size", type=float, default=0.1, help="concrete: box side (m)")
    args = ap.parse_args()
    if args.kind == "concrete":
        print(json.dumps(run_concrete(args.size), indent=1))
        return
    rows = [run(n, generator=args.generator) for n in args.n]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(
        f"{'generator':>9} {'spheres':>8} {'wall s':>8} {'relax':>6} {'iters':>7} {'porosity':>9} {'s/sphere':>10} {'s/sph-iter':>11}"
    )
    for r in rows:
        print(
            f"{r['generator']:>9} {r['n_spheres']:>8} {r['wall_s']:>8.1f} {r['relaxations']:>6} {r['relax_iterations']:>7} "
            f"{r['porosity']:>9.4f} {r['s_per_sphere']:>10.2e} {r['s_per_sphere_iteration']:>11.2e}"
        )


if __name__ == "__main__":
    main()
