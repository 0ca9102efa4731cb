"""Suites: one YAML that runs several cases in order and writes a report (``configs/paper.yaml``).

    suite: paper                  # a suite file has this key instead of ``test``
    cases:                        # run in order; config paths relative to the suite file
      - config: uniaxial_mortar.yaml
        set: {specimen.seed: 2}   # optional overrides of that case
        seeds: 1-10               # optional, uniaxial cases: also a batched sweep of these seeds
    scenes:                       # comparisons: each runs its variants and draws one plot
      - name: gas_content
        target: T13
        config: capillary_mortar.yaml
        set: {capillary.sorptivity_test: false}
        variants: [{label: "3 % gas", set: {capillary.initial_saturation: 0.97}}, ...]

``--set key=value`` on the command line applies to every case and variant (e.g. device=cuda:0);
``--jobs N`` runs the cases and variants in N worker processes (they are independent);
``--scheduler ADDRESS`` (or a top-level ``scheduler:`` key) runs each of them as one task of a Dask
cluster ('local' or tcp://host:port, ``cluster.py``), whose workers write the run folders (a
folder all of them and this machine share: docs/cluster.md).
A case or variant whose config (its output folder aside) and seeds repeat an earlier one's runs
once, and its folder is a copy of that run's. Each case writes to ``<out>/<case name>/``; the report is ``<out>/report.md`` with every number
next to the paper's (docs/validation.md) and the figures. A uniaxial case with ``seeds`` runs its
config once (its folder and figures, as any case) and then those seeds as one batched model
(``sweep.run_batched``): its summary's ``seed_sweep`` holds every seed's peak and their mean and
standard deviation (also in ``<case>/seed_sweep.json``), which the report's T1/T2 rows use, since
one seed's peak scatters by +-10 % (docs/validation.md).
"""

from __future__ import annotations

import copy
import signal
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import yaml

from .cluster import Executor, check_scheduler
from .config import ConfigError, load_config, read_yaml
from .driver import run_case
from .output import RunLock, atomic_path, check_run_dir, write_json
from .progress import STOP, fmt_duration, stop_between_tasks, terminate
from .report import ROW_KEYS, scene_rows, target_rows, write_report
from .sweep import parse_seeds, run_batched, seed_stats

SUITE_KEYS = {"suite", "cases", "scenes", "out", "scheduler"}
CASE_KEYS = {"config", "set", "seeds"}
SEED_SWEEP_TESTS = ("uniaxial",)  # the tests a case's ``seeds`` may batch


def is_suite(path) -> bool:
    """Whether a YAML file is a suite (has the key ``suite``); a bad file is a ConfigError."""
    return "suite" in read_yaml(path)


def _overrides(mapping):
    return [
        f"{k}={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}"
        for k, v in (mapping or {}).items()
    ]


def _load(base, entry, where, extra):
    if not isinstance(entry, dict) or "config" not in entry:
        raise ConfigError(f"suite key '{where}': got {entry!r}, allowed: a mapping with 'config' (and 'set')")
    unknown = set(entry) - CASE_KEYS
    if unknown:
        raise ConfigError(f"suite key '{where}.{sorted(unknown)[0]}': unknown, allowed: {sorted(CASE_KEYS)}")
    path = base / entry["config"]
    if not path.exists():
        raise ConfigError(
            f"suite key '{where}.config': got {entry['config']!r}, allowed: a file next to the suite "
            f"({path} does not exist)"
        )
    return load_config(path, _overrides(entry.get("set")) + list(extra))


def _case_seeds(entry, cfg, where):
    """The seeds of a case's ``seeds`` key ('1-10', '1,3,5' or a list of integers), or None; only a
    uniaxial case takes them."""
    text = entry.get("seeds") if isinstance(entry, dict) else None
    if text is None:
        return None
    if cfg.test not in SEED_SWEEP_TESTS:
        raise ConfigError(
            f"suite key '{where}.seeds': the case's test is {cfg.test!r}; seeds batch the "
            f"{', '.join(SEED_SWEEP_TESTS)} test only"
        )
    if isinstance(text, list):
        text = ",".join(str(v) for v in text)
    try:
        seeds = parse_seeds(text)
    except ConfigError as exc:
        raise ConfigError(f"suite key '{where}.seeds': {exc}") from None
    if len(seeds) < 2 or len(set(seeds)) != len(seeds):
        raise ConfigError(f"suite key '{where}.seeds': got {text!r}, allowed: two or more distinct seeds, e.g. 1-10")
    return seeds


