"""DEM throughput: particle-steps/s of the bonded law on a compressed hexagonal packing.

    python bench/dem.py                      # 400, 10k, 100k spheres on cpu (and cuda:0 if present)
    python bench/dem.py --device cuda:0 --n 1000000 --precision float32 --json
    python bench/dem.py --device cuda:0 --bandwidth   # also the force kernel's memory bandwidth
    python bench/dem.py --device cuda:0 --kernels     # also the GPU time of each kernel per step

Bandwidth (--bandwidth, CUDA): the contact-force kernel alone, timed with CUDA events over
repeated launches, against the least memory traffic it must move: every per-sphere array it
reads once (radius, E, T_c, C_c, x, v, omega, and in float32 the position's low part x_lo),
force and torque read and written, per occupied table slot the partner and state (int32) plus
rest overlap, shear force and moment read and shear, normal force and moment written, and per
row not full the partner -1 that ends it. Achieved = that traffic / kernel time (a lower bound
of the real traffic, which re-reads partners' data), next to a device-to-device copy of 1 GiB
(the bandwidth the card reaches in practice) and the card's datasheet peak.

The packing is a bonded hexagonal lattice with radii uniform in +-20 % (coordination ~6,
like the dense paper specimens), squeezed between the plates at 1/s. Timed: whole chunks of
captured steps including neighbour rebuilds and error checks, after a warm-up chunk.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from dempore_warp import wp_runtime  # noqa: E402
from dempore_warp.config import DemConfig  # noqa: E402
from dempore_warp.dem.build import DemParams, build_dem  # noqa: E402
from dempore_warp.dem.forces import launch_contact_forces  # noqa: E402
from dempore_warp.dem.step import DemRunner  # noqa: E402

PEAK_GB_S = {"H100 80GB HBM3": 3350.0, "H100 PCIe": 2000.0, "H100 NVL": 3900.0, "H200": 4800.0}


def peak_memory_mb(device):
    """The CUDA mempool's high-water mark, or the process's peak RSS on the CPU (MiB)."""
    import warp as wp

    if str(device).startswith("cuda"):
        return wp.get_mempool_used_mem_high(device) / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def datasheet_peak(name):
    return next((v for k, v in PEAK_GB_S.items() if k in name), None)


def copy_bandwidth(device, mib=1024, reps=10):
    """GB/s of a device-to-device copy (read + write counted)."""
    import warp as wp

    a = wp.zeros(mib * 2**20 // 4, dtype=wp.float32, device=device)
    b = wp.zeros_like(a)
    wp.copy(b, a)
    e0, e1 = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    wp.record_event(e0)
    for _ in range(reps):
        wp.copy(b, a)
    wp.record_event(e1)
    wp.synchronize_device(device)
    ms = wp.get_event_elapsed_time(e0, e1) / reps
    return 2.0 * a.size * 4 / (ms * 1e-3) / 1e9


def force_kernel_bandwidth(m, d, reps=50):
    """(GB/s, ms per launch) of the contact-force kernel, traffic as the module docstring says."""
    import warp as wp

    S = m.precision.np_dtype().itemsize
    partners = d.contact_j.numpy().reshape(m.max_contacts, m.n) >= 0  # slot k * n + i
    occupied, ended = int(partners.sum()), int((~partners.all(axis=0)).sum())
    traffic = m.n * (9 + 2 * m.compensated + 2 * 3) * S + occupied * (2 * 4 + 6 * S) + ended * 4
    saved = [a.numpy() for a in (d.contact_fs, d.contact_moment, d.contact_state, d.force, d.torque)]
    launch_contact_forces(m, d)
    e0, e1 = wp.Event(m.device, enable_timing=True), wp.Event(m.device, enable_timing=True)
    wp.record_event(e0)
    for _ in range(reps):
        launch_contact_forces(m, d)
    wp.record_event(e1)
    wp.synchronize_device(m.device)
    ms = wp.get_event_elapsed_time(e0, e1) / reps
    for a, v in zip((d.contact_fs, d.contact_moment, d.contact_state, d.force, d.torque), saved):
        a.assign(v)  # the repeated launches only measured time: the state goes back
    return traffic / (ms * 1e-3) / 1e9, ms


def hex_packing(n, r_mean=2.5e-4, seed=0):
    rng = np.random.default_rng(seed)
    a = 2.0 * r_mean * 0.97
    cols = int(np.ceil(np.sqrt(n * 2 / np.sqrt(3))))
    rows = int(np.ceil(n / cols))
    jj, ii = np.divmod(np.arange(rows * cols), cols)
    x = (ii + 0.5 * (jj % 2)) * a + r_mean
    y = jj * a * np.sqrt(3) / 2 + r_mean
    x, y = x[:n], y[:n]
    r = r_mean * rng.uniform(0.9, 1.1, n)
    return x, y, r, float(x.max() + r_mean), float(y.max() + r_mean)


def kernel_times(m, d, steps=50):
    """GPU ms per step of each kernel over ``steps`` uncaptured steps (Warp's activity timing),
    largest first: where a step's time goes."""
    import collections

    import warp as wp

    run = DemRunner(m, d, chunk=steps, capture=False)
    run.advance(1)
    wp.synchronize_device(m.device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    run.advance(1)
    results = wp.timing_end()
    by = collections.defaultdict(float)
    for x in results:
        by[x.name.split("_cuda_kernel")[0]] += x.elapsed / steps
    return sorted(by.items(), key=lambda kv: -kv[1])


def bench(device, n, precision, steps_target=None, chunk=50, bandwidth=False, kernels=False):
    wp = wp_runtime.init_warp()
    x, y, r, w, h = hex_packing(n)
    t0 = time.perf_counter()
    m, d = build_dem(
        x,
        y,
        r,
        np.full(n, -1),
        w,
        h,
        dataclasses.replace(DemParams.from_config(DemConfig()), bond_range=1.05, max_contacts_per_sphere=12),
        device=device,
        precision=precision,
    )
    setup = time.perf_counter() - t0
    d.plate_v.assign(np.array([0.0, -1.0 * h], dtype=m.precision.np_dtype))
    run = DemRunner(m, d, chunk=chunk, capture=True)
    run.advance(1)  # compile, capture, warm up
    wp.synchronize_device(device)
    if steps_target is None:
        steps_target = int(max(200, min(20000, 4e7 / n)))
    n_chunks = max(1, steps_target // chunk)
    t0 = time.perf_counter()
    run.advance(n_chunks)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    steps = n_chunks * chunk
    peak_mb = peak_memory_mb(device)
    extra = {}
    if bandwidth and str(device).startswith("cuda"):
        gbs, ms = force_kernel_bandwidth(m, d)
        name = wp.get_device(device).name
        extra = {
            "gpu": name,
            "force_kernel_ms": round(ms, 4),
            "force_kernel_GB_s": round(gbs, 1),
            "copy_GB_s": round(copy_bandwidth(device), 1),
            "datasheet_peak_GB_s": datasheet_peak(name),
        }
    if kernels and str(device).startswith("cuda"):
        extra["kernel_ms_per_step"] = {k: round(v, 5) for k, v in kernel_times(m, d)}
    return {
        **extra,
        "device": str(device),
        "n": n,
        "precision": precision,
        "bonds": d.counters["bonds_initial"],
        "steps": steps,
        "wall_s": round(wall, 4),
        "setup_s": round(setup, 2),
        "particle_steps_per_s": n * steps / wall,
        "peak_memory_mb": round(peak_mb, 1),
        "rebuilds": d.counters.get("rebuilds", 0),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", action="append", help="cpu, cuda:0 (repeatable); default cpu + cuda:0 if present")
    ap.add_argument("--n", type=int, action="append", help="sphere counts (repeatable); default 400 10000 100000")
    ap.add_argument("--precision", action="append", choices=["float32", "float64"], help="default float64")
    ap.add_argument("--steps", type=int, default=None, help="timed steps (default: scaled to n)")
    ap.add_argument("--bandwidth", action="store_true", help="CUDA: also the force kernel's memory bandwidth")
    ap.add_argument("--kernels", action="store_true", help="CUDA: also the GPU time of each kernel per step")
    ap.add_argument("--json", action="store_true", help="one JSON object a line")
    args = ap.parse_args()
    wp = wp_runtime.init_warp()
    devices = args.device or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    sizes = args.n or [400, 10_000, 100_000]
    precs = args.precision or ["float64"]
    if not args.json:
        print(
            f"{'device':8} {'n':>8} {'precision':9} {'steps':>7} {'wall s':>8} {'particle-steps/s':>17} {'peak MB':>8}"
        )
    for dev in devices:
        for prec in precs:
            for n in sizes:
                res = bench(dev, n, prec, args.steps, bandwidth=args.bandwidth, kernels=args.kernels)
                if args.json:
                    print(json.dumps(res), flush=True)
                else:
                    print(
                        f"{res['device']:8} {n:>8} {prec:9} {res['steps']:>7} {res['wall_s']:>8.3f} "
                        f"{res['particle_steps_per_s']:>17.3e} {res['peak_memory_mb']:>8.1f}"
                        + (
                            f"  force kernel {res['force_kernel_GB_s']:.0f} GB/s (copy {res['copy_GB_s']:.0f}, "
                            f"peak {res['datasheet_peak_GB_s']})"
                            if "force_kernel_GB_s" in res
                            else ""
                        ),
                        flush=True,
                    )
                    for name, ms in res.get("kernel_ms_per_step", {}).items():
                        print(f"    {ms:9.4f} ms/step  {name}")


if __name__ == "__main__":
    main()
