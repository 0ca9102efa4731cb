"""Figures (matplotlib): the specimen, the stress-strain curve, the crack pattern.

Every ``plot_*`` function builds a :class:`matplotlib.figure.Figure` without pyplot (no global
state, no backend chosen here, so notebooks keep their inline backend) and returns it. With a
``path`` it also writes the figure there, once per format of ``save["formats"]`` (the path's
suffix is replaced: ``specimen.png`` -> ``specimen.pdf``, ...) at ``save["dpi"]``; the config
keys ``output.figure_format`` and ``output.dpi`` set them for runs (:func:`save_options`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

PHASE_COLOURS = {0: "#9a9a9a", 1: "#404040", 2: "#d8d8d8"}  # mortar grey, aggregate dark, ITZ light (Fig. 1)
PHASE_NAMES = {0: "mortar", 1: "aggregate", 2: "ITZ"}
FIGURE_FORMATS = ("png", "pdf", "svg")
DEFAULT_DPI = 200
MANY_DISCS = 3000  # above it discs are drawn without outlines, rasterized (_discs)


def save_options(output_cfg=None) -> dict:
    """{"formats": [...], "dpi": N} of an ``output`` config section (defaults: png, 200 dpi)."""
    if output_cfg is None:
        return {"formats": ["png"], "dpi": DEFAULT_DPI}
    return {"formats": list(output_cfg.figure_format), "dpi": int(output_cfg.dpi)}


def new_figure(figsize, **subplots):
    """A pyplot-free Figure and its axes (``Figure.subplots`` arguments)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(**subplots)


def finish(fig, path=None, save=None):
    """Write ``fig`` at ``path`` in every format of ``save`` (when a path is given); return fig."""
    if path is not None:
        opts = {**save_options(), **(save or {})}
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        for fmt in opts["formats"]:
            fig.savefig(path.with_suffix("." + fmt), dpi=opts["dpi"], bbox_inches="tight")
    return fig


def _discs(ax, x, y, r, colours, alpha=1.0):
    """The discs (m) in mm: up to MANY_DISCS as circles with black outlines; more as one
    EllipseCollection without outlines (an outline would cover discs a few pixels wide),
    rasterized so that a PDF or SVG stays small."""
    if len(r) <= MANY_DISCS:
        patches = [Circle((a * 1e3, b * 1e3), c * 1e3) for a, b, c in zip(x, y, r)]
        ax.add_collection(PatchCollection(patches, facecolors=colours, edgecolors="k", linewidths=0.2, alpha=alpha))
        return
    d = 2e3 * np.asarray(r, float)
    ax.add_collection(
        EllipseCollection(
            d,
            d,
            np.zeros_like(d),
            units="xy",
            offsets=np.column_stack([x, y]) * 1e3,
            offset_transform=ax.transData,
            facecolors=colours,
            edgecolors="none",
            alpha=alpha,
            rasterized=True,
        )
    )


def _frame(ax, width, height, title):
    ax.add_patch(Rectangle((0, 0), width * 1e3, height * 1e3, fill=False, ls="--", lw=0.6, color="0.3", zorder=3))
    ax.set_xlim(-0.3, width * 1e3 + 0.3)
    ax.set_ylim(-0.3, height * 1e3 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title, fontsize=9)


def _legend_below(ax, handles, ncol=3):
    """A legend under the axes (outside the specimen, so it covers no disc)."""
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=ncol, fontsize=8, frameon=False)


