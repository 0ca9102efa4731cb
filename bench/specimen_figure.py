"""The meso-structure figure of a concrete specimen (the paper's Fig. 1) and its measured make-up.

    python -m dempore_warp specimen configs/concrete_100mm_uniaxial.yaml --out /tmp/c100.csv
    python bench/specimen_figure.py configs/concrete_100mm_uniaxial.yaml /tmp/c100.csv \
        --png docs/img/concrete_100mm_specimen.png

Draws the discs by phase (aggregate, ITZ, mortar) with a 10 mm scale bar, and prints (JSON) the
disc counts by phase and the area fractions of the box of the aggregate region (the union of
the aggregates' discs), the ITZ region and the mortar region (grading.py: the mortar region is
the part of the matrix farther than itz_layers x itz_d from the aggregates that a disc of one
mean mortar diameter sweeps, the ITZ region the rest of the matrix), on a raster of ``--cells``
cells along the width, with each region's measured void fraction, and the mortar discs' coordination
and mean overlap / mean pair radius among themselves, and the sieve curve's Kolmogorov distance
from the Fuller curve (the clumps' Feret diameters, area-weighted).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

import dempore_warp as dw  # noqa: E402
from dempore_warp.grading import OPENING, feret, grading_deviation, union_area  # noqa: E402
from dempore_warp.packer import covered, pocket_masks  # noqa: E402
from dempore_warp.packing_core import PHASE_AGGREGATE, PHASE_ITZ, PHASE_MORTAR, contact_stats  # noqa: E402
from dempore_warp.specimen import load_csv  # noqa: E402


def make_up(packing, sp, cells=4000):
    """Disc counts by phase and the regions' area fractions and void fractions (dict)."""
    p = packing
    nx = int(cells)
    ny = max(1, int(round(nx * p.height / p.width)))
    agg = p.phase == PHASE_AGGREGATE
    fixed = (np.column_stack([p.x[agg], p.y[agg]]), p.r[agg])
    w = sp.itz_layers * sp.itz_d
    opening = OPENING * 0.25 * (sp.d_min + sp.d_max)  # OPENING x the mean mortar radius
    mortar, itz = pocket_masks(p.width, p.height, nx, ny, fixed, w, opening)
    inside = covered(fixed[0][:, 0], fixed[0][:, 1], fixed[1], p.width, p.height, nx, ny)
    solid = covered(p.x, p.y, p.r, p.width, p.height, nx, ny)
    counts = {
        name: int((p.phase == ph).sum())
        for name, ph in (("mortar", PHASE_MORTAR), ("itz", PHASE_ITZ), ("aggregate", PHASE_AGGREGATE))
    }
    ids = np.unique(p.clump[agg])
    parts = [(np.column_stack([p.x[p.clump == k], p.y[p.clump == k]]), p.r[p.clump == k]) for k in ids]
    ks = grading_deviation(
        np.array([feret(c, r) for c, r in parts]), np.array([union_area(c, r) for c, r in parts]), sp.grading
    )
    m = p.phase == PHASE_MORTAR
    z, ov, _ = contact_stats(p.x[m], p.y[m], p.r[m], p.clump[m])
    return {
        "discs": int(p.n),
        "discs_by_phase": counts,
        "aggregates": int(len(ids)),
        "grading_ks": float(ks),
        "area_fraction": {"aggregate": float(inside.mean()), "itz": float(itz.mean()), "mortar": float(mortar.mean())},
        "void_fraction": {"itz": float(1.0 - solid[itz].mean()), "mortar": float(1.0 - solid[mortar].mean())},
        "mortar_coordination": float(z),
        "mortar_mean_overlap_over_R": float(ov),
        "raster_cells": [nx, ny],
    }


def _palette(path, colours):
    """Rewrite a PNG with a palette of ``colours`` entries (the few tones of the phases and their
    anti-aliased edges): a fraction of the RGBA file's size at no visible change."""
    from PIL import Image

    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    q.save(path, optimize=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", help="the config the packing was made from (its specimen section)")
    ap.add_argument("csv", help="the packing (python -m dempore_warp specimen CONFIG --out FILE)")
    ap.add_argument("--png", default=None, help="write the figure here")
    ap.add_argument("--size", type=float, default=7.0, help="figure width, inches (default 7)")
    ap.add_argument("--dpi", type=int, default=250, help="figure dpi (default 250)")
    ap.add_argument("--bar", type=float, default=10.0, help="scale bar, mm (default 10)")
    ap.add_argument("--colours", type=int, default=16, help="PNG palette entries (default 16)")
    ap.add_argument("--cells", type=int, default=4000, help="raster cells along the width (default 4000)")
    args = ap.parse_args()
    cfg = dw.load_config(args.config)
    sp = cfg.specimen
    p = load_csv(args.csv, width=sp.width, height=sp.height)
    out = make_up(p, sp, args.cells)
    if args.png:
        from dempore_warp.plots import plot_specimen

        a = out["area_fraction"]
        title = (
            f"{sp.width * 1e3:g} × {sp.height * 1e3:g} mm: {p.n:,} discs, {out['aggregates']} aggregates "
            f"({a['aggregate']:.0%} of the area), ITZ {a['itz']:.0%}, mortar {a['mortar']:.0%}"
        )
        plot_specimen(
            args.png, p, title, save={"formats": ["png"], "dpi": args.dpi}, scale_bar_mm=args.bar, size=args.size
        )
        _palette(args.png, args.colours)
        out["png_bytes"] = os.path.getsize(args.png)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
