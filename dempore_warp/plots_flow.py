"""PNG figures of the flow tests (matplotlib, headless): kappa(ch), i(sqrt t), VP field maps."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402


def plot_permeability(path, rows, title="", paper_range=None):
    """Log-log kappa against ch; paper_range = (kappa at ch=1, kappa at ch=20) draws the paper's ends."""
    ch = np.array([r["ch"] for r in rows])
    k = np.array([r["permeability_m2"] for r in rows])
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(ch, k, "o-", label="model")
    if paper_range is not None:
        ax.loglog([1, 20], paper_range, "s--", color="0.5", label="paper (ends of its range)")
    ax.set_xlabel("channel aperture factor ch")
    ax.set_ylabel("permeability κ (m²)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_sorptivity(path, curve, slope, intercept, title=""):
    """Absorbed depth i (mm) against sqrt(t) (min^0.5), the fitted samples and the fitted line."""
    t = np.asarray(curve["time_s"])
    i = np.asarray(curve["absorbed_m"]) * 1e3
    sel = np.asarray(curve["fitted"], dtype=bool)
    x = np.sqrt(t / 60.0)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(x, i, "o", ms=3, color="0.6", label="i(t)")
    ax.plot(x[sel], i[sel], "o", ms=3, color="C0", label="fitted samples")
    if np.isfinite(slope):
        xs = np.array([x[sel].min(), x[sel].max()]) if sel.any() else np.array([0, x.max()])
        ax.plot(xs, intercept + slope * xs, "-", color="C3", label=f"S = {slope:.3f} mm/min$^{{0.5}}$")
    ax.set_xlabel("√t (min$^{0.5}$)")
    ax.set_ylabel("absorbed depth i (mm)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_vp_maps(path, net, panels, label, cmap="Blues", vmin=None, vmax=None, title=""):
    """One panel per (subtitle, per-VP values): the VP triangles coloured by the value."""
    tri = net.node_coords[net.pore_triangle] * 1e3  # (np, 3, 2) mm
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 0.8, 3.4), squeeze=False)
    coll = None
    for ax, (sub, values) in zip(axes[0], panels):
        coll = PolyCollection(tri, array=np.asarray(values), cmap=cmap, edgecolors="face", linewidths=0.1)
        coll.set_clim(vmin, vmax)
        ax.add_collection(coll)
        ax.set_xlim(0, net.width * 1e3)
        ax.set_ylim(0, net.height * 1e3)
        ax.set_aspect("equal")
        ax.set_title(sub, fontsize=9)
        ax.set_xlabel("x (mm)")
    axes[0][0].set_ylabel("y (mm)")
    if coll is not None:
        fig.colorbar(coll, ax=axes[0].tolist(), label=label, shrink=0.85)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=150)
    plt.close(fig)


CAPILLARY_PANELS = (
    ("capillary_pressure_Pa", "(a) capillary pressure (MPa)", "magma_r", 1e-6),
    ("saturation", "(b) liquid fraction", "Blues", 1.0),
    ("saturated", "(c) saturated (s ≥ s_wet)", "Greys", 1.0),
    ("pressure_Pa", "(d) high hydraulic pressure zone (MPa)", "Reds", 1e-6),
)


def plot_capillary_maps(path, maps, width, height, title="", spheres=None):
    """The four panels of the paper's Figs. 2-4, one row per map time. ``maps``: {key: entry}
    with the arrays of capillary.py (triangles in node_coords / pore_triangle). Panel (d) shows
    the pressure of the VPs in the high-pressure zone (the others blank). ``spheres``: (x, y, r,
    phase) drawn as outlines of the aggregate / ITZ (phase > 0)."""
    rows = sorted(maps.values(), key=lambda e: float(np.asarray(e["time_s"])))
    fig, axes = plt.subplots(len(rows), 4, figsize=(13.5, 3.2 * len(rows) + 0.6), squeeze=False)
    for r, e in enumerate(rows):
        tri = np.asarray(e["node_coords"])[np.asarray(e["pore_triangle"])] * 1e3
        for c, (key, label, cmap, scale) in enumerate(CAPILLARY_PANELS):
            ax = axes[r][c]
            vals = np.asarray(e[key], dtype=float) * scale
            if key == "pressure_Pa":
                vals = np.where(np.asarray(e["high_pressure"]) > 0, vals, np.nan)
            clim = (0.0, 1.0) if key in ("saturation", "saturated") else (None, None)
            coll = PolyCollection(tri, array=np.ma.masked_invalid(vals), cmap=cmap, edgecolors="face", linewidths=0.1)
            coll.set_clim(*clim)
            if key == "saturation":
                coll.set_clim(0.9, 1.0)
            ax.add_collection(coll)
            if spheres is not None:
                x, y, rad, ph = spheres
                for xi, yi, ri in zip(x[ph > 0], y[ph > 0], rad[ph > 0]):
                    ax.add_patch(plt.Circle((xi * 1e3, yi * 1e3), ri * 1e3, fill=False, lw=0.3, color="0.3"))
            ax.set_xlim(0, width * 1e3)
            ax.set_ylim(0, height * 1e3)
            ax.set_aspect("equal")
            ax.set_title(f"{label}, t = {float(np.asarray(e['time_s'])):.3g} s", fontsize=8)
            ax.tick_params(labelsize=7)
            fig.colorbar(coll, ax=ax, shrink=0.8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_uptake(path, curves, title="", key="absorbed_m", ylabel="absorbed depth i (mm)", scale=1e3):
    """Several runs' time series against sqrt(t): curves = [(label, curve dict)] (scene comparisons)."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for label, c in curves:
        t = np.asarray(c["time_s"])
        ax.plot(np.sqrt(t / 60.0), np.asarray(c[key]) * scale, "-", label=label)
    ax.set_xlabel("√t (min$^{0.5}$)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
