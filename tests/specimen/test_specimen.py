"""Specimen generator: porosity against an independent raster (itself checked against closed
forms and a Monte Carlo estimate), determinism, CSV IO, aggregate clump, ITZ, sizes, box."""

import math
import time
from pathlib import Path

import numpy as np
import pytest

from dempore_warp.specimen import (
    PHASE_AGGREGATE,
    PHASE_ITZ,
    PHASE_MORTAR,
    Packing,
    fingerprint,
    generate_specimen,
    itz_region,
    load_csv,
    measure_porosity,
    mortar_region,
    save_csv,
)

W = H = 0.01
CASES = {
    "mortar5": ("mortar", {}),
    "mortar20": ("mortar", {"porosity": 0.20}),
    "aggregate": ("aggregate", {}),
    "itz": ("itz", {}),
}


@pytest.fixture(scope="module")
def specs():
    out = {}
    for name, (kind, kw) in CASES.items():
        t0 = time.process_time()
        p = generate_specimen(kind, seed=1, **kw)
        out[name] = (p, time.process_time() - t0)
    return out


def one(x, y, r):
    a = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    n = len(a(r))
    return Packing(a(x), a(y), a(r), np.zeros(n, np.int32), np.full(n, -1, np.int32), W, H, {})


def lens_area(r1, r2, d):
    """Closed-form area of the intersection of two discs (centre distance d)."""
    a1 = r1 * r1 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2 * r2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    return a1 + a2 - 0.5 * math.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2))


def outline_distance(p, x, y):
    ax, ay, ar = (np.asarray(p.info[k]) for k in ("aggregate_x", "aggregate_y", "aggregate_r"))
    return np.min(np.hypot(x[:, None] - ax, y[:, None] - ay) - ar, axis=1)


# --------------------------------------------------------------- the raster itself (oracle)
def test_measure_porosity_one_disc_closed_form():
    r = 2.0e-3
    expect = 1.0 - math.pi * r * r / (W * H)
    assert measure_porosity(one([5e-3], [5e-3], [r])) == pytest.approx(expect, abs=2e-4)
    # the same disc against a region mask: the left half of the box
    p = one([2.5e-3], [5e-3], [r])
    got = measure_porosity(p, region_mask=lambda X, Y: X < 5e-3)
    assert got == pytest.approx(1.0 - math.pi * r * r / (0.5 * W * H), abs=4e-4)


def test_measure_porosity_two_overlapping_discs_lens_formula():
    r1, r2, d = 2.0e-3, 1.5e-3, 2.2e-3
    union = math.pi * (r1 * r1 + r2 * r2) - lens_area(r1, r2, d)
    p = one([3.5e-3, 3.5e-3 + d], [5e-3, 5e-3], [r1, r2])
    assert measure_porosity(p) == pytest.approx(1.0 - union / (W * H), abs=2e-4)
    assert measure_porosity(p, cells=2000) == pytest.approx(1.0 - union / (W * H), abs=1e-4)


def test_measure_porosity_agrees_with_monte_carlo(specs):
    p, _ = specs["mortar5"]
    rng = np.random.default_rng(12345)
    q = rng.uniform(0.0, W, (100_000, 2))
    covered = np.zeros(len(q), bool)
    for x, y, r in zip(p.x, p.y, p.r):
        covered |= (q[:, 0] - x) ** 2 + (q[:, 1] - y) ** 2 <= r * r
    assert measure_porosity(p) == pytest.approx(1.0 - covered.mean(), abs=3e-3)  # ~4 sigma


# --------------------------------------------------------------- porosity targets
@pytest.mark.parametrize("name,target", [("mortar5", 0.05), ("mortar20", 0.20)])
def test_mortar_porosity(specs, name, target):
    p, _ = specs[name]
    assert p.n == 400 and np.all(p.phase == PHASE_MORTAR) and np.all(p.clump == -1)
    assert measure_porosity(p) == pytest.approx(target, abs=0.005)


def test_aggregate_mortar_region_porosity(specs):
    p, _ = specs["aggregate"]
    assert measure_porosity(p, region_mask=mortar_region(p)) == pytest.approx(0.05, abs=0.005)


def test_itz_porosities(specs):
    p, _ = specs["itz"]
    assert measure_porosity(p, region_mask=mortar_region(p)) == pytest.approx(0.05, abs=0.005)
    assert measure_porosity(p, region_mask=itz_region(p)) == pytest.approx(0.20, abs=0.005)
    assert itz_region(specs["mortar5"][0]) is None and itz_region(specs["aggregate"][0]) is None


