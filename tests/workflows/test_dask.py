"""Sweeps, suites and calibrations on a Dask cluster (an in-process LocalCluster of 2 worker
processes on the loopback address) give the numbers of the same work run in this process, bit
for bit: a task's result does not depend on where it ran."""

import json
from pathlib import Path

import pytest
import yaml

distributed = pytest.importorskip("distributed")

from dempore_warp.cli import main  # noqa: E402
from dempore_warp.sweep import sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
QUIET = lambda *a, **k: None  # noqa: E731
UNIAXIAL = [
    "specimen.n_spheres=40",
    "specimen.width=2.5e-3",
    "specimen.height=2.5e-3",
    "dem.dt=2.5e-8",
    "uniaxial.strain_rate=10",
    "uniaxial.record_every=100",
    "uniaxial.max_strain=0.02",
]
CAPILLARY = [
    "specimen.n_spheres=60",
    "specimen.width=3e-3",
    "specimen.height=3e-3",
    "output.vtk=false",
    "output.figures=false",
    "capillary.sorptivity_test=false",
    "capillary.duration=1",
    "capillary.samples=4",
    "capillary.map_times=[1]",
]


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def _sets(items):
    return [a for s in items for a in ("--set", s)]


def _results(path):
    """sweep.json without what depends on where and how fast it ran."""
    res = json.loads(Path(path).read_text())
    return {k: v for k, v in res.items() if k not in ("wall_time_s", "specimen_steps_per_s", "ran_in")}


def test_uniaxial_sweep_batches_on_the_cluster_are_the_local_ones(client, tmp_path):
    """Two batched models (one a value of specimen.porosity, a key a batch may vary: --batch 1)
    as two Dask tasks, through the CLI and the scheduler's address: the same sweep.json."""
    args = [
        "sweep",
        str(CONFIGS / "uniaxial_mortar.yaml"),
        "--seeds",
        "1",
        "--param",
        "specimen.porosity=0.05,0.1",
        "--batch",
        "1",
        "--quiet",
    ] + _sets(UNIAXIAL)
    assert main(args + ["--out", str(tmp_path / "here")]) == 0
    assert main(args + ["--out", str(tmp_path / "dask"), "--scheduler", client.scheduler.address]) == 0
    here, there = _results(tmp_path / "here" / "sweep.json"), _results(tmp_path / "dask" / "sweep.json")
    assert there == here
    ran = [json.loads((tmp_path / d / "sweep.json").read_text())["ran_in"] for d in ("here", "dask")]
    assert ran == ["this process", f"Dask scheduler {client.scheduler.address}"]
    assert here["tasks"] == 2 and here["batch"] == 1
    assert [r["specimen.porosity"] for r in here["runs"]] == [0.05, 0.1]
    assert len({r["specimen_fingerprint"] for r in here["runs"]}) == 2  # two porosities, two packings
    assert all(r["peak_stress_Pa"] > 0 for r in here["runs"])
    assert (tmp_path / "dask" / "sweep.csv").read_text() == (tmp_path / "here" / "sweep.csv").read_text()