def seed_sweep(cfg, seeds, log=print):
    """The uniaxial test of ``cfg`` on every seed of ``seeds`` in one batched model: each seed's
    peak, their mean and sample standard deviation, the wall time; written to the case's folder as
    ``seed_sweep.json``."""
    cfgs = []
    for seed in seeds:
        c = copy.deepcopy(cfg)
        c.specimen.seed = int(seed)
        cfgs.append(c)
    t0 = time.perf_counter()
    log(f"{cfg.name}: batched sweep of seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} specimens)")
    runs = run_batched(cfgs, log=lambda *a, **k: None, jobs=1)
    peaks = np.array([r["peak_stress_Pa"] if r["peak_stress_Pa"] is not None else np.nan for r in runs], float)
    ok = peaks[np.isfinite(peaks)]
    stats = seed_stats(runs)[0]
    result = {
        "seeds": [int(s) for s in seeds],
        "peak_stress_Pa": peaks.tolist(),
        "youngs_modulus_Pa": [r["youngs_modulus_Pa"] for r in runs],
        "specimen_fingerprint": [r["specimen_fingerprint"] for r in runs],
        "peak_stress_mean_Pa": stats["peak_stress_mean_Pa"],
        "peak_stress_std_Pa": stats["peak_stress_std_Pa"],
        "wall_time_s": time.perf_counter() - t0,
        "status": "interrupted" if any(r.get("status") == "interrupted" for r in runs) else "completed",
    }
    write_json(Path(cfg.output.dir) / "seed_sweep.json", result)
    sd = result["peak_stress_std_Pa"]
    log(
        f"{cfg.name}: peak {result['peak_stress_mean_Pa'] / 1e6:.2f}"
        + (f" +- {sd / 1e6:.2f}" if sd else "")
        + f" MPa over {len(ok)} seeds in {result['wall_time_s']:.0f} s"
    )
    return result


def run_case_seeds(cfg, seeds, log=print):
    """run_case of ``cfg`` and, with ``seeds``, its batched seed sweep in the summary (``seed_sweep``)."""
    summary = run_case(cfg, log=log)
    if seeds and summary.get("status") != "interrupted":
        sweep = seed_sweep(cfg, seeds, log=log)
        summary = {**summary, "seed_sweep": sweep}
        if sweep["status"] == "interrupted":
            summary["status"] = "interrupted"
    return summary


def _run_job(job, log=None):
    """One case as a task (here, in a worker process or on a Dask worker): its progress lines carry
    the case's name."""
    cfg, title, quiet, seeds = job  # seeds: a uniaxial case's batched sweep, or None
    main = threading.current_thread() is threading.main_thread()  # a Dask worker runs tasks in threads
    if main:
        signal.signal(signal.SIGTERM, terminate)  # as in the main process: SIGTERM stops the case as Ctrl-C does
    if log is not None:  # in this process
        log(title)
        return run_case_seeds(cfg, seeds, log=log)
    try:
        if STOP["requested"]:  # this worker was told to stop: a case still queued to it does not start
            return {
                "name": cfg.name,
                "test": cfg.test,
                "status": "interrupted",
                "stop_reason": "not started: the suite was interrupted",
            }
        print(f"{title}: started", flush=True)
        return run_case_seeds(
            cfg,
            seeds,
            log=(lambda *a, **k: None) if quiet else (lambda *a, **k: print(f"[{cfg.name}]", *a, **k, flush=True)),
        )
    finally:
        if main:
            signal.signal(signal.SIGTERM, stop_between_tasks)


