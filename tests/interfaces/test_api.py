"""The public Python API (dempore_warp.api) as a notebook user calls it, on tiny specimens: configs,
runs and their Result, the files' attributes, the network export, images, figures, the CLI's
config listing, progress estimates."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import yaml

import dempore_warp as dw
from dempore_warp.cli import main
from dempore_warp.config import CALIBRATED_FLOW, CALIBRATED_NETWORK, Config, config_from_dict, config_to_dict

ROOT = Path(__file__).resolve().parents[2]
TINY = {"specimen.n_spheres": 64, "specimen.width": 0.004, "specimen.height": 0.004}
UNIAXIAL = {**TINY, "uniaxial.strain_rate": 2.0, "uniaxial.record_every": 100, "output.vtk": True}


@pytest.fixture(scope="module")
def perm(tmp_path_factory):
    """A one-value permeability run and its network export."""
    base = tmp_path_factory.mktemp("api_perm")
    cfg = dw.load_config(ROOT / "configs/permeability_p05.yaml", set={**TINY, "network.ch": 1})
    res = dw.run(cfg, out=base / "run", quiet=True)
    dw.export_network(cfg, base / "net.npz")
    return cfg, res, base


@pytest.fixture(scope="module")
def uni(tmp_path_factory):
    cfg = dw.load_config(ROOT / "configs/uniaxial_mortar.yaml", set=UNIAXIAL)
    return dw.run(cfg, out=tmp_path_factory.mktemp("api_uni") / "run", quiet=True)


# ----------------------------------------------------------------------------- configs
def test_load_config_takes_paths_dicts_configs_and_both_override_forms():
    path = ROOT / "configs/permeability_p05.yaml"
    a = dw.load_config(path, set={"network.ch": [1, 20], "specimen.seed": 7})
    b = dw.load_config(str(path), set=["network.ch=[1,20]", "specimen.seed=7"])
    assert a == b and a.network.ch == [1.0, 20.0] and a.specimen.seed == 7
    c = dw.load_config(a, set={"specimen.seed": 8})
    assert c.specimen.seed == 8 and a.specimen.seed == 7, "a Config is copied, not changed"
    assert dw.load_config({"test": "permeability"}).test == "permeability"
    with pytest.raises(dw.ConfigError, match="network.hh0"):
        dw.load_config(path, set={"network.hh0": 1e-6})
    with pytest.raises(dw.ConfigError, match="output.figure_format"):
        dw.load_config({"output": {"figure_format": ["png", "jpg"]}})


def test_calibrated_network_defaults_agree_with_the_shipped_permeability_config():
    """A small config of one's own gets the calibrated network of configs/permeability_p05.yaml:
    every network key that config states (except the ch sweep) is the schema's default."""
    shipped = yaml.safe_load((ROOT / "configs/permeability_p05.yaml").read_text())["network"]
    defaults = config_to_dict(Config())["network"]
    for key, value in shipped.items():
        if key != "ch":
            assert defaults[key] == pytest.approx(value) if isinstance(value, float) else defaults[key] == value, key
    for key, value in CALIBRATED_NETWORK.items():
        assert defaults[key] == value, key
        assert key in ("ch", "itz_ch") or shipped[key] == value, key
    assert CALIBRATED_NETWORK["ch"] in shipped["ch"], "the calibrated ch is one of the shipped sweep's values"
    sorp = yaml.safe_load((ROOT / "configs/sorptivity_mortar.yaml").read_text())
    for key, value in CALIBRATED_FLOW.items():
        assert config_to_dict(Config())["flow"][key] == value == sorp["flow"][key], key
    assert (
        sorp["network"]["ch"] == CALIBRATED_NETWORK["ch"] and sorp["network"]["itz_ch"] == CALIBRATED_NETWORK["itz_ch"]
    )
    own = config_from_dict({"test": "permeability"})
    assert (
        own.network.hydraulic_geometry == shipped["hydraulic_geometry"] and own.network.ch == CALIBRATED_NETWORK["ch"]
    )
    doc = next(r["doc"] for r in dw.describe_config() if r["key"] == "network.hydraulic_geometry")
    assert "'midplane'" in doc, "the paper's reading stays documented"


