"""Figures of the flow tests (matplotlib, pyplot-free, see :mod:`dempore_warp.plots`):
kappa(ch), Hall's i(sqrt t) with its fitted line, VP field maps, the capillary test's panels.

Each ``plot_*`` function returns its Figure and, given a ``path``, writes it in the formats
and at the dpi of ``save`` (``output.figure_format``, ``output.dpi``).
"""

from __future__ import annotations

import numpy as np
from matplotlib.collections import PatchCollection, PolyCollection
from matplotlib import colormaps
from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
from matplotlib.patches import Circle
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from .plots import MANY_DISCS, finish, new_figure


def plot_permeability(path, rows, title="", paper_range=None, save=None):
    """Log-log kappa against ch; paper_range = (kappa at ch=1, kappa at ch=20) draws the paper's ends."""
    ch = np.array([r["ch"] for r in rows], float)
    k = np.array([r["permeability_m2"] for r in rows], float)
    fig, ax = new_figure((5, 4))
    ax.loglog(ch, k, "o-", color="C0", label="model")
    if paper_range is not None:
        ax.loglog([1, 20], paper_range, "s--", color="0.5", label="paper (ends of its range)")
    ax.set_xlabel("channel aperture factor ch (–)")
    ax.set_ylabel("Darcy permeability κ (m²)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return finish(fig, path, save)


def hall_fit(curve):
    """(S mm/min^0.5, intercept mm, fitted mask) of a sorptivity curve: the least-squares line of
    i (mm) against sqrt(t) (min^0.5) over its ``fitted`` samples (all samples with t > 0 when
    the curve has no mask)."""
    t = np.asarray(curve["time_s"], float)
    i = np.asarray(curve["absorbed_m"], float) * 1e3
    sel = np.asarray(curve["fitted"], bool) if "fitted" in curve else t > 0
    if sel.sum() < 2:
        return float("nan"), float("nan"), sel
    slope, icpt = np.polyfit(np.sqrt(t[sel] / 60.0), i[sel], 1)
    return float(slope), float(icpt), sel


def _hall(ax, curve, slope=None, intercept=None, label="i(t)", colour="C0"):
    """Hall's plot on ax: the samples, the fitted ones filled, the fitted line with S in its label."""
    t = np.asarray(curve["time_s"], float)
    i = np.asarray(curve["absorbed_m"], float) * 1e3
    s_fit, i_fit, sel = hall_fit(curve)
    slope = s_fit if slope is None else slope
    intercept = i_fit if intercept is None else intercept
    x = np.sqrt(t / 60.0)
    ax.plot(x, i, "o", ms=3, mfc="none", color=colour, label=label)
    ax.plot(x[sel], i[sel], "o", ms=3, color=colour, label="fitted samples")
    if np.isfinite(slope) and sel.any():
        xs = np.array([x[sel].min(), x[sel].max()])
        ax.plot(
            xs,
            intercept + slope * xs,
            "-",
            color="C3",
            lw=1.4,
            label=f"fit i = S√t + i₀: S = {slope:.3f} mm/min$^{{0.5}}$",
        )
        ax.plot([0.0, xs[0]], intercept + slope * np.array([0.0, xs[0]]), "--", color="C3", lw=0.8)


def plot_sorptivity(path, curve, slope, intercept, title="", save=None):
    """Absorbed depth i (mm) against sqrt(t) (min^0.5), the fitted samples and the fitted line."""
    fig, ax = new_figure((5, 4))
    _hall(ax, curve, slope, intercept)
    ax.set_xlabel("√t (min$^{0.5}$)")
    ax.set_ylabel("absorbed depth i (mm)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return finish(fig, path, save)


def plot_vp_maps(path, net, panels, label, cmap="Blues", vmin=None, vmax=None, title="", save=None):
    """One panel per (subtitle, per-VP values): the VP triangles coloured by the value, one colour
    scale (vmin, vmax: the panels' range when None) and one colour bar for all panels."""
    tri = np.asarray(net.node_coords)[np.asarray(net.pore_triangle)] * 1e3  # (np, 3, 2) mm
    n = len(panels)
    values = [np.asarray(v, float) for _, v in panels]
    vmin = min(float(np.nanmin(v)) for v in values) if vmin is None else vmin
    vmax = max(float(np.nanmax(v)) for v in values) if vmax is None else vmax
    fig = new_figure((3.0 * n + 1.0, 3.6), nrows=1, ncols=n, squeeze=False)[0]
    fig.set_layout_engine("constrained")
    axes = fig.axes
    coll = None
    for k, (ax, (sub, _), vals) in enumerate(zip(axes, panels, values)):
        coll = PolyCollection(
            tri, array=vals, cmap=cmap, edgecolors="face", linewidths=0.1, rasterized=len(tri) > MANY_DISCS
        )  # a PDF / SVG of 1e4 VPs stays small
        coll.set_clim(vmin, vmax)
        ax.add_collection(coll)
        ax.set_xlim(0, net.width * 1e3)
        ax.set_ylim(0, net.height * 1e3)
        ax.set_aspect("equal")
        ax.set_title(sub, fontsize=9)
        ax.set_xlabel("x (mm)")
        if k == 0:
            ax.set_ylabel("y (mm)")
    if coll is not None:
        fig.colorbar(coll, ax=axes, label=label, shrink=0.85)
    if title:
        fig.suptitle(title, fontsize=10)
    return finish(fig, path, save)


# (map key, colour-bar label, colour map, scale to the plotted unit)
CAPILLARY_PANELS = (
    ("capillary_pressure_Pa", "(a) capillary pressure $P_c$ (MPa)", "magma_r", 1e-6),
    ("saturation", "(b) liquid fraction s (–)", "Blues", 1.0),
    ("saturated", "(c) saturated VP (s ≥ $s_{wet}$)", None, 1.0),
    ("pressure_Pa", "(d) high hydraulic pressure zone, p (MPa)", "Reds", 1e-6),
)
SATURATED_CMAP = ListedColormap(["#f2f2f2", "#1f4e9c"])
SATURATED_NORM = BoundaryNorm([-0.5, 0.5, 1.5], 2)
NO_MENISCUS = "#e6e6e6"


def _panel_values(e, key, scale):
    """The plotted values of one panel; NaN where blank (outside the high-pressure zone, no meniscus)."""
    vals = np.asarray(e[key], dtype=float) * scale
    if key == "pressure_Pa":
        vals = np.where(np.asarray(e["high_pressure"]) > 0, vals, np.nan)
    if key == "capillary_pressure_Pa":
        vals = np.where(vals > 0, vals, np.nan)  # no meniscus
    return vals


def _limits(rows, key, scale):
    """One colour scale per quantity over every map time: (lo, hi, extend). The 1st and 99th
    percentiles of all times' values bound it (a few extreme VPs would wash the map out); the
    colour bar's arrows mark values beyond them."""
    if key == "saturated":
        return 0.0, 1.0, "neither"
    vals = np.concatenate([_panel_values(e, key, scale) for e in rows])
    vals = vals[np.isfinite(vals)]
    if not len(vals):
        return 0.0, 1.0, "neither"
    lo, hi = float(np.percentile(vals, 1)), float(np.percentile(vals, 99))
    if key == "saturation":
        lo, hi = min(lo, 0.999), 1.0
    elif key == "capillary_pressure_Pa":  # a log scale: P_c spans decades (the narrowest channels)
        lo, hi = float(vals.min()), float(vals.max())
        return (lo, hi if hi > lo else lo * 10.0, "neither")
    if not hi > lo:
        lo, hi = float(vals.min()), float(vals.max())
    if not hi > lo:
        lo, hi = lo - 0.5 * abs(lo or 1.0), hi + 0.5 * abs(hi or 1.0)
    below, above = bool(vals.min() < lo), bool(vals.max() > hi)
    return lo, hi, {(True, True): "both", (True, False): "min", (False, True): "max"}.get((below, above), "neither")


def plot_capillary_maps(path, maps, width, height, title="", spheres=None, save=None):
    """The four panels of the paper's Figs. 2-4, one row per map time. ``maps``: {key: entry}
    with the arrays of capillary.py (triangles in node_coords / pore_triangle). Panel (d) shows
    the pressure of the VPs in the high-pressure zone (the others blank). ``spheres``: (x, y, r,
    phase) drawn as outlines of the aggregate / ITZ (phase > 0). Each quantity has one colour
    scale over all times (:func:`_limits`) and one colour bar under its column; the 0/1 field
    a discrete one."""
    rows = sorted(maps.values(), key=lambda e: float(np.asarray(e["time_s"])))
    nrow = len(rows)
    fig, axes = new_figure((12.5, 2.9 * nrow + 1.6), nrows=nrow, ncols=4, squeeze=False, sharex=True, sharey=True)
    fig.set_layout_engine("constrained", h_pad=0.04, w_pad=0.04)
    for c, (key, label, cmap, scale) in enumerate(CAPILLARY_PANELS):
        lo, hi, extend = _limits(rows, key, scale)
        coll = None
        for r, e in enumerate(rows):
            ax = axes[r][c]
            tri = np.asarray(e["node_coords"])[np.asarray(e["pore_triangle"])] * 1e3
            vals = _panel_values(e, key, scale)
            vals = vals if key == "capillary_pressure_Pa" else np.ma.masked_invalid(vals)
            many = dict(edgecolors="face", linewidths=0.1, rasterized=len(tri) > MANY_DISCS)
            if key == "saturated":
                coll = PolyCollection(tri, array=vals, cmap=SATURATED_CMAP, norm=SATURATED_NORM, **many)
            elif key == "capillary_pressure_Pa":
                cm = colormaps[cmap].with_extremes(bad=NO_MENISCUS)
                coll = PolyCollection(tri, array=vals, cmap=cm, norm=LogNorm(lo, hi), **many)
            else:
                coll = PolyCollection(tri, array=vals, cmap=cmap, **many)
                coll.set_clim(lo, hi)
            ax.add_collection(coll)
            if spheres is not None:
                x, y, rad, ph = (np.asarray(a) for a in spheres)
                sel = ph > 0
                ax.add_collection(
                    PatchCollection(
                        [Circle((xi * 1e3, yi * 1e3), ri * 1e3) for xi, yi, ri in zip(x[sel], y[sel], rad[sel])],
                        facecolors="none",
                        edgecolors="0.3",
                        linewidths=0.3,
                        rasterized=int(sel.sum()) > MANY_DISCS,
                    )
                )
            ax.set_xlim(0, width * 1e3)
            ax.set_ylim(0, height * 1e3)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            if r == 0:
                ax.set_title(label, fontsize=9)
            if r == nrow - 1:
                ax.set_xlabel("x (mm)", fontsize=8)
            if c == 0:
                ax.set_ylabel(f"t = {float(np.asarray(e['time_s'])):.3g} s\ny (mm)", fontsize=8)
        cb = fig.colorbar(
            coll,
            ax=[axes[r][c] for r in range(nrow)],
            location="bottom",
            shrink=0.9,
            aspect=25,
            pad=0.02,
            extend=extend,
        )
        cb.ax.tick_params(labelsize=7)
        if key == "saturated":
            cb.set_ticks([0, 1], labels=["no", "yes"])
        elif key == "capillary_pressure_Pa":
            cb.ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            cb.ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            cb.ax.xaxis.set_minor_formatter(NullFormatter())
            cb.set_label("capillary pressure $P_c$ (MPa, log scale; grey: no meniscus)", fontsize=8)
        else:
            cb.set_label(label.split(") ", 1)[-1], fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return finish(fig, path, save)


def plot_uptake(
    path, curves, title="", key="absorbed_m", ylabel="absorbed depth i (mm)", scale=1e3, sorptivity=None, save=None
):
    """Several runs' time series against sqrt(t): curves = [(label, curve dict)] (scene comparisons).

    ``sorptivity``: a sorptivity curve (time_s, absorbed_m, fitted) drawn with Hall's fitted line
    and S in the legend, next to the curves."""
    fig, ax = new_figure((5.5, 4))
    for k, (label, c) in enumerate(curves):
        t = np.asarray(c["time_s"])
        ax.plot(np.sqrt(t / 60.0), np.asarray(c[key]) * scale, "-", color=f"C{k + 1 if sorptivity else k}", label=label)
    if sorptivity is not None:
        _hall(ax, sorptivity, label="sorptivity test (dry start)")
    ax.set_xlabel("√t (min$^{0.5}$)")
    ax.set_ylabel(ylabel)
    ax.set_xlim(left=0)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return finish(fig, path, save)
