"""End to end, as a user runs it: the CLI on a small specimen, its files, determinism, errors."""

import json

import h5py
import numpy as np
import pytest

from dempore_warp.cli import main
from dempore_warp.output import read_config_from_hdf5

KEYS = [
    "case",
    "test",
    "device",
    "precision",
    "seed",
    "n_spheres",
    "porosity",
    "peak_stress_Pa",
    "strain_at_peak",
    "youngs_modulus_Pa",
    "broken_bonds_at_peak",
    "broken_bonds_end",
    "steps",
    "wall_time_s",
    "particle_steps_per_s",
    "dempore_warp_version",
]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, small_uniaxial):
    return small_uniaxial.run(tmp_path_factory.mktemp("cli"), "a", ["output.vtk=true"])


def test_run_writes_summary_hdf5_and_figures(small_run):
    summary = json.loads((small_run / "summary.json").read_text())
    assert set(KEYS) <= set(summary)
    assert summary["test"] == "uniaxial" and summary["n_spheres"] == 64 and summary["device"] == "cpu"
    assert summary["peak_stress_Pa"] > 1e6 and 0 < summary["strain_at_peak"] < 0.02
    assert summary["broken_bonds_end"] >= summary["broken_bonds_at_peak"] > 0
    assert abs(summary["porosity"] - 0.05) < 0.005
    cfg = read_config_from_hdf5(small_run / "results.h5")
    with h5py.File(small_run / "results.h5") as f:
        assert cfg["specimen"]["n_spheres"] == 64 and cfg["dem"]["young_modulus"] == 16.8e9
        assert f.attrs["dempore_warp_version"] == summary["dempore_warp_version"]
        stress, balanced = f["curve/stress"][()], f["curve/balanced"][()]
        assert stress[balanced].max() == pytest.approx(summary["peak_stress_Pa"])
        i_peak = int(np.argmax(np.where(balanced, stress, -np.inf)))
        loaded = stress[:i_peak] > 0.1 * stress[i_peak]
        assert balanced[:i_peak][loaded].all(), "loading is quasi-static up to the peak"
        snaps = list(f["snapshots"])
        assert len(snaps) >= 3 and "contact_state" in f["snapshots"][snaps[-1]]
        assert np.all(np.isfinite(f["snapshots"][snaps[-1]]["x"][()]))
    for png in ("specimen.png", "stress_strain.png", "cracks.png"):
        assert (small_run / png).stat().st_size > 10_000
    assert not list(small_run.glob(".*.tmp")), "no temporary files left behind"
    pvd = (small_run / "vtk" / "spheres.pvd").read_text()
    import pyvista as pv

    first = pv.read(small_run / "vtk" / "spheres_000.vtp")
    assert first.n_points == 64 and pvd.count('part="0"') == len(snaps) == pvd.count('part="3"')
    with h5py.File(small_run / "results.h5") as f:
        np.testing.assert_array_equal(first["radius"], f["specimen/r"][()])
        np.testing.assert_allclose(first.points[:, 0], f["snapshots"][snaps[0]]["x"][()])


def test_same_seed_identical_result(small_run, tmp_path, small_uniaxial):
    again = small_uniaxial.run(tmp_path, "b")
    with h5py.File(small_run / "results.h5") as a, h5py.File(again / "results.h5") as b:
        np.testing.assert_array_equal(a["curve/stress"][()], b["curve/stress"][()])
        np.testing.assert_array_equal(a["curve/broken_bonds"][()], b["curve/broken_bonds"][()])


def test_specimen_csv_round_trip_runs_the_same(small_run, tmp_path, small_uniaxial):
    csv = tmp_path / "packing.csv"
    assert (
        main(
            ["specimen", "configs/uniaxial_mortar.yaml", "--quiet", "--out", str(csv)]
            + sum((["--set", s] for s in small_uniaxial.overrides), [])
        )
        == 0
    )
    assert csv.read_text().splitlines()[0] == "x,y,r,phase,clump"
    from_file = small_uniaxial.run(tmp_path, "c", [f"specimen.file={csv}"])
    a = json.loads((small_run / "summary.json").read_text())
    b = json.loads((from_file / "summary.json").read_text())
    assert a["peak_stress_Pa"] == b["peak_stress_Pa"] and a["steps"] == b["steps"]


