"""Where a graded concrete's implicit sorptivity step spends its time: for every trial step its dt,
whether it was accepted, its Newton iterations, BiCGSTAB iterations, host-LU fallbacks and wall time,
then the totals, the BiCGSTAB iterations per Newton iteration before and after ``--split`` (simulated
time, s: the wetting front forms in between), the time in the device Newton's evaluations, linear
solves and host-LU fallbacks (perf_counter around those methods; each reads back, so the device work
is inside), and the run's result (absorbed depth, mean saturation: to compare preconditioners).

    python bench/concrete_flow_steps.py --device cuda:0 --width 0.1 --duration 0.2
    python bench/concrete_flow_steps.py --device cpu --width 0.05 --duration 0.05

It runs configs/concrete_100mm_sorptivity.yaml at the given box (specimen.width = height), with
``--set``-style overrides in ``--set KEY=VALUE``; the device Newton (flow.linear_solver iterative).
"""

import argparse
import time

import dempore_warp as dw
from dempore_warp.experiments import sorptivity
from dempore_warp.flow import implicit, newton_device


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--width", type=float, default=0.05, help="box side (m)")
    ap.add_argument("--duration", type=float, default=0.05, help="simulated time (s)")
    ap.add_argument("--split", type=float, default=None, help="simulated time (s) of the before / after split")
    ap.add_argument("--set", action="append", default=[], help="config override KEY=VALUE")
    a = ap.parse_args()
    sets = {
        "device": a.device,
        "specimen.width": a.width,
        "specimen.height": a.width,
        "output.figures": False,
        "flow.linear_solver": "iterative",
    }
    sets.update(dict(kv.split("=", 1) for kv in a.set))
    cfg = dw.load_config("configs/concrete_100mm_sorptivity.yaml", set=sets)
    cfg.sorptivity.duration, cfg.sorptivity.map_times, cfg.sorptivity.samples = a.duration, [a.duration], 2

    timers = {"host LU fallback": [0, 0.0], "linear solve (launch + finish)": [0, 0.0], "evaluate": [0, 0.0]}

    def timed(cls, name, key):
        orig = getattr(cls, name)

        def wrapper(self, *args, **kw):
            t0 = time.perf_counter()
            try:
                return orig(self, *args, **kw)
            finally:
                timers[key][0] += 1
                timers[key][1] += time.perf_counter() - t0

        setattr(cls, name, wrapper)

    timed(newton_device.DeviceSystem, "host_solve", "host LU fallback")
    timed(newton_device.DeviceSystem, "launch_solve", "linear solve (launch + finish)")
    timed(newton_device.DeviceSystem, "finish_solve", "linear solve (launch + finish)")
    timed(newton_device.DeviceSystem, "evaluate", "evaluate")
    step = implicit.ImplicitRunner.step
    rows = []

    def logged(self, dt):
        n0, l0, f0, t0 = (
            self.newton_iterations,
            self.linear_iterations,
            timers["host LU fallback"][0],
            time.perf_counter(),
        )
        t_start = self.d.time
        ok = step(self, dt)
        rows.append(
            (
                dt,
                ok[0],
                self.newton_iterations - n0,
                self.linear_iterations - l0,
                timers["host LU fallback"][0] - f0,
                time.perf_counter() - t0,
                t_start,
            )
        )
        print(
            f"dt {dt:9.3g} s  accepted {str(ok[0]):5}  Newton {rows[-1][2]:3d}  BiCGSTAB {rows[-1][3]:5d}  "
            f"host LU {rows[-1][4]:2d}  {rows[-1][5]:7.3f} s",
            flush=True,
        )
        return ok

    implicit.ImplicitRunner.step = logged
    t0 = time.perf_counter()
    packing = dw.specimen(cfg)
    t1 = time.perf_counter()
    summary, _, (net, _, _) = sorptivity.run_sorptivity(cfg, packing, log=lambda *x, **k: None)
    t2 = time.perf_counter()
    steps = sum(r[5] for r in rows)
    print(
        f"{net.n_pores} VPs on {a.device}: specimen {t1 - t0:.1f} s, run {t2 - t1:.1f} s, of which trial steps "
        f"{steps:.1f} s ({len(rows)} trials, {sum(r[1] for r in rows)} accepted, t = {summary['simulated_time_s']:.4g} s)"
    )
    print(f"Newton {sum(r[2] for r in rows)}, BiCGSTAB {sum(r[3] for r in rows)}, host LU {sum(r[4] for r in rows)}")
    split = a.duration / 10 if a.split is None else a.split
    for name, part in (("before", [r for r in rows if r[6] < split]), ("after", [r for r in rows if r[6] >= split])):
        nn, nl = sum(r[2] for r in part), sum(r[3] for r in part)
        print(
            f"{name} t = {split:.3g} s: {len(part)} trials, Newton {nn}, BiCGSTAB {nl} "
            f"({nl / max(nn, 1):.1f} a Newton iteration), host LU {sum(r[4] for r in part)}, {sum(r[5] for r in part):.1f} s"
        )
    for k, (n, t) in timers.items():
        print(f"  {k:32s} {n:6d} calls {t:8.2f} s")
    print(
        f"absorbed {summary['absorbed_final_mm']!r} mm, front {summary['front_final_mm']!r} mm, "
        f"mean saturation {summary['mean_saturation_final']!r}"
    )


if __name__ == "__main__":
    main()
