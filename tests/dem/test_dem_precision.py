"""float32 DEM with compensated positions (dem/compensated.py): steps far below float32's
resolution of a coordinate add up, and a float32 uniaxial test follows the float64 one."""

import json

import h5py
import numpy as np
import pytest

from dempore_warp.cli import main
from dempore_warp.dem.compensated import plate_positions, positions
from dempore_warp.dem.step import dem_step


@pytest.mark.parametrize("compensated", [1, 0])
def test_float32_drift_far_below_the_coordinates_resolution(compensated, dem):
    """Two free spheres at 1 cm move at 1 cm/s and a plate at 1 cm at -1 cm/s with dt = 5e-8 s:
    5e-10 m a step, about half float32's spacing there (9.3e-10 m). With compensated positions
    they travel v t to float32's relative precision; without, every step rounds to 0 or one
    spacing and the distance is off by tens of percent."""
    m, d, _ = dem.scene(
        [1e-2, 1.1e-2],
        [1e-2, 1e-2],
        [1e-4, 1e-4],
        plates=(-1.0, 1e-2 + 0.5e-2),
        precision="float32",
        damping=0.0,
        dt=5e-8,
    )
    m.compensated = compensated
    dem.set_velocity(d, [[1e-2, 0.0], [1e-2, 0.0]])
    d.plate_v.assign(np.array([0.0, -1e-2], np.float32))
    assert np.spacing(np.float32(1e-2)) > 1.8 * 1e-2 * m.dt  # the step is below the spacing
    x0, p0 = positions(d), plate_positions(d)
    steps = 2000
    for _ in range(steps):
        dem_step(m, d)
    moved = positions(d)[:, 0] - x0[:, 0]
    plate_moved = plate_positions(d)[1] - p0[1]
    exact = 1e-2 * steps * m.dt  # 1e-6 m
    if compensated:
        np.testing.assert_allclose(moved, exact, rtol=1e-6)
        assert plate_moved == pytest.approx(-exact, rel=1e-6)
        np.testing.assert_allclose(positions(d)[:, 1], 1e-2, rtol=1e-12)  # no drift across the motion
    else:
        assert np.abs(moved / exact - 1).max() > 0.05 or abs(plate_moved / -exact - 1) > 0.05


def _uniaxial(small_uniaxial, tmp_path, precision):
    """test_cli's small uniaxial run in ``precision``: (summary, curve)."""
    out = small_uniaxial.run(
        tmp_path, precision, [f"precision={precision}", "output.vtk=false", "output.figures=false"]
    )
    with h5py.File(out / "results.h5") as f:
        curve = {k: f["curve"][k][()] for k in ("strain", "stress", "broken_bonds")}
    return json.loads((out / "summary.json").read_text()), curve


def test_float32_uniaxial_follows_float64_until_the_bonds_break(tmp_path, small_uniaxial):
    """The same specimen loaded in float32 and float64: the same modulus and, while no bond has
    broken, the same stress at every record up to float32's resolution of a contact's overlap
    (eps (r_i + r_j) ~ 2e-11 m, a residual force of K_n x that per contact: about 2 kPa here, 1e-4
    of the stress reached before the first break). After the first breaks the runs part as two
    seeds do."""
    s64, c64 = _uniaxial(small_uniaxial, tmp_path, "float64")
    s32, c32 = _uniaxial(small_uniaxial, tmp_path, "float32")
    assert s32["precision"] == "float32" and s64["precision"] == "float64"
    assert s32["youngs_modulus_Pa"] == pytest.approx(s64["youngs_modulus_Pa"], rel=2e-3)
    n = min(len(c32["strain"]), len(c64["strain"]))
    # compensated plates: the strains differ only by the float32 plate speed (6e-8 relative)
    np.testing.assert_allclose(c32["strain"][:n], c64["strain"][:n], rtol=1e-6)
    intact = (c64["broken_bonds"][:n] == 0) & (c32["broken_bonds"][:n] == 0) & (c64["strain"][:n] > 0)
    assert intact.sum() >= 5
    scale = np.abs(c64["stress"][:n][intact]).max()
    assert scale > 1e7  # well into the elastic range before a bond breaks
    np.testing.assert_allclose(c32["stress"][:n][intact], c64["stress"][:n][intact], rtol=0, atol=3e-4 * scale)
    assert 0.7 < s32["peak_stress_Pa"] / s64["peak_stress_Pa"] < 1.3


def test_a_loading_step_below_even_the_compensated_resolution_is_refused(tmp_path, capsys, small_uniaxial):
    """At 1e-6 /s a plate step is 1e-16 m, below what hi + lo resolves at 4 mm (~2e-17 m x 64)."""
    out = tmp_path / "slow"
    args = [
        "run",
        "configs/uniaxial_mortar.yaml",
        "--quiet",
        "--out",
        str(out),
        "--set",
        "precision=float32",
        "--set",
        "allow_long=true",
    ]  # past the cost estimate, to the precision check
    assert main(args + sum((["--set", s] for s in small_uniaxial.overrides + ["uniaxial.strain_rate=1e-6"]), [])) == 2
    err = capsys.readouterr().err
    assert "config key 'precision'" in err and "use precision: float64" in err
    assert not (out / "summary.json").exists()
