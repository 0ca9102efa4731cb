"""Batched flow throughput: many paper specimens' Darcy runs in one flow model (network_union.py).

    python bench/flow_batch.py                                   # 1, 4, 16 specimens on cpu
    python bench/flow_batch.py --device cuda:0 --worlds 1 --worlds 16 --worlds 64 --worlds 256

Each specimen is the p = 5 % mortar packing of configs/permeability_p05.yaml at ch = 1 (--seeds
distinct seeds, cycled: a packing takes seconds), all in one steady Darcy run
(``steady_permeability_batch``: the disjoint union of their networks, one time step, one
linear solve; ``flow.linear_solver: auto`` picks the LU or BiCGSTAB + AMG by the union's size
and device). Reported per batch: VPs, implicit steps, wall time (after a warm-up batch of the
same size: kernels compiled, AMG set up once per network anyway), specimens per second and
VP-steps per second, and the largest relative difference of a specimen's kappa from its seed's
own single run (both steady to permeability.steady_tol = 1e-4).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, ROOT)
from dempore_warp.config import load_config  # noqa: E402
from dempore_warp.experiments.permeability import steady_permeability_batch  # noqa: E402
from dempore_warp.sweep import make_packings  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--worlds", type=int, action="append", default=None)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--linear-solver", default="auto", choices=("auto", "direct", "iterative"))
    ap.add_argument(
        "--liquid-solve",
        default="on",
        choices=("on", "off"),
        help="iterative: Newton on the liquid rows alone (flow.liquid_solve; the Darcy runs hold no gas)",
    )
    args = ap.parse_args()
    sets = [
        f"device={args.device}",
        "network.ch=1",
        f"flow.linear_solver={args.linear_solver}",
        f"flow.liquid_solve={'true' if args.liquid_solve == 'on' else 'false'}",
    ]
    base = os.path.join(ROOT, "configs", "permeability_p05.yaml")
    cfgs = [load_config(base, sets + [f"specimen.seed={s}"]) for s in range(1, args.seeds + 1)]
    t0 = time.perf_counter()
    packs = make_packings([c.specimen for c in cfgs])
    print(
        f"{len(packs)} packings in {time.perf_counter() - t0:.1f} s; device {args.device}, "
        f"linear solver {args.linear_solver}, liquid solve {args.liquid_solve}"
    )
    quiet = dict(log=lambda *a, **k: None)
    alone = [steady_permeability_batch([c], [p], [1.0], **quiet)[0][0]["permeability_m2"] for c, p in zip(cfgs, packs)]
    print(
        f"{'specimens':>9} {'VPs':>8} {'steps':>6} {'wall s':>8} {'specimens/s':>12} {'VP-steps/s':>11} "
        f"{'vs single':>10}"
    )
    for W in args.worlds or [1, 4, 16]:
        cs = [cfgs[k % len(cfgs)] for k in range(W)]
        ps = [packs[k % len(packs)] for k in range(W)]
        steady_permeability_batch(cs, ps, [1.0] * W, **quiet)  # warm-up: kernels, graphs
        t0 = time.perf_counter()
        res, un, (net, m, d) = steady_permeability_batch(cs, ps, [1.0] * W, **quiet)
        wall = time.perf_counter() - t0
        steps = res[0]["steps"]
        k = np.array([r["permeability_m2"] for r in res])
        ref = np.array([alone[i % len(cfgs)] for i in range(W)])
        diff = float(np.max(np.abs(k - ref) / ref))
        print(
            f"{W:9d} {net.n_pores:8d} {steps:6d} {wall:8.2f} {W / wall:12.2f} {net.n_pores * steps / wall:11.3g} "
            f"{diff:10.1e}"
        )


if __name__ == "__main__":
    main()
