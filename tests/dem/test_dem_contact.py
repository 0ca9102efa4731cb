"""Two-sphere oracles for the contact law (docs/model.md §3): stiffness, damping, bond strength."""

import math

import numpy as np
import pytest


E = 16.8e9
R1, R2 = 2.0e-4, 1.5e-4


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_bond_oscillation_period_matches_kn_and_mass(precision, dem):
    """A bonded pair (damping off) oscillates with T = 2 pi sqrt(m_red / K_n)."""
    gap = R1 + R2 - 1e-6  # slightly overlapped: a bond with a rest overlap, no initial force
    m, d, run = dem.scene([0.0, gap], [0.0, 0.0], [R1, R2], damping=0.0, dt=4e-9, precision=precision)
    dem.set_velocity(d, [[-0.5, 0.0], [0.5, 0.0]])  # amplitude ~5e-8 m: many float32 ulps, bond stays intact
    xs = []
    for _ in range(2000):
        run.advance()
        x = d.x.numpy()
        xs.append(float(x[1, 0]) - float(x[0, 0]) - gap)
    xs = np.asarray(xs)
    t = (np.arange(len(xs)) + 1) * m.dt
    up = np.flatnonzero((xs[:-1] < 0) & (xs[1:] >= 0))
    # linear interpolation of upward zero crossings
    tc = t[up] - xs[up] * (t[up + 1] - t[up]) / (xs[up + 1] - xs[up])
    measured = np.mean(np.diff(tc))
    expected = dem.period(dem.kn_pair(E, R1, R2), dem.mass(R1), dem.mass(R2))
    assert len(tc) >= 3
    assert measured == pytest.approx(expected, rel=2e-3)
    assert dem.first_contact(m, d)["state"] == 1  # the bond never broke (tiny amplitude)


@pytest.mark.parametrize("alpha", [0.0, 0.2, 0.5])
def test_restitution_with_local_damping(alpha, dem):
    """A sphere bouncing off a plate leaves with e = sqrt((1 - alpha) / (1 + alpha))."""
    r = 2.0e-4
    m, d, run = dem.scene([0.0], [r], [r], plates=(0.0, 1.0), damping=alpha, dt=2e-9)
    v0 = -0.05
    dem.set_velocity(d, [[0.0, v0]])
    for _ in range(2000):
        run.advance()
        if d.x.numpy()[0, 1] > r:  # out of contact: no force acts any more
            break
    v1 = d.v.numpy()[0, 1]
    assert v1 / -v0 == pytest.approx(math.sqrt((1 - alpha) / (1 + alpha)), rel=5e-3)


def _pull_apart(dem, speed, steps, phase=None, **kw):
    gap = R1 + R2 - 2e-6
    m, d, run = dem.scene([0.0, gap], [0.0, 0.0], [R1, R2], density=1e12, dt=1e-7, phase=phase, **kw)
    dem.set_velocity(d, [[-speed, 0.0], [speed, 0.0]])  # huge masses: near-kinematic motion
    hist = []
    for _ in range(steps):
        run.advance()
        c = dem.first_contact(m, d)
        hist.append((c["state"], c["fn"], c["fs"]))
    return m, d, run, hist


# per-phase bond strengths (docs/model.md §3): (phases of the two spheres, dem keys, the pair's
# factor on T_c and C_c by the min rule: YADE's)
PHASE_PAIRS = {
    "mortar-mortar": (None, {}, 1.0),
    "mortar-aggregate": ([0, 1], {"aggregate_strength_ratio": 0.5}, 0.5),
    "ITZ-mortar, ITZ stronger": ([2, 0], {"itz_strength_ratio": 2.0}, 1.0),
    "ITZ-ITZ": ([2, 2], {"itz_strength_ratio": 0.3, "aggregate_strength_ratio": 0.5}, 0.3),
    "mortar-mortar, ratios set": ([0, 0], {"itz_strength_ratio": 0.3, "aggregate_strength_ratio": 0.5}, 1.0),
}


@pytest.mark.parametrize("pair", list(PHASE_PAIRS))
def test_bond_breaks_in_tension_at_tc_rmin2_and_never_rebonds(pair, dem):
    phase, keys, factor = PHASE_PAIRS[pair]
    speed = 1e-2
    m, d, run, hist = _pull_apart(dem, speed, 400, phase=phase, damping=0.0, **keys)
    states = np.array([h[0] for h in hist])
    fn = np.array([h[1] for h in hist])
    k_break = int(np.argmax(states == 2))
    assert states[0] == 1 and k_break > 0, "the bond must break during the pull"
    limit = factor * 28e6 * min(R1, R2) ** 2
    step_increment = dem.kn_pair(E, R1, R2) * 2 * speed * m.dt
    # last intact step carried at most the limit; the breaking step exceeded it by one increment at most
    assert -fn[k_break - 1] <= limit
    assert -fn[k_break - 1] >= limit - 1.01 * step_increment
    assert np.all(fn[k_break:] >= 0.0), "a broken bond carries no tension"
    # push back together: contact is frictional (compression only) and stays broken
    dem.set_velocity(d, [[speed, 0.0], [-speed, 0.0]])
    for _ in range(600):
        run.advance()
        c = dem.first_contact(m, d)
        assert c["state"] == 2 and c["fn"] >= 0.0
    assert c["fn"] > 0.0, "the pair is back in compression"
    dem.set_velocity(d, [[-speed, 0.0], [speed, 0.0]])
    for _ in range(200):
        run.advance()
        assert dem.first_contact(m, d)["fn"] >= 0.0


@pytest.mark.parametrize("pair", list(PHASE_PAIRS))
def test_shear_failure_at_cohesion_plus_friction_then_sliding_bound(pair, dem):
    """Shear + slow compression: the bond breaks at |F_s| = C_c R^2 + F_n tan(mu); then |F_s| = F_n tan(mu)."""
    phase, keys, factor = PHASE_PAIRS[pair]
    gap = R1 + R2 - 2e-6
    m, d, run = dem.scene([0.0, gap], [0.0, 0.0], [R1, R2], density=1e12, dt=1e-7, damping=0.0, phase=phase, **keys)
    dem.set_velocity(d, [[2e-3, -2e-2], [-2e-3, 2e-2]])
    hist = []
    for _ in range(6000):
        run.advance()
        c = dem.first_contact(m, d)
        hist.append((c["state"], c["fn"], c["fs"]))
        if c["state"] == 2 and len(hist) > 20 and hist[-20][0] == 2:
            break
    st = np.array([h[0] for h in hist])
    fn = np.array([h[1] for h in hist])
    fs = np.array([h[2] for h in hist])
    k = int(np.argmax(st == 2))
    assert k > 0
    tan_mu = math.tan(math.radians(18.0))
    limit_prev = factor * 180e6 * min(R1, R2) ** 2 + fn[k - 1] * tan_mu
    assert fn[k - 1] > 0
    assert abs(fs[k - 1]) <= limit_prev
    ks = 0.2 * dem.kn_pair(E, R1, R2)
    increment = ks * 2 * 2e-2 * m.dt * 1.01 + abs(fn[k] - fn[k - 1]) * tan_mu
    assert abs(fs[k - 1]) >= limit_prev - increment
    # after the break: Coulomb sliding at the friction bound
    np.testing.assert_allclose(np.abs(fs[k + 1 :]), fn[k + 1 :] * tan_mu, rtol=1e-12)
