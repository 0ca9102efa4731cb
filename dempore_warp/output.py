"""Result files and run folders.

Every file is written atomically (a temporary file in the same folder, then a rename), with the
user's umask, so an interrupted run never leaves a half-written HDF5 or JSON behind. A run folder
is checked for writing before any work (:func:`check_run_dir`), held by one live run at a time
(:class:`RunLock`), and filled through a staging folder whose files are published together, the
old ``summary.json`` removed first and the new one written last (:class:`Staging`): a folder
with a ``summary.json`` holds one run's complete set of files.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import yaml

from . import __version__
from .h5meta import annotate

SUMMARY = "summary.json"
LOCK = ".lock"
MANIFEST = ".files"  # the published set's files, one relative path a line
STAGING = ".staging"


class OutputError(ValueError):
    """An output path that cannot be written: says which path, and why."""


class RunLocked(RuntimeError):
    """Another live run writes to the same output folder."""


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _tmp_pid(name: str):
    """The pid in a temporary name ``.<file>.<pid>.<token>.tmp``, or None."""
    parts = name.split(".")
    return int(parts[-3]) if len(parts) >= 4 and parts[-1] == "tmp" and parts[-3].isdigit() else None


def remove_stale_tmp(folder, prefix=""):
    """Remove ``.<prefix>*.tmp`` files in ``folder`` left by processes that no longer run."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for f in folder.glob(f".{prefix}*.tmp"):
        pid = _tmp_pid(f.name)
        if pid is not None and pid != os.getpid() and not _pid_alive(pid):
            try:
                f.unlink()
            except OSError:
                pass


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; rename it onto ``path`` only on success.

    The temporary file is created with mode 0666 less the umask (as ``open`` does), and
    leftovers of earlier killed writers of the same file are removed first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp(path.parent, path.name + ".")
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _probe(folder: Path, what: str):
    """Create and remove a file in ``folder``; OutputError naming ``what`` if that fails."""
    probe = folder / f".write-test.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        os.remove(probe)
    except OSError as exc:
        raise OutputError(f"{what} '{folder}': cannot write into it ({exc.strerror})") from None


def check_run_dir(path, what="output folder"):
    """Create the run folder ``path`` (and its parents) and check that files can be written in
    it; OutputError naming the path otherwise. Returns the path."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} '{path}': is a file, not a folder (give a folder, e.g. '{path}_run')")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
        why = f"'{blocker}' is a file" if blocker is not None else exc.strerror
        raise OutputError(f"{what} '{path}': cannot be created ({why})") from None
    _probe(path, what)
    return path


def check_file_out(path, what="output file", force=True):
    """Check before any work that the file ``path`` can be written: not a folder, its folder
    exists and is writable, and (``force`` False) no file there yet. Returns the path."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} '{path}': is a folder; give a file name (e.g. '{path / 'out'}')")
    parent = path.parent
    if not parent.is_dir():
        why = "is a file" if parent.exists() else "does not exist (create it first)"
        raise OutputError(f"{what} '{path}': its folder '{parent}' {why}")
    if path.exists() and not force:
        raise OutputError(f"{what} '{path}': exists; give --force to overwrite it, or another --out")
    _probe(parent, f"{what} '{path}': its folder")
    return path


class RunLock:
    """``<folder>/.lock``: held by one live run at a time (an OS file lock, released when the
    process ends, however it ends), with the holder's pid inside for the message."""

    def __init__(self, folder):
        self.path = Path(folder) / LOCK
        self.fd = None

    def acquire(self):
        try:
            import fcntl  # POSIX only
        except ImportError:  # no POSIX locks: the pid file alone
            fcntl = None
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            if fcntl is None:
                holder = _read_pid(fd)
                if holder and holder != os.getpid() and _pid_alive(holder):
                    os.close(fd)
                    raise self._busy(holder)
                break
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_pid(fd)
                os.close(fd)
                raise self._busy(holder) from None
            try:  # the file may have been replaced between open and lock: lock the current one
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def _busy(self, holder):
        who = f"process {holder}" if holder else "another process"
        return RunLocked(
            f"output folder '{self.path.parent}': {who} is running into it now ({self.path}); "
            f"wait for it to end, stop it, or give another --out"
        )

    def release(self):
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self.fd)  # closing releases the OS lock
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


