"""Read a finished run back: ``load_run(run_dir)`` -> :class:`RunResults`.

A run folder holds ``results.h5`` (see :func:`dempore_warp.output.write_hdf5`): root attributes
``config`` (YAML), ``dempore_warp_version`` and ``summary`` (JSON), and groups of datasets such
as ``specimen``, ``curve``, ``maps`` / ``snapshots`` and ``network``. Everything is read into
memory as plain dicts of numpy arrays, so the file is closed again at once.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import yaml

RESULTS_FILE = "results.h5"


def _text(value) -> str:
    """An HDF5 string attribute as ``str`` (h5py may hand back bytes)."""
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _read_group(group: h5py.Group) -> dict:
    """{name: numpy array or nested dict} of every dataset below ``group``, recursively."""
    out = {}
    for name, item in group.items():
        out[name] = _read_group(item) if isinstance(item, h5py.Group) else np.asarray(item[()])
    return out


@dataclass
class RunResults:
    """The contents of one run's ``results.h5``.

    ``config``: the resolved config (dict); ``summary``: the run's summary (dict);
    ``version``: the dempore_warp version that wrote it; ``groups``: {group: {dataset: array}},
    nested as in the file; ``path``: the HDF5 file read.
    """

    config: dict
    summary: dict
    version: str
    groups: dict = field(default_factory=dict)
    path: Path | None = None

    @property
    def curve(self) -> dict:
        """The time series (``curve`` group): capillary uptake or uniaxial stress-strain."""
        return self.groups.get("curve", {})

    @property
    def maps(self) -> dict:
        """Capillary runs' field maps: {``t_<time>``: {array name: array}} (empty otherwise)."""
        return self.groups.get("maps", {})

    @property
    def specimen(self) -> dict:
        """The initial packing: x, y, r, phase, clump."""
        return self.groups.get("specimen", {})

    @property
    def snapshots(self) -> dict:
        """Uniaxial runs' DEM snapshots: {``NN_name``: {x, y, ...}} (empty otherwise)."""
        return self.groups.get("snapshots", {})


def load_run(run_dir_or_h5) -> RunResults:
    """Load a run from its folder (containing ``results.h5``) or from the HDF5 file itself.

    Raises FileNotFoundError, naming the path looked for, when there is no results file.
    """
    path = Path(run_dir_or_h5)
    if path.is_dir() or path.suffix not in (".h5", ".hdf5"):
        path = path / RESULTS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no run results at {path} (expected a run folder with {RESULTS_FILE})")
    with h5py.File(path, "r") as f:
        attrs = f.attrs
        config = yaml.safe_load(_text(attrs["config"])) if "config" in attrs else {}
        summary = json.loads(_text(attrs["summary"])) if "summary" in attrs else {}
        version = _text(attrs.get("dempore_warp_version", ""))
        groups = _read_group(f)
    return RunResults(config=config or {}, summary=summary, version=version, groups=groups, path=path)
