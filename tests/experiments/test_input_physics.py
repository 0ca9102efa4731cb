"""Physically impossible or absurd inputs stop with a message naming the key or file and the
numbers: a plate load above the specimen's strength (against the uniaxial peak of the same
packing), packings no test can use (CSV or generated), porosities the generator cannot reach,
and runs whose predicted cost is absurd or whose flow step collapses."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dempore_warp.config import load_config
from dempore_warp.driver import make_packing
from dempore_warp.specimen import check_geometry, generate_specimen, load_csv, save_csv

QUIET = dict(log=lambda *a, **k: None)
ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- plate load
def test_preload_loads_every_sphere_and_fails_at_the_uniaxial_peak(tiny_capillary):
    """The preload of a coupled run closes the plates on every sphere (the spheres held during
    the flow are let go): a load above the strength stops naming the peak, which is the
    uniaxial test's peak of the same packing at the same strain rate (both plates moving)."""
    from dempore_warp.coupling.skeleton import Skeleton
    from dempore_warp.experiments.uniaxial import run_uniaxial

    rate = 10.0
    cfg = tiny_capillary.config(["mechanics.mode=quasi_static"])
    pk = make_packing(cfg.specimen)
    sk = Skeleton(cfg, pk)
    assert sk.n_held > 0  # the tiny specimen has held spheres
    with pytest.raises(
        RuntimeError,
        match=r"load\.stress = 1e\+09 Pa cannot be held: the specimen failed.*"
        r"peak of (\S+) Pa",
    ) as exc:
        sk.preload(1e9, rate, **QUIET)
    peak = float(re.search(r"peak of (\S+) Pa", str(exc.value)).group(1))
    ucfg = load_config(
        "configs/uniaxial_mortar.yaml",
        [
            "specimen.file=null",
            "specimen.n_spheres=80",
            "specimen.width=4e-3",
            "specimen.height=4e-3",
            "dem.depth_rule=mean_radius",
            f"dem.bond_range={cfg.dem.bond_range}",
            "dem.dt=null",
            f"uniaxial.strain_rate={rate}",
            "uniaxial.moving_plate=both",
            "output.figures=false",
        ],
    )
    assert make_packing(ucfg.specimen).x.tolist() == pk.x.tolist()  # the same packing
    u, _, _, _ = run_uniaxial(ucfg, pk, **QUIET)
    assert peak == pytest.approx(u["peak_stress_Pa"], rel=0.03)


def test_held_load_leaves_the_held_spheres_where_the_load_put_them(tiny_capillary):
    """After a load the specimen carries, the spheres held during the flow are picked from the
    loaded state: the ones held before the load moved with the plates."""
    from dempore_warp.coupling.skeleton import Skeleton

    cfg = tiny_capillary.config(["mechanics.mode=quasi_static"])
    pk = make_packing(cfg.specimen)
    sk = Skeleton(cfg, pk)
    held0 = sk._free_inv[0].copy()
    x0, y0 = sk.centres()
    sk.preload(10e6, 2.0, **QUIET)
    x1, y1 = sk.centres()
    moved = np.hypot(x1 - x0, y1 - y0)
    assert np.all(moved[held0] > 0.1 * np.median(moved))
    held1 = sk._free_inv[0] if sk._free_inv is not None else np.zeros(pk.n, bool)
    assert sk.n_held == int(held1.sum())
    inv_mass = sk.m.inv_mass.numpy()
    assert np.all(inv_mass[held1] == 0) and np.all(inv_mass[~held1 & (pk.clump < 0)] > 0)


# ----------------------------------------------------------------------------- geometry
@pytest.fixture(scope="module")
def shipped():
    return load_csv(ROOT / "configs" / "specimens" / "mortar_seed1.csv", width=0.01, height=0.01)


def _edited(p, **changes):
    q = load_csv.__globals__["Packing"](
        p.x.copy(), p.y.copy(), p.r.copy(), p.phase.copy(), p.clump.copy(), p.width, p.height
    )
    for name, (k, v) in changes.items():
        getattr(q, name)[k] = v
    return q


