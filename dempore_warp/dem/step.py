"""One DEM time step, in order, and a runner that replays chunks of steps as a captured graph.

    forces:    zero -> bonds and contacts -> plates
    integrate: spheres (damped leap-frog) -> clumps (rigid) -> plates (prescribed velocity)
    contacts:  rebuild the table when a sphere moved past half the skin (checked between chunks)
"""

from __future__ import annotations

import numpy as np
import warp as wp

from . import forces as _forces_module
from . import integrate as _integrate_module
from .build import check_errors
from .contacts import build_contacts, check_motion
from .forces import compute_forces
from .integrate import integrate


def dem_step(m, d):
    """Advance the DEM by one time step (no host synchronisation)."""
    compute_forces(m, d)
    integrate(m, d)


class DemRunner:
    """Advance ``chunk`` steps at a time; between chunks check errors and rebuild contacts.

    With ``capture=True`` the chunk of launches is recorded once as a graph (a CUDA graph on GPU,
    Warp's replay stream on CPU) and replayed, which removes Python launch overhead.
    """

    def __init__(self, m, d, chunk: int = 50, capture: bool = True):
        self.m, self.d, self.chunk, self.capture = m, d, int(chunk), capture
        self._graph = None

    def _record(self):
        for mod in (_forces_module, _integrate_module):
            wp.load_module(mod, device=self.m.device)
        with wp.ScopedCapture(device=self.m.device) as cap:
            for _ in range(self.chunk):
                dem_step(self.m, self.d)
        self._graph = cap.graph

    def advance(self, n_chunks: int = 1):
        m, d = self.m, self.d
        for _ in range(n_chunks):
            if self.capture:
                if self._graph is None:
                    self._record()
                wp.capture_launch(self._graph)
            else:
                for _ in range(self.chunk):
                    dem_step(m, d)
            d.step += self.chunk
            d.time += self.chunk * m.dt
            disp, speed = check_motion(m, d)
            check_errors(m, d)
            if speed > m.max_speed:
                i = int(np.argmax(np.linalg.norm(d.v.numpy(), axis=1)))
                raise FloatingPointError(
                    f"step {d.step}: the DEM diverged: sphere {i} moves at {speed:.3g} m/s "
                    f"(> dem.max_speed = {m.max_speed:g}); lower dem.dt (now {m.dt:.3g} s) or set dem.dt: null"
                )
            if disp > 0.5 * m.skin:
                build_contacts(m, d)
                check_errors(m, d)