def _run_all(jobs_list, jobs, log, quiet=False, scheduler=None):
    """run_case_seeds of every (config, title, seeds), in order in this process (jobs 1), in ``jobs``
    worker processes or on a Dask cluster (the cases are independent); the summaries in the same order."""
    t0, n = time.perf_counter(), len(jobs_list)

    def overall(done, next_name="", finished_name=""):
        """The suite's progress line: cases done, elapsed, an ETA from the mean case so far."""
        wall = time.perf_counter() - t0
        eta = f", ETA ~{fmt_duration(wall / done * (n - done))}" if 0 < done < n else ""
        log(
            f"suite: {done}/{n} cases done ({done / n:.0%}), {fmt_duration(wall)} elapsed{eta}"
            + (f"; next {next_name}" if next_name else "")
            + (f"; {finished_name} done" if finished_name else "")
        )

    if scheduler is None and (jobs <= 1 or len(jobs_list) <= 1):
        out = []
        for k, (cfg, title, seeds) in enumerate(jobs_list):
            if k:
                overall(k, title)
            log(title)
            out.append(run_case_seeds(cfg, seeds, log=log))
            if out[-1].get("status") == "interrupted":  # Ctrl-C stops the suite, not just its case
                raise KeyboardInterrupt
        overall(n)
        return out
    items = []
    for cfg, title, seeds in jobs_list:
        if scheduler is not None:  # a worker may run in another folder: where to write, absolute
            cfg = copy.deepcopy(cfg)
            cfg.output.dir = str(Path(cfg.output.dir).resolve())
        items.append((cfg, title, quiet, seeds))
    with Executor(scheduler, jobs if len(jobs_list) > 1 else 1, log=log) as ex:
        if ex.client is not None or ex.jobs > 1:
            log(f"{len(items)} runs in {ex.describe()}")
        summaries = ex.map(_run_job, items, [title for _, title, _ in jobs_list], here={"log": log}, progress=overall)
    if any(s.get("status") == "interrupted" for s in summaries):  # Ctrl-C stops the suite
        raise KeyboardInterrupt
    return summaries


def _first_alike(jobs_list):
    """For each job, the index of the first job with the same config (its output folder aside) and
    seeds: a scene variant that repeats another run (e.g. the same mortar start in two scenes) is
    computed once."""
    import copy
    import dataclasses

    seen, first = {}, []
    for k, (cfg, _, seeds) in enumerate(jobs_list):
        c = copy.deepcopy(cfg)
        c.output.dir = ""
        first.append(seen.setdefault((repr(dataclasses.asdict(c)), tuple(seeds or ())), k))
    return first


def _share_alike(jobs_list, first, ran, log):
    """Every job's summary: those that ran, and for a repeat its original's, with the original's
    run folder copied into the repeat's (each scene folder stays complete)."""
    import shutil

    out = []
    for k, (cfg, title, _) in enumerate(jobs_list):
        summ = ran[first[k]]
        if first[k] != k:
            src, dst = Path(jobs_list[first[k]][0].output.dir), Path(cfg.output.dir)
            if src.is_dir() and not dst.exists():
                shutil.copytree(src, dst)
            log(f"{title}: the same run as {jobs_list[first[k]][1]} (its folder copied)")
        out.append(summ)
    return out


