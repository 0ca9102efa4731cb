"""VTK output of pore networks and spheres: files read back with pyvista, .pvd parsed as XML."""

import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import pyvista as pv

from dempore_warp.network import build_network
from dempore_warp.vtk_out import VtkSeries, channel_mesh, network_mesh, write_pvd, write_sphere_series

W = H = 3e-3
DEPTH = 5e-4


def _discs(seed, n=40):
    rng = np.random.default_rng(seed)
    r = rng.uniform(1e-4, 2.5e-4, n)
    x = rng.uniform(0.02 * W, 0.98 * W, n)
    y = rng.uniform(0.02 * H, 0.98 * H, n)
    return x, y, r


def _net(paper_network_params, seed):
    x, y, r = _discs(seed)
    return build_network(x, y, r, W, H, DEPTH, paper_network_params()), (x, y, r)


def _fields(net):
    sat = net.pore_coords[:, 0] / W
    flux = np.arange(net.n_throats, dtype=np.float64) * 1e-12
    return {"saturation": sat}, {"flux": flux}


@pytest.fixture(scope="module")
def series(tmp_path_factory, paper_network_params):
    folder = tmp_path_factory.mktemp("vtk")
    out = VtkSeries(folder, prefix="run")
    steps = []
    for k, seed in enumerate((1, 2)):  # a different network per step (remeshing)
        net, (x, y, r) = _net(paper_network_params, seed)
        pf, cf = _fields(net)
        spheres = {
            "x": x,
            "y": y,
            "r": r,
            "phase": np.zeros(len(x), dtype=np.int32),
            "vx": np.full(len(x), 1e-3),
            "vy": np.zeros(len(x)),
        }
        written = out.add(0.5 * k, net, pore_fields=pf, channel_fields=cf, spheres=spheres)
        steps.append((net, pf, cf, written))
    return out, steps


def test_files_per_step_and_pvd(series):
    out, steps = series
    assert out.pvd_path == out.folder / "run.pvd"
    for k, (_, _, _, written) in enumerate(steps):
        assert {p.name for p in written.values()} == {
            f"run_spheres_{k:03d}.vtp",
            f"run_pores_{k:03d}.vtp",
            f"run_channels_{k:03d}.vtp",
        }
    root = ET.parse(out.pvd_path).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    sets = root.findall("./Collection/DataSet")
    assert len(sets) == 6
    assert sorted({float(d.get("timestep")) for d in sets}) == [0.0, 0.5]
    for t in (0.0, 0.5):
        assert sorted(int(d.get("part")) for d in sets if float(d.get("timestep")) == t) == [0, 1, 2]
    for d in sets:
        assert (out.folder / d.get("file")).is_file()
    assert not [p for p in out.folder.iterdir() if ".tmp" in p.name], "no temporary files left"


def test_pores_read_back(series):
    out, steps = series
    for k, (net, pf, _, _) in enumerate(steps):
        mesh = pv.read(out.folder / f"run_pores_{k:03d}.vtp")
        assert mesh.n_cells == net.n_pores
        np.testing.assert_array_equal(mesh.cell_data["saturation"], pf["saturation"])
        np.testing.assert_array_equal(mesh.cell_data["pore_volume"], net.pore_volume)
        np.testing.assert_array_equal(mesh.points[:, :2], net.node_coords)
        area = mesh.compute_cell_sizes(length=False, area=True, volume=False).cell_data["Area"]
        assert abs(area.sum() - W * H) <= 1e-9 * W * H, "the VP triangles tile the box"


def test_channels_read_back(series):
    out, steps = series
    for k, (net, _, cf, _) in enumerate(steps):
        mesh = pv.read(out.folder / f"run_channels_{k:03d}.vtp")
        assert mesh.n_cells == mesh.n_lines == net.n_throats
        np.testing.assert_array_equal(mesh.cell_data["flux"], cf["flux"])
        np.testing.assert_array_equal(mesh.cell_data["aperture"], net.throat_aperture)
        np.testing.assert_array_equal(mesh.cell_data["virtual"], net.throat_virtual.astype(np.int8))
        np.testing.assert_array_equal(mesh.lines.reshape(-1, 3)[:, 1:], net.throat_conns)
        ends = mesh.points[:, :2][net.throat_conns]
        np.testing.assert_allclose(np.linalg.norm(ends[:, 0] - ends[:, 1], axis=1), net.throat_length, rtol=1e-12)


def test_spheres_read_back(series):
    out, _ = series
    x, y, r = _discs(2)
    cloud = pv.read(out.folder / "run_spheres_001.vtp")
    np.testing.assert_array_equal(cloud.points[:, 0], x)
    np.testing.assert_array_equal(cloud["radius"], r)
    assert cloud["velocity"].shape == (len(x), 3)


def test_wrong_field_length_raises_naming_it(tmp_path, paper_network_params):
    net, _ = _net(paper_network_params, 3)
    with pytest.raises(ValueError, match="saturation"):
        network_mesh(net, {"saturation": np.zeros(net.n_pores + 1)})
    with pytest.raises(ValueError, match="flux"):
        channel_mesh(net, {"flux": np.zeros(net.n_throats - 1)})
    out = VtkSeries(tmp_path, prefix="bad")
    with pytest.raises(ValueError, match="flux"):
        out.add(0.0, net, channel_fields={"flux": np.zeros(3)})
    assert not list(tmp_path.iterdir()), "a rejected step writes no file"


def test_write_pvd_and_sphere_series(tmp_path):
    p = write_pvd(tmp_path / "c.pvd", [(0.0, 0, "a.vtp"), (1e-3, 1, "b&c.vtp")])
    sets = ET.parse(p).getroot().findall("./Collection/DataSet")
    assert [d.get("file") for d in sets] == ["a.vtp", "b&c.vtp"]
    assert float(sets[1].get("timestep")) == 1e-3
    x, y, r = _discs(4, n=5)
    packing = SimpleNamespace(r=r, phase=np.arange(5))
    snaps = [(f"s{k}", {"time": 0.1 * k, "x": x, "y": y, "vx": x, "vy": y}) for k in range(3)]
    pvd = write_sphere_series(tmp_path / "s", packing, snaps)
    assert pvd.name == "spheres.pvd" and len(ET.parse(pvd).getroot().findall(".//DataSet")) == 3
    cloud = pv.read(tmp_path / "s" / "spheres_002.vtp")
    np.testing.assert_array_equal(cloud["phase"], np.arange(5))
    np.testing.assert_array_equal(cloud["velocity"][:, 1], y)


def test_a_run_with_vtk_but_without_pyvista_stops_before_any_work_naming_the_key(tmp_path, monkeypatch):
    """output.vtk with pyvista missing: a ConfigError naming the key before the specimen is made,
    and no output folder left behind (not a traceback after the run)."""
    import dempore_warp as dw
    from dempore_warp import driver
    from dempore_warp.config import ConfigError

    monkeypatch.setattr(driver, "pyvista_available", lambda: False)
    root = Path(__file__).resolve().parents[2]
    cfg = dw.load_config(root / "configs/permeability_p05.yaml", set={"output.vtk": True, "output.figures": False})
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match="output.vtk"):
        dw.run(cfg, out=out, quiet=True)
    assert not out.exists()
