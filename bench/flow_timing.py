"""Where the time of one implicit step goes on the GPU (device Newton, BiCGSTAB + AMG or Jacobi).

    python bench/flow_timing.py --vps 10000 --vps 1000000 [--preconditioner amg] [--steps 5]

The bench problem of bench/flow.py (saturated pressure diffusion on a jittered grid, dt = 1000 x
the explicit bound). For each network and solve loop (device: BiCGSTAB's convergence test on
the device and the whole solve one captured graph, the default where the driver supports
conditional graph nodes; host: the test on the host every few iterations, the same
loop of flow/bicgstab.py launched from Python), and with the AMG also the device loop with the
float32 fine level (flow.amg_precision), and with a coarsest level of at most 64 VPs (16 by
default: the dense inverse of the coarsest level costs 4 launches per VP), it prints the wall time per step and,
from Warp's activity timing (wp.timing_begin) over the same steps, the GPU time per step by
activity (kernels launched one by one, graph replays, copies), largest first. With --kernels
also a run with no graphs at all (every kernel launched on its own): GPU time per kernel. Wall minus the
GPU's busy time is the host's share (launches, captures, read-backs); --profile N prints
Python's profile of the device loop's steps (its N largest entries by own time). The saturated
problem is solved on the liquid rows alone (flow.liquid_solve, newton_device.LiquidSolve);
--two-phase repeats every variant with the 2 x 2 system.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from dempore_warp import wp_runtime  # noqa: E402
from dempore_warp.flow import ImplicitRunner, build_flow, stable_dt  # noqa: E402
from dempore_warp.flow import amg  # noqa: E402
from dempore_warp.flow.newton_device import DeviceSystem, LiquidSolve  # noqa: E402
from dempore_warp.network import grid_network  # noqa: E402
from flow import BC, GRID_PARAMS, WARMUP, flow_params  # noqa: E402  (bench/flow.py's problem: liquid at 4 MPa below, 1 MPa above)


def run(net, device, preconditioner, device_loop, steps, kernels=False, precision="float64", profile=0, liquid=True):
    wp = wp_runtime.init_warp()
    m, d = build_flow(net, flow_params(BC), device=device)
    dt = 1000.0 * stable_dt(m, d, safety=0.5)
    # the runner's own system is replaced by one with the loop asked for (jacobi: no AMG set-up for nothing)
    r = ImplicitRunner(m, d, dt_max=dt, dt_init=dt, linear_solver="iterative", preconditioner="jacobi")
    r.system = DeviceSystem(
        m,
        newton_tol=r.newton_tol,
        linear_tol=r.linear_tol,
        linear_maxiter=r.linear_maxiter,
        preconditioner=preconditioner,
        device_loop=device_loop,
        amg_precision=precision,
        liquid_solve=liquid,
    )
    if liquid:  # the saturated problem is solved on the liquid rows alone (built here, not at the first solve)
        r.system.liquid = LiquidSolve(r.system)
    lin = r.system.liquid or r.system  # the solve that runs: its AMG, its loop
    if kernels and lin.amg is not None:  # every launch on its own (no graphs): GPU time per kernel
        lin.amg.update = lin.amg._update_launches
    r.advance(WARMUP * dt)  # warm up: modules, the AMG update graph, the solve graph, the first steps
    wp.synchronize_device(device)
    t0, n0, it0 = time.perf_counter(), r.steps, r.system.linear_iterations
    newton0 = r.system.linear_solves
    r.advance(d.time + steps * dt)
    wp.synchronize_device(device)
    wall = (time.perf_counter() - t0) / (r.steps - n0)
    newton = (r.system.linear_solves - newton0) / (r.steps - n0)
    bicg = (r.system.linear_iterations - it0) / max(r.system.linear_solves - newton0, 1)
    if profile:  # the host's share: Python's profile of the same steps (wall in numpy(): waiting on the GPU)
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        r.advance(d.time + steps * dt)
        wp.synchronize_device(device)
        pr.disable()
        print(f"\nhost profile, {steps} steps (tottime, largest {profile}):")
        pstats.Stats(pr).sort_stats("tottime").print_stats(profile)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    k0 = r.steps
    r.advance(d.time + steps * dt)
    results = wp.timing_end()
    k = r.steps - k0
    by = collections.defaultdict(lambda: [0.0, 0])
    for x in results:
        key = x.name if len(x.name) < 60 else x.name[:57] + "..."
        by[key][0] += x.elapsed / k
        by[key][1] += 1
    busy = sum(v[0] for v in by.values())
    loop = "no graphs, host" if kernels else "device" if lin.device_loop else "host"
    if lin.amg is not None:
        preconditioner = f"amg {precision} ({len(lin.amg.levels)} levels, coarsest {lin.amg.sizes[-1]} VPs)"
    preconditioner += ", liquid rows" if liquid else ", 2 x 2"
    print(
        f"\n{net.n_pores} VPs, {preconditioner}, {loop} loop: {1e3 * wall:.2f} ms/step wall, GPU busy "
        f"{busy:.2f} ms/step (timed run), {newton:.2f} Newton/step, {bicg:.2f} BiCGSTAB/Newton"
    )
    for name, (ms, cnt) in sorted(by.items(), key=lambda kv: -kv[1][0])[: 24 if kernels else 14]:
        print(f"  {ms:9.3f} ms/step  {cnt / k:7.1f} x/step  {name}")
    return wall


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--vps", type=int, action="append", default=None)
    ap.add_argument("--preconditioner", action="append", default=None, choices=("amg", "cpr", "jacobi"))
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--kernels", action="store_true", help="also a run with no CUDA graphs: GPU time per kernel")
    ap.add_argument("--device-loop-only", action="store_true", help="only the device loop (float64, float32)")
    ap.add_argument("--profile", type=int, default=0, help="also the host's Python profile: its N largest entries")
    ap.add_argument(
        "--two-phase",
        action="store_true",
        help="also every variant with the 2 x 2 system "
        "(flow.liquid_solve false; the saturated problem is otherwise solved on the liquid rows)",
    )
    args = ap.parse_args()
    default_coarse = amg.DENSE_MAX
    for n in args.vps or [10_000, 1_000_000]:
        net = grid_network(n, GRID_PARAMS)
        for pc in args.preconditioner or ["amg"]:
            c = default_coarse
            variants = [(None, False, "float64", c), (False, False, "float64", c)]  # device loop, host loop
            if pc == "amg":  # the float32 fine level, and a coarsest level of at most 64 VPs
                variants += [(None, False, "float32", c), (None, False, "float32", 64)]
            if args.kernels:
                variants.append((False, True, "float32" if pc == "amg" else "float64", c))
            if args.device_loop_only:
                variants = [v for v in variants if v[0] is None and v[3] == c]
            for liquid in (True, False) if args.two_phase else (True,):
                for loop, kern, prec, coarse in variants:
                    amg.DENSE_MAX = coarse
                    try:
                        run(
                            net,
                            args.device,
                            pc,
                            loop,
                            args.steps,
                            kern,
                            prec,
                            args.profile if loop is None else 0,
                            liquid,
                        )
                    except Exception as exc:  # report and go on with the other variants
                        print(
                            f"\n{net.n_pores} VPs, {pc} {prec}, device_loop={loop}, liquid={liquid}: failed: "
                            f"{type(exc).__name__}: {exc}"
                        )
            amg.DENSE_MAX = default_coarse


if __name__ == "__main__":
    main()
