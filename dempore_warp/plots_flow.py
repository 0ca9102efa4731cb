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
