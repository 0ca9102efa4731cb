"""The public Python API: configs, runs, specimens, networks and finished runs as objects.

>>> import dempore_warp as dw
>>> cfg = dw.load_config("configs/permeability_p05.yaml", set={"network.ch": [1, 20]})
>>> res = dw.run(cfg, out="runs/p05")          # a Result: .summary, .arrays, .plot_*(), .save()
>>> res.summary["permeability_m2"][0]["permeability_m2"]
>>> spec = dw.specimen(cfg); net = dw.network(cfg, spec)
>>> res = dw.load("runs/p05")                  # reopen a finished run

The command line (``python -m dempore_warp``) calls the same functions.
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import yaml

from .calibrate import calibrate as _calibrate
from .config import Config, ConfigError, config_from_dict, config_to_dict, describe
from .config import load_config as _load_yaml
from .driver import export_network as _export
from .driver import run_case
from .output import atomic_path
from .results import load_run
from .scene import make_network, make_packing
from .suite import is_suite
from .suite import run_suite as _run_suite
from .sweep import parse_param, parse_seeds
from .sweep import sweep as _sweep

__all__ = [
    "load_config",
    "run",
    "run_suite",
    "run_sweep",
    "run_calibration",
    "specimen",
    "network",
    "load",
    "describe_config",
    "export_network",
    "specimen_image",
    "save_image",
    "Result",
    "ConfigError",
]


def _override_items(set):
    """``set`` as a list of ``"key=value"`` strings (a dict's values written as YAML)."""
    if set is None:
        return []
    if isinstance(set, str):
        return [set]
    if isinstance(set, dict):
        items = []
        for key, value in set.items():
            text = yaml.safe_dump(value, default_flow_style=True).strip()
            items.append(f"{key}={text.removesuffix('...').strip()}")
        return items
    return list(set)


def load_config(source, set=None) -> Config:
    """A validated run configuration.

    Parameters
    ----------
    source : str, pathlib.Path, dict or Config
        A YAML config file (``configs/<case>.yaml``), a dict of the same keys (missing keys take
        the schema's defaults, see :func:`describe_config`), or a :class:`Config` (copied).
    set : dict or list of str, optional
        Overrides of dotted keys, e.g. ``{"network.ch": [1, 20], "specimen.seed": 7}`` or
        ``["network.ch=[1,20]", "specimen.seed=7"]`` (the CLI's ``--set``).

    Returns
    -------
    Config
        The checked config (a tree of dataclasses: ``cfg.specimen.seed``, ``cfg.network.h0``...).

    Raises
    ------
    ConfigError
        A bad key or value, naming the dotted key, the value given and what is allowed.
    """
    items = _override_items(set)
    if isinstance(source, Config):
        return config_from_dict(config_to_dict(source), items) if items else copy.deepcopy(source)
    if isinstance(source, dict):
        return config_from_dict(source, items)
    if isinstance(source, (str, Path)):
        if Path(source).is_file():
            try:
                suite = is_suite(source)
            except yaml.YAMLError:
                suite = False  # load_config names the YAML error
            if suite:
                raise ConfigError(
                    f"{source} is a suite (several cases and a report), not a config: run it with "
                    f"dw.run_suite({str(source)!r})"
                )
        return _load_yaml(source, items)
    raise ConfigError(f"load_config: expected a YAML path, a dict or a Config, got {type(source).__name__}")


def _config(cfg) -> Config:
    return cfg if isinstance(cfg, Config) else load_config(cfg)


def _logger(log, quiet):
    if quiet:
        return lambda *a, **k: None
    return log or (lambda *a, **k: print(*a, **k, flush=True))


def describe_config() -> list[dict]:
    """Every config key of the schema.

    Returns
    -------
    list of dict
        One dict per dotted key with ``key``, ``type``, ``default``, ``unit`` (SI; ``"1"`` for a
        ratio), ``doc`` and ``allowed`` (the accepted values in words), in schema order.
        ``python -m dempore_warp config`` prints the same table.
    """
    return describe()


def specimen(cfg):
    """The specimen (packing) of a config: read from ``specimen.file`` or generated.

    Parameters
    ----------
    cfg : Config, dict or path
        A config (anything :func:`load_config` takes).

    Returns
    -------
    dempore_warp.specimen.Packing
        Discs ``x``, ``y``, ``r`` (m), ``phase`` (0 mortar, 1 aggregate, 2 ITZ), ``clump``
        (aggregate id, -1 none), ``width``, ``height`` (m), ``n``. Deterministic for a seed.
    """
    return make_packing(_config(cfg).specimen)


def network(cfg, spec=None, ch=None):
    """The pore network of a config's specimen at rest (stress-free bonds).

    Parameters
    ----------
    cfg : Config, dict or path
        A config; its ``network`` section sets the channel laws, ``dem.depth``/``depth_rule``
        the depth t_z.
    spec : Packing, optional
        The specimen (default: :func:`specimen` of ``cfg``).
    ch : float, optional
        The aperture factor (default ``network.ch``; needed when that is a sweep).

    Returns
    -------
    dempore_warp.network.PoreNetwork
        Virtual pores (``pore_coords``, ``pore_volume`` m^3, ``pore_triangle``), channels
        (``throat_conns``, ``throat_aperture``, ``throat_length`` m, ``throat_virtual``), the
        boundary faces and ``depth`` (t_z, m).
    """
    cfg = _config(cfg)
    return make_network(cfg, spec if spec is not None else specimen(cfg), ch)


def export_network(cfg, path, log=None, quiet=True) -> dict:
    """Write the config's pore network as an OpenPNM-style ``.npz`` and return its arrays.

    Parameters
    ----------
    cfg : Config, dict or path
        A config.
    path : str or pathlib.Path
        The ``.npz`` file to write.

    Returns
    -------
    dict
        The arrays written (``pore.*``, ``throat.*`` and the metadata keys, docs/outputs-files.md).
    """
    return _export(_config(cfg), path, log=_logger(log, quiet))


def run(cfg, out=None, log=None, quiet=False, resume=False) -> "Result":
    """Run the test of a config and write its run folder.

    Parameters
    ----------
    cfg : Config, dict or path
        A config (anything :func:`load_config` takes). It is not modified.
    out : str or pathlib.Path, optional
        The run folder (default ``output.dir``, else ``runs/<name>``).
    log : callable, optional
        Receives the progress lines (default ``print``).
    quiet : bool
        No progress lines.
    resume : bool
        Capillary runs: continue from the folder's ``checkpoint.pkl``.

    Returns
    -------
    Result
        The finished run, read back from its ``results.h5``.

    Raises
    ------
    ConfigError, ValueError, RuntimeError
        A bad config, or a run that cannot proceed (the message says why).
    """
    cfg = copy.deepcopy(_config(cfg))
    if out is not None:
        cfg.output.dir = str(out)
    summary = run_case(cfg, log=_logger(log, quiet), resume=resume)
    res = load(cfg.run_dir())
    res.summary = summary
    return res


def run_suite(path, set=None, out=None, jobs=1, log=None, quiet=False) -> Path:
    """Run a suite (``configs/paper.yaml``: cases, scenes and a report).

    Parameters
    ----------
    path : str or pathlib.Path
        The suite's YAML file.
    set : dict or list of str, optional
        Overrides applied to every case (as :func:`load_config`'s ``set``).
    out : str or pathlib.Path, optional
        The suite's folder (default the suite's ``out``, else ``runs/<suite>``).
    jobs : int
        Cases run in this many worker processes.

    Returns
    -------
    pathlib.Path
        The report (``report.md``); each case's run folder is ``<out>/<case name>``
        (:func:`load` reopens it) and ``suite_summary.json`` lists them.
    """
    return Path(_run_suite(path, _override_items(set), out=out, log=_logger(log, quiet), jobs=jobs, quiet=quiet))


def run_sweep(config, seeds, param=None, set=None, out=None, batch=None, log=None, quiet=False, **options) -> dict:
    """A seed (and parameter) study of a uniaxial or permeability config as batched models.

    Parameters
    ----------
    config : str or pathlib.Path
        The YAML config of the case.
    seeds : list of int or str
        The specimens' seeds, e.g. ``range(1, 65)`` or ``"1-64"``.
    param : tuple (str, list of float) or str, optional
        A per-specimen key and its values, ``("dem.tensile_strength", [20e6, 28e6])`` or
        ``"dem.tensile_strength=20e6,28e6"``.
    set : dict or list of str, optional
        Overrides (as :func:`load_config`'s).
    out : str or pathlib.Path, optional
        The folder of sweep.json, sweep.csv and sweep.png (default ``runs/<name>_sweep``).
    batch : int, optional
        Specimens per batched model (default all).
    **options
        Passed on to :func:`dempore_warp.sweep.sweep`.

    Returns
    -------
    dict
        sweep.json's contents: ``runs`` (one row per specimen) and ``stats`` (mean and standard
        deviation over seeds per parameter value).
    """
    seeds = parse_seeds(seeds) if isinstance(seeds, str) else [int(s) for s in seeds]
    if isinstance(param, str):
        param = parse_param(param)
    return _sweep(config, seeds, param, _override_items(set), out, batch, log=_logger(log, quiet), **options)


def run_calibration(
    config, target, param="network.ch", bracket=None, set=None, out=None, seeds=None, log=None, quiet=False, **options
) -> dict:
    """Find the value of a config key that makes a test hit a target number.

    Parameters
    ----------
    config : str or pathlib.Path
        The YAML config.
    target : str
        ``"permeability=4e-16"`` (m^2), ``"sorptivity=0.405"`` (mm/min^0.5) or
        ``"peak_stress=57e6"`` (Pa, with ``seeds``).
    param : str
        The dotted key to calibrate.
    bracket : tuple (float, float), optional
        The search interval of the parameter.
    seeds : list of int, optional
        Calibrate the seed mean (batched specimens: peak_stress, permeability).
    out : str or pathlib.Path, optional
        The calibrated YAML (default ``<config>.calibrated.yaml``); its plot is ``<out>.png``.

    Returns
    -------
    dict
        ``value`` (the calibrated parameter), ``metric_value``, ``evaluations`` [(x, metric)],
        ``config`` (the calibrated YAML's path).
    """
    if isinstance(seeds, str):
        seeds = parse_seeds(seeds)
    return _calibrate(
        config,
        target,
        param,
        tuple(bracket) if bracket else None,
        _override_items(set),
        out,
        log=_logger(log, quiet),
        seeds=seeds,
        **options,
    )


def load(run_dir) -> "Result":
    """Reopen a finished run.

    Parameters
    ----------
    run_dir : str or pathlib.Path
        A run folder (holding ``results.h5``) or the ``results.h5`` file itself.

    Returns
    -------
    Result

    Raises
    ------
    FileNotFoundError
        There is no ``results.h5`` there (the message names the path looked for).
    """
    return Result(load_run(run_dir))


class Result:
    """A finished run: its summary, config, arrays and figures.

    Attributes
    ----------
    summary : dict
        ``summary.json`` (peak stress, kappa, S, ... in SI units; keys name their unit).
    config : dict
        The resolved config the run used (every key).
    version : str
        The dempore_warp version that wrote the run.
    dir : pathlib.Path
        The run folder.
    arrays : dict
        Every dataset of ``results.h5`` as numpy arrays, nested by group
        (``arrays["curve"]["stress"]``); ``res["curve/stress"]`` is the same.
    attrs : dict
        {dataset path: {"units": ..., "description": ..., ...}} of ``results.h5``.
    """

    def __init__(self, run_results):
        self._r = run_results
        self.summary = run_results.summary
        self.config = run_results.config
        self.version = run_results.version
        self.path = Path(run_results.path)
        self.dir = self.path.parent
        self.arrays = run_results.groups
        self.attrs = _dataset_attrs(self.path)

    def __repr__(self):
        return (
            f"Result({self.config.get('name')!r}, test={self.test!r}, dir='{self.dir}', groups={sorted(self.arrays)})"
        )

    @property
    def test(self) -> str:
        """The test run: uniaxial, permeability, sorptivity or capillary."""
        return self.config.get("test", self.summary.get("test", ""))

    def __getitem__(self, path):
        """A dataset by its path in ``results.h5``, e.g. ``res["curve/stress"]``."""
        node = self.arrays
        for part in str(path).strip("/").split("/"):
            if not isinstance(node, dict) or part not in node:
                raise KeyError(f"{path!r}: no such dataset in {self.path} (groups: {sorted(self.arrays)})")
            node = node[part]
        return node

    def datasets(self) -> list[str]:
        """The paths of every dataset, e.g. ``["curve/stress", "specimen/x", ...]``."""
        out = []

        def walk(node, prefix):
            for k, v in node.items():
                if isinstance(v, dict):
                    walk(v, f"{prefix}{k}/")
                else:
                    out.append(prefix + k)

        walk(self.arrays, "")
        return out

    def units(self, path) -> str:
        """The ``units`` attribute of a dataset (``"Pa"``, ``"m"``, ``"1"``...)."""
        return self.attrs.get(str(path).strip("/"), {}).get("units", "")

    # convenience views -------------------------------------------------------------------------
    @property
    def curve(self) -> dict:
        """The time series (``curve``): stress-strain (uniaxial) or uptake (sorptivity, capillary)."""
        return self.arrays.get("curve", {})

    @property
    def maps(self) -> dict:
        """Flow runs' field maps per time: {``t_<time>``: {name: array}}."""
        return self.arrays.get("maps", {})

    @property
    def snapshots(self) -> dict:
        """Uniaxial runs' DEM states: {``NN_name``: {x, y, contact_state, ...}}."""
        return self.arrays.get("snapshots", {})

    def packing(self):
        """The specimen as an object with x, y, r, phase, clump, width, height, n."""
        sp = self.arrays.get("specimen", {})
        sc = self.config.get("specimen", {})
        return SimpleNamespace(
            **{k: np.asarray(v) for k, v in sp.items()},
            width=float(sc.get("width", 0.01)),
            height=float(sc.get("height", 0.01)),
            n=len(sp.get("x", ())),
        )

    # figures -----------------------------------------------------------------------------------
    def _need(self, *tests):
        if self.test not in tests:
            raise ValueError(f"this {self.test} run has no such figure (it needs a {' or '.join(tests)} run)")

    def plot_specimen(self, path=None):
        """The specimen coloured by phase; returns a matplotlib Figure (written to ``path`` if given)."""
        from .plots import plot_specimen  # matplotlib: only when plotting

        p = self.packing()
        return plot_specimen(path, p, f"{self.config.get('name')}: specimen ({p.n} spheres)")

    def plot_stress_strain(self, path=None):
        """Uniaxial runs: axial stress against strain with the peak; returns a Figure."""
        from .plots import plot_stress_strain  # matplotlib: only when plotting

        self._need("uniaxial")
        return plot_stress_strain(path, self.curve, f"{self.config.get('name')}: uniaxial compression")

    def plot_cracks(self, path=None, snapshot=-1):
        """Uniaxial runs: broken bonds in a snapshot (default the last); returns a Figure."""
        from .plots import plot_cracks  # matplotlib: only when plotting

        self._need("uniaxial")
        names = sorted(self.snapshots)
        name = names[snapshot] if isinstance(snapshot, int) else snapshot
        p = self.packing()
        return plot_cracks(
            path, p, self.snapshots[name], p.width, p.height, f"{self.config.get('name')}: broken bonds ({name})"
        )

    def plot_permeability(self, path=None):
        """Permeability runs: kappa against ch (log-log); returns a Figure."""
        from .plots_flow import plot_permeability  # matplotlib: only when plotting

        self._need("permeability")
        return plot_permeability(
            path, self.summary["permeability_m2"], f"{self.config.get('name')}: Darcy permeability"
        )

    def plot_sorptivity(self, path=None):
        """Sorptivity and capillary runs: Hall's i against sqrt(t), the fitted line and S; a Figure."""
        from .plots_flow import plot_sorptivity  # matplotlib: only when plotting

        self._need("sorptivity", "capillary")
        curve = self.arrays.get("sorptivity_curve") if self.test == "capillary" else self.curve
        if not curve:
            raise ValueError("this capillary run has no sorptivity stage (capillary.sorptivity_test: false)")
        return plot_sorptivity(path, curve, None, None, f"{self.config.get('name')}: sorptivity")

    def plot_uptake(self, path=None):
        """Capillary runs: absorbed depth against sqrt(t), with Hall's fit of the sorptivity stage."""
        from .plots_flow import plot_uptake  # matplotlib: only when plotting

        self._need("capillary")
        return plot_uptake(
            path,
            [("capillary test", self.curve)],
            f"{self.config.get('name')}: absorbed liquid",
            sorptivity=self.arrays.get("sorptivity_curve") or None,
        )

    def plot_capillary_maps(self, path=None):
        """Capillary runs: the four field panels per map time; returns a Figure."""
        from .plots_flow import plot_capillary_maps  # matplotlib: only when plotting

        self._need("capillary")
        p = self.packing()
        return plot_capillary_maps(
            path,
            self.maps,
            p.width,
            p.height,
            f"{self.config.get('name')}: capillary flow",
            spheres=(p.x, p.y, p.r, p.phase),
        )

    def plot_liquid_fraction(self, path=None):
        """Sorptivity runs: the liquid fraction of the VPs at the map times; returns a Figure."""
        from .plots_flow import plot_vp_maps  # matplotlib: only when plotting

        self._need("sorptivity")
        net = SimpleNamespace(**self.arrays["network"], width=self.packing().width, height=self.packing().height)
        panels = [
            (f"t = {float(v['time_s']):.3g} s", v["saturation"])
            for v in sorted(self.maps.values(), key=lambda v: float(v["time_s"]))
        ]
        return plot_vp_maps(
            path,
            net,
            panels,
            "liquid fraction s (–)",
            vmin=0.0,
            vmax=1.0,
            title=f"{self.config.get('name')}: liquid fraction",
        )

    FIGURES = {
        "uniaxial": ("specimen", "stress_strain", "cracks"),
        "permeability": ("specimen", "permeability"),
        "sorptivity": ("specimen", "sorptivity", "liquid_fraction"),
        "capillary": ("specimen", "capillary_maps", "uptake", "sorptivity"),
    }

    def figures(self, folder=None, formats=None, dpi=None) -> dict:
        """Every figure of this run's test: {name: Figure}; written into ``folder`` when given,
        as ``<name>.<format>`` for each of ``formats`` (default ``output.figure_format``)."""
        from .plots import finish, save_options  # matplotlib: only when plotting

        out = self.config.get("output", {})
        save = {
            **save_options(),
            **({"formats": out["figure_format"]} if "figure_format" in out else {}),
            **({"dpi": out["dpi"]} if "dpi" in out else {}),
        }
        save.update({k: v for k, v in (("formats", formats), ("dpi", dpi)) if v is not None})
        figs = {}
        for name in self.FIGURES.get(self.test, ()):
            try:
                fig = getattr(self, f"plot_{name}")()
            except (ValueError, KeyError):
                continue  # e.g. a capillary run without its sorptivity stage
            figs[name] = fig
            if folder is not None:
                finish(fig, Path(folder) / f"{name}.png", save)
        return figs

    def save(self, folder) -> Path:
        """Copy the run folder (results.h5, summary.json, figures, VTK) to ``folder``; returns it.

        The copy is a complete run folder: :func:`load` reopens it.
        """
        folder = Path(folder)
        if folder.resolve() == self.dir.resolve():
            return folder
        shutil.copytree(self.dir, folder, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".*.tmp", "checkpoint.pkl"))
        return folder


