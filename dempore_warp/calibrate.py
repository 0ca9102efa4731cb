"""Calibration: find the value of one config key that makes a test hit a target number.

``python -m dempore_warp calibrate CONFIG --target permeability=4e-16 [--param network.ch]``
(or ``--target sorptivity=0.405``).

``--target peak_stress=57e6 --param dem.tensile_strength --seeds 1-16`` calibrates the DEM on
the seed mean of the uniaxial peak with batched specimens (:func:`calibrate_batched`): each round
runs a log-spaced scan of the bracket for all seeds as one batched model, keeps the interval
where the mean crosses the target, and the last round interpolates in log-log.
``--target permeability=4e-16 --param network.h0 --seeds 1-16`` does the same for the
geometric mean over seeds of kappa, every (value, seed) one steady Darcy run of one batched
flow model (``sweep.FLOW_SWEEPABLE`` keys). The metric of the config's specimen is evaluated at trial
values of the parameter, and a bracketing root finder (scipy ``brentq``) solves
log(metric(x)) = log(target) in log x. The bracket is ``--bracket LO,HI`` or a default around
the start value; when the target is not bracketed, a log-spaced scan of the bracket looks for a
sign change, and if there is none the command stops and reports the metric's range.
The calibrated config (the input YAML with the key set) is written atomically, and next to it a
plot of the metric against the parameter (``<out>.png``).
"""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import brentq

from .cluster import Executor, check_scheduler
from .cost import CALIBRATE_EVALS, check_runs
from .config import ConfigError, apply_override, config_from_dict, config_to_dict, describe, read_yaml
from .experiments.permeability import steady_permeability
from .experiments.sorptivity import run_sorptivity
from .output import atomic_path, check_file_out
from .scene import make_packing, single_ch
from .sweep import _batch_task, batch_configs, batch_keys, plan_tasks

METRICS = {
    "permeability": "permeability_m2 of one steady Darcy run",
    "sorptivity": "sorptivity_mm_per_sqrt_min of the sorptivity test",
    "peak_stress": "peak_stress_Pa of the uniaxial test, the mean over --seeds (batched specimens)",
}
BATCH_METRIC = {"peak_stress": "peak_stress_Pa", "permeability": "permeability_m2"}  # with --seeds
DEFAULT_BRACKET = {"network.ch": (0.25, 100.0)}


def _metric(cfg, name, packing, log):
    if name == "permeability":
        cfg.test = "permeability"
        res, _ = steady_permeability(cfg, packing, single_ch(cfg), log=lambda *a, **k: None)
        return res["permeability_m2"]

    cfg.test = "sorptivity"
    summary, _, _ = run_sorptivity(cfg, packing, log=lambda *a, **k: None)
    return summary["sorptivity_mm_per_sqrt_min"]


def _metric_task(item, log=None):
    """A task: the metric of one trial config on the packing."""
    cfg, name, packing = item
    return _metric(cfg, name, packing, log)


def _get(d, dotted):
    node = d
    for k in dotted.split("."):
        node = node[k]
    return node


def calibrate_batched(
    raw,
    base_dir,
    goal,
    param,
    lo,
    hi,
    seeds,
    log=print,
    scan=8,
    rounds=3,
    rtol=1e-3,
    metric="peak_stress",
    batch=None,
    executor=None,
):
    """Seed mean of ``metric`` (the uniaxial peak: arithmetic; the permeability: geometric) = goal
    by rounds of batched scans; returns (x, evaluations [(x, mean)]). A round's specimens run in
    batched models of at most ``batch`` (default all, or an equal share a worker of ``executor``),
    each a task of ``executor`` (default this process)."""
    ex = executor or Executor()
    quiet = lambda *a, **kw: None  # noqa: E731

    field = BATCH_METRIC[metric]
    evals = []
    for k in range(rounds):
        xs = np.geomspace(lo, hi, scan)
        cfgs, _ = batch_configs(raw, base_dir, seeds, (param, [float(x) for x in xs]))
        tasks, _ = plan_tasks(cfgs, param, batch, ex.workers)
        summ = [None] * len(cfgs)
        jobs = 1 if ex.client is not None or ex.jobs > 1 else None
        parts = ex.map(
            _batch_task,
            [([cfgs[i] for i in t], jobs) for t in tasks],
            [f"round {k + 1}, batch {j + 1}/{len(tasks)}" for j in range(len(tasks))],
            here={"log": quiet},
        )
        for t, part in zip(tasks, parts):
            for i, s in zip(t, part):
                summ[i] = s
        vals = np.array([s[field] or np.nan for s in summ], float).reshape(len(xs), len(seeds))
        if metric == "permeability":
            vals[vals <= 0] = np.nan  # an unsteady run's outflow may be negative
            means = np.exp(np.nanmean(np.log(vals), axis=1))
        else:
            means = np.nanmean(vals, axis=1)
        evals += list(zip(xs.tolist(), means.tolist()))
        show = (lambda v: f"{v / 1e6:.2f} MPa") if metric == "peak_stress" else (lambda v: f"{v:.4g}")
        log(
            f"  round {k + 1}: {len(cfgs)} specimens in {len(tasks)} batch{'es' if len(tasks) > 1 else ''}; {param} "
            + ", ".join(f"{x:.4g}: {show(v)}" for x, v in zip(xs, means))
        )
        g = np.log(means) - math.log(goal)
        cross = np.flatnonzero(np.isfinite(g[:-1]) & np.isfinite(g[1:]) & (g[:-1] * g[1:] <= 0))
        if not len(cross):
            raise RuntimeError(
                f"calibrate: {metric} = {goal:g} is not reached for {param} in [{lo:g}, {hi:g}]: "
                f"the seed mean spans {np.nanmin(means):.4g} .. {np.nanmax(means):.4g}; try "
                f"another --param or --bracket"
            )
        i = int(cross[0])
        lo, hi, g_lo, g_hi = xs[i], xs[i + 1], g[i], g[i + 1]
        if hi / lo - 1.0 < rtol:
            break
    u = math.log(lo) if g_lo == g_hi else math.log(lo) + (math.log(hi) - math.log(lo)) * g_lo / (g_lo - g_hi)
    return math.exp(u), evals