def test_capillary_sweep_runs_one_task_a_value(client, tmp_path):
    """The capillary test is not batched: each (value, seed) one run, in its own folder; the
    seed statistics are those of the rows (numpy)."""
    import numpy as np

    cfg = CONFIGS / "capillary_mortar.yaml"
    param = ("specimen.porosity", [0.05, 0.1])
    here = sweep(cfg, [1, 2], param, CAPILLARY, tmp_path / "here", log=QUIET)
    there = sweep(cfg, [1, 2], param, CAPILLARY, tmp_path / "dask", log=QUIET, scheduler=client)
    assert here["tasks"] == there["tasks"] == 4 and there["ran_in"].startswith("Dask cluster tcp://127.0.0.1:")
    assert there["runs"] == here["runs"] and there["stats"] == here["stats"]
    for d in ("here", "dask"):
        assert sorted(p.name for p in (tmp_path / d / "runs").iterdir()) == [
            "specimen.porosity=0.05_seed1",
            "specimen.porosity=0.05_seed2",
            "specimen.porosity=0.1_seed1",
            "specimen.porosity=0.1_seed2",
        ]
    for run in here["runs"]:
        s = json.loads(
            (
                tmp_path
                / "dask"
                / "runs"
                / f"specimen.porosity={run['specimen.porosity']:g}_seed{run['seed']}"
                / "summary.json"
            ).read_text()
        )
        assert s["absorbed_final_mm"] == run["absorbed_final_mm"] and s["porosity"] == run["porosity"]
    for st in here["stats"]:
        a = np.array(
            [r["absorbed_final_mm"] for r in here["runs"] if r["specimen.porosity"] == st["specimen.porosity"]]
        )
        assert st["absorbed_final_mm_mean"] == pytest.approx(a.mean(), rel=1e-12)
        assert st["absorbed_final_mm_std"] == pytest.approx(a.std(ddof=1), rel=1e-12)
    # more pore space, more liquid taken up in the same time
    assert here["stats"][1]["absorbed_final_mm_mean"] > here["stats"][0]["absorbed_final_mm_mean"]


def test_suite_on_the_cluster_writes_the_local_summary(client, tmp_path):
    """A suite's scene's variants as Dask tasks (the scheduler given by the suite's
    ``scheduler:`` key): the same suite_summary.json tables and run summaries."""
    tiny = {
        "specimen.n_spheres": 60,
        "specimen.width": 3e-3,
        "specimen.height": 3e-3,
        "capillary.sorptivity_test": False,
        "capillary.duration": 1.0,
        "capillary.samples": 4,
        "capillary.map_times": [1.0],
        "output.vtk": False,
        "output.figures": False,
    }
    suite = {
        "suite": "tiny",
        "scenes": [
            {
                "name": "gas",
                "target": "T13",
                "config": str(CONFIGS / "capillary_mortar.yaml"),
                "set": tiny,
                "variants": [
                    {"label": "3 %", "set": {"capillary.initial_saturation": 0.97}},
                    {"label": "30 %", "set": {"capillary.initial_saturation": 0.7}},
                ],
            }
        ],
    }
    here_yaml, dask_yaml = tmp_path / "here.yaml", tmp_path / "dask.yaml"
    here_yaml.write_text(yaml.safe_dump(suite))
    dask_yaml.write_text(yaml.safe_dump({**suite, "scheduler": client.scheduler.address}))
    assert main(["run", str(here_yaml), "--out", str(tmp_path / "here"), "--quiet"]) == 0
    assert main(["run", str(dask_yaml), "--out", str(tmp_path / "dask"), "--quiet"]) == 0
    a, b = (json.loads((tmp_path / d / "suite_summary.json").read_text()) for d in ("here", "dask"))
    assert b["cases"] == a["cases"] and b["targets"] == a["targets"] and b["scenes"] == a["scenes"]
    assert [r["target"] for r in a["targets"]] == ["T13"] or a["scenes"][0]["rows"]
    for sub in ("gas/3__", "gas/30__"):
        sa, sb = (json.loads((tmp_path / d / sub / "summary.json").read_text()) for d in ("here", "dask"))
        sa.pop("wall_time_s"), sb.pop("wall_time_s")
        assert sb == sa
    assert (tmp_path / "dask" / "gas" / "comparison.png").stat().st_size > 1000


def test_calibration_trials_on_the_cluster(client, tmp_path):
    """A single specimen's calibration: the bracket's ends run at once on the workers, brentq's
    steps one task each; the value and evaluations of the local run."""
    from dempore_warp.calibrate import calibrate

    base = tmp_path / "perm.yaml"
    raw = yaml.safe_load((CONFIGS / "permeability_p05.yaml").read_text())
    raw["specimen"].update(width=0.003, height=0.003, n_spheres=30)
    raw["network"].update(ch=1.0, hydraulic_geometry="midplane")  # h0 sets kappa in the midplane reading
    base.write_text(yaml.safe_dump(raw))
    kw = dict(param="network.h0", bracket=(0.5e-6, 4e-6), log=QUIET, rtol=0.02)
    here = calibrate(base, "permeability=1e-16", out=tmp_path / "here.yaml", **kw)
    there = calibrate(base, "permeability=1e-16", out=tmp_path / "dask.yaml", scheduler=client, **kw)
    assert there["value"] == here["value"] and there["evaluations"] == here["evaluations"]
    assert 0.5e-6 < here["value"] < 4e-6 and len(here["evaluations"]) > 3