def run_suite(path, overrides=(), out=None, log=print, jobs=1, quiet=False, scheduler=None):
    """Run the suite's cases and scenes (here, in ``jobs`` processes or on the Dask ``scheduler``,
    default the suite's ``scheduler`` key); write report.md and suite_summary.json; the report's path."""
    path = Path(path)
    data = read_yaml(path, "suite file")
    unknown = set(data) - SUITE_KEYS
    if unknown:
        raise ConfigError(f"suite key '{sorted(unknown)[0]}': unknown, allowed: {sorted(SUITE_KEYS)}")
    scheduler = check_scheduler(scheduler) or check_scheduler(data.get("scheduler"), "suite key 'scheduler'")
    out = Path(out or data.get("out") or Path("runs") / str(data["suite"]))
    base = path.parent
    # every config is checked before any work
    entries = data.get("cases") or []
    cases = [_load(base, e, f"cases[{k}]", overrides) for k, e in enumerate(entries)]
    case_seeds = [_case_seeds(e, c, f"cases[{k}]") for k, (e, c) in enumerate(zip(entries, cases))]
    scenes = []
    for k, sc in enumerate(data.get("scenes") or []):
        variants = []
        for j, v in enumerate(sc.get("variants") or []):
            entry = {"config": sc["config"], "set": {**(sc.get("set") or {}), **(v.get("set") or {})}}
            variants.append(
                (v.get("label", f"variant {j}"), _load(base, entry, f"scenes[{k}].variants[{j}]", overrides))
            )
        scenes.append((sc, variants))
    out = check_run_dir(out, "suite output folder (--out or the suite's 'out')")
    with RunLock(out):
        t0 = time.perf_counter()
        jobs_list = []
        for k, (cfg, seeds) in enumerate(zip(cases, case_seeds)):
            cfg.output.dir = str(out / cfg.name)
            what = f", seeds {seeds[0]}..{seeds[-1]}" if seeds else ""
            jobs_list.append((cfg, f"[{k + 1}/{len(cases)}] {cfg.name} ({cfg.test}{what})", seeds))
        for sc, variants in scenes:
            for label, cfg in variants:
                cfg.output.dir = str(out / sc["name"] / "".join(ch if ch.isalnum() else "_" for ch in label))
                jobs_list.append((cfg, f"scene {sc['name']}: {label}", None))
        first = _first_alike(jobs_list)
        ran = _run_all([j for k, j in enumerate(jobs_list) if first[k] == k], jobs, log, quiet, scheduler)
        summaries = _share_alike(jobs_list, first, dict(zip([k for k in range(len(first)) if first[k] == k], ran)), log)
        results = [(cfg, summ) for (cfg, _, _), summ in zip(jobs_list[: len(cases)], summaries)]
        scene_results, k = [], len(cases)
        for sc, variants in scenes:
            runs = [(label, cfg, summaries[k + j]) for j, (label, cfg) in enumerate(variants)]
            k += len(variants)
            scene_results.append((sc, runs))
            _plot_scene(out / sc["name"], sc, runs)
        wall = time.perf_counter() - t0
        rows = target_rows(results, scene_results)
        report = write_report(out / "report.md", results, scene_results, wall, rows)
        write_json(
            out / "suite_summary.json",
            {
                "suite": data["suite"],
                "wall_time_s": wall,
                "cases": [
                    {"name": c.name, "test": c.test, "dir": str(Path(c.output.dir).relative_to(out))}
                    for c, _ in results
                ],
                # report.md's table, for scripts: one dict per row, met "yes" / "no" / "n/a"
                "targets": [dict(zip(ROW_KEYS, r)) for r in rows],
                "scenes": [{"name": sc["name"], "rows": scene_rows(sc, runs)} for sc, runs in scene_results],
            },
        )
        log(f"suite {data['suite']}: {len(results)} cases, {len(scene_results)} scenes in {wall:.0f} s -> {report}")
        return report


def _plot_scene(folder, sc, runs):
    from .plots_flow import plot_uptake  # matplotlib: only when a scene is plotted

    curves = []
    for label, cfg, summary in runs:
        with h5py.File(Path(cfg.output.dir) / "results.h5") as f:
            curves.append((label, {k: f["curve"][k][()] for k in f["curve"]}))
    folder.mkdir(parents=True, exist_ok=True)
    key = sc.get("plot", "absorbed_m")
    labels = {
        "absorbed_m": ("absorbed depth i (mm)", 1e3),
        "saturated_fraction": ("saturated VPs (fraction)", 1.0),
        "mean_saturation": ("mean liquid fraction", 1.0),
        "saturated_height_m": ("saturated zone (mm)", 1e3),
    }
    ylabel, scale = labels.get(key, (key, 1.0))
    plot_uptake(
        folder / "comparison.png", curves, f"{sc['name']} ({sc.get('target', '')})", key=key, ylabel=ylabel, scale=scale
    )
    with atomic_path(folder / "scene.yaml") as tmp:
        tmp.write_text(yaml.safe_dump({"scene": sc, "rows": scene_rows(sc, runs)}, sort_keys=False))
