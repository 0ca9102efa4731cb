"""Calibration: find the value of one config key that makes a test hit a target number.

``python -m dempore_warp calibrate CONFIG --target permeability=4e-16 [--param network.ch]``
(or ``--target sorptivity=0.405``). The metric of the config's specimen is evaluated at trial
values of the parameter, and a bracketing root finder (scipy ``brentq``) solves
log(metric(x)) = log(target) in log x. The bracket is ``--bracket LO,HI`` or a default around
the start value; when the target is not bracketed, a log-spaced scan of the bracket looks for a
sign change, and if there is none the command stops and reports the metric's range.
The calibrated config (the input YAML with the key set) is written atomically.
"""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import brentq

from .config import ConfigError, apply_override, config_from_dict, config_to_dict

METRICS = {"permeability": "permeability_m2 of one steady Darcy run",
           "sorptivity": "sorptivity_mm_per_sqrt_min of the sorptivity test"}
DEFAULT_BRACKET = {"network.ch": (0.25, 100.0)}


def _metric(cfg, name, packing, log):
    if name == "permeability":
        from .driver import single_ch
        from .experiments.permeability import steady_permeability

        cfg.test = "permeability"
        res, _ = steady_permeability(cfg, packing, single_ch(cfg), log=lambda *a, **k: None)
        return res["permeability_m2"]
    from .experiments.sorptivity import run_sorptivity

    cfg.test = "sorptivity"
    summary, _, _ = run_sorptivity(cfg, packing, log=lambda *a, **k: None)
    return summary["sorptivity_mm_per_sqrt_min"]


def _get(d, dotted):
    node = d
    for k in dotted.split("."):
        node = node[k]
    return node


def calibrate(config_path, target, param="network.ch", bracket=None, overrides=(), out=None, log=print,
              rtol=1e-3, scan=9):
    """Solve metric(param) = value; returns a dict with the value found, the metric there, the
    evaluations, and the path of the calibrated config."""
    name, sep, text = target.partition("=")
    if not sep or name not in METRICS:
        raise ConfigError(f"--target {target!r}: expected NAME=VALUE with NAME one of {', '.join(METRICS)}")
    try:
        goal = float(text)
    except ValueError:
        raise ConfigError(f"--target {target!r}: {text!r} is not a number") from None
    if not goal > 0:
        raise ConfigError(f"--target {target!r}: the target must be > 0")
    raw = yaml.safe_load(Path(config_path).read_text()) or {}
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
        raise ConfigError(f"network.ch is the sweep {cfg0.network.ch}: calibrating {param} needs one value, "
                          f"e.g. --set network.ch={cfg0.network.ch[0]:g}")
    if not isinstance(x0, (int, float)) or isinstance(x0, bool) or not x0 > 0:
        raise ConfigError(f"--param {param!r}: needs a positive number to calibrate, got {x0!r}")
    lo, hi = bracket or DEFAULT_BRACKET.get(param, (x0 / 20.0, x0 * 20.0))
    if not 0 < lo < hi:
        raise ConfigError(f"--bracket {lo},{hi}: need 0 < LO < HI")
    from .driver import make_packing

    packing = make_packing(cfg0.specimen)
    evals = []
    t0 = time.perf_counter()

    cache = {}  # brentq evaluates its bracket ends again: each run once

    def f(u):
        if u in cache:
            return cache[u]
        x = math.exp(u)
        trial = copy.deepcopy(raw)
        apply_override(trial, f"{param}={x!r}")
        cfg = config_from_dict(trial, base_dir=base_dir)
        val = _metric(cfg, name, packing, log)
        evals.append((x, val))
        log(f"  {param} = {x:.6g}: {name} = {val:.6g} (target {goal:.6g})")
        if not (np.isfinite(val) and val > 0):
            raise RuntimeError(f"calibrate: {name} is {val} at {param} = {x:.6g}")
        cache[u] = math.log(val) - math.log(goal)
        return cache[u]

    a, b = math.log(lo), math.log(hi)
    fa, fb = f(a), f(b)
    if fa * fb > 0:
        us = np.linspace(a, b, scan)[1:-1]
        found = False
        prev_u, prev_f = a, fa
        for u in us:
            fu = f(u)
            if prev_f * fu <= 0:
                a, fa, b, fb, found = prev_u, prev_f, u, fu, True
                break
            prev_u, prev_f = u, fu
        if not found:
            vals = [v for _, v in evals]
            raise RuntimeError(f"calibrate: {name} = {goal:g} is not reached for {param} in [{lo:g}, {hi:g}]: "
                               f"the metric spans {min(vals):.4g} .. {max(vals):.4g}; try another --param or "
                               f"--bracket")
    u = brentq(f, a, b, xtol=rtol, rtol=1e-12, maxiter=60) if fa * fb < 0 else (a if fa == 0 else b)
    x = math.exp(u)
    best = min(evals, key=lambda e: abs(math.log(e[1] / goal)))
    out = Path(out) if out else Path(config_path).with_name(Path(config_path).stem + ".calibrated.yaml")
    result = copy.deepcopy(raw)
    apply_override(result, f"{param}={float(f'{x:.6g}')!r}")
    header = (f"# calibrated by `python -m dempore_warp calibrate {config_path} --target {target} --param {param}`\n"
              f"# {param} = {x:.6g} gives {name} = {best[1]:.6g} (target {goal:g}); {len(evals)} evaluations in "
              f"{time.perf_counter() - t0:.1f} s\n")
    from .output import atomic_path

    with atomic_path(out) as tmp:
        tmp.write_text(header + yaml.safe_dump(result, sort_keys=False))
    log(f"{param} = {x:.6g}: {name} = {best[1]:.6g} (target {goal:g}) -> {out}")
    return {"param": param, "value": x, "metric": name, "metric_value": best[1], "target": goal,
            "evaluations": evals, "config": str(out)}