def plot_specimen(path, packing, title="", save=None, scale_bar_mm=None, size=5.0):
    """The discs coloured by phase (mortar, aggregate, ITZ); ``packing``: x, y, r, phase, width, height (m).
    ``scale_bar_mm``: a bar of that length (mm) under the specimen instead of the axes' ticks;
    ``size``: the figure's width (inches)."""
    fig, ax = new_figure((size, size * 1.08))
    phase = np.asarray(packing.phase)
    _discs(ax, packing.x, packing.y, packing.r, [PHASE_COLOURS[int(p)] for p in phase])
    handles = [
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            color=PHASE_COLOURS[int(ph)],
            mec="k",
            ms=7,
            label=f"{PHASE_NAMES[int(ph)]} ({int((phase == ph).sum())})",
        )
        for ph in np.unique(phase)
    ]
    _frame(ax, packing.width, packing.height, title)
    if scale_bar_mm:
        w, h = packing.width * 1e3, packing.height * 1e3
        ax.set_axis_off()
        ax.plot([0, scale_bar_mm], [-0.03 * h] * 2, "k-", lw=3, solid_capstyle="butt", clip_on=False)
        ax.text(0.5 * scale_bar_mm, -0.045 * h, f"{scale_bar_mm:g} mm", ha="center", va="top", fontsize=9)
        ax.set_ylim(-0.03 * h - 0.3, h + 0.3)
        ax.set_xlim(-0.3, w + 0.3)
        ax.legend(handles=handles, loc="upper right", bbox_to_anchor=(1.0, -0.01), ncol=3, fontsize=8, frameon=False)
    else:
        _legend_below(ax, handles)
    fig.tight_layout()
    return finish(fig, path, save)


def plot_stress_strain(path, curve, title="", save=None):
    """Axial stress (MPa) against axial strain (%), the peak among balanced records marked."""
    fig, ax = new_figure((5, 4))
    strain, stress = np.asarray(curve["strain"]), np.asarray(curve["stress"])
    ax.plot(strain * 100, stress / 1e6, "k-", lw=1.2, label="mean of the plates")
    ok = np.asarray(curve.get("balanced", np.ones(len(stress), bool)), bool)
    i = int(np.argmax(np.where(ok, stress, -np.inf)))
    ax.plot(
        strain[i] * 100,
        stress[i] / 1e6,
        "o",
        color="C3",
        ms=5,
        label=f"peak {stress[i] / 1e6:.1f} MPa at {strain[i]:.2%}",
    )
    ax.set_xlabel("axial strain ε (%)")
    ax.set_ylabel("axial stress σ (MPa)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=min(0.0, float(np.nanmin(stress)) / 1e6))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return finish(fig, path, save)


def plot_cracks(path, packing, snap, width, height, title="", save=None):
    """Spheres (faded, in their final position) and the crack faces of broken bonds in red."""
    fig, ax = new_figure((5, 5.4))
    x, y = np.asarray(snap["x"]), np.asarray(snap["y"])
    r = np.asarray(packing.r)
    _discs(ax, x, y, r, [PHASE_COLOURS[int(p)] for p in np.asarray(packing.phase)], alpha=0.35)
    i, j, st = (np.asarray(snap[k]) for k in ("contact_i", "contact_j", "contact_state"))
    broken = st == 2
    dist = np.hypot(x[j] - x[i], y[j] - y[i])
    opening = dist - (r[i] + r[j] - np.asarray(snap["contact_rest_overlap"]))  # > 0: faces apart
    is_open = broken & (opening > 0.02 * np.minimum(r[i], r[j]))
    handles = []
    thin = min(1.0, (0.01 / max(width, height)) ** 0.5)  # thinner lines in a box wider than 10 mm
    for sel, colour, lw, label in (
        (broken & ~is_open, "orange", 0.8 * thin, "broken, closed"),
        (is_open, "red", 1.8 * thin, "broken, open (crack)"),
    ):
        # a crack face per broken bond: a segment across the bond at its contact point, as wide as the smaller sphere
        pi, pj = np.stack([x[i[sel]], y[i[sel]]], 1), np.stack([x[j[sel]], y[j[sel]]], 1)
        ri, rj = r[i[sel]], r[j[sel]]
        n = (pj - pi) / np.maximum(dist[sel], 1e-300)[:, None]
        centre = pi + n * (ri + 0.5 * (dist[sel] - ri - rj))[:, None]
        half = np.minimum(ri, rj)[:, None] * np.stack([-n[:, 1], n[:, 0]], 1)
        segs = np.stack([centre - half, centre + half], 1) * 1e3
        ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw))
        handles.append(Line2D([], [], color=colour, lw=lw, label=f"{label} ({int(sel.sum())})"))
    _frame(ax, width, height, title)
    _legend_below(ax, handles, ncol=2)
    fig.tight_layout()
    return finish(fig, path, save)