def _dataset_attrs(path) -> dict:
    """{dataset path: {attribute: value}} of every dataset in an HDF5 file."""
    out = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in obj.attrs.items()}

        f.visititems(visit)
    return out


def config_dict(cfg) -> dict:
    """The full config as plain Python types (what ``results.h5`` stores)."""
    return config_to_dict(_config(cfg))


def specimen_image(spec, pixel_size=None, pixels=500):
    """A raster of the specimen: True where the pixel centre is void (PoreSpy's convention:
    True = pore space), False where it lies in a disc.

    Parameters
    ----------
    spec : Packing or Config
        A specimen (or a config whose specimen is generated).
    pixel_size : float, optional
        The side of a square pixel (m); default ``width / pixels``.
    pixels : int
        Pixels along the width when ``pixel_size`` is not given.

    Returns
    -------
    numpy.ndarray of bool, shape (ny, nx)
        ``im[iy, ix]`` is the pixel whose centre is at ``((ix + 0.5) dx, (iy + 0.5) dx)``: row 0
        is the bottom of the specimen (y = 0). Its mean is the 2D porosity.
    """
    if isinstance(spec, (Config, dict, str, Path)):
        spec = specimen(spec)
    dx = float(pixel_size) if pixel_size else spec.width / int(pixels)
    nx, ny = max(int(round(spec.width / dx)), 1), max(int(round(spec.height / dx)), 1)
    cx, cy = (np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dx
    solid = np.zeros((ny, nx), dtype=bool)
    for x, y, r in zip(spec.x, spec.y, spec.r):
        i0, i1 = np.searchsorted(cx, [x - r, x + r])
        j0, j1 = np.searchsorted(cy, [y - r, y + r])
        if i0 < i1 and j0 < j1:
            solid[j0:j1, i0:i1] |= (cy[j0:j1, None] - y) ** 2 + (cx[None, i0:i1] - x) ** 2 <= r * r
    return ~solid


def save_image(image, path, pixel_size=None):
    """Write a :func:`specimen_image` as ``.npy`` (the bool array) or ``.png``/``.tif`` (void
    white, solid black, the top of the specimen up); returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npy", ".png", ".tif", ".tiff"):
        raise ValueError(f"specimen image {path}: the file name must end in .npy, .png or .tif")
    with atomic_path(path) as tmp:
        if suffix == ".npy":
            with open(tmp, "wb") as f:
                np.save(f, np.asarray(image, dtype=bool))
        else:
            from matplotlib.image import imsave  # matplotlib: only when saving an image

            imsave(
                tmp,
                np.flipud(np.asarray(image, dtype=np.uint8) * 255),
                cmap="gray",
                vmin=0,
                vmax=255,
                format="png" if suffix == ".png" else "tiff",
            )
    return path