@pytest.mark.parametrize(
    "change,match",
    [
        (dict(x=(0, 1e-4)), r"sphere 0 \(CSV line 2\).*crosses a wall .* by 0\.000181 m"),
        (dict(x=(3, -2e-3)), r"sphere 3 \(CSV line 5\).*centre is not strictly inside the box \[0, 0\.01\]"),
        (dict(y=(7, 0.0105)), r"sphere 7 .*not strictly inside"),
        (dict(r=(2, 0.0)), r"sphere 2 .*radius must be > 0"),
        (dict(x=(9, np.nan)), r"sphere 9 .*not finite"),
    ],
)
def test_geometry_check_names_the_sphere_and_the_rule(shipped, change, match):
    check_geometry(shipped, "f.csv")  # the shipped packing passes
    q = _edited(shipped, **change)
    with pytest.raises(ValueError, match=r"^f\.csv: " + match):
        check_geometry(q, "f.csv")


def test_geometry_check_refuses_duplicates_and_too_few_spheres(shipped):
    q = _edited(shipped, x=(11, shipped.x[4]), y=(11, shipped.y[4]))
    with pytest.raises(ValueError, match=r"sphere 11 \(CSV line 13\).*same centre as sphere 4 \(CSV line 6\)"):
        check_geometry(q, "f.csv")
    few = load_csv.__globals__["Packing"](
        shipped.x[:3], shipped.y[:3], shipped.r[:3], shipped.phase[:3], shipped.clump[:3], 0.01, 0.01
    )
    with pytest.raises(ValueError, match=r"3 sphere\(s\); a test needs at least 4"):
        check_geometry(few, "f.csv")


def test_every_test_gets_the_check_from_a_csv_file(tmp_path, shipped):
    """A CSV whose disc pokes out of the box stops every test before any work, naming the file."""
    bad = _edited(shipped, y=(0, 0.01 - 1e-4))
    path = tmp_path / "bad.csv"
    save_csv(bad, path)
    for config in ("uniaxial_mortar", "permeability_p05", "sorptivity_mortar", "capillary_mortar"):
        cfg = load_config(f"configs/{config}.yaml", [f"specimen.file={path}"])
        with pytest.raises(ValueError, match=rf"specimen\.file '{re.escape(str(path))}': sphere 0 .*crosses a wall"):
            make_packing(cfg.specimen)


def test_cli_stops_a_bad_csv_without_a_traceback(tmp_path, shipped):
    path = tmp_path / "one.csv"
    save_csv(
        load_csv.__globals__["Packing"](
            shipped.x[:1], shipped.y[:1], shipped.r[:1], shipped.phase[:1], shipped.clump[:1], 0.01, 0.01
        ),
        path,
    )
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "dempore_warp",
            "run",
            "configs/uniaxial_mortar.yaml",
            "--set",
            f"specimen.file={path}",
            "--out",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 1
    assert "one.csv" in out.stderr and "a test needs at least 4" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run" / "summary.json").exists()


# ----------------------------------------------------------------------------- porosity
def test_porosity_above_the_reach_of_the_diameters_stops_up_front():
    """0.999 would need the radii shrunk 30 x: refused before any relaxation, with the bound
    1 - 0.5^2 x (disc area / box area) (discs that small do not overlap: exact)."""
    with pytest.raises(ValueError, match=r"specimen\.porosity': got 0\.999.*reachable: at most (\S+);") as exc:
        generate_specimen("mortar", seed=1, n_spheres=400, porosity=0.999)
    bound = float(re.search(r"at most (\S+);", str(exc.value)).group(1))
    r0 = np.random.default_rng(1).uniform(0.25e-3, 0.75e-3, 400) / 2  # the generator's first draw
    assert bound == pytest.approx(1 - 0.5**2 * np.pi * np.sum(r0**2) / 1e-4, abs=1e-4)


