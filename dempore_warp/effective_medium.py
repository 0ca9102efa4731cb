"""Effective-medium estimates of a graded concrete's permeability from its phases' (docs/validation.md).

The concrete (grading.py) is three phases in 2D: impermeable aggregates (area fraction f, the
sealed clumps: network.aggregate sealed), the ITZ (phi_i, permeability k_i) and the mortar
(phi_m, k_m), f + phi_i + phi_m = 1. The fractions are the specimen's own (``phase_areas``).

1. Matrix (ITZ + mortar, fraction 1 - f; shares c_i = phi_i / (1 - f), c_m = 1 - c_i):
   - arithmetic mean  k_A = c_i k_i + c_m k_m        (layers parallel to the flow: an upper bound)
   - harmonic mean    k_H = 1 / (c_i / k_i + c_m / k_m)  (layers across the flow: a lower bound)
   - 2D Hashin-Shtrikman bounds of an isotropic two-phase matrix (k_i > k_m):
       k_HS+ = k_i + c_m / (1 / (k_m - k_i) + c_i / (2 k_i)),
       k_HS- = k_m + c_i / (1 / (k_i - k_m) + c_m / (2 k_m)),
     k_H <= k_HS- <= k_HS+ <= k_A. The span k_HS+ / k_HS- is how far the matrix's permeability
     can move, given only the shares and isotropy, with the arrangement of the two phases.
2. Aggregates: impermeable circular inclusions at area fraction f in a matrix k_M. A circular
   inclusion of permeability 0 in a 2D field far-field gradient G perturbs the pressure by
   G a^2 cos(t) / r (the no-flux condition dp/dr = 0 at r = a); Maxwell's construction (a circle
   of radius b = a / sqrt(f) holding the inclusion, embedded in the effective medium, gives no
   perturbation outside it) then gives
       k_eff = k_M (1 - f) / (1 + f)
   (2D Maxwell-Garnett; for the coated-cylinder assemblage it is exact, and it is the
   Hashin-Shtrikman upper bound of an isotropic matrix + impermeable-inclusion composite).
3. Estimate (a): k_est = k_A (1 - f) / (1 + f), the area-weighted mean of the matrix times the
   Maxwell factor.
4. Bounds of the three-phase composite: Wiener's, valid for any geometry: 0 (harmonic: the
   aggregates' k = 0 in series) <= k <= phi_i k_i + phi_m k_m = (1 - f) k_A (arithmetic, the
   aggregates carrying nothing); and, replacing the ITZ by the less permeable mortar lowers k
   (the effective permeability rises with each phase's), so k >= k_m (1 - f) / (1 + f), the
   mortar-only concrete's Maxwell estimate, and k <= k_i (1 - f) / (1 + f) (the ITZ-only one,
   an HS upper bound).
"""

from __future__ import annotations

import numpy as np

from .packer import covered, nearest_surface

PHASE_MORTAR, PHASE_AGGREGATE, PHASE_ITZ = 0, 1, 2  # specimen.py's phase codes


def phase_areas(packing, cells=1000):
    """Area fractions of the box {"aggregate": f, "itz": phi_i, "mortar": phi_m} of a packing, from
    its discs and phase column on a raster of ``cells`` cells along the width: a cell is aggregate
    when its centre lies inside an aggregate disc, else it belongs to the phase of the nearest
    disc surface among the ITZ and mortar discs (a void between them goes to the nearer one)."""
    p = packing
    nx = int(cells)
    ny = max(1, int(round(nx * p.height / p.width)))
    agg = p.phase == PHASE_AGGREGATE
    inside = (
        covered(p.x[agg], p.y[agg], p.r[agg], p.width, p.height, nx, ny).ravel()
        if agg.any()
        else np.zeros(nx * ny, bool)
    )
    gx, gy = (np.arange(nx) + 0.5) * (p.width / nx), (np.arange(ny) + 0.5) * (p.height / ny)
    X, Y = np.meshgrid(gx, gy)
    q = np.column_stack([X.ravel(), Y.ravel()])[~inside]
    mat = ~agg
    _, near = nearest_surface(q[:, 0], q[:, 1], p.x[mat], p.y[mat], p.r[mat])
    ph = p.phase[mat]
    n = nx * ny
    n_itz = int(np.sum(ph[near] == PHASE_ITZ))
    f = float(inside.mean())
    return {"aggregate": f, "itz": n_itz / n, "mortar": 1.0 - f - n_itz / n}


def maxwell_factor(f):
    """k_eff / k_matrix of impermeable circular inclusions at area fraction f in 2D: (1 - f) / (1 + f)."""
    return (1.0 - f) / (1.0 + f)


def estimates(areas, k_mortar, k_itz):
    """The estimates and bounds of the module docstring (dict, m^2), from the area fractions
    (``phase_areas``) and the phases' permeabilities."""
    f, phi_i, phi_m = areas["aggregate"], areas["itz"], areas["mortar"]
    c_i = phi_i / (phi_i + phi_m)
    c_m = 1.0 - c_i
    k_i, k_m = float(k_itz), float(k_mortar)
    mx = maxwell_factor(f)
    arith = c_i * k_i + c_m * k_m
    harm = 1.0 / (c_i / k_i + c_m / k_m)
    hi, lo = max(k_i, k_m), min(k_i, k_m)
    c_hi, c_lo = (c_i, c_m) if k_i >= k_m else (c_m, c_i)
    hs_up = hi + c_lo / (1.0 / (lo - hi) + c_hi / (2.0 * hi)) if hi > lo else hi
    hs_lo = lo + c_hi / (1.0 / (hi - lo) + c_lo / (2.0 * lo)) if hi > lo else lo
    return {
        "estimate": arith * mx,
        "matrix_arithmetic": arith,
        "matrix_harmonic": harm,
        "matrix_hs_upper": hs_up,
        "matrix_hs_lower": hs_lo,
        "maxwell_factor": mx,
        "hs_span": hs_up / hs_lo,
        "estimate_hs_upper": hs_up * mx,
        "estimate_hs_lower": hs_lo * mx,
        "estimate_harmonic": harm * mx,
        "wiener_upper": (1.0 - f) * arith,
        "mortar_only": k_m * mx,
        "itz_only": k_i * mx,
    }
