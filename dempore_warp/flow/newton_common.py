"""What the host Newton (implicit.py) and the device Newton (newton_device.py) share: the
iteration's constants, the Newton loop (``newton_solve``) driven by a backend, its stopping
rule, the conservative mass update at the converged state (``conservative_update``) and the
failure the runner retries at dt / 2.

A backend (implicit.HostNewton: numpy and a sparse LU; newton_device.DeviceNewton: Warp arrays,
BiCGSTAB) holds one step's iterate and answers the loop's few calls:
- ``system``: the ImplicitSystem or DeviceSystem whose ``newton_iterations`` the loop sets;
- ``start()``: Newton's first iterate evaluated (warm start, predictor), its Norms;
- ``solve(tol)``: the Newton update dx of J dx = -R at the iterate (tol: Newton's, Pa);
- ``trial(lam)``: the iterate moved by lam dx (limited, s kept in [0, 1]) evaluated, its Norms
  (``rms_at_base`` at the compressibilities of the iterate: the line search's merit);
- ``accept()``: the last trial becomes the iterate;
- ``worst_vp()``: the VP of the largest residual (StepFailed's message);
- ``write_state(d)``: the channel fluxes and the Newton pressure of the iterate into the state.
Where the two differ in ways their results depend on (the predictor's and the warm start's
handling, the device's first trial launched between the solve's halves to share a read-back),
the difference stays inside the backend.

Both steppers import it, so neither imports the other for these. The choice tuples
(``PREDICTORS``, ``PRECONDITIONERS``) are the flow's own; the config schema offers them."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .eos import update_pressure
from .explicit import update_masses
from .fluxes import scatter_fluxes, zero_rates

LINE_SEARCH = 6
DS_CHOP = 0.3  # largest saturation change of one Newton update
ROUNDOFF = 64.0 * np.finfo(np.float64).eps  # relative round-off of a residual's terms (float64 host sums)
STALL_WINDOW, STALL_TOL = 3, 100.0  # accept a residual <= 100 x tol that has not halved in 3 iterations
MAX_NEWTON = 25  # Newton iterations of a step (implicit.py's doc; config flow.max_newton has the same default)
PREDICTORS = ("auto", "none", "linear")  # Newton's first pressure (implicit.pick_predictor)
PRECONDITIONERS = ("amg", "jacobi", "cpr")  # BiCGSTAB's preconditioner (newton_device.py)


class StepFailed(Exception):
    """An implicit step that cannot be taken at this dt (the runner retries with a smaller one)."""


class Norms(NamedTuple):
    """The residual norms of one evaluation (Pa): the largest above its round-off floor, the rms,
    the rms at the base point's scaling (the line search's merit), and the largest |q|."""

    largest: float
    rms: float
    rms_at_base: float
    q_max: float


def newton_solve(backend, p0, n, newton_tol=1e-7, max_newton=MAX_NEWTON, accept_tol=0.0):
    """Newton on the backend's iterate (module doc) until ``newton_done``: each iteration one
    linear solve, then a backtracking line search on the rms residual at the base point's
    scaling (lam halved up to LINE_SEARCH trials, the last one taken whatever its merit).
    ``p0``: the pressure scale (Pa) of the tolerance, newton_tol x (p0 + largest |q| of the
    start); ``n``: the VPs. Raises StepFailed (newton_done, or the backend's solve)."""
    start = backend.start()
    tol = newton_tol * (p0 + start.q_max if n else p0)
    history, l2 = [start.largest], start.rms
    for it in range(max_newton + 1):
        backend.system.newton_iterations = it  # so far (also when StepFailed leaves the loop)
        if newton_done(it, history, tol, max_newton, accept_tol, backend.worst_vp):
            break
        backend.solve(tol)
        lam = 1.0
        for _ls in range(LINE_SEARCH):
            got = backend.trial(lam)
            if got.rms_at_base < l2 or _ls == LINE_SEARCH - 1:
                break
            lam *= 0.5
        backend.accept()
        history.append(got.largest)
        l2 = got.rms


def conservative_update(m, d, dt, L, backend):
    """The step's mass update from the fluxes at Newton's converged state (``backend.write_state``
    puts them and the Newton pressure into ``d``): scattered pairwise (what leaves one VP enters
    the other, boundary masses counted), masses advanced by dt, then the EOS pressure from the
    new masses (the Newton pressure its first guess). Mass is conserved to round-off whatever
    the Newton tolerance. ``L``: the Launches of ``m.device``."""
    n = m.n_pores
    L.launch(zero_rates, n, [d.rate_liquid, d.rate_gas, d.out_liquid, d.out_gas])
    d.alpha_liquid.fill_(1.0)
    d.alpha_gas.fill_(1.0)
    backend.write_state(d)
    scatter_fluxes(m, d, dt)
    L.launch(
        update_masses,
        n,
        [m.precision.s(dt), d.rate_liquid, d.rate_gas, d.vp_liquid_mass, d.vp_gas_mass, d.clipped_mass],
    )
    update_pressure(m, d)
    d.step += 1
    d.time += dt


def newton_done(it, history, tol, max_newton, accept_tol, worst_vp):
    """Whether Newton stops at iteration ``it`` with the residuals ``history`` (largest, Pa):
    converged, stalled, or slow but acceptable at max_newton. Raises StepFailed where it cannot
    converge (``worst_vp()``: the VP to name)."""
    err = history[-1]
    if err <= tol or stalled(history, tol):
        return True
    if it == max_newton and err <= accept_tol:
        return True  # slow (kinks of the laws) but small: the mass update is conservative regardless
    if it == max_newton:
        raise StepFailed(f"Newton: pressure residual {err:.3g} Pa at VP {worst_vp()} after {max_newton} iterations")
    return False


def stalled(history, tol):
    """Newton has stopped making progress at a small residual (round-off of the fluxes across
    wide channels at large dt): further iterations only repeat it, so the step is taken."""
    return (
        len(history) > STALL_WINDOW
        and history[-1] <= STALL_TOL * tol
        and history[-1] > 0.5 * history[-1 - STALL_WINDOW]
    )