@contextmanager
def deferred_interrupts():
    """SIGINT and SIGTERM wait until the block ends (then raise KeyboardInterrupt): a short
    critical section, such as publishing a run's files, is never cut in the middle."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    sigs = [s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None]
    old = {s: signal.signal(s, lambda n, f: got.append(n)) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if got:
            raise KeyboardInterrupt


def _read_pid(fd):
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 64).decode(errors="replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


class Staging:
    """A run's files are written into ``<folder>/.staging/`` and published together.

    ``publish`` removes the folder's old ``summary.json`` first, moves every staged file into
    place, removes the files of the previous set that the new one does not have (unless the run
    continues an earlier one, ``keep_old``), lists the set's files in ``.files`` and writes
    ``summary.json`` last. A run that is killed leaves the previous complete set; the next run
    on the folder removes its staging folder (a resumed run keeps it)."""

    def __init__(self, folder, keep=False):
        self.folder = Path(folder)
        self.dir = self.folder / STAGING
        if self.dir.exists() and not keep:
            shutil.rmtree(self.dir, ignore_errors=True)
        self.dir.mkdir(exist_ok=True)
        self.published = False
        remove_stale_tmp(self.folder)

    def publish(self, summary: dict, keep_old=False):
        with deferred_interrupts():
            self._publish(summary, keep_old)

    def _publish(self, summary, keep_old):
        old, manifest = self.folder / SUMMARY, self.folder / MANIFEST
        try:
            previous = manifest.read_text().splitlines() if manifest.exists() else []
        except (OSError, UnicodeDecodeError):
            previous = []
        if old.exists():
            old.unlink()
        staged = sorted(p for p in self.dir.rglob("*") if p.is_file() and not p.name.endswith(".tmp"))
        names = []
        for src in staged:
            rel = src.relative_to(self.dir)
            dst = self.folder / rel
            if dst.is_dir() and not src.is_dir():
                shutil.rmtree(dst)
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            names.append(rel.as_posix())
        files = sorted(set(names) | (set(previous) if keep_old else set()))
        if not keep_old:
            for rel in set(previous) - set(names):
                stale = self.folder / rel
                safe = isinstance(rel, str) and not Path(rel).is_absolute() and ".." not in Path(rel).parts
                if safe and stale.is_file():
                    stale.unlink()
                    if stale.parent != self.folder and not any(stale.parent.iterdir()):
                        stale.parent.rmdir()
        with atomic_path(manifest) as tmp:
            tmp.write_text("".join(f"{f}\n" for f in files if (self.folder / f).is_file()))
        write_json(old, summary)
        self.published = True
        shutil.rmtree(self.dir, ignore_errors=True)


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def json_text(data: dict, indent=None) -> str:
    """JSON of a summary-like dict: numpy scalars as Python numbers, non-finite floats as null."""
    return json.dumps(_jsonable(data), indent=indent)


def write_json(path, data: dict):
    with atomic_path(path) as tmp:
        tmp.write_text(json_text(data, indent=2) + "\n")


def write_hdf5(path, config: dict, groups: dict, attrs: dict | None = None):
    """Write ``groups`` ({group: {dataset: array}} , nested dicts allowed) plus the resolved config.

    The full config is stored as YAML text in the root attribute ``config`` and the package
    version in ``dempore_warp_version``; every dataset gets ``units`` and ``description``
    attributes and every group a ``description`` (:mod:`dempore_warp.h5meta`).
    """
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["config"] = yaml.safe_dump(config, sort_keys=False)
            f.attrs["dempore_warp_version"] = __version__
            for k, v in (attrs or {}).items():
                f.attrs[k] = v

            def put(g, data):
                for k, v in data.items():
                    if isinstance(v, dict):
                        put(g.require_group(k), v)
                    else:
                        g.create_dataset(k, data=np.asarray(v))

            put(f, groups)
            annotate(f)


def read_config_from_hdf5(path) -> dict:
    with h5py.File(path, "r") as f:
        return yaml.safe_load(f.attrs["config"])