def test_bad_scheduler_is_a_clear_error(tmp_path, capsys):
    from dempore_warp.cluster import Executor

    cfg = str(CONFIGS / "uniaxial_mortar.yaml")
    assert main(["sweep", cfg, "--scheduler", "somewhere:8786", "--out", str(tmp_path)]) == 2
    assert "--scheduler: got 'somewhere:8786'" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**yaml.safe_load(open(cfg)), "scheduler": "dask"}))
    assert main(["sweep", str(bad), "--out", str(tmp_path)]) == 2
    assert "config key 'scheduler'" in capsys.readouterr().err
    with pytest.raises(RuntimeError, match="no Dask scheduler answers"):
        Executor("tcp://127.0.0.1:9", connect_timeout=1)


def test_plan_tasks_groups_what_a_batch_may_not_vary():
    """A key a batched model may vary per specimen shares batches; any other key's values get
    batches of their own; a test that is not batched gets one task a specimen."""
    from dempore_warp.sweep import plan_tasks, sweep_configs

    raw = yaml.safe_load((CONFIGS / "uniaxial_mortar.yaml").read_text())
    shared, _ = sweep_configs(raw, CONFIGS, [1, 2, 3], ("dem.tensile_strength", [20e6, 30e6]))
    assert plan_tasks(shared) == ([[0, 1, 2, 3, 4, 5]], 6)
    assert plan_tasks(shared, "dem.tensile_strength", workers=2) == ([[0, 1, 2], [3, 4, 5]], 3)
    assert plan_tasks(shared, "dem.tensile_strength", batch=4) == ([[0, 1, 2, 3], [4, 5]], 4)
    own, labels = sweep_configs(raw, CONFIGS, [1, 2, 3], ("uniaxial.strain_rate", [1.0, 2.0]))
    assert [lab["uniaxial.strain_rate"] for lab in labels] == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    assert plan_tasks(own, "uniaxial.strain_rate") == ([[0, 1, 2], [3, 4, 5]], 6)
    assert plan_tasks(own, "uniaxial.strain_rate", batch=2) == ([[0, 1], [2], [3, 4], [5]], 2)
    cap, _ = sweep_configs(yaml.safe_load((CONFIGS / "capillary_mortar.yaml").read_text()), CONFIGS, [1, 2])
    assert plan_tasks(cap, batch=2, workers=2) == ([[0], [1]], 1)


def test_batched_calibration_rounds_on_the_cluster(client, tmp_path):
    """A seed-mean calibration's rounds split into batched models (--batch 4) on the workers:
    the value and every round's means of the same rounds run here."""
    from dempore_warp.calibrate import calibrate

    base = tmp_path / "perm.yaml"
    raw = yaml.safe_load((CONFIGS / "permeability_p05.yaml").read_text())
    raw["specimen"].update(width=0.003, height=0.003, n_spheres=30)
    raw["network"].update(ch=1.0, hydraulic_geometry="midplane")  # h0 sets kappa in the midplane reading
    base.write_text(yaml.safe_dump(raw))
    kw = dict(param="network.h0", bracket=(1e-6, 3e-6), log=QUIET, seeds=[1, 2], batch=4, rtol=0.05)
    here = calibrate(base, "permeability=3e-16", out=tmp_path / "here.yaml", **kw)
    there = calibrate(base, "permeability=3e-16", out=tmp_path / "dask.yaml", scheduler=client, **kw)
    assert there["value"] == here["value"] and there["evaluations"] == here["evaluations"]
    assert 1e-6 < here["value"] < 3e-6
