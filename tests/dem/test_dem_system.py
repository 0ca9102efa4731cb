"""Many-body oracles: momentum conservation, rigid clumps, the stability check."""

import numpy as np
import pytest

from dempore_warp.dem.build import sphere_mass


def _cluster(seed, n=24):
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    r = rng.uniform(1.2e-4, 1.8e-4, n)
    xy = g * 3.2e-4 + rng.normal(0, 1e-5, (n, 2)) + 2e-3
    return xy[:, 0], xy[:, 1], r


def test_linear_momentum_conserved_without_damping(dem):
    x, y, r = _cluster(3)
    clump = np.full(len(r), -1)
    clump[[0, 1, 6]] = 0  # one rigid clump inside the cluster
    m, d, run = dem.scene(x, y, r, clump=clump, damping=0.0, dt=1e-8, bond_range=1.15)
    assert d.counters["bonds_initial"] > 20
    rng = np.random.default_rng(0)
    v = rng.normal(0, 0.2, (len(r), 2))
    mass = sphere_mass(r, 2600.0)
    d.v.assign(v)
    cv = d.clump_v.numpy()
    cv[0] = (mass[[0, 1, 6], None] * v[[0, 1, 6]]).sum(0) / mass[[0, 1, 6]].sum()
    d.clump_v.assign(cv)
    d.v.assign(np.where(clump[:, None] == 0, cv[0], v))
    p0 = (mass[:, None] * d.v.numpy()).sum(0)
    scale = (mass[:, None] * np.abs(d.v.numpy())).sum()
    run.chunk = 50
    for _ in range(20):
        run.advance()
    p1 = (mass[:, None] * d.v.numpy()).sum(0)
    st = d.contact_state.numpy()
    assert np.any(st == 1)
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)
    assert np.abs(d.v.numpy() - v).max() > 1e-3, "the bodies interacted"


def test_clump_moves_as_one_rigid_body(dem):
    # three overlapping spheres form a clump; a fourth sphere hits it off-centre
    r = np.array([2e-4, 2e-4, 2e-4, 1.5e-4])
    x = np.array([3e-3, 3.3e-3, 3.15e-3, 2.6645e-3])
    y = np.array([3e-3, 3e-3, 3.26e-3, 3.1e-3])
    clump = np.array([0, 0, 0, -1])
    m, d, run = dem.scene(x, y, r, clump=clump, damping=0.0, dt=1e-8, bond_range=1.0)
    v = np.zeros((4, 2))
    v[3] = [0.5, 0.0]
    d.v.assign(v)
    dist0 = np.linalg.norm(d.x.numpy()[:3, None] - d.x.numpy()[None, :3], axis=-1)
    run.chunk = 20
    for _ in range(60):
        run.advance()
    xs, vs = d.x.numpy(), d.v.numpy()
    dist = np.linalg.norm(xs[:3, None] - xs[None, :3], axis=-1)
    np.testing.assert_allclose(dist, dist0, atol=1e-15)
    w = d.clump_omega.numpy()[0]
    xc, vc = d.clump_x.numpy()[0], d.clump_v.numpy()[0]
    arm = xs[:3] - xc
    np.testing.assert_allclose(vs[:3], vc + w * np.stack([-arm[:, 1], arm[:, 0]], 1), rtol=0, atol=1e-12)
    assert abs(w) > 1e-3 and np.linalg.norm(vc) > 1e-3, "the off-centre hit made it translate and spin"
    np.testing.assert_allclose(d.omega.numpy()[:3], w)


def test_time_step_above_stability_limit_is_refused(dem):
    x, y, r = _cluster(1, n=9)
    with pytest.raises(ValueError, match="dem.dt"):
        dem.scene(x, y, r, dt=1e-6, bond_range=1.1)


def test_divergence_stops_with_step_and_sphere(dem):
    x, y, r = _cluster(2, n=9)
    m, d, run = dem.scene(x, y, r, dt=1e-8, bond_range=1.1, max_speed=5.0)
    v = np.zeros((9, 2))
    v[4] = [30.0, 0.0]
    d.v.assign(v)
    with pytest.raises(FloatingPointError, match=r"step 1: the DEM diverged: sphere 4 .*dem.max_speed"):
        run.advance()
    m, d, run = dem.scene(x, y, r, dt=1e-8, bond_range=1.1)
    v[4] = [np.nan, 0.0]
    d.v.assign(v)
    with pytest.raises(FloatingPointError, match=r"sphere 4 has a non-finite"):
        run.advance()