def calibrate(
    config_path,
    target,
    param="network.ch",
    bracket=None,
    overrides=(),
    out=None,
    log=print,
    rtol=1e-3,
    scan=9,
    seeds=None,
    batch=None,
    scheduler=None,
    jobs=1,
):
    """Solve metric(param) = value; returns a dict with the value found, the metric there, the
    evaluations, and the path of the calibrated config. The trials run in this process, in
    ``jobs`` local processes or on a Dask cluster (``scheduler``, default the config's key): a
    batched round's batches at once; a single specimen's bracket ends, then its scan, at once."""
    name, sep, text = target.partition("=")
    if not sep or name not in METRICS:
        raise ConfigError(f"--target {target!r}: expected NAME=VALUE with NAME one of {', '.join(METRICS)}")
    try:
        goal = float(text)
    except ValueError:
        raise ConfigError(f"--target {target!r}: {text!r} is not a number") from None
    if not goal > 0:
        raise ConfigError(f"--target {target!r}: the target must be > 0")
    raw = read_yaml(config_path)
    check_file_out(_calibrated_path(config_path, out), "calibrated config (--out)")
    for item in overrides:
        apply_override(raw, item)
    base_dir = Path(config_path).parent
    cfg0 = config_from_dict(raw, base_dir=base_dir)
    try:
        x0 = _get(config_to_dict(cfg0), param)
    except (KeyError, TypeError):
        raise ConfigError(f"--param {param!r}: not a config key") from None
    if isinstance(x0, list):
        x0 = x0[0]
    if param != "network.ch" and isinstance(cfg0.network.ch, list) and len(cfg0.network.ch) > 1:
        raise ConfigError(
            f"network.ch is the sweep {cfg0.network.ch}: calibrating {param} needs one value, "
            f"e.g. --set network.ch={cfg0.network.ch[0]:g}"
        )
    if not isinstance(x0, (int, float)) or isinstance(x0, bool) or not x0 > 0:
        raise ConfigError(f"--param {param!r}: needs a positive number to calibrate, got {x0!r}")
    wide = (x0 / 4.0, x0 * 4.0) if name == "peak_stress" else (x0 / 20.0, x0 * 20.0)
    lo, hi = bracket or DEFAULT_BRACKET.get(param, wide)
    if not 0 < lo < hi:
        raise ConfigError(f"--bracket {lo},{hi}: need 0 < LO < HI")
    n_spec = len(list(seeds)) if seeds else 1
    check_runs(
        [cfg0] * n_spec,
        "calibration",
        "--bracket, --seeds or the config's run length",
        runs_each=CALIBRATE_EVALS,
        workers=jobs or 1,
        log=log,
    )
    scheduler = check_scheduler(scheduler) or check_scheduler(cfg0.scheduler, "config key 'scheduler'")
    with Executor(scheduler, jobs, log=lambda *a, **k: None) as ex:
        if ex.client is not None or ex.jobs > 1:
            log(f"calibrate: the trials run in {ex.describe()}")
        return _calibrate(
            config_path, raw, base_dir, cfg0, target, name, goal, param, lo, hi, out, log, rtol, scan, seeds, batch, ex
        )


