"""Progress lines for long runs: the stage, steps, simulated time, rate and an ETA estimate,
at most every few seconds.

The ETA is an estimate from the recent rate (the last ``window_s`` seconds of wall time): of
simulated time when the stage knows its end time (``t_end``: flow tests, whose time steps grow
as the front slows), else of steps. It is printed as "ETA ~".
"""

from __future__ import annotations

import time
from collections import deque


def fmt_duration(seconds) -> str:
    """'45 s', '3.2 min', '1.5 h' ('?' when unknown)."""
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "?"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


STOP = {"requested": False}  # set by ``terminate``: a worker told to stop starts no further task


def terminate(signum, frame):
    """SIGTERM handler: stops a run as Ctrl-C does (KeyboardInterrupt), so what was computed is
    written, and marks the process as stopping (``STOP``). The CLI's main process and the
    suite's workers install it."""
    STOP["requested"] = True
    raise KeyboardInterrupt


def stop_between_tasks(signum, frame):
    """SIGTERM handler of an idle suite worker: marks it as stopping (no further task starts)."""
    STOP["requested"] = True


def stage(log, name, detail=""):
    """Announce a stage as it starts: ``== name: detail``."""
    log(f"== {name}" + (f": {detail}" if detail else ""))


class Progress:
    """Rate-limited progress lines of one stage.

    ``total_steps``: the count ``update`` goes to (steps or samples, ``unit``); ``t_end``: the
    stage's end in simulated time (s), the better basis of the ETA when known; ``note``: said
    after the ETA (e.g. that the run may stop earlier).
    """

    def __init__(
        self,
        total_steps: int,
        log=print,
        every_s: float = 5.0,
        unit: str = "step",
        t_end: float | None = None,
        note: str = "",
        window_s: float = 30.0,
    ):
        self.total, self.log, self.every, self.unit = total_steps, log, every_s, unit
        self.t_end, self.note, self.window = t_end, note, window_s
        self.t0 = self.last = time.perf_counter()
        self._points = deque([(self.t0, 0, None)])

    def _remember(self, now, step, sim_time):
        if now - self._points[-1][0] >= 0.2:
            self._points.append((now, step, sim_time))
        while len(self._points) > 2 and now - self._points[1][0] > self.window:
            self._points.popleft()

    def eta(self, now, step, sim_time=None):
        """Seconds left at the recent rate (None when there is no rate yet)."""
        w0, s0, _ = self._points[0]
        dt = now - w0
        if dt <= 0:
            return None
        timed = next(((w, t) for w, _, t in self._points if t is not None), None)
        if self.t_end is not None and sim_time is not None and timed and sim_time > timed[1] and now > timed[0]:
            return max(self.t_end - sim_time, 0.0) / ((sim_time - timed[1]) / (now - timed[0]))
        if step > s0:
            return max(self.total - step, 0) / ((step - s0) / dt)
        return None

    def update(self, step: int, text: str = "", sim_time: float | None = None):
        now = time.perf_counter()
        self._remember(now, step, sim_time)
        if now - self.last < self.every:
            return
        self.last = now
        rate = step / max(now - self.t0, 1e-9)
        if sim_time is not None:
            t = f", t = {sim_time:.4g}" + (f" of {self.t_end:.4g}" if self.t_end is not None else "") + " s"
        else:
            t = ""
        note = f" ({self.note})" if self.note else ""
        self.log(
            f"  {self.unit} {step}/{self.total} ({step / max(self.total, 1):.0%}){t}, {rate:.3g} {self.unit}s/s, "
            f"ETA ~{fmt_duration(self.eta(now, step, sim_time))}{note}  {text}"
        )


class RunInterrupted(KeyboardInterrupt):
    """An interrupt that carries what a stage computed before it: ``partial`` = (summary
    entries, arrays for results.h5), and ``reason``, the stop reason for the summary."""

    def __init__(self, reason, partial=None):
        super().__init__(reason)
        self.reason, self.partial = reason, partial
