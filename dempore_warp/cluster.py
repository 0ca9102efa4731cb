"""Where independent tasks run: this process, local worker processes, or a Dask cluster.

A suite's cases, a sweep's batches of specimens (or its single runs) and a calibration's trial
values are independent tasks. :class:`Executor` runs a list of them and returns their results in
the order given, wherever they ran:

- ``scheduler=None``, ``jobs=1``: one after the other in this process;
- ``scheduler=None``, ``jobs=N``: in N local worker processes (``concurrent.futures``, spawn);
- ``scheduler="local"``: a Dask ``LocalCluster`` of ``jobs`` (default: the CPU count) single-threaded
  worker processes on this machine, on the loopback address;
- ``scheduler="tcp://host:port"`` (any Dask address): the Dask scheduler there, whose workers
  must have the same dempore_warp installed (``dask scheduler`` / ``dask worker``: docs/cluster.md);
- a ``distributed.Client``: that client's cluster (left open).

A task's result does not depend on where it ran, so a run on a cluster gives the same numbers as
the local one bit for bit. What decides a sweep's numbers is how its specimens are grouped into
batched models (``--batch``), not where the batches run.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import re
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as _pool_completed

from .config import ConfigError

SCHEDULER_PATTERN = r"local|(tcp|tls|inproc|ucx|ws|wss)://\S+"
SCHEDULER_ALLOWED = "'local' (a LocalCluster on this machine) or a Dask address such as tcp://host:8786"


def check_scheduler(value, where="--scheduler"):
    """The scheduler address (None: no Dask), or a ConfigError naming ``where``."""
    if value is None or value == "":
        return None
    if not isinstance(value, str):
        try:
            from distributed import Client  # dask: optional, only with a scheduler
        except ImportError:  # pragma: no cover - a dependency of the package
            Client = ()
        if isinstance(value, Client):
            return value
    if not isinstance(value, str) or not re.fullmatch(SCHEDULER_PATTERN, value):
        raise ConfigError(f"{where}: got {value!r}, allowed: {SCHEDULER_ALLOWED}")
    return value


class Executor:
    """Runs independent tasks ``fn(item)`` (``fn`` a module-level function, ``item`` picklable)
    here, in local processes or on a Dask cluster; a context manager that closes what it opened."""

    def __init__(self, scheduler=None, jobs=1, log=print, connect_timeout=30.0):
        self.scheduler = check_scheduler(scheduler)
        self.jobs = max(1, int(jobs or 1))
        self.log = log
        self.client = None
        self._pool = None  # the local process pool (jobs > 1), made at the first map
        self._own = []  # the LocalCluster / Client this executor opened
        if self.scheduler is None:
            return
        try:
            from distributed import Client, LocalCluster  # dask: optional, only with a scheduler
        except ImportError as exc:  # pragma: no cover - a dependency of the package
            raise RuntimeError(f"--scheduler {self.scheduler}: dask.distributed is not installed ({exc})") from None
        if not isinstance(self.scheduler, str):
            self.client = self.scheduler
            self.where = f"Dask cluster {self.client.scheduler.address}"
            return
        if self.scheduler == "local":
            n = jobs if jobs and jobs > 1 else (os.cpu_count() or 1)
            cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
            )
            self._own.append(cluster)
            self.client = Client(cluster)
            self._own.insert(0, self.client)
            self.where = f"a local Dask cluster of {n} workers"
            return
        try:
            self.client = Client(self.scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(
                f"--scheduler {self.scheduler}: no Dask scheduler answers there ({exc}); start one "
                f"with `dask scheduler` (docs/cluster.md)"
            ) from None
        self._own.append(self.client)
        self.where = f"Dask scheduler {self.scheduler}"

    @property
    def workers(self):
        """How many tasks run at once (a Dask cluster's workers, waiting up to 60 s for the first)."""
        if self.client is None:
            return self.jobs
        n = len(self.client.scheduler_info()["workers"])
        if n == 0:
            try:
                self.client.wait_for_workers(1, timeout=60)
            except (OSError, TimeoutError):
                raise RuntimeError(
                    f"{self.where}: no worker joined in 60 s; start some with "
                    f"`dask worker {self.client.scheduler.address}`"
                ) from None
            n = len(self.client.scheduler_info()["workers"])
        return max(1, n)

    def describe(self):
        if self.client is not None:
            return self.where
        return "this process" if self.jobs == 1 else f"{self.jobs} local processes"

    def map(self, fn, items, names=None, here=None, progress=None):
        """``[fn(item) for item in items]``, run where this executor runs tasks; a task's error is
        raised here. ``here``: keyword arguments of ``fn`` when it runs in this process (a logger).
        ``progress(done, next_name="", finished_name="")``: called as tasks finish (in this process
        before each next one, with its name, and at the end); default a line a finished task."""
        items = list(items)
        n = len(items)
        names = list(names) if names else [f"task {k + 1}" for k in range(n)]
        if self.client is None and (self.jobs == 1 or n <= 1):
            out = []
            for k, item in enumerate(items):
                if progress and k:
                    progress(k, next_name=names[k])
                out.append(fn(item, **(here or {})))
            if progress:
                progress(n)
            return out
        if progress is None:

            def progress(done, next_name="", finished_name=""):
                self.log(f"  [{done}/{n}] {finished_name} done")

        if self.client is not None:
            from distributed import as_completed  # dask: optional, only with a scheduler

            futures = self.client.map(fn, items, pure=False)
            index = {f.key: k for k, f in enumerate(futures)}
            out = [None] * n
            for done, fut in enumerate(as_completed(futures), 1):
                if fut.status == "error":
                    self.cancel(futures)
                    fut.result()  # raises the task's own exception
                k = index[fut.key]
                out[k] = fut.result()
                progress(done, finished_name=names[k])
            return out
        if self._pool is None:  # kept for the next map (a calibration's rounds): the workers start once
            self._pool = ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"))
        futures = {self._pool.submit(fn, item): k for k, item in enumerate(items)}
        out = [None] * n
        try:
            for done, fut in enumerate(_pool_completed(futures), 1):
                k = futures[fut]
                out[k] = fut.result()
                progress(done, finished_name=names[k])
        except BaseException as exc:
            for fut in futures:
                fut.cancel()
            if isinstance(exc, KeyboardInterrupt):
                self._stop_workers()
            raise
        return out

    def _stop_workers(self):
        """Ctrl-C or SIGTERM here: SIGTERM to every worker process, which stops its task as
        Ctrl-C does (what it computed is written) and starts none of those still queued to it
        (progress.terminate); ``close`` then waits for them. A SIGTERM sent to this process
        alone would otherwise leave the workers running their cases to the end."""
        for proc in list(getattr(self._pool, "_processes", {}).values()):
            try:
                os.kill(proc.pid, signal.SIGTERM)
            except (OSError, AttributeError):  # already gone
                pass

    def cancel(self, futures):
        try:
            self.client.cancel(futures)
        except Exception:  # noqa: BLE001 - best effort; the task's error is what is reported
            pass

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        for obj in self._own:
            obj.close()
        self._own = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
