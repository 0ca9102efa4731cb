"""Flow throughput: explicit channel-updates/s, implicit steps/s, and the sorptivity case per scheme.

    python bench/flow.py                         # paper network (~870 VPs) and ~100k VPs, cpu (+ cuda:0)
    python bench/flow.py --device cuda:0 --vps 1000000 --json
    python bench/flow.py --sorptivity            # also the wall time of configs/sorptivity_mortar.yaml

Networks: the paper's mortar specimen (configs/uniaxial_mortar.yaml, seed 1), and a jittered
grid of discs with open gaps (every channel actual) of about --vps VPs. Problem: saturated
pressure diffusion (liquid at 4 MPa on the bottom, 1 MPa on top), the stiffest single-phase
case. Explicit: captured graphs of 200 steps at 0.5 x the stability bound; one channel update =
one throat evaluated in one step. Implicit: steps of fixed dt = 1000 x the explicit bound,
Newton with sparse LU on the host (direct) or on the device with BiCGSTAB (iterative, with
--preconditioner amg (default), cpr or jacobi: Newton and BiCGSTAB iterations per step are reported,
and the AMG levels with the runner's setup and warm-up time; the saturated problem holds no gas,
so Newton (either solver) solves the liquid rows alone unless --liquid-solve off, "2x2" in the
table). Sorptivity: the whole case for the implicit scheme, and a
short window of the explicit scheme scaled to the case's duration (explicit needs ~1e-7 s steps).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, ROOT)
from dempore_warp import scene, wp_runtime  # noqa: E402
from dempore_warp.config import PRECONDITIONERS, Config  # noqa: E402
from dempore_warp.flow import FlowRunner, ImplicitRunner, build_flow, stable_dt  # noqa: E402
from dempore_warp.network import grid_network  # noqa: E402

BC = {"bottom": (4e6, 1.0), "top": (1e6, 1.0)}
# the benchmark's physics: the schema's defaults with the paper's capillary law and midplane network
GRID_PARAMS = dataclasses.replace(
    scene.network_params(Config()),
    ch=1.0,
    itz_ch=None,
    hydraulic_geometry="midplane",
    hydraulic_offset=0.0,
    virtual_overlap=0.0,
)


def flow_params(boundary):
    """FlowParams of the benchmark: liquid at rest at P0, the paper's tube law."""
    return dataclasses.replace(scene.flow_params(Config(), boundary, 1e5, 1.0), capillary_law="tube", pc_prefactor=1.0)


WARMUP = 5  # implicit steps before the timed ones


def paper_network():
    from dempore_warp.config import load_config
    from dempore_warp.driver import make_network, make_packing

    cfg = load_config(os.path.join(ROOT, "configs", "uniaxial_mortar.yaml"))
    return make_network(cfg, make_packing(cfg.specimen))


def bench_explicit(net, device, precision="float64", target_s=3.0):
    wp = wp_runtime.init_warp()
    m, d = build_flow(net, flow_params(BC), device=device, precision=precision)
    dt = stable_dt(m, d, safety=0.5)
    r = FlowRunner(m, d, dt=dt, capture=True, chunk=200)
    r.advance(200)  # compile, capture
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    r.advance(200)
    wp.synchronize_device(device)
    one = time.perf_counter() - t0
    n = max(1, int(target_s / max(one, 1e-9))) * 200
    t0 = time.perf_counter()
    r.advance(n)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    return {
        "scheme": "explicit",
        "device": device,
        "n_pores": m.n_pores,
        "n_throats": m.n_throats,
        "steps": n,
        "wall_s": wall,
        "steps_per_s": n / wall,
        "channel_updates_per_s": n * m.n_throats / wall,
        "dt_s": dt,
    }


