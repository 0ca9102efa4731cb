"""What the flow tests share: a runner that advances either scheme to a given time, with the
collapse watch, and the Reynolds number and timer of a run (their parameters: scene.py)."""

from __future__ import annotations

import math
import time

import numpy as np

from ..flow import FlowRunner, ImplicitRunner, stable_dt
from ..flow import explicit as _explicit

PRESSURE_BOUND = _explicit.PRESSURE_BOUND  # Pa: beyond it the run diverged
check_state = _explicit.check_state  # stop with a message naming the step, the VP and the quantity
FlowDiverged = _explicit.FlowDiverged
COLLAPSE_WINDOW = 400  # implicit: trial steps over which the step size is judged
COLLAPSE_STEPS = 1e7  # a flow whose last window's steps would need more than this over its horizon collapsed


class SchemeRunner:
    """Advance the flow of either scheme to a time: ``advance_to(t)``; counts steps.

    ``horizon`` (s, the run's simulated duration): a flow whose step size collapses stops with
    a FlowDiverged naming the VP and channel that forced it and the quantity (``_collapse``):
    implicit, when the last COLLAPSE_WINDOW trial steps advanced so little that the horizon
    would take more than COLLAPSE_STEPS of them; explicit, when the stable step does. Off with
    ``allow_long: true``."""

    def __init__(self, cfg, m, d, liquid_bound=True, dt_init=None, horizon=None, **implicit_options):
        self.scheme, self.m, self.d = cfg.flow.scheme, m, d
        fl = cfg.flow
        self.ds_max = fl.ds_max
        self.horizon = None if cfg.allow_long or horizon is None else float(horizon)
        self._window = None
        self.safety, self.liquid_bound = fl.explicit_safety, liquid_bound
        if self.scheme == "implicit":
            self.r = ImplicitRunner(
                m,
                d,
                dt_max=fl.dt_max,
                ds_max=fl.ds_max,
                dt_init=fl.dt_init if dt_init is None else dt_init,
                linear_solver=fl.linear_solver,
                linear_tol=fl.linear_tol,
                linear_maxiter=fl.linear_maxiter,
                preconditioner=fl.preconditioner,
                amg_precision=fl.amg_precision,
                predictor=fl.predictor,
                liquid_solve=fl.liquid_solve,
                **{"max_newton": fl.max_newton, **implicit_options},
            )
        else:
            self.r = FlowRunner(m, d, dt=self._explicit_dt(), capture=True, chunk=200)

    def _explicit_dt(self):
        dt = stable_dt(self.m, self.d, safety=self.safety, liquid=self.liquid_bound)
        if not math.isfinite(dt):
            raise ValueError("explicit flow: the network has no open channel (no stability bound)")
        if self.horizon is not None and self.horizon / dt > COLLAPSE_STEPS:
            rates = np.abs(self.r.throat_rates()[0]) if hasattr(self, "r") else None
            raise FlowDiverged(
                self._collapse(
                    f"the explicit stability bound (flow.explicit_safety = {self.safety:g} x c V / sum G) is "
                    f"dt = {dt:.3g} s, so the {self.horizon:g} s of the run need {self.horizon / dt:.3g} steps",
                    None,
                    rates,
                    "flow.scheme: implicit",
                )
            )
        return dt

    def _collapse(self, why, ds, rates, keys):
        """The message of a collapsed step size: why, the VP whose saturation changed most (ds:
        (np,) weighted changes, or None) and the channel with the largest liquid rate (the widest
        channel when no rates are known)."""
        m, d = self.m, self.d
        ti, tj = m.throat_i.numpy(), m.throat_j.numpy()
        h = m.throat_aperture.numpy().astype(np.float64)
        parts = [f"flow step size collapsed at t = {d.time:.6g} s: {why}"]
        if ds is not None and len(ds):
            k = int(np.argmax(ds))
            parts.append(
                f"VP {k} changed its saturation most ({ds[k]:.3g} over the window, volume "
                f"{float(d.vp_volume.numpy()[k]):.3g} m^3)"
            )
        if len(h):
            c = int(np.argmax(rates)) if rates is not None and len(rates) and np.max(rates) > 0 else int(np.argmax(h))
            what = "carries the largest liquid rate" if rates is not None and len(rates) else "is the widest"
            parts.append(
                f"channel {c} (VPs {ti[c]}-{tj[c]}, aperture {h[c]:.3g} m, length "
                f"{float(m.throat_length.numpy()[c]):.3g} m) {what}"
            )
        return "; ".join(parts) + f"; change {keys}, or set allow_long: true to run it anyway"

    def _watch(self):
        """Implicit: after each trial step, judge the step size over the last window."""
        d, r = self.d, self.r
        trials = r.steps + r.retries
        if self._window is None or trials < self._window[0]:
            self._window = (trials, d.time, d.vp_saturation.numpy().astype(np.float64), r.retries)
            return
        n = trials - self._window[0]
        if n < COLLAPSE_WINDOW:
            return
        advanced = d.time - self._window[1]
        if advanced * COLLAPSE_STEPS < n * self.horizon:
            s = d.vp_saturation.numpy().astype(np.float64)
            ds = np.abs(s - self._window[2]) * r.weight
            tl = np.abs(self.step_rates()[0]) if r.steps else None
            retried = r.retries - self._window[3]
            limit = (
                f"the saturation change per step (flow.ds_max = {self.ds_max:g})"
                if not retried
                else f"retries ({retried} in the window), the last: {r.last_failure}"
            )
            raise FlowDiverged(
                self._collapse(
                    f"the last {n} trial steps ({retried} of them retried) advanced {advanced:.3g} s (mean dt "
                    f"{advanced / n:.3g} s), so the {self.horizon:g} s of the run would take more than "
                    f"{COLLAPSE_STEPS:.0e} steps; the steps are limited by {limit}",
                    ds,
                    tl,
                    "flow.ds_max, flow.max_newton or the network's apertures (network.ch, network.gamma)",
                )
            )
        self._window = (trials, d.time, d.vp_saturation.numpy().astype(np.float64), r.retries)

    def refresh_geometry(self):
        """The model's V, h, L changed in place (coupling): rebuild what depends on them."""
        if self.scheme == "implicit":
            self.r.refresh_geometry()
        else:
            self.r.set_dt(self._explicit_dt())

    @property
    def steps(self):
        return self.r.steps if self.scheme == "implicit" else self.d.step

    @property
    def retries(self):
        return self.r.retries if self.scheme == "implicit" else 0

    @property
    def dt(self):
        return self.r.dt

    def advance_to(self, t, callback=None):
        if self.scheme == "implicit":
            if self.horizon is None:
                self.r.advance(t, callback)
                return

            def watched():
                if callback is not None:
                    callback()
                self._watch()

            self.r.advance(t, watched)
        else:
            n = int(round((t - self.d.time) / self.r.dt))
            if n > 0:
                self.r.advance(n)
            elif t > self.d.time:  # a coupling interval shorter than one stable step
                self.r.set_dt(t - self.d.time)
                self.r.advance(1)
                self.r.set_dt(self._explicit_dt())

    def face_rates(self):
        return self.r.face_rates()

    def throat_rates(self):
        return self.r.throat_rates()

    def step_rates(self):
        """(throat liquid, throat gas, face liquid, face gas) kg/s of the flow as stepped: implicit,
        those the last step applied (``ImplicitRunner.step_rates``); explicit, the raw fluxes of
        the current state (what its next step applies)."""
        if self.scheme == "implicit":
            return self.r.step_rates()
        self.r.face_rates()  # one raw evaluation fills the throat and face arrays
        return self.d.flux_rates()

    def applied_throat_rates(self):
        """(liquid, gas) channel rates kg/s of the flow as stepped (``step_rates``); before this
        runner's first step (a new run, a rebuilt network) the raw rates of the state."""
        return self.step_rates()[:2] if self.steps > 0 else self.throat_rates()

    def mass_balance(self):
        return self.r.mass_balance()


def max_reynolds(m, throat_liquid_rate):
    """Largest channel Reynolds number rho v (2h) / mu = 2 |M| / (mu t_z) of the liquid (M kg/s)."""
    if len(throat_liquid_rate) == 0:
        return 0.0
    return float(np.max(2.0 * np.abs(throat_liquid_rate) / (m.mu_l * m.depth)))


class Timer:
    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self):
        return time.perf_counter() - self.t0
