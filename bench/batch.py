"""Batched throughput: many 400-sphere paper specimens in one DEM model (one launch advances all).

    python bench/batch.py                                  # 1, 4, 16 specimens on cpu (+ cuda:0 if present)
    python bench/batch.py --device cuda:0 --worlds 1 --worlds 64 --worlds 1024 --worlds 4096 --json

Each specimen is the paper's mortar packing (configs/uniaxial_mortar.yaml; --seeds distinct
seeds, cycled, since generating a packing takes seconds), compressed between its own plates at
the config's strain rate. Timed: whole chunks of captured steps (record_every steps, as the
uniaxial test runs them) after a warm-up chunk. Reported: specimens x steps / s and
particle-steps / s (all spheres of the batch).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, ROOT)
from dempore_warp import wp_runtime  # noqa: E402
from dempore_warp.config import load_config  # noqa: E402
from dempore_warp.dem.build import DemParams, SpecimenInput, build_dem_batch  # noqa: E402
from dempore_warp.dem.compensated import plate_positions  # noqa: E402
from dempore_warp.dem.step import DemRunner  # noqa: E402
from dempore_warp.sweep import make_packings  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from dem import peak_memory_mb  # noqa: E402


def bench(device, worlds, packings, cfg, precision, steps):
    wp = wp_runtime.init_warp()
    specs = [
        SpecimenInput(p.x, p.y, p.r, p.clump, p.width, p.height, p.phase)
        for p in (packings[k % len(packings)] for k in range(worlds))
    ]
    t0 = time.perf_counter()
    m, d = build_dem_batch(specs, [DemParams.from_config(cfg.dem)] * worlds, device=device, precision=precision)
    setup = time.perf_counter() - t0
    h = plate_positions(d).reshape(-1, 2)
    speed = cfg.uniaxial.strain_rate * (h[:, 1] - h[:, 0])
    d.plate_v.assign(np.stack([np.zeros(worlds), -speed], 1).reshape(-1).astype(m.precision.np_dtype))
    chunk = int(cfg.uniaxial.record_every)
    run = DemRunner(m, d, chunk=chunk, capture=True)
    run.advance(1)
    wp.synchronize_device(device)
    n_chunks = max(1, steps // chunk)
    t0 = time.perf_counter()
    run.advance(n_chunks)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    done = n_chunks * chunk
    peak_mb = peak_memory_mb(device)
    return {
        "device": str(device),
        "worlds": worlds,
        "spheres": m.n,
        "precision": precision,
        "steps": done,
        "wall_s": round(wall, 4),
        "setup_s": round(setup, 2),
        "specimen_steps_per_s": worlds * done / wall,
        "particle_steps_per_s": m.n * done / wall,
        "peak_memory_mb": round(peak_mb, 1),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", action="append", help="cpu, cuda:0 (repeatable); default cpu + cuda:0 if present")
    ap.add_argument("--worlds", type=int, action="append", help="specimens per batch (repeatable); default 1 4 16")
    ap.add_argument("--precision", default="float64", choices=["float32", "float64"])
    ap.add_argument("--steps", type=int, default=2000, help="timed steps")
    ap.add_argument("--seeds", type=int, default=4, help="distinct packings, cycled over the specimens")
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "uniaxial_mortar.yaml"))
    ap.add_argument("--json", action="store_true", help="one JSON object a line")
    args = ap.parse_args()
    wp = wp_runtime.init_warp()
    devices = args.device or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    cfg = load_config(args.config)
    packings = make_packings([load_config(args.config, [f"specimen.seed={s + 1}"]).specimen for s in range(args.seeds)])
    if not args.json:
        print(
            f"{'device':8} {'worlds':>6} {'spheres':>8} {'steps':>6} {'wall s':>8} {'specimen-steps/s':>17} "
            f"{'particle-steps/s':>17} {'peak MB':>8}"
        )
    for dev in devices:
        for w in args.worlds or [1, 4, 16]:
            res = bench(dev, w, packings, cfg, args.precision, args.steps)
            if args.json:
                print(json.dumps(res), flush=True)
            else:
                print(
                    f"{res['device']:8} {w:>6} {res['spheres']:>8} {res['steps']:>6} {res['wall_s']:>8.3f} "
                    f"{res['specimen_steps_per_s']:>17.3e} {res['particle_steps_per_s']:>17.3e} "
                    f"{res['peak_memory_mb']:>8.1f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
