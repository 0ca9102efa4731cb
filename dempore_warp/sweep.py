"""Batched sweeps: many specimens (seeds x parameter values) in one model.

``python -m dempore_warp sweep configs/uniaxial_mortar.yaml --seeds 1-64 [--param dem.tensile_strength=20e6,28e6]``
``python -m dempore_warp sweep configs/permeability_p05.yaml --seeds 1-64 [--param network.h0=1e-6,2e-6]``

Every combination of seed and parameter value is one specimen. The uniaxial test: one *world*
of the batched DEM (``dem.build.build_dem_batch``), where only ``dem.build.SWEEPABLE_PARAMS``
and the packing (its seed, ``specimen.porosity``) may vary. The permeability test: one part of a flow model that is the disjoint union of the
specimens' networks (``network_union.py``), where the specimen and the keys of
``FLOW_SWEEPABLE`` (the network's geometry) may vary. Either way one kernel launch advances all
of them, which is what fills a GPU with the paper's 400-sphere specimens. ``--batch K`` splits a
large sweep into batches of at most K specimens. Any other key and test can be swept as well: a key a batch may not vary keeps each value's specimens in batched
models of their own, and the sorptivity and capillary tests run one specimen a task, each in a
folder of ``runs/``. The tasks run here, in ``--jobs`` processes or on a Dask cluster
(``--scheduler``, ``cluster.py``). Writes ``sweep.png`` (the metric per seed with the mean ±
std), ``sweep.json`` (every specimen's summary and, per parameter value, the seed mean and
standard deviation of the peak stress and Young's modulus, of the permeability and its
geometric mean, or of a flow test's numbers) and ``sweep.csv``, atomically.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import os
import time
from pathlib import Path

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import yaml

from . import __version__, blas
from .cluster import Executor, check_scheduler
from .config import ConfigError, apply_override, config_from_dict, read_yaml
from .cost import check_runs
from .dem.build import SWEEPABLE_PARAMS
from .driver import make_packing, run_case, single_ch
from .experiments.permeability import steady_permeability_batch
from .experiments.uniaxial import run_uniaxial_batch
from .output import RunLock, atomic_path, check_run_dir, write_json
from .specimen import fingerprint
from .wp_runtime import resolve_device

# network keys a batched permeability run may vary per specimen: geometry only (network_union.py)
FLOW_SWEEPABLE = ("ch", "h0", "gamma", "beta", "h_inf", "contact_gap", "itz_h0", "itz_contact_gap")
BATCHED_TESTS = {"uniaxial": ("dem", SWEEPABLE_PARAMS), "permeability": ("network", FLOW_SWEEPABLE)}
SPECIMEN_SWEEPABLE = ("porosity",)  # the packing's: every specimen of a batch has its own packing anyway


def batch_keys(test=None):
    """The config keys a batch may vary per specimen ('dem.tensile_strength', ...), of one test or all."""
    tests = [test] if test else list(BATCHED_TESTS)
    return [f"specimen.{k}" for k in SPECIMEN_SWEEPABLE] + [
        f"{BATCHED_TESTS[t][0]}.{k}" for t in tests for k in BATCHED_TESTS[t][1]
    ]


def parse_seeds(text):
    """'1-8' -> [1..8]; '1,5,9' -> [1, 5, 9]; '1-4,10' -> [1, 2, 3, 4, 10]."""
    seeds = []
    for part in str(text).split(","):
        a, sep, b = part.strip().partition("-")
        try:
            seeds += list(range(int(a), int(b) + 1)) if sep else [int(a)]
        except ValueError:
            raise ConfigError(f"--seeds {text!r}: expected integers like 1-8 or 1,5,9") from None
    if not seeds or min(seeds) < 0:
        raise ConfigError(f"--seeds {text!r}: expected non-negative integers like 1-8 or 1,5,9")
    return seeds


def parse_param(text):
    """'dem.tensile_strength=20e6,28e6' -> ('dem.tensile_strength', [20e6, 28e6]). Any config key
    but specimen.seed (``--seeds``); the values of a key a batch may vary are numbers, the others
    YAML scalars ('flow.scheme=implicit,explicit')."""
    key, sep, values = str(text).partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise ConfigError(
            f"--param {text!r}: expected KEY=V1,V2,... with KEY a config key, e.g. "
            f"dem.tensile_strength=20e6,28e6 or specimen.porosity=0.05,0.1"
        )
    if key == "specimen.seed":
        raise ConfigError(f"--param {text!r}: the seeds are --seeds (e.g. --seeds 1-8)")
    try:
        apply_override({}, f"{key}=0")
    except ConfigError as exc:
        raise ConfigError(f"--param {text!r}: {exc}") from None
    parts = [v.strip() for v in values.split(",")]
    if key in batch_keys():
        try:
            return key, [float(v) for v in parts]
        except ValueError:
            raise ConfigError(f"--param {text!r}: the values must be numbers") from None
    try:
        return key, [_scalar(v) for v in parts]
    except yaml.YAMLError:
        raise ConfigError(f"--param {text!r}: a value is not a YAML scalar") from None


def _scalar(text):
    """'60' -> 60, '1e-6' -> 1e-06, 'implicit' -> 'implicit', 'true' -> True."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def sweep_configs(raw, base_dir, seeds, param=None, overrides=()):
    """One validated config per (parameter value, seed), in that order, and their labels."""
    key, values = param if param else (None, [None])
    cfgs, labels = [], []
    for value, seed in itertools.product(values, seeds):
        trial = copy.deepcopy(raw)
        for item in overrides:
            apply_override(trial, item)
        apply_override(trial, f"specimen.seed={seed}")
        if key:
            apply_override(trial, f"{key}={value!r}" if isinstance(value, float) else f"{key}={_yaml_scalar(value)}")
        try:
            cfg = config_from_dict(trial, base_dir=base_dir)
        except ConfigError as exc:
            raise ConfigError(f"{exc}" + (f" (--param {key}={value!r})" if key else "")) from None
        if cfg.test == "permeability" and isinstance(cfg.network.ch, list) and len(cfg.network.ch) > 1:
            raise ConfigError(
                f"config key 'network.ch': the sweep {cfg.network.ch} in the config; a batched sweep "
                f"takes one value a specimen (--param network.ch=... or --set network.ch=...)"
            )
        cfgs.append(cfg)
        labels.append({"seed": seed, **({key: value} if key else {})})
    return cfgs, labels


