"""Permeability of the layer hydraulic geometry over its two constants, ch, seeds and the laminar cap.

kappa is computed here by a direct sparse solve of the network's conductance Laplacian (bottom
reservoir at 1, top at 0, sides sealed), independent of the flow solver; the permeability case
(``python -m dempore_warp run configs/permeability_p05.yaml``) gives the same numbers to 1e-3.

    OPENBLAS_NUM_THREADS=1 python studies/hydraulic_layer/kappa_scan.py offsets   # offset x overlap table
    OPENBLAS_NUM_THREADS=1 python studies/hydraulic_layer/kappa_scan.py seeds     # seeds 1-5 at the shipped values
    OPENBLAS_NUM_THREADS=1 python studies/hydraulic_layer/kappa_scan.py cap       # Reynolds numbers, laminar cap
"""

import dataclasses
import sys

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from dempore_warp import scene
from dempore_warp.config import Config, load_config
from dempore_warp.scene import make_packing, run_depth
from dempore_warp.network import build_network, hydraulic_conductance

MU, RHO, DP = 1.002e-3, 998.3, 3.0e6  # the permeability test's viscosity, density and pressure drop


def network(pk, depth, ch, offset=80e-6, overlap=68e-6):
    p = dataclasses.replace(
        scene.network_params(Config()),
        ch=ch,
        h0=3.25e-6,
        itz_ch=None,
        hydraulic_geometry="layer",
        hydraulic_offset=offset,
        virtual_overlap=overlap,
    )
    return build_network(pk.x, pk.y, pk.r, pk.width, pk.height, depth, p)


def darcy(net):
    """(kappa m^2, Reynolds number of each channel) at the test's pressure drop."""
    n, c = net.n_pores, net.throat_conns
    G, Gf = hydraulic_conductance(net, MU)
    side, bp = net.boundary_side, net.boundary_pore
    op = (side == 0) | (side == 1)
    fp, Gf, pf = bp[op], Gf[op], np.where(side[op] == 0, DP, 0.0)
    rows = np.r_[c[:, 0], c[:, 1], c[:, 0], c[:, 1], fp, np.arange(n)]
    cols = np.r_[c[:, 0], c[:, 1], c[:, 1], c[:, 0], fp, np.arange(n)]
    A = sp.csc_matrix((np.r_[G, G, -G, -G, Gf, np.full(n, 1e-30 * G.max())], (rows, cols)), shape=(n, n))
    p = spsolve(A, np.bincount(fp, weights=Gf * pf, minlength=n))
    top = side[op] == 1
    kappa = MU * float((Gf[top] * p[fp[top]]).sum()) * net.height / (net.width * net.depth * DP)
    re = RHO * net.throat_aperture**3 * np.abs(p[c[:, 0]] - p[c[:, 1]]) / (6 * MU**2 * net.throat_length)
    return kappa, re


def packing(name, seed=1):
    cfg = load_config(f"configs/permeability_{name}.yaml", [f"specimen.seed={seed}"])
    pk = make_packing(cfg.specimen)
    return pk, run_depth(cfg, pk)


def main(what):
    chs = (1.0, 6.0, 20.0)
    if what == "offsets":
        packs = {name: packing(name) for name in ("p05", "p20")}
        print("offset_um overlap_um  " + "  ".join(f"{n}_ch{c:g}" for n in packs for c in chs))
        for offset in (40e-6, 60e-6, 80e-6, 100e-6, 120e-6):
            for frac in (0.8, 0.85, 1.0):
                ks = [darcy(network(pk, tz, ch, offset, frac * offset))[0] for pk, tz in packs.values() for ch in chs]
                print(f"{offset * 1e6:9.0f} {frac * offset * 1e6:10.0f}  " + "  ".join(f"{k:.2e}" for k in ks))
    elif what == "seeds":
        for name, chosen in (("p05", 2.5946), ("p20", 2.8855)):
            rows = []
            for seed in range(1, 6):
                pk, tz = packing(name, seed)
                rows.append([darcy(network(pk, tz, ch))[0] for ch in (1.0, chosen, 20.0)])
                print(name, seed, " ".join(f"{k:.3g}" for k in rows[-1]))
            lg = np.log10(rows)
            print(
                name,
                "geometric mean",
                " ".join(f"{10**v:.3g}" for v in lg.mean(0)),
                "| log10 std",
                " ".join(f"{v:.2f}" for v in lg.std(0, ddof=1)),
            )
    elif what == "cap":
        for name in ("p05", "p20"):
            pk, tz = packing(name)
            for ch in chs:
                net = network(pk, tz, ch)
                k0, re = darcy(net)
                re0 = re.max()
                for _ in range(100):  # narrow channels above Re = 10 to the aperture that carries Re = 10
                    over = re > 10.0 * (1 + 1e-3)
                    if not over.any():
                        break
                    net.throat_aperture = np.where(
                        over, net.throat_aperture * (10.0 / np.where(over, re, 1.0)) ** (1 / 3), net.throat_aperture
                    )
                    k, re = darcy(net)
                k = darcy(net)[0]
                print(f"{name} ch {ch:g}: kappa {k0:.3g} m^2, max Re {re0:.3g}; capped at Re 10: kappa {k:.3g} m^2")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "seeds")