_SWEEP_METRICS = {
    "peak_stress_Pa": ("peak stress (MPa)", 1e-6, False),
    "permeability_m2": ("Darcy permeability κ (m²)", 1.0, True),
    "sorptivity_mm_per_sqrt_min": ("sorptivity S (mm/min^0.5)", 1.0, False),
    "absorbed_final_mm": ("absorbed depth i at the end (mm)", 1.0, False),
}


def plot_sweep(path, rows, key=None, title="", save=None):
    """A seed study: the metric of every specimen against its seed, with the mean ± one standard
    deviation over seeds as a line and a band (one colour per value of the swept ``key``).
    ``rows``: sweep.json's ``runs`` (seed, the key's value, peak_stress_Pa, permeability_m2, or a
    flow test's sorptivity or absorbed depth)."""
    metric = next(
        (m for m in _SWEEP_METRICS if m in rows[0] and any(r[m] is not None for r in rows)),
        next(m for m in _SWEEP_METRICS if m in rows[0]),
    )
    label, scale, log = _SWEEP_METRICS[metric]
    groups = {}
    for r in rows:
        groups.setdefault(r.get(key) if key else None, []).append(r)
    fig, ax = new_figure((6, 4))
    for c, (value, rs) in enumerate(groups.items()):
        seeds = np.array([r["seed"] for r in rs])
        vals = np.array([np.nan if r[metric] is None else r[metric] for r in rs], float) * scale
        ok = np.isfinite(vals)
        colour = f"C{c}"
        name = (f"{key} = {value:g}" if isinstance(value, float) else f"{key} = {value}") if key else "specimens"
        ax.plot(seeds[ok], vals[ok], "o", color=colour, ms=4, label=f"{name} ({int(ok.sum())})")
        if ok.sum() >= 1:
            mean = float(np.mean(vals[ok]))
            sd = float(np.std(vals[ok], ddof=1)) if ok.sum() > 1 else 0.0
            lo, hi = seeds.min() - 0.5, seeds.max() + 0.5
            ax.hlines(mean, lo, hi, colors=colour, lw=1.2)
            ax.fill_between(
                [lo, hi],
                mean - sd,
                mean + sd,
                color=colour,
                alpha=0.15,
                lw=0,
                label=f"mean ± std {mean:.3g} ± {sd:.2g}",
            )
    ax.set_xlabel("specimen seed")
    ax.set_ylabel(label)
    if log:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.tight_layout()
    return finish(fig, path, save)


def plot_calibration(path, evals, param, metric, goal, value, unit="", title="", save=None):
    """A calibration: the metric at every evaluated value of the parameter (log-log), the target
    as a horizontal line and the calibrated value as a vertical one."""
    xs, ys = (np.array(v, float) for v in zip(*sorted(evals))) if evals else (np.array([]), np.array([]))
    fig, ax = new_figure((5, 4))
    ax.loglog(xs, ys, "o-", color="C0", ms=4, label="evaluations")
    ax.axhline(goal, color="C3", ls="--", lw=1, label=f"target {goal:.4g}{(' ' + unit) if unit else ''}")
    ax.axvline(value, color="0.4", ls=":", lw=1, label=f"calibrated {param} = {value:.4g}")
    ax.set_xlabel(param)
    ax.set_ylabel(f"{metric}" + (f" ({unit})" if unit else ""))
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return finish(fig, path, save)
