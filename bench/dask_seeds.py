"""Wall time of a uniaxial seed study (default 64 seeds) on 1, 2 and 4 local Dask workers.

Each worker count gets a LocalCluster of single-threaded worker processes on the loopback
address; the study is ``dempore_warp.sweep.sweep`` with the same ``--batch`` for every count, so
every run computes the same batched models and must give the same numbers (checked). The
workers import Warp and load its kernels before the clock starts. Prints one JSON line per
worker count and a table.

    python bench/dask_seeds.py                                  # 64 seeds, the config's specimen
    python bench/dask_seeds.py --seeds 1-64 --batch 8 --workers 1,2,4 \
        --set specimen.n_spheres=40 --set specimen.width=2.5e-3 --set specimen.height=2.5e-3 \
        --set uniaxial.strain_rate=10 --set dem.dt=2.5e-8
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# the worker processes import this checkout too
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])


def _warm():
    """On a worker: import the package and start Warp (not part of the timed study)."""
    import warp as wp

    import dempore_warp.sweep  # noqa: F401

    wp.init()
    return os.getpid()


def _commit():
    try:
        return subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(ROOT / "configs" / "uniaxial_mortar.yaml"))
    ap.add_argument("--seeds", default="1-64")
    ap.add_argument("--batch", type=int, default=8, help="specimens per batched model, the same for every count")
    ap.add_argument("--workers", default="1,2,4")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    args = ap.parse_args()

    from distributed import Client, LocalCluster

    from dempore_warp.sweep import parse_seeds, sweep

    seeds = parse_seeds(args.seeds)
    rows, reference = [], None
    for n in [int(w) for w in args.workers.split(",")]:
        t0 = time.perf_counter()
        with (
            LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            client.run(_warm)
            start = time.perf_counter() - t0
            with tempfile.TemporaryDirectory() as out:
                res = sweep(
                    args.config,
                    seeds,
                    None,
                    args.overrides,
                    out,
                    args.batch,
                    log=lambda *a, **k: None,
                    scheduler=client,
                )
        numbers = [(r["seed"], r["peak_stress_Pa"], r["youngs_modulus_Pa"]) for r in res["runs"]]
        reference = reference or numbers
        row = {
            "workers": n,
            "specimens": res["specimens"],
            "batch": res["batch"],
            "tasks": res["tasks"],
            "cluster_start_s": round(start, 2),
            "wall_s": round(res["wall_time_s"], 2),
            "specimen_steps_per_s": round(res["specimen_steps_per_s"]),
            "same_numbers": numbers == reference,
            "peak_mean_MPa": res["stats"][0]["peak_stress_mean_Pa"] / 1e6,
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    base = rows[0]["wall_s"]
    print(f"\n{date()} commit {_commit()}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    print(f"{'workers':>7} {'tasks':>5} {'wall s':>8} {'speed-up':>8} {'same numbers':>12}")
    for r in rows:
        print(
            f"{r['workers']:>7} {r['tasks']:>5} {r['wall_s']:>8.1f} {base / r['wall_s']:>8.2f} {str(r['same_numbers']):>12}"
        )
    return 0 if all(r["same_numbers"] for r in rows) else 1


def date():
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())


if __name__ == "__main__":
    sys.exit(main())
