"""Explicit flow step (docs/numerics.md §2): forward Euler on the phase masses, then the EOS.

One step, in order (no host synchronisation):
    raw fluxes (pass 1)  -> per VP and phase: unlimited outgoing rate ``out``
    limiter              -> alpha = min(1, m / (dt * out)) (1 where out = 0)
    scatter (pass 2)     -> every channel's flux of a phase is scaled by its donor's alpha;
                            per-VP net rates; boundary in/out masses (float64)
    update               -> m += dt * rate; EOS -> pressure, saturation

Outflow-limiting rule: a VP can lose at most what it holds of a phase within one step; all its
outgoing fluxes of that phase are scaled by the same factor alpha, so the outflow is
dt * alpha * out <= m and the flux leaving one VP is the flux arriving at the other (conserved to
round-off). Incoming fluxes are not scaled (they are limited by their own donors). A remaining
round-off negative (|m| ~ ulp) is clamped to 0 and the clamped mass is counted in
``clipped_mass`` so that the reported balance stays exact.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import warp as wp

from . import eos as _eos_module
from . import fluxes as _fluxes_module
from .eos import update_pressure
from .fluxes import host_conductances, raw_fluxes, scatter_fluxes
from .types import IN_GAS, IN_LIQUID, OUT_GAS, OUT_LIQUID, side_slot

wp.set_module_options({"enable_backward": False})


@wp.kernel
def outflow_limiter(
    # Model:
    dt: Any,
    # Data in:
    m_l: wp.array(dtype=Any),
    m_g: wp.array(dtype=Any),
    out_l: wp.array(dtype=Any),
    out_g: wp.array(dtype=Any),
    # Data out:
    alpha_l: wp.array(dtype=Any),
    alpha_g: wp.array(dtype=Any),
):
    i = wp.tid()
    one = type(dt)(1.0)
    zero = type(dt)(0.0)
    a = one
    if dt * out_l[i] > m_l[i]:
        a = wp.max(m_l[i], zero) / (dt * out_l[i])
    alpha_l[i] = a
    b = one
    if dt * out_g[i] > m_g[i]:
        b = wp.max(m_g[i], zero) / (dt * out_g[i])
    alpha_g[i] = b


@wp.kernel
def update_masses(
    # Model:
    dt: Any,
    # Data in:
    rate_l: wp.array(dtype=Any),
    rate_g: wp.array(dtype=Any),
    # Data in/out:
    m_l: wp.array(dtype=Any),
    m_g: wp.array(dtype=Any),
    # Data out:
    clipped_mass: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    zero = type(dt)(0.0)
    ml = m_l[i] + dt * rate_l[i]
    mg = m_g[i] + dt * rate_g[i]
    if ml < zero:
        wp.atomic_add(clipped_mass, 0, -wp.float64(ml))
        ml = zero
    if mg < zero:
        wp.atomic_add(clipped_mass, 1, -wp.float64(mg))
        mg = zero
    m_l[i] = ml
    m_g[i] = mg


def explicit_step(m, d, dt):
    """Advance the flow by one forward-Euler step of dt seconds (no host synchronisation)."""
    p = m.precision
    raw_fluxes(m, d)
    wp.launch(
        outflow_limiter,
        m.n_pores,
        inputs=[p.s(dt), d.vp_liquid_mass, d.vp_gas_mass, d.out_liquid, d.out_gas],
        outputs=[d.alpha_liquid, d.alpha_gas],
        device=m.device,
    )
    scatter_fluxes(m, d, dt)
    wp.launch(
        update_masses,
        m.n_pores,
        inputs=[p.s(dt), d.rate_liquid, d.rate_gas],
        outputs=[d.vp_liquid_mass, d.vp_gas_mass, d.clipped_mass],
        device=m.device,
    )
    update_pressure(m, d)


def stable_dt(m, d, safety=None, liquid=False):
    """safety * min_i c_i V_i / (lambda_i * sum_j k_ij)  (s), host-side.

    k_ij = h^3 t_z / (12 L) over the VP's channels and open faces; c_i = s c_l + (1 - s) / p
    (effective compressibility by volume fractions, p absolute); lambda_i = s / mu_l +
    (1 - s) / mu_g (mobility by volume fractions), so lambda_i k_ij is the conductance G_ij of
    docs/model.md §5 with the viscosity of the phase the VP holds. The bound is a VP's pressure
    relaxation time (dp/dt = sum G dP / (c V)), c_i V_i / sum G. The meniscus and upwinded fluxes
    are linear in the pressure difference with the same conductances. Returns inf for no channels.

    The bound follows the state: liquid (c_l ~ 1e-10 1/Pa) is ~1e5 times stiffer than gas, so a
    run that fills dry VPs needs ``liquid=True`` (every VP taken as saturated, s = 1: the stiffest
    state except gas entering a fully wet VP, which has mobility 1/mu_g, 55x more).
    """
    safety = m.safety if safety is None else safety
    V = d.vp_volume.numpy().astype(np.float64)
    s = np.ones(m.n_pores) if liquid else d.vp_saturation.numpy().astype(np.float64)
    pa = np.maximum(m.p0 + d.vp_pressure.numpy().astype(np.float64), 1e-300)
    ksum = np.zeros(m.n_pores)
    kt, kf = host_conductances(m)
    np.add.at(ksum, m.throat_i.numpy(), kt)
    np.add.at(ksum, m.throat_j.numpy(), kt)
    np.add.at(ksum, m.face_pore.numpy(), kf)
    c = s * m.c_l + (1.0 - s) / pa
    lam = s / m.mu_l + (1.0 - s) / m.mu_g
    rate = lam * ksum / (c * V)
    return safety / float(rate.max()) if rate.max() > 0.0 else float("inf")


PRESSURE_BOUND = 1e9  # Pa: ten times what concrete's pores can hold; beyond it the run diverged


class FlowDiverged(RuntimeError):
    """The flow cannot be advanced: names the step, the time and the cause."""


@wp.kernel
def state_flags(
    bound: Any,
    # Data in:
    q: wp.array(dtype=Any),
    ml: wp.array(dtype=Any),
    mg: wp.array(dtype=Any),
    # Data out:
    flags: wp.array(dtype=wp.int32),
):
    """flags[0]: a non-finite value, [1]: |q| > bound, [2]: a negative mass (any VP)."""
    i = wp.tid()
    zero = q[i] * type(q[i])(0.0)
    if not (wp.isfinite(q[i]) and wp.isfinite(ml[i]) and wp.isfinite(mg[i])):
        flags[0] = 1
    elif wp.abs(q[i]) > bound:
        flags[1] = 1
    if ml[i] < zero or mg[i] < zero:
        flags[2] = 1


def check_state(m, d, where, pressure_bound=PRESSURE_BOUND):
    """Stop with a FlowDiverged naming ``where``, the VP and the quantity when the state is not
    physical: a non-finite pressure or mass, |gauge pressure| > pressure_bound, a negative mass.
    A device reduction decides (three flags come back); the arrays are copied only to name the VP."""
    flags = wp.zeros(3, dtype=wp.int32, device=m.device)
    wp.launch(
        state_flags,
        m.n_pores,
        inputs=[m.precision.s(pressure_bound), d.vp_pressure, d.vp_liquid_mass, d.vp_gas_mass],
        outputs=[flags],
        device=m.device,
    )
    if not flags.numpy().any():
        return
    ml, mg = d.vp_liquid_mass.numpy(), d.vp_gas_mass.numpy()
    q = d.vp_pressure.numpy()
    for name, a in (("pressure", q), ("liquid mass", ml), ("gas mass", mg)):
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argmax(bad))
            raise FlowDiverged(f"flow diverged at {where}: {name} of VP {k} is {a[k]}")
    if len(q) and np.abs(q).max() > pressure_bound:
        k = int(np.argmax(np.abs(q)))
        raise FlowDiverged(
            f"flow diverged at {where}: pressure of VP {k} is {q[k] + m.p0:.4g} Pa, beyond +-{pressure_bound:.3g} Pa"
        )
    for name, a in (("liquid mass", ml), ("gas mass", mg)):
        if (a < 0).any():
            k = int(np.argmin(a))
            raise FlowDiverged(f"flow diverged at {where}: {name} of VP {k} is negative ({a[k]:.3g} kg)")


def mass_balance(m, d):
    """Per phase: stored now, stored at the reset, boundary in / out, clipped, and the relative
    error (stored - stored0 + out - in - clipped) / max(stored0 + in, tiny). kg, float64."""
    stored = d.stored_mass()
    b = d.boundary_mass.numpy()
    c = d.clipped_mass.numpy()
    res = {}
    for k, (name, i_in, i_out) in enumerate((("liquid", IN_LIQUID, OUT_LIQUID), ("gas", IN_GAS, OUT_GAS))):
        s0 = d.initial_mass[k]
        err = stored[k] - s0 + b[i_out] - b[i_in] - c[k]
        scale = max(s0 + b[i_in], 1e-300)
        res[name] = {
            "stored": stored[k],
            "stored0": s0,
            "inflow": float(b[i_in]),
            "outflow": float(b[i_out]),
            "clipped": float(c[k]),
            "error": float(err),
            "relative_error": float(err / scale),
        }
    return res


def boundary_by_side(d, side_names=("bottom", "top", "left", "right")):
    """Per phase and side: the mass (kg, float64) that entered and left through that side's
    faces since the balance was reset; the sides' sums are the totals of ``mass_balance``."""
    b = d.boundary_mass.numpy()
    return {
        name: {
            s: {"inflow": float(b[side_slot(k, i_in)]), "outflow": float(b[side_slot(k, i_out)])}
            for k, s in enumerate(side_names)
        }
        for name, i_in, i_out in (("liquid", IN_LIQUID, OUT_LIQUID), ("gas", IN_GAS, OUT_GAS))
    }


