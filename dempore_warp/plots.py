"""PNG figures (matplotlib, headless): the specimen, the stress-strain curve, the crack pattern."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

PHASE_COLOURS = {0: "#9a9a9a", 1: "#404040", 2: "#d8d8d8"}  # mortar grey, aggregate dark, ITZ light (Fig. 1)
PHASE_NAMES = {0: "mortar", 1: "aggregate", 2: "ITZ"}


def _discs(ax, x, y, r, colours, alpha=1.0):
    patches = [Circle((a * 1e3, b * 1e3), c * 1e3) for a, b, c in zip(x, y, r)]
    ax.add_collection(PatchCollection(patches, facecolors=colours, edgecolors="k", linewidths=0.2, alpha=alpha))


def _frame(ax, width, height, title):
    ax.set_xlim(-0.3, width * 1e3 + 0.3)
    ax.set_ylim(-0.3, height * 1e3 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)


def plot_specimen(path, packing, title=""):
    fig, ax = plt.subplots(figsize=(5, 5))
    _discs(ax, packing.x, packing.y, packing.r, [PHASE_COLOURS[int(p)] for p in packing.phase])
    for ph in np.unique(packing.phase):
        ax.plot([], [], "o", color=PHASE_COLOURS[int(ph)], mec="k", label=PHASE_NAMES[int(ph)])
    ax.legend(loc="upper right", fontsize=7, framealpha=0.9)
    _frame(ax, packing.width, packing.height, title)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_stress_strain(path, curve, title=""):
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(np.asarray(curve["strain"]) * 100, np.asarray(curve["stress"]) / 1e6, "k-", lw=1.2)
    stress = np.asarray(curve["stress"])
    ok = np.asarray(curve.get("balanced", np.ones(len(stress), bool)), bool)
    i = int(np.argmax(np.where(ok, stress, -np.inf)))
    ax.plot(curve["strain"][i] * 100, curve["stress"][i] / 1e6, "ro", ms=4,
            label=f"peak {curve['stress'][i] / 1e6:.1f} MPa")
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("axial stress (MPa)")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_cracks(path, packing, snap, width, height, title=""):
    """Spheres (faded, in their final position) and the crack faces of broken bonds in red."""
    fig, ax = plt.subplots(figsize=(5, 5))
    x, y = snap["x"], snap["y"]
    _discs(ax, x, y, packing.r, [PHASE_COLOURS[int(p)] for p in packing.phase], alpha=0.35)
    i, j, st = snap["contact_i"], snap["contact_j"], snap["contact_state"]
    broken = st == 2
    dist = np.hypot(x[j] - x[i], y[j] - y[i])
    opening = dist - (packing.r[i] + packing.r[j] - snap["contact_rest_overlap"])  # > 0: faces apart
    is_open = broken & (opening > 0.02 * np.minimum(packing.r[i], packing.r[j]))
    for sel, colour, lw, label in ((broken & ~is_open, "orange", 0.8, "broken, closed"),
                                   (is_open, "red", 1.8, "broken, open (crack)")):
        # a crack face per broken bond: a segment across the bond at its contact point, as wide as the smaller sphere
        pi, pj = np.stack([x[i[sel]], y[i[sel]]], 1), np.stack([x[j[sel]], y[j[sel]]], 1)
        ri, rj = packing.r[i[sel]], packing.r[j[sel]]
        n = (pj - pi) / np.maximum(dist[sel], 1e-300)[:, None]
        centre = pi + n * (ri + 0.5 * (dist[sel] - ri - rj))[:, None]
        half = np.minimum(ri, rj)[:, None] * np.stack([-n[:, 1], n[:, 0]], 1)
        segs = np.stack([centre - half, centre + half], 1) * 1e3
        ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw))
        ax.plot([], [], "-", color=colour, lw=lw, label=f"{label} ({int(sel.sum())})")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.9)
    _frame(ax, width, height, title)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