def _yaml_scalar(value):
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def batch_configs(raw, base_dir, seeds, param=None, overrides=()):
    """:func:`sweep_configs` of a batched test (uniaxial, permeability) whose parameter a batch may
    vary per specimen."""
    cfgs, labels = sweep_configs(raw, base_dir, seeds, param, overrides)
    test = cfgs[0].test
    if test not in BATCHED_TESTS:
        raise ConfigError(f"config key 'test': sweep batches the {' and '.join(BATCHED_TESTS)} tests, got {test!r}")
    if param and param[0] not in batch_keys(test):
        raise ConfigError(f"--param {param[0]}: the {test} test batches " + ", ".join(batch_keys(test)))
    return cfgs, labels


def plan_tasks(cfgs, key=None, batch=None, workers=1):
    """The sweep's tasks: lists of indices into ``cfgs`` (value-major, as :func:`sweep_configs` orders
    them). A batched test's specimens go into batched models of at most ``batch`` specimens
    (default: all, or an equal share a worker when ``workers`` > 1); a key a batch may not vary
    keeps each value's specimens in batches of their own. Any other test: one task a specimen.
    Returns (tasks, batch size)."""
    n = len(cfgs)
    test = cfgs[0].test
    if test not in BATCHED_TESTS:
        return [[k] for k in range(n)], 1
    if key is None or key in batch_keys(test):
        groups = [list(range(n))]
    else:
        groups, last = [], object()
        for k, c in enumerate(cfgs):
            value = repr(_get(c, key))
            if value != last:
                groups.append([])
                last = value
            groups[-1].append(k)
    size = int(batch) if batch else (-(-n // workers) if workers > 1 else n)
    return [g[i : i + size] for g in groups for i in range(0, len(g), size)], size


def _get(cfg, dotted):
    node = cfg
    for name in dotted.split("."):
        node = getattr(node, name)
    return node


_PACKINGS = {}  # repr(specimen section) -> Packing: calibration rounds re-use their seeds' packings
_PACKINGS_MAX = 8192  # ~16 kB a 400-sphere packing


def make_packings(specimen_cfgs, jobs=None):
    """The packings of many specimen sections; generated in ``jobs`` processes (default: the
    CPU count) when there are more than a few (a 400-sphere packing takes seconds), and kept for
    the next call in this process (the packings are not modified by the runs)."""
    keys = [repr(c) for c in specimen_cfgs]  # a parameter sweep repeats each seed's packing
    unique = {k: c for k, c in zip(keys, specimen_cfgs) if k not in _PACKINGS}
    jobs = jobs or os.cpu_count() or 1
    if len(unique) <= 2 or jobs == 1:
        made = {k: make_packing(c) for k, c in unique.items()}  # (none when all were kept)
    else:
        with ProcessPoolExecutor(min(jobs, len(unique)), mp_context=multiprocessing.get_context("spawn")) as pool:
            made = dict(zip(unique, pool.map(make_packing, unique.values())))
    if len(_PACKINGS) + len(made) > _PACKINGS_MAX:
        _PACKINGS.clear()
    _PACKINGS.update(made)
    return [_PACKINGS[k] if k in _PACKINGS else made[k] for k in keys]


def run_batched(cfgs, batch=None, log=print, jobs=None):
    """Summaries of ``cfgs`` (all of one test: uniaxial, or one steady Darcy run each), ``batch``
    specimens per batched model (None: all at once); ``jobs`` processes generate the packings."""
    size = len(cfgs) if not batch else int(batch)
    out = []
    for k in range(0, len(cfgs), size):
        part = cfgs[k : k + size]
        packings = make_packings([c.specimen for c in part], jobs=jobs)
        if part[0].test == "permeability":
            res, _, _ = steady_permeability_batch(part, packings, [single_ch(c) for c in part], log=log)
        else:
            res, _ = run_uniaxial_batch(part, packings, log=log, keep_snapshots=False)
            res = [s for s, _, _ in res]
        # which packing each run had (a generated one follows the BLAS kernels: blas.py)
        out += [{**s, "specimen_fingerprint": fingerprint(p)} for s, p in zip(res, packings)]
    return out


# the numbers of a sorptivity or capillary run whose seed mean and standard deviation a sweep gives
STAT_FIELDS = (
    "sorptivity_mm_per_sqrt_min",
    "absorbed_final_mm",
    "pc_max_Pa",
    "saturated_height_final_mm",
    "mean_saturation_final",
    "time_to_full_saturation_s",
)
BATCH_FIELDS = {
    "permeability": ("permeability_m2", "flow_rate_m3_per_s", "steady", "steady_mismatch", "max_reynolds", "steps"),
    "uniaxial": (
        "peak_stress_Pa",
        "youngs_modulus_Pa",
        "strain_at_peak",
        "broken_bonds_at_peak",
        "bonds_initial",
        "steps",
    ),
}
VOLATILE = ("wall_time_s", "specimen_blas", "dempore_warp_version")  # not a result: left out of a run's row


def seed_stats(rows, key=None):
    """Mean and standard deviation over seeds of the peak stress and E (or of the permeability,
    with its geometric mean; or of a flow test's ``STAT_FIELDS``), per parameter value."""
    groups = {}
    for r in rows:
        groups.setdefault(r.get(key) if key else None, []).append(r)
    stats = []
    for value, rs in groups.items():
        if "permeability_m2" in rs[0]:
            k = np.array([r["permeability_m2"] for r in rs], float)
            ok = k[np.isfinite(k) & (k > 0)]
            stats.append(
                {
                    **({key: value} if key else {}),
                    "specimens": len(rs),
                    "steady": sum(bool(r["steady"]) for r in rs),
                    "permeability_mean_m2": float(k.mean()),
                    "permeability_std_m2": float(k.std(ddof=1)) if len(k) > 1 else None,
                    "permeability_geomean_m2": float(np.exp(np.log(ok).mean())) if len(ok) else None,
                }
            )
            continue
        if "peak_stress_Pa" not in rs[0]:  # a test run one specimen a task: the mean and std of its numbers
            st = {**({key: value} if key else {}), "specimens": len(rs)}
            for name in STAT_FIELDS:
                v = np.array(
                    [
                        r[name]
                        for r in rs
                        if isinstance(r.get(name), (int, float)) and not isinstance(r.get(name), bool)
                    ],
                    float,
                )
                if name in rs[0]:
                    st[f"{name}_mean"] = float(v.mean()) if len(v) else None
                    st[f"{name}_std"] = float(v.std(ddof=1)) if len(v) > 1 else None
            stats.append(st)
            continue
        peaks = np.array([r["peak_stress_Pa"] for r in rs if r["peak_stress_Pa"] is not None], float)
        emods = np.array([r["youngs_modulus_Pa"] for r in rs], float)
        emods = emods[np.isfinite(emods)]
        stats.append(
            {
                **({key: value} if key else {}),
                "specimens": len(rs),
                "peak_stress_mean_Pa": float(peaks.mean()) if len(peaks) else None,
                "peak_stress_std_Pa": float(peaks.std(ddof=1)) if len(peaks) > 1 else None,
                "youngs_modulus_mean_Pa": float(emods.mean()) if len(emods) else None,
                "youngs_modulus_std_Pa": float(emods.std(ddof=1)) if len(emods) > 1 else None,
            }
        )
    return stats


def _batch_task(item, log=None):
    """A task: one batched model of specimens; their summaries."""
    cfgs, jobs = item
    for c in cfgs:
        c.device = resolve_device(c.device)
    return run_batched(cfgs, log=log or (lambda *a, **k: None), jobs=jobs)


def _case_task(item, log=None):
    """A task: one run of a test that is not batched (its run folder written); its summary."""
    return [run_case(item, log=log or (lambda *a, **k: None))]


def _row(label, summary, test):
    if test in BATCH_FIELDS:
        fields = BATCH_FIELDS[test] + ("specimen_fingerprint",)
        return {**label, **{f: summary[f] for f in fields}}
    scalars = {
        k: v for k, v in summary.items() if k not in VOLATILE and (v is None or isinstance(v, (int, float, str)))
    }
    return {**label, **scalars}


def sweep(config_path, seeds, param=None, overrides=(), out=None, batch=None, log=print, scheduler=None, jobs=1):
    """Run the sweep; write ``sweep.json`` and ``sweep.csv`` into ``out``; return the result dict.

    Every (value, seed) is a specimen. The uniaxial and permeability tests run batched models
    (:func:`plan_tasks`), any other test one run a specimen, each in a folder ``out/runs/<label>``.
    The tasks run in this process, in ``jobs`` local processes or on a Dask cluster
    (``scheduler``: 'local', an address, a ``distributed.Client``; default the config's
    ``scheduler`` key); the numbers do not depend on where. The output folder is checked and
    locked before any work.
    """
    raw = read_yaml(config_path)
    cfgs, labels = sweep_configs(raw, Path(config_path).parent, seeds, param, overrides)
    check_runs(cfgs, "sweep", "--seeds or --param", workers=jobs or 1, log=log)
    out = check_run_dir(out if out else Path("runs") / f"{cfgs[0].name}_sweep", "sweep output folder (--out)")
    with RunLock(out):
        return _sweep(config_path, cfgs, labels, seeds, param, overrides, out, batch, log, scheduler, jobs)


def _sweep(config_path, cfgs, labels, seeds, param, overrides, out, batch, log, scheduler, jobs):
    test = cfgs[0].test
    key = param[0] if param else None
    scheduler = check_scheduler(scheduler, "--scheduler") or check_scheduler(
        cfgs[0].scheduler, "config key 'scheduler'"
    )
    with Executor(scheduler, jobs, log=log) as ex:
        if ex.client is None:  # on a cluster, each worker checks the device it has
            for c in cfgs:
                c.device = resolve_device(c.device)
        tasks, size = plan_tasks(cfgs, key, batch, ex.workers)
        log(
            f"sweep: {len(cfgs)} specimens ({len(seeds)} seed{'s' if len(seeds) > 1 else ''}"
            + (f" x {len(param[1])} values of {key}" if param else "")
            + f") on {cfgs[0].device}, {len(tasks)} task{'s' if len(tasks) > 1 else ''} "
            + (f"(batches of up to {size}) " if test in BATCHED_TESTS else "")
            + f"in {ex.describe()} -> {out}"
        )
        t0 = time.perf_counter()
        if test in BATCHED_TESTS:
            items = [([cfgs[k] for k in task], 1 if ex.client is not None or ex.jobs > 1 else None) for task in tasks]
            fn = _batch_task
        else:
            items = []
            for k, (c, lab) in enumerate(zip(cfgs, labels)):
                c = copy.deepcopy(c)
                c.output.dir = str((out / "runs" / _label_dir(lab, key)).resolve())
                items.append(c)
            fn = _case_task
        names = [_task_name([labels[k] for k in task], key) for task in tasks]
        parts = ex.map(fn, items, names, here={"log": log})
        wall = time.perf_counter() - t0
        where = ex.describe()
    summaries = [None] * len(cfgs)
    for task, part in zip(tasks, parts):
        for k, summ in zip(task, part):
            summaries[k] = summ
    rows = [_row(lab, s, test) for lab, s in zip(labels, summaries)]
    result = {
        "config": str(config_path),
        "overrides": list(overrides),
        "device": cfgs[0].device,
        "specimens": len(cfgs),
        "batch": size,
        "tasks": len(tasks),
        "ran_in": where,
        "wall_time_s": wall,
        "specimen_steps_per_s": sum(s["steps"] for s in summaries) / wall,
        "stats": seed_stats(rows, key),
        "runs": rows,
        "specimen_blas": "; ".join(blas.kernels()),
        "dempore_warp_version": __version__,
        "status": "interrupted" if any(s.get("status") == "interrupted" for s in summaries) else "completed",
    }
    write_json(out / "sweep.json", result)
    fieldnames = list(dict.fromkeys(f for r in rows for f in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fieldnames, restval="")
    writer.writeheader()
    writer.writerows(rows)
    with atomic_path(out / "sweep.csv") as tmp:
        tmp.write_text(buf.getvalue())
    if cfgs[0].output.figures:
        from .plots import plot_sweep, save_options  # matplotlib: only with figures

        what = {"uniaxial": "peak stress", "permeability": "permeability"}.get(test, "uptake")
        plot_sweep(
            out / "sweep.png",
            rows,
            key,
            f"{cfgs[0].name}: {what} of {len(cfgs)} specimens",
            save=save_options(cfgs[0].output),
        )
    for st in result["stats"]:
        what = f"{key} = {_fmt_value(st[key])}: " if key else ""
        if "permeability_mean_m2" in st:
            sd = st["permeability_std_m2"]
            log(
                f"{what}kappa {st['permeability_mean_m2']:.4g}"
                + (f" +- {sd:.2g}" if sd else "")
                + f" m^2 (geometric mean {st['permeability_geomean_m2']:.4g}) over {st['specimens']} specimens, "
                + f"{st['steady']} steady"
            )
            continue
        if "peak_stress_std_Pa" not in st:
            shown = [
                f"{name} {st[name + '_mean']:.4g}" + (f" +- {st[name + '_std']:.2g}" if st[name + "_std"] else "")
                for name in STAT_FIELDS
                if st.get(name + "_mean") is not None
            ]
            log(f"{what}" + ", ".join(shown) + f" over {st['specimens']} specimens")
            continue
        sd = st["peak_stress_std_Pa"]
        log(
            f"{what}peak {st['peak_stress_mean_Pa'] / 1e6:.2f}"
            + (f" +- {sd / 1e6:.2f}" if sd else "")
            + f" MPa over {st['specimens']} specimens"
        )
    log(f"{len(cfgs)} specimens in {wall:.1f} s")
    if result["status"] == "interrupted":  # what was computed is written; the CLI exits 130
        raise KeyboardInterrupt
    return result


def _fmt_value(v):
    return f"{v:g}" if isinstance(v, float) else str(v)


def _task_name(labels, key):
    """'seed 3', 'seeds 1..32' or 'dem.tensile_strength=2e+07 seeds 1..8': what a task runs."""
    values = list(dict.fromkeys(_fmt_value(lab[key]) for lab in labels)) if key else []
    seeds = [lab["seed"] for lab in labels]
    what = (
        f"{key}={','.join(values)} "
        if len(values) == 1 or 0 < len(values) <= 3
        else (f"{len(values)} values of {key}, " if values else "")
    )
    if len(seeds) == 1:
        return what + f"seed {seeds[0]}"
    return (
        what + f"seeds {seeds[0]}..{seeds[-1]}" if len(set(seeds)) == len(seeds) else what + f"{len(seeds)} specimens"
    )


def _label_dir(label, key):
    text = (f"{key}={_fmt_value(label[key])}_" if key else "") + f"seed{label['seed']}"
    return "".join(ch if ch.isalnum() or ch in "._=-" else "_" for ch in text)