# --------------------------------------------------------------- determinism
def test_deterministic_same_seed_and_different_seeds(specs):
    for name in ("mortar5", "itz"):
        kind, kw = CASES[name]
        a, b = specs[name][0], generate_specimen(kind, seed=1, **kw)
        for f in ("x", "y", "r", "phase", "clump"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (name, f)
    c = generate_specimen("mortar", seed=2)
    assert not np.array_equal(specs["mortar5"][0].x, c.x)
    assert not np.array_equal(specs["mortar5"][0].r, c.r)


def test_bad_kind_names_the_argument():
    with pytest.raises(ValueError, match="kind"):
        generate_specimen("granite", seed=1)


# the seed-1 fingerprints of the exact generator, computed with the code before the scalable
# generator existed, on a CPU whose OpenBLAS picks the Haswell kernels
PINNED_KERNELS = "Haswell"
PINNED = {"mortar": "72f166fc7643bfdc", "aggregate": "c6cebaec6e1f4b12", "itz": "49711120c60655cf"}


@pytest.mark.parametrize("name,kind", [("mortar5", "mortar"), ("aggregate", "aggregate"), ("itz", "itz")])
def test_exact_generator_seed_1_fingerprints_are_pinned(specs, name, kind):
    """Regression guard, not an oracle: the 400-sphere packings (generator "auto" picks "exact"
    for them) are bit-identical to the ones the configs and validation runs were made with.
    The values were recorded from the generator before the scalable one was added; checked where
    OpenBLAS picks the kernels they were recorded with (the relaxation follows them, blas.py)."""
    p = specs[name][0]
    if PINNED_KERNELS not in p.info["blas"]:
        pytest.skip(f"this OpenBLAS picks other kernels ({p.info['blas']})")
    assert fingerprint(p) == PINNED[kind]
    assert fingerprint(generate_specimen(kind, seed=1, generator="exact")) == PINNED[kind]


def test_auto_generator_switches_at_the_documented_count():
    from dempore_warp.specimen import EXACT_MAX_SPHERES, pick_generator

    assert pick_generator("auto", EXACT_MAX_SPHERES) == "exact"
    assert pick_generator("auto", EXACT_MAX_SPHERES + 1) == "scalable"
    with pytest.raises(ValueError, match="specimen.generator"):
        pick_generator("fast", 400)


@pytest.fixture(scope="module")
def scalable():
    """A scalable-generator mortar specimen of 3000 spheres (box grown with the count)."""
    side = 0.01 * math.sqrt(3000 / 400)
    return generate_specimen("mortar", seed=4, width=side, height=side, n_spheres=3000, generator="scalable"), side


def test_scalable_generator_porosity_box_and_sizes(scalable):
    p, side = scalable
    assert p.info["generator"] == "scalable" and p.n == 3000
    assert measure_porosity(p, cells=1500) == pytest.approx(0.05, abs=0.005)  # independent raster
    assert np.all(p.x - p.r >= -1e-12) and np.all(p.x + p.r <= side + 1e-12)
    assert np.all(p.y - p.r >= -1e-12) and np.all(p.y + p.r <= side + 1e-12)
    g = p.info["growth_factor"]
    d = 2 * p.r
    assert d.min() >= 0.25e-3 * g * (1 - 1e-12) and d.max() <= 0.75e-3 * g * (1 + 1e-12)
    assert 1.03 < g < 1.25 and p.info["coordination_mortar"] > 4.5


def test_scalable_generator_is_deterministic(scalable):
    p, side = scalable
    q = generate_specimen("mortar", seed=4, width=side, height=side, n_spheres=3000, generator="scalable")
    assert fingerprint(p) == fingerprint(q)


def test_packer_raster_matches_the_per_disc_raster():
    """packer.covered (vectorised) against the raster stamped one disc at a time: the same cells."""
    from dempore_warp.packer import covered

    def _covered(x, y, r, width, height, cells):
        gx = gy = (np.arange(cells) + 0.5) * (width / cells)
        dx = dy = width / cells
        cov = np.zeros((cells, cells), dtype=bool)
        for xi, yi, ri in zip(x, y, r):
            i0, i1 = max(int((xi - ri) / dx - 0.5), 0), min(int((xi + ri) / dx + 0.5) + 1, cells)
            j0, j1 = max(int((yi - ri) / dy - 0.5), 0), min(int((yi + ri) / dy + 0.5) + 1, cells)
            if i0 < i1 and j0 < j1:
                cov[j0:j1, i0:i1] |= (gy[j0:j1, None] - yi) ** 2 + (gx[None, i0:i1] - xi) ** 2 <= ri * ri
        return cov

    rng = np.random.default_rng(3)
    x, y, r = rng.uniform(0, 10, 300), rng.uniform(0, 10, 300), rng.uniform(0.1, 1.2, 300)
    assert np.array_equal(covered(x, y, r, 10.0, 10.0, 333, 333), _covered(x, y, r, 10.0, 10.0, 333))


# --------------------------------------------------------------- CSV
def test_csv_round_trip_exact(specs, tmp_path):
    for name in ("mortar5", "itz"):
        p = specs[name][0]
        path = tmp_path / f"{name}.csv"
        save_csv(p, path)
        assert path.read_text().splitlines()[0] == "x,y,r,phase,clump"
        q = load_csv(path)
        for f in ("x", "y", "r", "phase", "clump"):
            assert np.array_equal(getattr(p, f), getattr(q, f)), f
        assert q.phase.dtype == np.int32 and q.clump.dtype == np.int32
        assert (q.width, q.height) == (W, H)  # bounding box rounded out to 0.1 mm
        assert load_csv(path, width=0.02, height=0.03).width == 0.02
    # a loaded ITZ specimen (no info) rebuilds its regions from the phases
    for region in (itz_region, mortar_region):
        assert measure_porosity(q, region_mask=region(q)) == pytest.approx(
            measure_porosity(p, region_mask=region(p)), abs=1e-4
        )


@pytest.mark.parametrize(
    "body,match",
    [
        ("x,y,phase,clump\n1e-3,1e-3,0,-1\n", r"line 1.*'r'"),
        ("x,y,r,phase,clump\n1e-3,1e-3,2e-4,0,-1\n1e-3,abc,2e-4,0,-1\n", r"line 3.*'y'.*abc"),
        ("x,y,r,phase,clump\n1e-3,1e-3,2e-4,0,-1\n1e-3,1e-3,0,0,-1\n", r"line 3.*'r'"),
        ("x,y,r,phase,clump\n1e-3,1e-3,2e-4,0,-1\n1e-3,1e-3,-2e-4,0,-1\n", r"line 3.*'r'"),
        ("x,y,r,phase,clump\nnan,1e-3,2e-4,0,-1\n", r"line 2.*'x'"),
        ("x,y,r,phase,clump\n1e-3,1e-3,2e-4\n", r"line 2.*'phase'"),
        ("x,y,r,phase,clump\n1e-3,1e-3,2e-4,7,-1\n", r"line 2.*'phase'"),
    ],
)
def test_load_csv_errors_name_file_line_column(tmp_path, body, match):
    path = tmp_path / "bad_specimen.csv"
    path.write_text(body)
    with pytest.raises(ValueError, match=match) as e:
        load_csv(path)
    assert "bad_specimen.csv" in str(e.value)


# --------------------------------------------------------------- aggregate clump, ITZ
@pytest.mark.parametrize("name", ["aggregate", "itz"])
def test_aggregate_clump(specs, name):
    p, _ = specs[name]
    agg = p.phase == PHASE_AGGREGATE
    assert agg.sum() == 12 and np.all(p.clump[agg] == 0) and np.all(p.clump[~agg] == -1)
    w = p.r[agg] ** 2
    cx, cy = np.average(p.x[agg], weights=w), np.average(p.y[agg], weights=w)
    assert abs(cx - W / 2) < 1e-6 and abs(cy - H / 2) < 1e-6
    ext = [np.max(c + p.r[agg]) - np.min(c - p.r[agg]) for c in (p.x[agg], p.y[agg])]
    assert 2.0e-3 < min(ext) and max(ext) <= 3.0e-3 + 1e-12  # non-spherical, ~3 mm across
    # overlapping members: the union is one connected blob (each member touches another)
    d = np.hypot(p.x[agg][:, None] - p.x[agg], p.y[agg][:, None] - p.y[agg])
    np.fill_diagonal(d, np.inf)
    assert np.all(np.min(d - p.r[agg][:, None] - p.r[agg], axis=1) < 0)
    # no free disc centre inside the aggregate
    free = ~agg
    assert np.all(outline_distance(p, p.x[free], p.y[free]) > 0)


def test_itz_discs(specs):
    p, _ = specs["itz"]
    itz = p.phase == PHASE_ITZ
    w = p.info["itz_width"]
    assert w == pytest.approx(3 * 0.25e-3)
    assert itz.sum() > 80 and np.all(p.clump[itz] == -1)
    assert np.allclose(2 * p.r[itz], 0.25e-3, rtol=1e-12, atol=0)
    da = outline_distance(p, p.x[itz], p.y[itz])
    ri = 0.125e-3
    # inside the annulus (its soft outer wall lets discs poke out a little: < 0.25 R_itz)
    assert np.all(da > 0) and np.all(da + p.r[itz] <= w + 0.25 * ri)
    mor = p.phase == PHASE_MORTAR
    assert np.all(outline_distance(p, p.x[mor], p.y[mor]) > w)  # mortar centres outside
    assert p.info["n_mortar"] == mor.sum() and p.info["n_itz"] == itz.sum()


# --------------------------------------------------------------- sizes, contacts, box
@pytest.mark.parametrize("name", list(CASES))
def test_mortar_diameters_scaled_by_growth_factor(specs, name):
    p, _ = specs[name]
    g = p.info["growth_factor"]
    d = 2 * p.r[p.phase == PHASE_MORTAR]
    lo, hi = 0.25e-3 * g, 0.75e-3 * g
    assert d.min() >= lo * (1 - 1e-12) and d.max() <= hi * (1 + 1e-12)
    assert d.min() < lo * 1.03 and d.max() > hi * 0.97
    assert p.info["d_mortar_min"] == d.min() and p.info["d_mortar_max"] == d.max()
    assert abs(np.mean(d) - 0.5e-3 * g) < 0.03e-3
    if name != "mortar20":  # dense: grown radii, overlaps and a well-connected network
        assert 1.03 < g < 1.25
        assert p.info["coordination_mortar"] > 4.5
        assert 0.08 < p.info["mean_overlap_over_R_mortar"] < 0.25
    else:  # 20 % with 400 discs is below jamming: shrunk, near-contacts
        assert g < 1.0 and p.info["coordination_near"] > 2.5


@pytest.mark.parametrize("name", list(CASES))
def test_discs_inside_box_with_flat_faces(specs, name):
    p, _ = specs[name]
    tol = 1e-9
    assert np.all((p.x >= 0) & (p.x <= W) & (p.y >= 0) & (p.y <= H))
    assert np.all(p.x - p.r >= -tol) and np.all(p.x + p.r <= W + tol)
    assert np.all(p.y - p.r >= -tol) and np.all(p.y + p.r <= H + tol)
    # loading faces: the outermost discs reach each wall (within 0.02 mm)
    assert np.min(p.y - p.r) < 2e-5 and np.max(p.y + p.r) > H - 2e-5
    assert np.min(p.x - p.r) < 2e-5 and np.max(p.x + p.r) > W - 2e-5
    # dense specimens: flat top / bottom layers, in every 1 mm strip a disc reaches the plate
    # (the 20 % packing is below jamming, its boundary layer is as loose as its interior)
    for lo in np.arange(0, W, 1e-3) if name != "mortar20" else []:
        s = (p.x >= lo) & (p.x < lo + 1e-3)
        assert np.min(p.y[s] - p.r[s]) < 0.1e-3 and np.max(p.y[s] + p.r[s]) > H - 0.1e-3


def test_generation_time(specs):
    for name, (_, cpu) in specs.items():
        assert cpu < 15.0, (name, cpu)  # target < 5 s; generous against a busy machine


def test_same_specimen_whatever_the_blas_threads():
    """The relaxation's L-BFGS-B calls OpenBLAS, whose sums change order with its thread count
    (two threads gave another packing, and 61.9 against 66.6 MPa for the mortar's peak): the
    specimen is generated with one BLAS thread (blas.py), the same in a process whose
    environment asks for two, and the caller's thread count is restored after."""
    import os
    import subprocess
    import sys

    from dempore_warp import blas

    code = (
        "import numpy as np; from dempore_warp.specimen import generate_specimen; "
        "p = generate_specimen('mortar', seed=1); "
        "print(repr(np.round(np.concatenate([p.x, p.y, p.r]), 15).tolist()))"
    )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    two = np.array(eval(out.stdout.strip().splitlines()[-1]))
    before = blas.threads()
    p = generate_specimen("mortar", seed=1)  # the paper's size: a smaller one did not show it
    assert blas.threads() == before and len(before) >= 1
    one = np.round(np.concatenate([p.x, p.y, p.r]), 15)
    assert np.array_equal(one, two)


# --------------------------------------------------------------- which packing: fingerprint, shipped files
def test_fingerprint_tells_packings_apart_and_survives_a_csv_round_trip(specs, tmp_path):
    p = specs["itz"][0]
    save_csv(p, tmp_path / "itz.csv")
    assert fingerprint(load_csv(tmp_path / "itz.csv")) == fingerprint(p)
    assert fingerprint(generate_specimen("itz", seed=1)) == fingerprint(p)  # same seed, same kernels
    r1 = p.r.copy()
    r1[0] = np.nextafter(r1[0], 1.0)  # one ULP of one radius
    c1 = p.clump.copy()
    c1[0] += 1
    for field, arr in (("r", r1), ("clump", c1), ("x", p.x[::-1].copy())):  # x: the same values, reordered
        q = Packing(**{k: getattr(p, k) for k in ("x", "y", "r", "phase", "clump", "width", "height")})
        setattr(q, field, arr)
        assert fingerprint(q) != fingerprint(p), field
    q = Packing(p.x, p.y, p.r, p.phase, p.clump, p.width + 1e-3, p.height)
    assert fingerprint(q) != fingerprint(p)
    assert len(fingerprint(p)) == 16 and int(fingerprint(p), 16) >= 0
    assert "OpenBLAS" in p.info["blas"] or p.info["blas"] == ""  # the kernels it was relaxed with


SHIPPED = Path(__file__).resolve().parents[2] / "configs" / "specimens"
SHIPPED_KERNELS = "SkylakeX"  # the OpenBLAS kernel set the shipped packings were generated with


@pytest.mark.parametrize("name,kind", [("mortar5", "mortar"), ("aggregate", "aggregate"), ("itz", "itz")])
def test_shipped_packings_are_the_generators_seed_1(specs, name, kind):
    """configs/specimens/<kind>_seed1.csv is generate_specimen(kind, seed=1) (the configs'
    specimens) as written by `python -m dempore_warp specimen`: checked where OpenBLAS picks the
    kernels it was made with; elsewhere the generator gives another packing for the same seed
    (docs/reproducibility.md), which the file exists to avoid, and only its geometry is checked."""
    q = load_csv(SHIPPED / f"{kind}_seed1.csv")
    p = specs[name][0]
    assert (q.width, q.height) == (W, H) and abs(q.n - p.n) <= 0.02 * p.n  # (the ITZ disc count is searched)
    assert sorted(set(q.phase.tolist())) == sorted(set(p.phase.tolist()))
    assert np.all(q.x - q.r >= -1e-12) and np.all(q.x + q.r <= W + 1e-12)
    assert measure_porosity(q, region_mask=mortar_region(q)) == pytest.approx(0.05, abs=0.005)
    if SHIPPED_KERNELS not in p.info["blas"]:
        pytest.skip(f"this OpenBLAS picks other kernels ({p.info['blas']}): another packing for seed 1")
    assert fingerprint(q) == fingerprint(p)


def test_outline_distance_equals_the_loop_over_every_disc():
    """The k-d tree search of the distance to a union of discs against the direct minimum over all
    discs (the oracle), bit for bit, with enough discs that many points need the wider search."""
    from dempore_warp.specimen import _outline_distance

    rng = np.random.default_rng(3)
    for n in (5, 400):
        ax, ay, ar = rng.uniform(0, 1e-2, n), rng.uniform(0, 1e-2, n), rng.uniform(1e-5, 2e-3, n)
        X, Y = np.meshgrid(np.linspace(-1e-3, 1.1e-2, 120), np.linspace(-1e-3, 1.1e-2, 110))
        direct = np.full(X.shape, np.inf)
        for cx, cy, cr in zip(ax, ay, ar):
            direct = np.minimum(direct, np.hypot(X - cx, Y - cy) - cr)
        assert np.array_equal(_outline_distance(X, Y, ax, ay, ar), direct)