def reset_balance(d):
    """Start the mass balance from the current state."""
    d.initial_mass = d.stored_mass()
    d.boundary_mass.zero_()
    d.clipped_mass.zero_()


class FlowRunner:
    """Advance the explicit flow with a fixed dt, ``n`` steps at a time.

    With ``capture=True`` a block of ``chunk`` steps is recorded once as a graph (a CUDA graph on
    GPU, Warp's replay on CPU) and replayed; leftover steps replay a one-step graph. Changing dt
    drops the graphs (dt is baked into them).

    With ``check=True`` (default) the state is checked on the host after every block of at most
    ``chunk`` steps (``check_state``): a dt above the stability bound (an explicit_safety > 1)
    makes the pressures oscillate and grow without bound, and the run stops with a FlowDiverged
    naming the step, the VP and dt against the bound instead of carrying on with garbage (the
    outflow limiter keeps the masses >= 0, so that garbage stays finite and conserved).
    """

    def __init__(self, m, d, dt=None, chunk: int = 100, capture: bool = False, check: bool = True):
        self.m, self.d, self.chunk, self.capture, self.check = m, d, int(chunk), capture, check
        self.dt = stable_dt(m, d) if dt is None else float(dt)
        self._graphs = {}

    def set_dt(self, dt):
        if float(dt) != self.dt:
            self.dt = float(dt)
            self._graphs = {}

    def _graph(self, size):
        if size not in self._graphs:
            for mod in (_eos_module, _fluxes_module, sys.modules[__name__]):
                wp.load_module(mod, device=self.m.device)
            with wp.ScopedCapture(device=self.m.device) as cap:
                for _ in range(size):
                    explicit_step(self.m, self.d, self.dt)
            self._graphs[size] = cap.graph
        return self._graphs[size]

    def advance(self, n: int = 1):
        m, d, n = self.m, self.d, int(n)
        while n > 0:
            block = min(n, self.chunk)
            if not self.capture:
                for _ in range(block):
                    explicit_step(m, d, self.dt)
            elif block == self.chunk:
                wp.capture_launch(self._graph(self.chunk))
            else:
                for _ in range(block):
                    wp.capture_launch(self._graph(1))
            d.step += block
            d.time += block * self.dt
            n -= block
            if self.check:
                self._check(block)

    def _check(self, block):
        d = self.d
        try:
            check_state(self.m, d, f"explicit step {d.step}")
        except FlowDiverged as exc:
            bound = stable_dt(self.m, d, safety=1.0, liquid=True)  # geometry only: the state is garbage
            raise FlowDiverged(
                f"{exc} (within the last {block} steps, t = {d.time:.6g} s); dt = {self.dt:.4g} s is "
                f"{self.dt / bound:.3g} x the liquid stability bound c_l V / sum G = {bound:.4g} s "
                f"(flow.explicit_safety <= 1 keeps dt within it)"
            ) from None

    def face_rates(self):
        """(liquid, gas) kg/s out of each VP through each face, from the current state (raw,
        unlimited; sealed faces 0). Leaves the work arrays of a pass-1 evaluation."""
        raw_fluxes(self.m, self.d)
        return self.d.face_flux_liquid.numpy().copy(), self.d.face_flux_gas.numpy().copy()

    def throat_rates(self):
        """(liquid, gas) kg/s from throat_i to throat_j, from the current state (raw)."""
        raw_fluxes(self.m, self.d)
        return self.d.throat_flux_liquid.numpy().copy(), self.d.throat_flux_gas.numpy().copy()

    def mass_balance(self):
        return mass_balance(self.m, self.d)
