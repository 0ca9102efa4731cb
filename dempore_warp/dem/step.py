"""One DEM time step, in order, and a runner that replays chunks of steps as a captured graph.

forces:    zero -> bonds and contacts -> plates -> external (pore pressure, when coupled)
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


def dem_step(m, d, external=None):
    """Advance the DEM by one time step (no host synchronisation). ``external(m, d)`` launches
    kernels that add forces after the contact laws (the coupling's pore pressure)."""
    compute_forces(m, d)
    if external is not None:
        external(m, d)
    integrate(m, d)


class DemRunner:
    """Advance ``chunk`` steps at a time; between pieces check motion and errors, rebuild contacts.

    With ``capture=True`` the chunk of launches is recorded once as a graph (a CUDA graph on GPU,
    Warp's replay stream on CPU) and replayed, which removes Python launch overhead.

    The contact table is valid while no sphere has moved more than half the skin since it was
    built. A chunk runs whole only if the fastest sphere cannot use up that budget within it
    (with a factor 2 for acceleration); otherwise the chunk is cut into pieces that can, with a
    check and, where needed, a rebuild between pieces — so fast fragments never pass through
    each other between two neighbour searches.
    """

    MAX_PIECE = 50  # steps between motion checks at most: a sphere shot off by a breaking bond
    # goes from rest to fragment speed within a few steps, faster than any prediction sees

    def __init__(self, m, d, chunk: int = 50, capture: bool = True, external=None):
        self.m, self.d, self.chunk, self.capture, self.external = m, d, int(chunk), capture, external
        self.piece = min(self.chunk, self.MAX_PIECE)
        self._graphs = {}
        self._disp, self._speed = 0.0, 0.0

    def _run(self, steps):
        """``steps`` steps: a captured graph of ``chunk`` steps or replays of a one-step graph."""
        m, d = self.m, self.d
        if not self.capture:
            for _ in range(steps):
                dem_step(m, d, self.external)
            return
        size = self.piece if steps == self.piece else 1
        if size not in self._graphs:
            for mod in (_forces_module, _integrate_module):
                wp.load_module(mod, device=m.device)
            with wp.ScopedCapture(device=m.device) as cap:
                for _ in range(size):
                    dem_step(m, d, self.external)
            self._graphs[size] = cap.graph
        for _ in range(steps // size):
            wp.capture_launch(self._graphs[size])

    def reset_graphs(self):
        """Drop the captured graphs (the external forces' arrays were replaced)."""
        self._graphs = {}

    def _safe_steps(self):
        budget = 0.5 * self.m.skin - self._disp
        return int(0.5 * budget / max(self._speed * self.m.dt, 1e-300))

    def advance(self, n_chunks: int = 1):
        m, d = self.m, self.d
        for _ in range(n_chunks):
            left = self.chunk
            while left:
                want = min(left, self.piece)
                if self._safe_steps() < want and self._disp > 0.0:
                    build_contacts(m, d)
                    check_errors(m, d)
                    self._disp = 0.0
                steps = want if self._safe_steps() >= want else max(1, self._safe_steps())
                self._run(steps)
                left -= steps
                d.step += steps
                d.time += steps * m.dt
                self._disp, self._speed = check_motion(m, d)
                check_errors(m, d)
                if self._speed > m.max_speed:
                    i = int(np.argmax(np.linalg.norm(d.v.numpy(), axis=1)))
                    raise FloatingPointError(
                        f"step {d.step}: the DEM diverged: sphere {i} moves at {self._speed:.3g} m/s "
                        f"(> dem.max_speed = {m.max_speed:g}); lower dem.dt (now {m.dt:.3g} s) or set dem.dt: null"
                    )
                if self._disp > m.skin:  # two spheres may have closed a gap of a whole skin unseen
                    d.counters["late_neighbour_searches"] = d.counters.get("late_neighbour_searches", 0) + 1
                if self._disp > 3.0 * m.skin:
                    raise RuntimeError(
                        f"step {d.step}: a sphere moved {self._disp:.3g} m between two neighbour searches, "
                        f"three times the skin ({m.skin:.3g} m): contacts were missed; raise dem.skin"
                    )
                if self._disp > 0.5 * m.skin:
                    build_contacts(m, d)
                    check_errors(m, d)
                    self._disp = 0.0