def test_describe_config_and_the_config_command(capsys, tmp_path):
    rows = dw.describe_config()
    assert {"key", "type", "default", "unit", "doc", "allowed"} <= set(rows[0])
    assert main(["config"]) == 0
    text = capsys.readouterr().out
    assert all(r["key"] in text for r in rows) and f"{len(rows)} keys" in text
    assert main(["config", "network", "--format", "yaml"]) == 0
    assert "hydraulic_geometry: layer" in capsys.readouterr().out
    assert main(["config", "--format", "yaml"]) == 0
    full = tmp_path / "defaults.yaml"
    full.write_text(capsys.readouterr().out)
    assert dw.load_config(full) == Config(), "the YAML listing is a config of every default"
    assert main(["config", "nosuchsection"]) == 2
    proc = subprocess.run([sys.executable, "-m", "dempore_warp", "--version"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0 and proc.stdout.strip() == f"dempore_warp {dw.__version__}"


# ----------------------------------------------------------------------------- runs and results
def test_permeability_result_matches_its_files_and_an_independent_darcy_solve(perm):
    cfg, res, base = perm
    assert res.test == "permeability" and res.dir == base / "run"
    on_disk = json.loads((res.dir / "summary.json").read_text())
    assert res.summary == on_disk
    assert dw.load(res.dir).summary == on_disk
    kappa = on_disk["permeability_m2"][0]["permeability_m2"]
    assert res["sweep/permeability_m2"][0] == pytest.approx(kappa, rel=1e-15)
    assert res.units("sweep/permeability_m2") == "m^2"
    # kappa from the exported network alone: the Laplacian of its conductances, reservoirs fixed
    d = np.load(base / "net.npz")
    n = len(d["pore.volume"])
    c, g = d["throat.conns"], d["throat.hydraulic_conductance"]
    lap = sp.coo_matrix(
        (np.r_[g, g, -g, -g], (np.r_[c[:, 0], c[:, 1], c[:, 0], c[:, 1]], np.r_[c[:, 0], c[:, 1], c[:, 1], c[:, 0]])),
        (n, n),
    ).tocsr()
    fixed = d["pore.inlet"] | d["pore.outlet"]
    dp = 3e6
    p = np.where(d["pore.inlet"], dp, 0.0)
    free = ~fixed
    p[free] = spla.spsolve(lap[free][:, free].tocsc(), -lap[free][:, fixed] @ p[fixed])
    q = -(lap @ p)[d["pore.outlet"]].sum()
    k_np = q * float(d["meta.viscosity"]) * float(d["meta.flow_length"]) / (float(d["meta.cross_section"]) * dp)
    assert k_np == pytest.approx(kappa, rel=2e-3)
    # the export's metadata: t_z, viscosity, the geometry, units and the config
    net = dw.network(cfg)
    assert float(d["meta.depth"]) == pytest.approx(net.depth, rel=1e-15) == on_disk["depth_m"]
    assert float(d["meta.viscosity"]) == cfg.fluid.liquid_viscosity
    assert float(d["meta.cross_section"]) == pytest.approx(cfg.specimen.width * net.depth)
    units = json.loads(str(d["meta.units"]))
    assert units["throat.hydraulic_conductance"] == "m^3/(Pa s)" and units["meta.depth"] == "m"
    assert yaml.safe_load(str(d["meta.config"]))["network"]["h0"] == cfg.network.h0


def test_openpnm_reads_the_export_in_five_lines(perm):
    op = pytest.importorskip("openpnm")
    _, res, base = perm
    d = np.load(base / "net.npz")
    pn = op.network.Network(coords=d["pore.coords"], conns=d["throat.conns"])
    for k in d.files:
        if k.startswith(("pore.", "throat.")) and k not in ("pore.coords", "throat.conns"):
            pn[k] = d[k]
    water = op.phase.Phase(network=pn)
    water["throat.hydraulic_conductance"] = d["throat.hydraulic_conductance"]
    sf = op.algorithms.StokesFlow(network=pn, phase=water)
    sf.set_value_BC(pores=pn.pores("inlet"), values=3e6)
    sf.set_value_BC(pores=pn.pores("outlet"), values=0.0)
    sf.run()
    q = sf.rate(pores=pn.pores("inlet"))[0]
    kappa = q * float(d["meta.viscosity"]) * float(d["meta.flow_length"]) / (float(d["meta.cross_section"]) * 3e6)
    assert kappa == pytest.approx(res.summary["permeability_m2"][0]["permeability_m2"], rel=2e-3)


def test_every_dataset_and_group_describes_itself(perm, uni):
    from dempore_warp.dem.types import CONTACT_BONDED, CONTACT_BROKEN, CONTACT_FRICTIONAL

    for res in (perm[1], uni):
        with h5py.File(res.path) as f:
            assert "SI units" in f.attrs["conventions"] and "config" in f.attrs and "dempore_warp_version" in f.attrs

            def check(name, obj):
                assert obj.attrs.get("description"), f"{res.path}: {name} has no description"
                if isinstance(obj, h5py.Dataset):
                    assert obj.attrs.get("units"), f"{res.path}: {name} has no units"

            f.visititems(check)
    snap = sorted(uni.snapshots)[-1]
    a = uni.attrs[f"snapshots/{snap}/contact_state"]
    meanings = dict(zip(a["flag_values"].tolist(), a["flag_meanings"].split()))
    assert meanings == {CONTACT_FRICTIONAL: "frictional", CONTACT_BONDED: "bonded", CONTACT_BROKEN: "broken"}
    assert set(np.unique(uni.snapshots[snap]["contact_state"])) <= set(meanings)
    assert uni.units("curve/stress") == "Pa" and uni.units(f"snapshots/{snap}/x") == "m"
    assert uni.units(f"snapshots/{snap}/contact_fn") == "N"


def test_uniaxial_result_figures_save_and_reload(uni, tmp_path):
    assert uni.summary["peak_stress_Pa"] == pytest.approx(uni["curve/stress"][uni["curve/balanced"]].max())
    fig = uni.plot_stress_strain()
    ax = fig.axes[0]
    assert "(MPa)" in ax.get_ylabel() and "(%)" in ax.get_xlabel()
    peak_line = ax.get_lines()[1]
    assert peak_line.get_ydata()[0] == pytest.approx(uni.summary["peak_stress_Pa"] / 1e6)
    figs = uni.figures(tmp_path / "figs", formats=["png", "svg"])
    assert set(figs) == {"specimen", "stress_strain", "cracks"}
    for name in figs:
        assert (tmp_path / "figs" / f"{name}.png").stat().st_size > 10_000
        assert (tmp_path / "figs" / f"{name}.svg").read_text().lstrip().startswith("<?xml")
    with pytest.raises(ValueError, match="uniaxial run has no such figure"):
        uni.plot_permeability()
    copy = uni.save(tmp_path / "copy")
    again = dw.load(copy)
    assert again.summary == uni.summary
    np.testing.assert_array_equal(again["curve/stress"], uni["curve/stress"])


def test_legends_leave_the_specimen_uncovered(uni):
    for fig in (uni.plot_specimen(), uni.plot_cracks()):
        fig.canvas.draw()
        ax = fig.axes[0]
        legend = ax.get_legend().get_window_extent()
        assert legend.y1 <= ax.get_window_extent().y0, "the legend is below the axes"


def test_vtk_holds_the_contacts_with_state_force_and_broken_flag(uni):
    import pyvista as pv

    names = sorted(uni.snapshots)
    last = uni.snapshots[names[-1]]
    mesh = pv.read(uni.dir / "vtk" / f"contacts_{len(names) - 1:03d}.vtp")
    assert mesh.n_cells == len(last["contact_i"]) and mesh.n_points == len(uni["specimen/x"])
    np.testing.assert_array_equal(mesh.cell_data["state"], last["contact_state"])
    np.testing.assert_array_equal(mesh.cell_data["broken"], (last["contact_state"] == 2).astype(np.int8))
    np.testing.assert_array_equal(mesh.cell_data["normal_force"], last["contact_fn"])
    lines = mesh.lines.reshape(-1, 3)
    np.testing.assert_array_equal(lines[:, 1:], np.stack([last["contact_i"], last["contact_j"]], 1))
    np.testing.assert_allclose(mesh.points[:, 0], last["x"])


def test_sweep_and_calibration_write_their_plots(tmp_path):
    config = ROOT / "configs/permeability_p05.yaml"
    res = dw.run_sweep(config, "1-2", set={**TINY, "network.ch": 1}, out=tmp_path / "sw", quiet=True)
    kappas = [r["permeability_m2"] for r in res["runs"]]
    assert res["stats"][0]["permeability_mean_m2"] == pytest.approx(np.mean(kappas))
    assert (tmp_path / "sw" / "sweep.png").stat().st_size > 10_000
    cal = dw.run_calibration(
        config,
        "permeability=1e-15",
        "network.h0",  # h0 sets kappa in the midplane reading
        set={**TINY, "network.ch": 1, "network.hydraulic_geometry": "midplane"},
        out=tmp_path / "cal.yaml",
        quiet=True,
    )
    assert (tmp_path / "cal.png").stat().st_size > 10_000
    assert dw.load_config(tmp_path / "cal.yaml").network.h0 == pytest.approx(cal["value"], rel=1e-5)


# ----------------------------------------------------------------------------- images, figures
def test_specimen_image_against_the_area_of_one_disc():
    from types import SimpleNamespace

    one = SimpleNamespace(x=np.array([0.3e-3]), y=np.array([0.25e-3]), r=np.array([0.2e-3]), width=1e-3, height=0.8e-3)
    im = dw.specimen_image(one, pixels=800)
    assert im.shape == (640, 800) and im.dtype == bool
    assert 1.0 - im.mean() == pytest.approx(np.pi * 0.2e-3**2 / (1e-3 * 0.8e-3), rel=2e-3)
    assert not im[200, 240] and im[-1, -1], "row 0 is y = 0: the disc is low and left, the top right is void"


def test_specimen_command_writes_a_void_image_with_the_packing_porosity(tmp_path):
    from dempore_warp.specimen import measure_porosity

    sets = sum((["--set", f"{k}={v}"] for k, v in TINY.items()), [])
    assert (
        main(
            [
                "specimen",
                "configs/uniaxial_mortar.yaml",
                "--quiet",
                "--out",
                str(tmp_path / "p.csv"),
                "--image",
                str(tmp_path / "p.npy"),
                "--pixels",
                "400",
            ]
            + sets
        )
        == 0
    )
    im = np.load(tmp_path / "p.npy")
    packing = dw.specimen(dw.load_config(ROOT / "configs/uniaxial_mortar.yaml", set=TINY))
    assert im.shape == (400, 400) and im.mean() == pytest.approx(measure_porosity(packing), abs=5e-3)
    assert (
        main(
            [
                "specimen",
                "configs/uniaxial_mortar.yaml",
                "--quiet",
                "--out",
                str(tmp_path / "q.csv"),
                "--image",
                str(tmp_path / "p.jpg"),
            ]
            + sets
        )
        == 2
    )


def test_porespy_reads_the_image():
    ps = pytest.importorskip("porespy")
    packing = dw.specimen(dw.load_config(ROOT / "configs/uniaxial_mortar.yaml", set=TINY))
    im = dw.specimen_image(packing, pixels=300)
    assert ps.metrics.porosity(im) == pytest.approx(im.mean())
    lt = ps.filters.local_thickness(im)
    assert lt[~im].max() == 0 and lt[im].min() > 0, "PoreSpy sizes the void, not the discs"


def _maps():
    """Two map times of a two-triangle network, different value ranges."""
    tri = {
        "node_coords": np.array([[0, 0], [1e-3, 0], [1e-3, 1e-3], [0, 1e-3]], float),
        "pore_triangle": np.array([[0, 1, 2], [0, 2, 3]]),
    }
    return {
        "t_1": {
            **tri,
            "time_s": 1.0,
            "capillary_pressure_Pa": np.array([1e5, 2e5]),
            "saturation": [0.95, 1.0],
            "saturated": np.array([0, 1], np.int8),
            "pressure_Pa": np.array([1.4e5, 1.5e5]),
            "high_pressure": np.array([1, 1], np.int8),
        },
        "t_2": {
            **tri,
            "time_s": 2.0,
            "capillary_pressure_Pa": np.array([3e5, 0.0]),
            "saturation": [0.99, 1.0],
            "saturated": np.array([1, 1], np.int8),
            "pressure_Pa": np.array([1.2e5, 1.6e5]),
            "high_pressure": np.array([0, 1], np.int8),
        },
    }


def test_capillary_maps_one_scale_per_quantity_discrete_saturated_bar_labels():
    from matplotlib.colors import BoundaryNorm, LogNorm

    from dempore_warp.plots_flow import plot_capillary_maps

    fig = plot_capillary_maps(None, _maps(), 1e-3, 1e-3, "t")
    panels = fig.axes[:8]  # the panels, row by row; then the four colour bars
    assert len(fig.axes) == 12
    grid = [panels[k * 4 : (k + 1) * 4] for k in range(2)]
    clims = [[ax.collections[0].get_clim() for ax in row] for row in grid]
    assert clims[0] == clims[1], "one colour scale per quantity across the map times"
    assert clims[0][0] == pytest.approx((0.1, 0.3)), "P_c: the menisci of both times (MPa), log scale"
    assert isinstance(grid[0][0].collections[0].norm, LogNorm)
    assert 0.14 <= clims[0][3][0] < 0.15 < 0.155 < clims[0][3][1] <= 0.16, "p: the high-pressure VPs of both times"
    assert isinstance(grid[0][2].collections[0].norm, BoundaryNorm), "the 0/1 field has a discrete scale"
    assert all(ax.get_xlabel() == "x (mm)" for ax in grid[1]) and "y (mm)" in grid[0][0].get_ylabel()
    assert all("(MPa)" in grid[0][c].get_title() for c in (0, 3))


def test_uptake_draws_halls_fit_with_s_in_the_legend():
    from dempore_warp.plots_flow import plot_uptake

    t = np.linspace(0, 600, 31)
    i = 1e-3 * (0.05 + 0.4 * np.sqrt(t / 60.0))  # i = i0 + S sqrt(t), S = 0.4 mm/min^0.5
    fitted = (t > 60).astype(np.int8)
    curve = {"time_s": t, "absorbed_m": i}
    fig = plot_uptake(None, [("capillary", curve)], sorptivity={**curve, "fitted": fitted})
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    fit = next(lab for lab in labels if "S =" in lab)
    assert "S = 0.400 mm/min" in fit


def test_figure_format_and_dpi_keys(tmp_path):
    from dempore_warp.plots import plot_sweep, save_options

    out = dw.load_config({"output": {"figure_format": ["png", "pdf"], "dpi": 300}}).output
    assert save_options(out) == {"formats": ["png", "pdf"], "dpi": 300}
    assert Config().output.dpi >= 200
    rows = [{"seed": s, "peak_stress_Pa": v} for s, v in zip((1, 2, 3), (50e6, 60e6, 70e6))]
    fig = plot_sweep(tmp_path / "sweep.png", rows, save=save_options(out))
    assert (tmp_path / "sweep.pdf").read_bytes()[:4] == b"%PDF"
    from matplotlib.image import imread

    assert imread(tmp_path / "sweep.png").shape[1] == pytest.approx(fig.get_figwidth() * 300, rel=0.25)
    mean_line = fig.axes[0].collections[0].get_segments()[0]
    assert mean_line[0][1] == pytest.approx(60.0), "the mean peak (MPa)"


# ----------------------------------------------------------------------------- progress, warnings
def test_eta_is_the_remaining_simulated_time_at_the_recent_rate(monkeypatch):
    from dempore_warp import progress

    clock = [0.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: clock[0])
    lines = []
    p = progress.Progress(100, log=lines.append, unit="sample", t_end=200.0, every_s=5.0, window_s=30.0)
    for k in range(1, 61):  # 1 s of simulated time per wall second for 20 s, then 2 s per second
        clock[0] = float(k)
        sim = k if k <= 20 else 20 + 2 * (k - 20)
        p.update(k, sim_time=float(sim))
    # at t = 100 of 200 s: the last 30 s ran at 2 s/s (ETA 50 s), the whole run's mean is 1.67 s/s (60 s)
    assert p.eta(60.0, 60, 100.0) == pytest.approx(50.0, rel=0.02), "the recent rate, not the mean"
    assert "ETA ~" in lines[-1] and "t = " in lines[-1] and "of 200 s" in lines[-1]


def test_no_cuda_driver_warning_for_cpu():
    code = "from dempore_warp.wp_runtime import init_warp, resolve_device; init_warp('cpu'); resolve_device('cpu')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "CUDA driver" not in proc.stderr + proc.stdout