def test_porosity_below_the_reach_of_the_diameters_stops_with_the_range():
    with pytest.raises(ValueError, match=r"specimen\.porosity': got 1e-06.*reachable: (\S+) to (\S+);") as exc:
        generate_specimen("mortar", seed=1, width=3e-3, height=3e-3, n_spheres=40, porosity=1e-6)
    lo, hi = map(float, re.search(r"reachable: (\S+) to (\S+);", str(exc.value)).groups())
    assert 0.0 < lo < 0.1 < hi < 1.0
    # the lower end is reachable: a porosity just above it is generated
    p = generate_specimen("mortar", seed=1, width=3e-3, height=3e-3, n_spheres=40, porosity=lo + 0.01)
    assert p.info["porosity_estimate"] == pytest.approx(lo + 0.01, abs=5e-3)


# ----------------------------------------------------------------------------- cost
ABSURD = [
    ("uniaxial_mortar", ["dem.dt=1e-12"], r"uniaxial compression: at least 2e\+10 steps.*dem\.dt = 1e-12"),
    ("sorptivity_mortar", ["flow.dt_max=1e-9"], r"sorptivity flow: at least 9e\+10 steps.*flow\.dt_max = 1e-09"),
    ("capillary_mortar", ["mechanics.mode=dynamic"], r"dynamic DEM: at least .* steps.*mechanics\.mode = 'dynamic'"),
    ("capillary_mortar", ["load.stress=10e6", "dem.dt=1e-12"], r"plate preload: at least 5\.95e\+08 steps"),
]


@pytest.mark.parametrize("config,overrides,match", ABSURD)
def test_absurd_cost_is_refused_up_front_with_the_numbers_and_keys(tmp_path, config, overrides, match):
    from dempore_warp.config import ConfigError
    from dempore_warp.driver import run_case

    cfg = load_config(f"configs/{config}.yaml", overrides + [f"output.dir={tmp_path / 'run'}"])
    with pytest.raises(
        ConfigError,
        match=r"^predicted cost on cpu: about .* at best, more than the 60 min .*" + match + r".*set allow_long: true",
    ):
        run_case(cfg, **QUIET)
    assert not (tmp_path / "run").exists()  # nothing made, nothing written


def test_cost_floor_of_the_uniaxial_test_is_its_step_count():
    """max_strain / (strain_rate dt) DEM steps at the optimistic per-step time."""
    from dempore_warp.cost import DEM_STEP, estimate

    cfg = load_config("configs/uniaxial_mortar.yaml", ["dem.dt=2e-8", "uniaxial.max_strain=0.01"])
    (stage,) = [s for s in estimate(cfg) if s.name == "uniaxial compression"]
    assert stage.steps == 500000
    assert stage.seconds == pytest.approx(500000 * max(DEM_STEP["cpu"][0], DEM_STEP["cpu"][1] * 400))


def test_generation_cost_follows_the_generator_the_sphere_count_picks():
    """The exact generator's floor grows faster than linearly, the scalable one's linearly."""
    from dempore_warp.cost import GENERATION, SCALABLE_GENERATION, estimate
    from dempore_warp.specimen import EXACT_MAX_SPHERES

    def generation(n):
        cfg = load_config("configs/uniaxial_mortar.yaml", [f"specimen.n_spheres={n}"])
        return next(s.seconds for s in estimate(cfg) if s.name == "specimen generation")

    assert generation(400) == pytest.approx(GENERATION[0] * 400)
    n = EXACT_MAX_SPHERES
    assert generation(n) == pytest.approx(GENERATION[0] * n * (n / 400) ** GENERATION[1])
    assert generation(100000) == pytest.approx(SCALABLE_GENERATION * 100000)


