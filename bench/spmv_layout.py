"""y = A x on a GPU in two layouts: CSR with a thread per row (the flow's matrices: amg.py,
bicgstab.py) against slot-major ELL (entry k of row i at k * n + i, the DEM contact table's
layout), on a 2D 7-point matrix of float64 (a side x side grid with one diagonal, like a
Delaunay network's ~6 neighbours): time per product and the bandwidth of its least traffic.

    python bench/spmv_layout.py --side 1000 --side 316      # 1e6 and 1e5 rows, cuda:0
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from dempore_warp import wp_runtime  # noqa: E402

wp = wp_runtime.init_warp()


@wp.kernel
def csr_mv(
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.float64),
    x: wp.array(dtype=wp.float64),
    y: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    acc = wp.float64(0.0)
    for k in range(offsets[i], offsets[i + 1]):
        acc += values[k] * x[columns[k]]
    y[i] = acc


@wp.kernel
def ell_mv(
    width: int,
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.float64),
    x: wp.array(dtype=wp.float64),
    y: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    n = x.shape[0]
    acc = wp.float64(0.0)
    for k in range(width):
        c = columns[k * n + i]
        if c < 0:
            break
        acc += values[k * n + i] * x[c]
    y[i] = acc


def grid_matrix(side, seed=0):
    """CSR of a side x side grid with its horizontal, vertical and one diagonal neighbours."""
    n = side * side
    ids = np.arange(n).reshape(side, side)
    rows, cols = [ids.ravel()], [ids.ravel()]
    for di, dj in ((0, 1), (1, 0), (1, 1)):
        a, b = ids[: side - di, : side - dj].ravel(), ids[di:, dj:].ravel()
        rows += [a, b]
        cols += [b, a]
    r, c = np.concatenate(rows), np.concatenate(cols)
    A = sp.csr_matrix((np.random.default_rng(seed).uniform(1.0, 2.0, len(r)), (r, c)), shape=(n, n))
    A.sort_indices()
    return A


def ms_per_launch(launch, device, reps=100):
    launch()
    wp.synchronize_device(device)
    e0, e1 = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    wp.record_event(e0)
    for _ in range(reps):
        launch()
    wp.record_event(e1)
    wp.synchronize_device(device)
    return wp.get_event_elapsed_time(e0, e1) / reps


def bench(side, device):
    A = grid_matrix(side)
    n = A.shape[0]
    lengths = np.diff(A.indptr)
    width = int(lengths.max())
    row = np.repeat(np.arange(n), lengths)
    k = np.arange(A.nnz) - A.indptr[row]
    ell_c, ell_v = np.full((width, n), -1, np.int32), np.zeros((width, n))
    ell_c[k, row], ell_v[k, row] = A.indices, A.data
    x = wp.array(np.random.default_rng(1).uniform(size=n), dtype=wp.float64, device=device)
    y_csr, y_ell = wp.zeros(n, dtype=wp.float64, device=device), wp.zeros(n, dtype=wp.float64, device=device)
    csr = [wp.array(a, device=device) for a in (A.indptr.astype(np.int32), A.indices.astype(np.int32))]
    csr.append(wp.array(A.data, dtype=wp.float64, device=device))
    ell = [wp.array(ell_c.ravel(), device=device), wp.array(ell_v.ravel(), dtype=wp.float64, device=device)]
    t_csr = ms_per_launch(lambda: wp.launch(csr_mv, n, inputs=[*csr, x, y_csr], device=device), device)
    t_ell = ms_per_launch(lambda: wp.launch(ell_mv, n, inputs=[width, *ell, x, y_ell], device=device), device)
    diff = float(np.abs(y_csr.numpy() - y_ell.numpy()).max())
    traffic = A.nnz * 12 + n * 8 * 2 + n * 4  # entries (value + column), x and y once, row starts
    print(
        f"{n:>9} rows {A.nnz:>9} entries: CSR {t_csr:.4f} ms ({traffic / t_csr / 1e6:.0f} GB/s), "
        f"slot-major ELL {t_ell:.4f} ms ({traffic / t_ell / 1e6:.0f} GB/s), |y_CSR - y_ELL| {diff:.1e}",
        flush=True,
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side", type=int, action="append", help="grid side (repeatable); default 1000")
    ap.add_argument("--device", default="cuda:0")
    args = ap.parse_args()
    for side in args.side or [1000]:
        bench(side, args.device)


if __name__ == "__main__":
    main()