def bench_implicit(
    net, device, steps=20, solver="direct", preconditioner="amg", warmup=WARMUP, predictor="auto", liquid_solve=True
):
    """Fixed-dt implicit steps after ``warmup`` steps (compilation, captures, and the first
    steps after the boundary pressures are switched on, which no predictor foresees); solver:
    direct (host LU) or iterative (device BiCGSTAB, preconditioned by block Jacobi or the
    aggregation AMG); predictor: ImplicitRunner's; liquid_solve: the iterative Newton on the
    liquid rows alone where no gas is present (flow.liquid_solve; the whole run here)."""
    wp = wp_runtime.init_warp()
    m, d = build_flow(net, flow_params(BC), device=device)
    dt = 1000.0 * stable_dt(m, d, safety=0.5)
    t0 = time.perf_counter()
    r = ImplicitRunner(
        m,
        d,
        dt_max=dt,
        dt_init=dt,
        linear_solver=solver,
        preconditioner=preconditioner,
        predictor=predictor,
        liquid_solve=liquid_solve,
    )
    r.advance(warmup * dt)
    wp.synchronize_device(device)
    setup_s = (
        time.perf_counter() - t0
    )  # the runner and the warm-up steps: the AMG's host setup (at the first solve), compiles, captures
    its0, solves0 = (r.system.linear_iterations, r.system.linear_solves) if r.iterative else (0, 0)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    r.advance(d.time + steps * dt)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    n = r.steps - warmup
    row = {
        "scheme": "implicit",
        "solver": solver,
        "predictor": r.predictor,
        "device": device,
        "n_pores": m.n_pores,
        "n_throats": m.n_throats,
        "steps": n,
        "wall_s": wall,
        "steps_per_s": n / wall,
        "ms_per_step": 1e3 * wall / max(n, 1),
        "channel_updates_per_s": n * m.n_throats / wall,
        "dt_s": dt,
        "retries": r.retries,
        "liquid_solve": liquid_solve,
        "liquid_share": r.system.liquid_solves / max(r.newton_iterations, 1),
    }
    if r.iterative:
        solves = r.system.linear_solves - solves0
        row.update(
            preconditioner=preconditioner,
            newton_per_step=solves / max(n, 1),
            bicgstab_per_newton=(r.system.linear_iterations - its0) / max(solves, 1),
            fallbacks=r.system.fallbacks,
            setup_s=setup_s,
        )
        lin = r.system.liquid or r.system  # the system solved: the liquid rows' or the 2 x 2 one
        if lin.amg is not None:
            row["amg_levels"] = lin.amg.sizes
    return row


def bench_sorptivity(device, explicit_window=2e-5):
    """Wall time of the sorptivity case: implicit in full; explicit over a window, scaled."""
    rows = []
    for scheme, extra in (
        ("implicit", []),
        (
            "explicit",
            [
                f"sorptivity.duration={explicit_window}",
                f"sorptivity.map_times=[{explicit_window}]",
                "sorptivity.samples=4",
                "sorptivity.fit_start=0",
            ],
        ),
    ):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                sys.executable,
                "-m",
                "dempore_warp",
                "run",
                os.path.join(ROOT, "configs", "sorptivity_mortar.yaml"),
                "--out",
                tmp,
                "--quiet",
                "--set",
                f"device={device}",
                "--set",
                f"flow.scheme={scheme}",
                "--set",
                "output.figures=false",
            ] + [a for e in extra for a in ("--set", e)]
            t0 = time.perf_counter()
            p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if p.returncode != 0:
                rows.append({"scheme": scheme, "device": device, "error": p.stderr.strip()[-300:]})
                continue
            s = json.load(open(os.path.join(tmp, "summary.json")))
        scale = 90.0 / s["simulated_time_s"]
        rows.append(
            {
                "scheme": scheme,
                "device": device,
                "simulated_s": s["simulated_time_s"],
                "wall_s": wall,
                "case_wall_s_estimate": s["wall_time_s"] * scale,
                "steps": s["steps"],
                "sorptivity": s["sorptivity_mm_per_sqrt_min"] if scheme == "implicit" else None,
                "mass_balance_rel_error": s["mass_balance_rel_error"],
            }
        )
    return rows


HEADER = (
    f"{'network':>10} {'VPs':>8} {'throats':>8} {'scheme':>41} {'device':>7} {'steps/s':>10} {'ms/step':>9} "
    f"{'channel-upd/s':>14} {'dt (s)':>9} {'Newton/step':>11} {'BiCGSTAB/Newton':>15}"
)