def _calibrate(
    config_path, raw, base_dir, cfg0, target, name, goal, param, lo, hi, out, log, rtol, scan, seeds, batch, ex
):
    t0 = time.perf_counter()
    if name == "peak_stress" or (name == "permeability" and seeds):
        test = "uniaxial" if name == "peak_stress" else "permeability"
        if param not in batch_keys(test):
            raise ConfigError(
                f"--param {param!r}: {name} calibrates a key a batch may vary: " + ", ".join(batch_keys(test))
            )
        seeds = list(seeds) if seeds else [cfg0.specimen.seed]
        if cfg0.test != test:
            raise ConfigError(f"--target {target!r}: needs a {test} config (test: {test}), got {cfg0.test!r}")
        x, evals = calibrate_batched(
            raw, base_dir, goal, param, lo, hi, seeds, log=log, rtol=rtol, metric=name, batch=batch, executor=ex
        )
        mean = "mean" if name == "peak_stress" else "geometric mean"
        return _write_calibrated(
            config_path,
            raw,
            target,
            param,
            name,
            goal,
            x,
            evals,
            t0,
            out,
            log,
            extra=f" ({mean} over seeds {seeds[0]}..{seeds[-1]}, {len(seeds)} specimens a value)",
        )
    if seeds:
        raise ConfigError(f"--seeds: {name} is calibrated on one specimen (batched: peak_stress, permeability)")

    packing = make_packing(cfg0.specimen)
    evals = []

    cache = {}  # brentq evaluates its bracket ends again: each run once
    ahead = {}  # u -> metric, evaluated at once by several workers before the walk needs them
    parallel = ex.client is not None or ex.jobs > 1

    def trial(u):
        t = copy.deepcopy(raw)
        apply_override(t, f"{param}={math.exp(u)!r}")
        return config_from_dict(t, base_dir=base_dir)

    def prefetch(us):
        us = [u for u in us if u not in cache and u not in ahead]
        if parallel and len(us) > 1:
            vals = ex.map(
                _metric_task,
                [(trial(u), name, packing) for u in us],
                [f"{param} = {math.exp(u):.6g}" for u in us],
                here={"log": lambda *a, **k: None},
            )
            ahead.update(zip(us, vals))

    def f(u):
        if u in cache:
            return cache[u]
        x = math.exp(u)
        if u in ahead:
            val = ahead.pop(u)
        else:
            val = ex.map(
                _metric_task, [(trial(u), name, packing)], [f"{param} = {x:.6g}"], here={"log": lambda *a, **k: None}
            )[0]
        evals.append((x, val))
        log(f"  {param} = {x:.6g}: {name} = {val:.6g} (target {goal:.6g})")
        if not (np.isfinite(val) and val > 0):
            raise RuntimeError(f"calibrate: {name} is {val} at {param} = {x:.6g}")
        cache[u] = math.log(val) - math.log(goal)
        return cache[u]

    a, b = math.log(lo), math.log(hi)
    prefetch([a, b])
    fa, fb = f(a), f(b)
    if fa * fb > 0:
        us = np.linspace(a, b, scan)[1:-1]
        prefetch([float(u) for u in us])
        found = False
        prev_u, prev_f = a, fa
        for u in us:
            fu = f(float(u))
            if prev_f * fu <= 0:
                a, fa, b, fb, found = prev_u, prev_f, float(u), fu, True
                break
            prev_u, prev_f = u, fu
        if not found:
            vals = [v for _, v in evals]
            raise RuntimeError(
                f"calibrate: {name} = {goal:g} is not reached for {param} in [{lo:g}, {hi:g}]: "
                f"the metric spans {min(vals):.4g} .. {max(vals):.4g}; try another --param or "
                f"--bracket"
            )
    u = brentq(f, a, b, xtol=rtol, rtol=1e-12, maxiter=60) if fa * fb < 0 else (a if fa == 0 else b)
    return _write_calibrated(config_path, raw, target, param, name, goal, math.exp(u), evals, t0, out, log)


def _calibrated_path(config_path, out):
    return Path(out) if out else Path(config_path).with_name(Path(config_path).stem + ".calibrated.yaml")


def _write_calibrated(config_path, raw, target, param, name, goal, x, evals, t0, out, log, extra=""):
    """Write the input YAML with ``param = x`` atomically; the result dict."""
    best = min(evals, key=lambda e: abs(math.log(e[1] / goal)))
    out = _calibrated_path(config_path, out)
    result = copy.deepcopy(raw)
    apply_override(result, f"{param}={float(f'{x:.6g}')!r}")
    header = (
        f"# calibrated by `python -m dempore_warp calibrate {config_path} --target {target} --param {param}`\n"
        f"# {param} = {x:.6g}: nearest evaluation {name} = {best[1]:.6g} at {best[0]:.6g} (target {goal:g}){extra}; "
        f"{len(evals)} evaluations in {time.perf_counter() - t0:.1f} s\n"
    )

    with atomic_path(out) as tmp:
        tmp.write_text(header + yaml.safe_dump(result, sort_keys=False))
    from .plots import plot_calibration  # matplotlib: only with figures

    units = {"permeability": "m²", "sorptivity": "mm/min$^{0.5}$", "peak_stress": "Pa"}

    punit = next((r["unit"] for r in describe() if r["key"] == param), "")
    plot_calibration(
        out.with_suffix(".png"),
        evals,
        param + (f" ({punit})" if punit not in ("", "1") else ""),
        name,
        goal,
        x,
        units.get(name, ""),
        f"calibrate {param} on {name} = {goal:g}",
    )
    log(f"{param} = {x:.6g}: {name} = {best[1]:.6g} (target {goal:g}) -> {out} (plot {out.with_suffix('.png')})")
    return {
        "param": param,
        "value": x,
        "metric": name,
        "metric_value": best[1],
        "target": goal,
        "evaluations": evals,
        "config": str(out),
    }
