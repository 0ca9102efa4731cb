"""The DEM specimen a flow runs in: smooth plates at the top and bottom, free sides.

``Skeleton`` wraps the bonded-sphere DEM (dem/) for the coupling: an optional mechanical load
applied by the plates and then held (``preload``), relaxation to equilibrium under the current
pore pressures (``relax``, the quasi_static mode), plain time steps (``advance``, the dynamic
mode) and host views of what the pore network needs (centres, contact forces, broken bonds).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..dem.compensated import plate_positions, positions
from ..dem.build import DemParams, build_dem
from ..dem.snapshot import contact_pairs, world_bond_counts
from ..dem.step import DemRunner
from ..dem.types import CONTACT_BONDED, CONTACT_BROKEN
from . import pressure_forces
from .geometry import ContactTable
from .pressure_forces import PressureLoad


class Skeleton:
    MIN_BONDS = 3
    POST_PEAK = 0.5  # preload: a plate stress below this x its peak means the specimen failed

    def __init__(self, cfg, packing, chunk=100):
        self.packing = packing
        self.m, self.d = build_dem(
            packing.x,
            packing.y,
            packing.r,
            packing.clump,
            packing.width,
            packing.height,
            DemParams.from_config(cfg.dem),
            device=cfg.device,
            precision=cfg.precision,
            phase=packing.phase,
        )
        wp.load_module(pressure_forces, device=self.m.device)  # before any graph capture
        self._free_inv, self.n_held = None, 0
        self._hold_rattlers()
        self.load = None
        self.runner = DemRunner(self.m, self.d, chunk=chunk, capture=True, external=self._external)

    def _hold_rattlers(self):
        """Spheres held by fewer than MIN_BONDS intact bonds are held in place [C]: in 2D without
        contact moments such a grain is a mechanism (it swings about its bonds), and the pore
        pressure, which the contact law does not resist there, would push it out of the specimen
        over a long flow run. Only during the flow: ``preload`` and ``drive`` let them go, so the
        plates load every sphere. Returns how many."""
        self._release_held()
        m = self.m
        c = contact_pairs(m, self.d)
        intact = c["state"] == CONTACT_BONDED
        bonds = np.bincount(c["i"][intact], minlength=m.n) + np.bincount(c["j"][intact], minlength=m.n)
        free = (bonds < self.MIN_BONDS) & (m.clump_of.numpy() < 0)
        if free.any():
            inv_m, inv_i = m.inv_mass.numpy(), m.inv_inertia.numpy()
            self._free_inv = (free, inv_m[free].copy(), inv_i[free].copy())
            inv_m[free], inv_i[free] = 0.0, 0.0
            m.inv_mass.assign(inv_m)
            m.inv_inertia.assign(inv_i)
        self.n_held = int(free.sum())
        return self.n_held

    def _release_held(self):
        """Give the held spheres their masses back (they move with the plates' load again)."""
        if getattr(self, "_free_inv", None) is not None:
            free, im, ii = self._free_inv
            inv_m, inv_i = self.m.inv_mass.numpy(), self.m.inv_inertia.numpy()
            inv_m[free], inv_i[free] = im, ii
            self.m.inv_mass.assign(inv_m)
            self.m.inv_inertia.assign(inv_i)
        self._free_inv, self.n_held = None, 0

    def _external(self, m, d):
        if self.load is not None:
            self.load(m, d)

    # --------------------------------------------------------------- fluid -> solids
    def attach(self, net):
        """Push with the VP pressures of ``net`` from now on (zero until set_pressure)."""
        self.load = PressureLoad(self.m, net.node_coords, net.pore_triangle)
        self.runner.reset_graphs()

    def set_pressure(self, gauge):
        self.load.set_pressure(gauge)

    # --------------------------------------------------------------- mechanics
    def plate_stress(self):
        """Mean compressive stress of the two plates (Pa), from the last step's forces."""
        f = self.d.plate_force.numpy().astype(np.float64)
        return float(0.5 * f.sum() / (self.m.width * self.m.depth))

    def preload(self, stress, strain_rate=1.0, max_strain=0.02, log=print):
        """Close the plates at ``strain_rate`` until their mean stress reaches ``stress`` (Pa),
        then stop them there (displacement held) and relax. Returns the held stress. A stress the
        specimen cannot carry (its stress falls below POST_PEAK x the peak, or max_strain is reached
        first) stops with a RuntimeError naming load.stress and the peak reached. Every sphere
        carries the load (the held ones are let go first, and the spheres held during the flow are
        picked again from the loaded state's bonds)."""
        m, d = self.m, self.d
        if stress <= 0.0:
            return 0.0
        self._release_held()
        y0, y1 = plate_positions(d)
        speed = strain_rate * (y1 - y0)
        d.plate_v.assign(np.array([0.5 * speed, -0.5 * speed], dtype=m.precision.np_dtype))
        steps_max = int(np.ceil(max_strain / (strain_rate * m.dt)))
        step0, peak, peak_strain = d.step, 0.0, 0.0
        while (now := self.plate_stress()) < stress:
            strain = (d.step - step0) * m.dt * strain_rate
            if now > peak:
                peak, peak_strain = now, strain
            failed = now < self.POST_PEAK * peak
            if failed or d.step - step0 > steps_max:
                why = (
                    f"the specimen failed: the plate stress fell to {now:.4g} Pa after its peak of {peak:.4g} Pa "
                    f"at a strain of {peak_strain:.3g}"
                    if failed
                    else f"the plates reached a strain of {max_strain:g} first (stress now {now:.4g} Pa, peak "
                    f"{peak:.4g} Pa at a strain of {peak_strain:.3g})"
                )
                raise RuntimeError(
                    f"load.stress = {stress:.4g} Pa cannot be held: {why}, at DEM step {d.step}; "
                    f"set load.stress below the peak"
                )
            self.runner.advance(1)
        d.plate_v.zero_()
        self.relax(max_steps=20 * self.runner.chunk)
        self._hold_rattlers()
        held = self.plate_stress()
        log(f"load: plates hold {held / 1e6:.3g} MPa (target {stress / 1e6:.3g} MPa) after {d.step} DEM steps")
        return held

    def drive(self, strain_rate):
        """Keep closing the plates at ``strain_rate`` (the dynamic mode's time) until the specimen
        fails: ``drive_check`` stops them then. The held spheres are let go first: pinned, they would
        be rigid anchors that a crushed specimen cannot push aside."""
        self._release_held()
        y0, y1 = plate_positions(self.d)
        speed = strain_rate * (y1 - y0)
        self.d.plate_v.assign(np.array([0.5 * speed, -0.5 * speed], dtype=self.m.precision.np_dtype))
        self.driven, self.drive_peak, self.failed_at = True, 0.0, None

    def drive_check(self):
        """While driven: stop the plates once the plate stress fell below POST_PEAK x its peak
        (the specimen failed). True at the step it failed."""
        if not getattr(self, "driven", False):
            return False
        now = self.plate_stress()
        self.drive_peak = max(self.drive_peak, now)
        if self.drive_peak > 0.0 and now < self.POST_PEAK * self.drive_peak:
            self.d.plate_v.zero_()
            self.driven, self.failed_at = False, self.d.time
            return True
        return False

    def relax(self, max_steps=2000, speed_tol=1e-5):
        """Damped DEM steps until the fastest sphere is slower than ``speed_tol`` (m/s) or
        ``max_steps`` have run; returns the steps taken."""
        taken = 0
        while taken < max_steps:
            self.runner.advance(1)
            taken += self.runner.chunk
            if float(np.max(np.abs(self.d.v.numpy()))) < speed_tol:  # per velocity component
                break
        return taken

    def advance(self, chunks=1):
        self.runner.advance(chunks)

    # --------------------------------------------------------------- solids -> fluid
    def centres(self):
        x = positions(self.d)
        return x[:, 0].copy(), x[:, 1].copy()

    def contact_state(self):
        """The occupied contacts: compressive F_n (N) and broken bonds, as a geometry.ContactTable."""
        c = contact_pairs(self.m, self.d)
        return ContactTable(c["i"], c["j"], c["fn"], c["state"] == CONTACT_BROKEN, self.m.n)

    def broken_bonds(self):
        return int(world_bond_counts(self.m, self.d)[0, 1])  # counted on the device