def table_row(r):
    """One line of the table for a row of bench_explicit / bench_implicit."""
    scheme = (
        r["scheme"]
        + (f" {r['solver']}" if "solver" in r else "")
        + (f"+{r['preconditioner']}" if "preconditioner" in r else "")
        + (f" pred={r['predictor']}" if "predictor" in r else "")
        + ("" if r.get("liquid_solve", True) else " 2x2")
    )
    extra = f" {r['newton_per_step']:>11.3g} {r['bicgstab_per_newton']:>15.3g}" if "newton_per_step" in r else ""
    if "amg_levels" in r:
        extra += f"  AMG levels {r['amg_levels']} (setup + warm-up {r['setup_s']:.2f} s)"
    return (
        f"{r['network']:>10} {r['n_pores']:>8} {r['n_throats']:>8} {scheme:>41} {r['device']:>7} "
        f"{r['steps_per_s']:>10.3g} {1e3 / r['steps_per_s']:>9.3g} {r['channel_updates_per_s']:>14.3g} "
        f"{r['dt_s']:>9.2g}{extra}"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--device", action="append", default=None, help="cpu, cuda:0 (repeatable; default cpu + cuda:0 if present)"
    )
    ap.add_argument("--vps", type=int, action="append", default=None, help="VPs of the grid network (repeatable)")
    ap.add_argument("--no-implicit", action="store_true", help="skip the implicit steps/s")
    ap.add_argument("--no-explicit", action="store_true", help="skip the explicit channel-updates/s")
    ap.add_argument(
        "--linear-solver",
        action="append",
        choices=("direct", "iterative"),
        default=None,
        help="implicit: Newton's linear solve (repeatable; default iterative on cuda, direct on cpu)",
    )
    ap.add_argument(
        "--preconditioner",
        action="append",
        choices=PRECONDITIONERS,
        default=None,
        help="implicit iterative: BiCGSTAB's preconditioner (repeatable; default amg)",
    )
    ap.add_argument(
        "--predictor",
        action="append",
        choices=("auto", "none", "linear"),
        default=None,
        help="implicit: Newton's first pressure (repeatable; default auto: linear with iterative)",
    )
    ap.add_argument(
        "--liquid-solve",
        action="append",
        choices=("on", "off"),
        default=None,
        help="implicit: Newton's linear solve on the liquid rows alone where no gas is present "
        "(repeatable; default on)",
    )
    ap.add_argument("--sorptivity", action="store_true", help="also time the sorptivity case per scheme")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    wp = wp_runtime.init_warp()
    devices = args.device or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    nets = [("paper", paper_network())] + [(f"grid{n}", grid_network(n, GRID_PARAMS)) for n in (args.vps or [100_000])]
    rows = []

    def add(row):  # each row also on stderr as it is measured (a run cut off by a time limit still reports)
        rows.append(row)
        print(table_row(row), file=sys.stderr, flush=True)

    for dev in devices:
        for name, net in nets:
            if not args.no_explicit:
                add({"network": name, **bench_explicit(net, dev)})
            if args.no_implicit:
                continue
            steps = 20 if net.n_pores < 1e5 else 5
            for solver in args.linear_solver or (["iterative"] if dev.startswith("cuda") else ["direct"]):
                if solver == "direct" and net.n_pores > 3e5:
                    continue  # host LU: minutes a step
                for pc in (args.preconditioner or ["amg"]) if solver == "iterative" else ["amg"]:
                    for pred in args.predictor or ["auto"]:
                        for liq in args.liquid_solve or ["on"]:
                            add(
                                {
                                    "network": name,
                                    **bench_implicit(
                                        net,
                                        dev,
                                        steps=steps,
                                        solver=solver,
                                        preconditioner=pc,
                                        predictor=pred,
                                        liquid_solve=liq == "on",
                                    ),
                                }
                            )
    sorp = [r for dev in devices for r in bench_sorptivity(dev)] if args.sorptivity else []
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if args.json:
        print(json.dumps({"rows": rows, "sorptivity": sorp, "peak_rss_MiB": peak}, indent=1))
        return
    print(HEADER)
    for r in rows:
        print(table_row(r))
    for r in sorp:
        if "error" in r:
            print(f"sorptivity {r['scheme']} {r['device']}: error {r['error']}")
        else:
            print(
                f"sorptivity {r['scheme']:>9} {r['device']:>7}: {r['simulated_s']:.3g} s simulated in {r['wall_s']:.1f} s "
                f"wall (process), case estimate {r['case_wall_s_estimate']:.3g} s, {r['steps']} steps"
            )
    print(f"peak RSS {peak:.0f} MiB")


if __name__ == "__main__":
    main()
