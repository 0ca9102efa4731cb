"""Up-front cost of a run: the fewest steps each stage can take and their wall time, from the
config (and a CSV specimen's radii) before any work starts.

Steps are lower bounds (the flow takes at least duration / dt_max implicit steps; the uniaxial
test max_strain / (strain_rate dt) DEM steps), and times use optimistic throughputs measured on
this code (``DEM_STEP``, ``FLOW_STEP``, ``GENERATION``; bench/dem.py, bench/flow.py,
bench/specimen.py), so the estimate is a floor of the real cost. A run whose floor exceeds
``LIMIT_S`` is refused with the numbers and the keys to change, unless the config says
``allow_long: true`` (``--set allow_long=true``). docs/checks.md lists every check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import ConfigError
from .dem.build import sphere_mass, worst_case_dt
from .packing_core import GROWTH_RANGE
from .specimen import pick_generator

LIMIT_S = 3600.0  # a run predicted to need more than this (at best) is refused without allow_long

# (seconds a step at least, seconds per sphere or VP and step): optimistic throughputs
DEM_STEP = {"cpu": (2e-5, 5e-8), "cuda": (1e-5, 5e-10)}
FLOW_STEP = {"cpu": (1e-3, 5e-6), "cuda": (5e-3, 5e-8)}
GENERATION = (2e-3, 0.45)  # exact generator: s per sphere at 400 spheres, exponent of the L-BFGS-B iterations' growth
SCALABLE_GENERATION = 3e-4  # scalable generator: s per sphere (6.3 s at 1e4, 50 s at 1e5: docs/performance.md)
PERMEABILITY_STEPS = 10  # implicit steps a permeability run takes to confirm its steady state, at least
CALIBRATE_EVALS = 4  # runs of a calibration at least: its bracket's two ends and two root steps
VP_PER_SPHERE = 2.0  # a Delaunay network has about two triangles a sphere
RELAX_CHUNK = 100  # quasi_static: DEM steps of one relaxation at least (Skeleton's chunk)


@dataclass
class Stage:
    """One stage of a run: its fewest steps (None: not a stepped stage), their wall time and the
    config keys (with their values) that set them."""

    name: str
    steps: float | None
    seconds: float
    keys: dict


def _kind(device):
    return "cuda" if str(device).startswith("cuda") else "cpu"


def _per_step(table, device, count):
    floor, per = table[_kind(device)]
    return max(floor, per * count)


def dem_dt(cfg, packing=None):
    """The DEM time step the run will take: dem.dt, or dt_safety x the worst-case bound of the
    smallest sphere (dem/build.py): a CSV's own, else d_min / 2 times the generator's growth
    factor estimate (or itz_d / 2)."""
    if cfg.dem.dt is not None:
        return float(cfg.dem.dt)
    sc = cfg.specimen
    if packing is not None:
        r = float(np.min(packing.r))
    else:  # the generator's growth factor when the discs do not overlap (specimen.py, step 4)
        mean_r2 = (sc.d_min**2 + sc.d_min * sc.d_max + sc.d_max**2) / 12.0
        covered = sc.n_spheres * math.pi * mean_r2 / (sc.width * sc.height)
        g = min(max(math.sqrt((1.0 - sc.porosity) / covered), GROWTH_RANGE[0]), GROWTH_RANGE[1])
        r = 0.5 * g * sc.d_min
        if sc.kind == "itz":
            r = min(r, 0.5 * sc.itz_d)
    r = np.array([r])
    return cfg.dem.dt_safety * worst_case_dt(r, sphere_mass(r, cfg.dem.density), cfg.dem.young_modulus)


def estimate(cfg, packing=None):
    """The stages of a run (list of Stage) with their fewest steps and wall time."""
    sc, dev = cfg.specimen, cfg.device
    n = packing.n if packing is not None else sc.n_spheres
    n_vp = VP_PER_SPHERE * n
    stages = []
    if packing is None and not sc.file:
        if pick_generator(sc.generator, n) == "scalable":
            seconds = SCALABLE_GENERATION * n
        else:
            coef, expo = GENERATION
            seconds = coef * n * (n / 400.0) ** expo
        stages.append(Stage("specimen generation", None, seconds, {"specimen.n_spheres": sc.n_spheres}))
    dt = dem_dt(cfg, packing)
    dt_key = {"dem.dt": cfg.dem.dt} if cfg.dem.dt is not None else {"dem.dt": None, "dem.dt_safety": cfg.dem.dt_safety}

    def dem(name, steps, keys):
        stages.append(Stage(name, steps, steps * _per_step(DEM_STEP, dev, n), {**dt_key, **keys}))

    def flow(name, duration, dt_max, keys):
        steps = math.ceil(duration / dt_max)
        stages.append(Stage(name, steps, steps * _per_step(FLOW_STEP, dev, n_vp), keys))
        return steps

    if cfg.test == "uniaxial":
        uc = cfg.uniaxial
        dem(
            "uniaxial compression",
            math.ceil(uc.max_strain / (uc.strain_rate * dt)) + uc.settle_steps,
            {"uniaxial.strain_rate": uc.strain_rate, "uniaxial.max_strain": uc.max_strain},
        )
    elif cfg.test == "permeability":
        n_ch = len(cfg.network.ch) if isinstance(cfg.network.ch, list) else 1
        steps = PERMEABILITY_STEPS * n_ch
        stages.append(
            Stage("permeability flow", steps, steps * _per_step(FLOW_STEP, dev, n_vp), {"network.ch": cfg.network.ch})
        )
    elif cfg.test == "sorptivity" and cfg.flow.scheme == "implicit":
        flow(
            "sorptivity flow",
            cfg.sorptivity.duration,
            cfg.flow.dt_max,
            {"flow.dt_max": cfg.flow.dt_max, "sorptivity.duration": cfg.sorptivity.duration},
        )
    elif cfg.test == "capillary":
        cc, mc, lc = cfg.capillary, cfg.mechanics, cfg.load
        if cc.sorptivity_test and cfg.flow.scheme == "implicit":
            flow(
                "sorptivity stage",
                cfg.sorptivity.duration,
                cc.sorptivity_dt_max,
                {"capillary.sorptivity_dt_max": cc.sorptivity_dt_max, "sorptivity.duration": cfg.sorptivity.duration},
            )
        if lc.stress > 0:
            strain = lc.stress / cfg.dem.young_modulus  # the specimen is stiffer than its contacts
            dem(
                "plate preload",
                math.ceil(strain / (lc.strain_rate * dt)),
                {"load.stress": lc.stress, "load.strain_rate": lc.strain_rate},
            )
        if cfg.flow.scheme == "implicit":
            steps = flow(
                "capillary flow",
                cc.duration,
                cfg.flow.dt_max,
                {"flow.dt_max": cfg.flow.dt_max, "capillary.duration": cc.duration},
            )
            if mc.mode == "quasi_static":
                dem(
                    "quasi-static relaxations",
                    steps * RELAX_CHUNK,
                    {"mechanics.mode": mc.mode, "flow.dt_max": cfg.flow.dt_max},
                )
        if mc.mode == "dynamic":
            dem(
                "dynamic DEM",
                math.ceil(cc.duration / dt),
                {"mechanics.mode": mc.mode, "capillary.duration": cc.duration},
            )
    return stages


def _fmt_time(s):
    if s < 120:
        return f"{s:.3g} s"
    if s < 7200:
        return f"{s / 60:.3g} min"
    if s < 2 * 86400:
        return f"{s / 3600:.3g} h"
    return f"{s / 86400:.3g} days"


def check_runs(cfgs, what, keys, runs_each=1, workers=1, log=None):
    """Refuse (ConfigError) a sweep or calibration whose runs (``cfgs``, each taken ``runs_each``
    times at least, shared by ``workers`` processes) are predicted to exceed LIMIT_S together,
    naming the count, the cost of one run and ``keys`` (what to change), unless the first
    config's ``allow_long``; returns the predicted seconds."""
    each = [sum(s.seconds for s in estimate(c)) for c in cfgs]
    total = runs_each * sum(each) / max(int(workers), 1)
    if total <= LIMIT_S or not cfgs:
        return total
    msg = (
        f"predicted cost of the {what} on {cfgs[0].device}: about {_fmt_time(total)} at best "
        f"({runs_each * len(cfgs)} runs, the longest about {_fmt_time(max(each))} at best"
        f"{f', in {workers} processes' if workers > 1 else ''}), more than the {_fmt_time(LIMIT_S)} a run may "
        f"take without asking; change {keys}, or set allow_long: true (--set allow_long=true) to run it anyway"
    )
    if cfgs[0].allow_long:
        if log is not None:
            log(f"warning: {msg.split(', more than')[0]} (allow_long: true)")
        return total
    raise ConfigError(msg)


