"""The host LU of the implicit flow with COLAMD's column order computed once (ImplicitSystem.lu_solve)
against SuperLU ordering every factorization (``splu(J, permc_spec="COLAMD")``), on the Jacobians of
the first seconds of the ITZ sorptivity case (configs/sorptivity_itz.yaml, the report's longest job).

    OPENBLAS_NUM_THREADS=1 python studies/lu_order/lu_order.py [--duration 10] [--keep 200]

Prints ms per factorization and solve for both, the fill of L + U, and how many of the solutions
are bit for bit the same (the rest differ at round-off, in components ~1e-28 of the largest).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.sparse.linalg import splu

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from dempore_warp.config import load_config  # noqa: E402
from dempore_warp.driver import make_packing  # noqa: E402
from dempore_warp.experiments.sorptivity import run_sorptivity  # noqa: E402
from dempore_warp.flow import implicit  # noqa: E402


def collect(duration, keep):
    """(J, rhs) of the first ``keep`` Newton solves of the ITZ sorptivity case over ``duration`` s."""
    cfg = load_config(
        Path(__file__).resolve().parents[2] / "configs" / "sorptivity_itz.yaml",
        [f"sorptivity.duration={duration}", "sorptivity.samples=4", f"sorptivity.map_times=[{duration}]"],
    )
    saved, solve = [], implicit.ImplicitSystem.lu_solve

    def keep_solve(self, A, rhs):
        if len(saved) < keep:
            saved.append((A.copy(), np.array(rhs)))
        return solve(self, A, rhs)

    implicit.ImplicitSystem.lu_solve = keep_solve
    try:
        run_sorptivity(cfg, make_packing(cfg.specimen), log=lambda *a, **k: None)
    finally:
        implicit.ImplicitSystem.lu_solve = solve
    return saved


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds of the case (s)")
    ap.add_argument("--keep", type=int, default=200, help="Jacobians to time")
    a = ap.parse_args()
    pairs = collect(a.duration, a.keep)
    order = np.argsort(splu(pairs[0][0], permc_spec="COLAMD").perm_c)
    methods = (
        ("COLAMD at every factorization", lambda J: splu(J, permc_spec="COLAMD")),
        ("COLAMD once, then natural", lambda J: splu(J[:, order], permc_spec="NATURAL")),
    )
    tf, ts, fill, xs = np.zeros((2, len(pairs))), np.zeros((2, len(pairs))), np.zeros((2, len(pairs))), ([], [])
    for r in range(3):  # interleaved, the best of three per Jacobian (a shared machine's noise)
        for k, (J, b) in enumerate(pairs):
            for j, (_, factor) in enumerate(methods):
                t0 = time.perf_counter()
                lu = factor(J)
                t1 = time.perf_counter()
                x = lu.solve(b)
                t2 = time.perf_counter()
                tf[j, k] = t1 - t0 if r == 0 else min(tf[j, k], t1 - t0)
                ts[j, k] = t2 - t1 if r == 0 else min(ts[j, k], t2 - t1)
                fill[j, k] = lu.L.nnz + lu.U.nnz
                if r == 0:
                    xs[j].append(x)
    rows, same = (
        [(name, 1e3 * tf[j].mean(), 1e3 * ts[j].mean(), fill[j].mean(), xs[j]) for j, (name, _) in enumerate(methods)],
        0,
    )
    for x, y in zip(rows[0][4], rows[1][4]):
        z = np.empty_like(y)
        z[order] = y
        same += np.array_equal(x, z)
    n = pairs[0][0].shape[0]
    print(f"{len(pairs)} Jacobians of {n} unknowns ({pairs[0][0].nnz} entries), ITZ sorptivity, first {a.duration:g} s")
    print("| column order | ms / factorization | ms / solve | nnz(L + U) |\n|---|---|---|---|")
    for name, tf, ts, fill, _ in rows:
        print(f"| {name} | {tf:.2f} | {ts:.3f} | {fill:.0f} |")
    print(f"solutions bit for bit the same: {same} of {len(pairs)}")


if __name__ == "__main__":
    main()
