"""One BLAS thread while a result must not depend on the machine's core count.

The specimen's overlap relaxation (specimen.py, SciPy's L-BFGS-B with its box bounds) calls the
OpenBLAS that NumPy and SciPy bundle, and with more than one BLAS thread its sums run in another
order: the relaxation, which is chaotic, then ends in another packing, and every number of a
run moves (docs/reproducibility.md). ``single_thread()`` sets every loaded OpenBLAS to one thread for the
duration of a block, then back, by its own ``*_set_num_threads`` entry (found in the libraries
this process has mapped; Linux). Where none can be found (another OS or BLAS), it does nothing:
OPENBLAS_NUM_THREADS=1 in the environment gives the same result there.

The packing also follows the kernel set OpenBLAS picks for the CPU (AVX-512, AVX2, ...), which
no call can change once it is loaded (OPENBLAS_CORETYPE, read at load time, can): ``kernels()``
names it, and every run records it with the packing's fingerprint (specimen.fingerprint), so
that two machines' runs of one seed can be told apart; a packing saved as CSV (``python -m
dempore_warp specimen``, loaded by ``specimen.file``) is the same everywhere.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib

_PREFIXES = ("scipy_openblas", "openblas")
_SUFFIXES = ("64_", "")
_found = None


def _libraries():
    """Every OpenBLAS mapped into this process once NumPy and SciPy's optimizer have loaded theirs,
    found once: [(library, name): name % "get_num_threads" its entry of that name]."""
    global _found
    if _found is not None:
        return _found
    for mod in ("numpy", "scipy.optimize"):
        importlib.import_module(mod)
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line})
    except OSError:  # not Linux
        paths = []
    names = [f"{pre}_%s{suf}" for pre in _PREFIXES for suf in _SUFFIXES]
    found = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        name = next(
            (nm for nm in names if hasattr(lib, nm % "get_num_threads") and hasattr(lib, nm % "set_num_threads")), None
        )
        if name is not None:
            found.append((lib, name))
    _found = found
    return found


def _thread_calls():
    """(get, set) thread-count function pairs of every OpenBLAS found."""
    pairs = []
    for lib, name in _libraries():
        get, put = getattr(lib, name % "get_num_threads"), getattr(lib, name % "set_num_threads")
        get.restype, put.argtypes = ctypes.c_int, [ctypes.c_int]
        pairs.append((get, put))
    return pairs


def kernels():
    """What each OpenBLAS found says of itself, e.g. "OpenBLAS 0.3.30 DYNAMIC_ARCH NO_AFFINITY
    SkylakeX MAX_THREADS=64": its version and the kernel set it picked for this CPU (empty where
    none is found). The specimen's relaxation follows that kernel set (specimen.py): runs that
    report other kernels may have other packings for the same seed."""
    out = []
    for lib, name in _libraries():
        f = getattr(lib, name % "get_config", None)
        if f is not None:
            f.restype = ctypes.c_char_p
            out.append(" ".join(f().decode(errors="replace").split()))
    return out


def threads():
    """The thread count of each OpenBLAS found (empty where none is)."""
    return [get() for get, _ in _thread_calls()]


@contextlib.contextmanager
def single_thread():
    """Every loaded OpenBLAS at one thread inside the block (restored after)."""
    pairs = _thread_calls()
    before = [get() for get, _ in pairs]
    for _, put in pairs:
        put(1)
    try:
        yield
    finally:
        for (_, put), n in zip(pairs, before):
            put(n)