@pytest.mark.parametrize(
    "bad, words",
    [
        ("dem.youngs_modulus=1e9", ["dem.youngs_modulus", "did you mean"]),
        ("specimen.d_min=-1", ["specimen.d_min", "-1"]),
        ("specimen.porosity=1.5", ["specimen.porosity", "1.5", "(0, 1)"]),
        ("specimen.file=/nonexistent/packing.csv", ["specimen.file", "/nonexistent/packing.csv"]),
        ("dem.dt=abc", ["dem.dt", "abc"]),
    ],
)
def test_bad_config_stops_before_any_work(tmp_path, capsys, bad, words):
    out = tmp_path / "never"
    assert main(["run", "configs/uniaxial_mortar.yaml", "--out", str(out), "--set", bad]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err
    assert not out.exists()


def test_interrupted_run_leaves_valid_files(tmp_path, monkeypatch, small_uniaxial):
    """Ctrl-C mid-run: exit code 130, complete files that say so, no temporary leftovers."""
    from dempore_warp.dem import step

    calls = {"n": 0}
    original = step.DemRunner.advance

    def advance(self, n_chunks=1):
        calls["n"] += 1
        if calls["n"] > 50:
            raise KeyboardInterrupt
        return original(self, n_chunks)

    monkeypatch.setattr(step.DemRunner, "advance", advance)
    out = tmp_path / "int"
    args = ["run", "configs/uniaxial_mortar.yaml", "--quiet", "--out", str(out)] + sum(
        (["--set", s] for s in small_uniaxial.overrides), []
    )
    assert main(args) == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["steps"] == 50 * 100
    with h5py.File(out / "results.h5") as f:
        assert len(f["curve/stress"]) == 50
    assert not list(out.glob(".*.tmp"))


def test_network_export_in_openpnm_naming(tmp_path, capsys, small_uniaxial):
    out = tmp_path / "net.npz"
    args = [
        "network",
        "configs/uniaxial_mortar.yaml",
        "--quiet",
        "--out",
        str(out),
        "--set",
        "fluid.liquid_viscosity=2e-3",
    ]
    assert main(args + sum((["--set", s] for s in small_uniaxial.overrides), [])) == 0
    d = np.load(out)
    n = len(d["pore.volume"])
    assert d["pore.coords"].shape == (n, 3) and d["pore.inlet"].sum() == 1 and d["pore.outlet"].sum() == 1
    conns, h, length = d["throat.conns"], d["throat.aperture"], d["throat.length"]
    assert conns.min() >= 0 and conns.max() < n
    # conductance = t_z h^3 / (12 mu L) with the config's viscosity and the run's stress depth
    from dempore_warp.config import load_config
    from dempore_warp.dem.build import default_depth
    from dempore_warp.driver import make_packing

    packing = make_packing(load_config("configs/uniaxial_mortar.yaml", small_uniaxial.overrides).specimen)
    t_z = default_depth(packing.r, packing.phase, "mean_radius")
    np.testing.assert_allclose(d["throat.hydraulic_conductance"], t_z * h**3 / (12 * 2e-3 * length), rtol=1e-12)
    inlet = int(np.flatnonzero(d["pore.inlet"])[0])
    fed = conns[(conns == inlet).any(1)]
    fed_pores = fed[fed != inlet]
    assert np.all(d["pore.coords"][fed_pores, 1] < 0.002), "the inlet feeds only pores along the bottom"
    assert main(["network", "configs/uniaxial_mortar.yaml", "--set", "network.outlet_side=bottom"]) == 2
    assert "network.outlet_side" in capsys.readouterr().err
