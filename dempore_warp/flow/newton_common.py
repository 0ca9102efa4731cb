"""What the host Newton (implicit.py) and the device Newton (newton_device.py) share: the
iteration's constants, its stopping rule and the failure the runner retries at dt / 2.

Both steppers import it, so neither imports the other for these. The choice tuples
(``PREDICTORS``, ``PRECONDITIONERS``) are the flow's own; the config schema offers them."""

from __future__ import annotations

import numpy as np

LINE_SEARCH = 6
DS_CHOP = 0.3  # largest saturation change of one Newton update
ROUNDOFF = 64.0 * np.finfo(np.float64).eps  # relative round-off of a residual's terms (float64 host sums)
STALL_WINDOW, STALL_TOL = 3, 100.0  # accept a residual <= 100 x tol that has not halved in 3 iterations
MAX_NEWTON = 25  # Newton iterations of a step (implicit.py's doc; config flow.max_newton has the same default)
PREDICTORS = ("auto", "none", "linear")  # Newton's first pressure (implicit.pick_predictor)
PRECONDITIONERS = ("amg", "jacobi")  # BiCGSTAB's preconditioner (newton_device.py)


class StepFailed(Exception):
    """An implicit step that cannot be taken at this dt (the runner retries with a smaller one)."""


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
    return (len(history) > STALL_WINDOW and history[-1] <= STALL_TOL * tol
            and history[-1] > 0.5 * history[-1 - STALL_WINDOW])
