"""Compile every Warp module of dempore_warp for a CUDA architecture on a machine without a GPU
(NVRTC, which Warp's wheel carries): a check that the kernels build for cuda:0 where no GPU is at hand.

    python bench/cuda_compile.py [--arch 90] [--tests tests/flow/test_flow_liquid.py ...]

Generic kernels (``dtype=Any``) exist only as the overloads a run has used, so it first runs
test files in this process on the CPU (default: the flow's device Newton, its AMG and
BiCGSTAB, the explicit flow, the DEM contacts and the coupling), then compiles each module that
holds kernels for ``--arch`` (90: H100 / H200) to PTX, and prints a table: module, kernels and
overloads compiled, seconds, ok or the compiler's error. Exit status 1 if one failed. It checks
that the code compiles, not that it runs: a kernel's behaviour on the GPU is
bench/gpu_check.sh's job.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, ROOT)

TESTS = [
    "tests/flow/test_flow_liquid.py",
    "tests/flow/test_flow_amg.py",
    "tests/flow/test_flow_bicgstab.py",
    "tests/flow/test_flow_newton_device.py",
    "tests/flow/test_flow.py",
    "tests/dem/test_dem_contact.py",
    "tests/coupling/test_coupling.py",
]
# modules that hold kernels (flow/laws.py holds functions only: they compile in the kernels that call them)
MODULES = [
    "flow.newton_kernels",
    "flow.amg",
    "flow.bicgstab",
    "flow.newton_device",
    "flow.eos",
    "flow.explicit",
    "flow.fluxes",
    "dem.contacts",
    "dem.forces",
    "dem.integrate",
    "dem.snapshot",
    "coupling.pressure_forces",
]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", type=int, default=90, help="CUDA compute capability x 10 (default 90)")
    ap.add_argument("--tests", action="append", default=None, help="test files run first (repeatable)")
    args = ap.parse_args()
    import pytest
    import warp as wp

    wp.config.quiet = True
    os.chdir(ROOT)
    t0 = time.perf_counter()
    rc = pytest.main(["-q", "-x", "-p", "no:cacheprovider", *(args.tests or TESTS)])
    print(f"tests (overloads in use): exit {int(rc)} in {time.perf_counter() - t0:.0f} s")
    failed = 0
    out = tempfile.mkdtemp(prefix="cuda_compile_")
    print(f"{'module':>26} {'kernels':>8} {'overloads':>9} {'s':>6}  result (sm_{args.arch}, PTX in {out})")
    for name in MODULES:
        mod = importlib.import_module(f"dempore_warp.{name}")
        wm = wp.get_module(mod.__name__)
        kernels = list(wm.kernels.values())
        overloads = sum(len(k.overloads) if k.is_generic else 1 for k in kernels)
        t = time.perf_counter()
        try:
            wp.compile_aot_module(mod, device=None, arch=args.arch, module_dir=out, use_ptx=True)
            result = "ok"
        except Exception as exc:  # report every module
            failed += 1
            result = f"FAILED: {type(exc).__name__}: {str(exc)[:400]}"
        print(f"{name:>26} {len(kernels):>8} {overloads:>9} {time.perf_counter() - t:>6.1f}  {result}")
    sys.exit(1 if failed or rc else 0)


if __name__ == "__main__":
    main()