def test_a_sweep_and_a_calibration_whose_runs_add_up_past_the_limit_are_refused(tmp_path):
    """Each run is below the limit; their count (x the calibration's fewest evaluations) is not."""
    from dempore_warp.calibrate import calibrate
    from dempore_warp.config import ConfigError
    from dempore_warp.cost import CALIBRATE_EVALS, LIMIT_S, check_runs, estimate
    from dempore_warp.sweep import sweep

    one = sum(s.seconds for s in estimate(load_config("configs/uniaxial_mortar.yaml")))
    seeds = list(range(1, int(LIMIT_S / one) + 2))
    with pytest.raises(ConfigError, match=rf"sweep on cpu: .*{len(seeds)} runs.*change --seeds or --param"):
        sweep("configs/uniaxial_mortar.yaml", seeds, out=tmp_path / "sweep", **QUIET)
    assert not (tmp_path / "sweep").exists()
    with pytest.raises(ConfigError, match=rf"calibration on cpu: .*{CALIBRATE_EVALS} runs"):
        calibrate(
            "configs/sorptivity_mortar.yaml",
            "sorptivity=0.4",
            param="flow.pc_prefactor",
            overrides=["flow.dt_max=2e-4"],
            out=tmp_path / "cal.yaml",
            **QUIET,
        )
    assert not (tmp_path / "cal.yaml").exists()
    # the total is the runs' floors added up and shared by the workers
    cfg = load_config("configs/uniaxial_mortar.yaml")
    assert check_runs([cfg] * 3, "sweep", "--seeds", workers=3) == pytest.approx(one)


def test_allow_long_runs_an_absurd_config_with_a_warning():
    from dempore_warp.cost import check_cost

    lines = []
    cfg = load_config("configs/uniaxial_mortar.yaml", ["dem.dt=1e-12", "allow_long=true"])
    stages = check_cost(cfg, log=lines.append)
    assert stages and len(lines) == 1 and lines[0].startswith("warning: predicted cost on cpu")


def test_cli_refuses_an_absurd_run_without_a_traceback(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "dempore_warp",
            "run",
            "configs/sorptivity_mortar.yaml",
            "--set",
            "flow.dt_max=1e-9",
            "--out",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert out.returncode in (1, 2)
    assert "flow.dt_max" in out.stderr and "allow_long" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run").exists()


# ----------------------------------------------------------------------------- collapsing steps
SORP_TINY = ["specimen.n_spheres=40", "specimen.width=3e-3", "specimen.height=3e-3", "output.figures=false"]


def test_collapsing_implicit_step_stops_naming_the_vp_channel_and_quantity():
    """flow.ds_max = 1e-7 holds every implicit step to a saturation change that the 90 s of the
    run cannot afford: the run stops once a window of trial steps shows it, naming the quantity,
    the VP and the channel."""
    from dempore_warp.experiments.sorptivity import run_sorptivity
    from dempore_warp.flow.explicit import FlowDiverged

    cfg = load_config("configs/sorptivity_mortar.yaml", SORP_TINY + ["flow.ds_max=1e-7"])
    with pytest.raises(
        FlowDiverged,
        match=r"flow step size collapsed at t = .*: the last 400 trial steps .* the "
        r"90 s of the run would take more than 1e\+07 steps; the steps are limited "
        r"by .*; VP \d+ changed its saturation most .*; channel \d+ \(VPs \d+-\d+, "
        r"aperture .* m.*\).*flow\.ds_max",
    ):
        run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)


def test_explicit_scheme_over_a_long_run_stops_before_stepping():
    from dempore_warp.experiments.sorptivity import run_sorptivity
    from dempore_warp.flow.explicit import FlowDiverged

    cfg = load_config("configs/sorptivity_mortar.yaml", SORP_TINY + ["flow.scheme=explicit"])
    with pytest.raises(
        FlowDiverged,
        match=r"explicit stability bound .* dt = .* s, so the 90 s of the run need "
        r".* steps.*flow\.scheme: implicit",
    ):
        run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)
    # a short window is fine, and allow_long lifts the stop
    cfg = load_config(
        "configs/sorptivity_mortar.yaml",
        SORP_TINY
        + [
            "flow.scheme=explicit",
            "allow_long=true",
            "sorptivity.duration=2e-7",
            "sorptivity.samples=4",
            "sorptivity.map_times=[2e-7]",
        ],
    )
    s, _, _ = run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)
    assert s["status"] == "completed"