def check_cost(cfg, packing=None, log=None):
    """Refuse (ConfigError) a run whose predicted cost exceeds LIMIT_S, naming the stages, their
    steps and times and the keys to change, unless ``allow_long``; returns the stages."""
    stages = estimate(cfg, packing)
    total = sum(s.seconds for s in stages)
    if total <= LIMIT_S:
        return stages
    worst = sorted(stages, key=lambda s: -s.seconds)
    lines = []
    for s in worst:
        if s.seconds < 0.01 * total:
            continue
        steps = f"at least {s.steps:.3g} steps, " if s.steps is not None else ""
        keys = ", ".join(
            f"{k} = null" if v is None else f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v:g}"
            for k, v in s.keys.items()
        )
        lines.append(f"{s.name}: {steps}about {_fmt_time(s.seconds)} at best ({keys})")
    msg = (
        f"predicted cost on {cfg.device}: about {_fmt_time(total)} at best, more than the {_fmt_time(LIMIT_S)} "
        f"a run may take without asking: "
        + "; ".join(lines)
        + f"; change {', '.join(worst[0].keys)}, or set allow_long: true (--set allow_long=true) to run it anyway"
    )
    if cfg.allow_long:
        if log is not None:
            log(f"warning: {msg.split(': ', 1)[0]} (allow_long: true): " + "; ".join(lines))
        return stages
    raise ConfigError(msg)
