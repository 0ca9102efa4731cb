"""The YAML-configured driver: make the specimen, run the case's test, write every output.

The config -> physics mapping (specimen, network, parameters) is scene.py's; its functions are
importable from here too (``driver.make_packing`` and the rest), as the workflows use them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import yaml

from . import __version__
from .config import ConfigError, config_to_dict
from .cost import check_cost
from .experiments import case_for
from .experiments.case import CaseContext
from .network import SIDE_NAMES, to_openpnm
from .output import RunLock, Staging, atomic_path, check_run_dir, json_text, write_hdf5
from .progress import stage as stage_line
from .scene import make_network, make_packing
from .scene import single_ch  # noqa: F401 (sweep.py takes it from here with make_packing)
from .specimen import fingerprint, itz_region, measure_porosity, mortar_region
from .vtk_out import pyvista_available
from .wp_runtime import resolve_device


# units of the network export's arrays (the .npz's "meta.units", docs/outputs-files.md)
NPZ_UNITS = {
    "pore.coords": "m",
    "pore.volume": "m^3",
    "pore.area": "m^2",
    "pore.inlet": "1",
    "pore.outlet": "1",
    "throat.conns": "1",
    "throat.aperture": "m",
    "throat.length": "m",
    "throat.hydraulic_conductance": "m^3/(Pa s)",
    "throat.virtual": "1",
    "meta.depth": "m",
    "meta.viscosity": "Pa s",
    "meta.flow_length": "m",
    "meta.cross_section": "m^2",
    "meta.width": "m",
    "meta.height": "m",
}


def network_metadata(cfg, net):
    """The ``meta.*`` entries of a network export: t_z, viscosity, the Darcy geometry (flow length
    L and cross-section A, kappa = Q mu L / (A dP)), the units of every key, the config (YAML)."""
    along = cfg.network.inlet_side in ("bottom", "top")
    length, across = (net.height, net.width) if along else (net.width, net.height)
    return {
        "meta.depth": np.float64(net.depth),
        "meta.viscosity": np.float64(cfg.fluid.liquid_viscosity),
        "meta.flow_length": np.float64(length),
        "meta.cross_section": np.float64(across * net.depth),
        "meta.width": np.float64(net.width),
        "meta.height": np.float64(net.height),
        "meta.inlet_side": np.str_(cfg.network.inlet_side),
        "meta.outlet_side": np.str_(cfg.network.outlet_side),
        "meta.units": np.str_(json.dumps(NPZ_UNITS)),
        "meta.config": np.str_(yaml.safe_dump(config_to_dict(cfg), sort_keys=False)),
        "meta.dempore_warp_version": np.str_(__version__),
    }


def export_network(cfg, path, log=print):
    """Write the config's pore network as an OpenPNM-style ``.npz`` (see ``network.to_openpnm``)
    with the ``meta.*`` entries of :func:`network_metadata`; returns the arrays written."""
    packing = make_packing(cfg.specimen, log=log)
    net = make_network(cfg, packing)
    data = to_openpnm(
        net,
        cfg.fluid.liquid_viscosity,
        SIDE_NAMES.index(cfg.network.inlet_side),
        SIDE_NAMES.index(cfg.network.outlet_side),
    )
    data.update(network_metadata(cfg, net))
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **data)
    log(
        f"wrote {path}: {net.n_pores} pores (+2 reservoirs), {len(data['throat.conns'])} throats "
        f"({int(net.throat_virtual.sum())} of {net.n_throats} interior channels virtual), t_z = {net.depth:.3g} m"
    )
    return data


def run_case(cfg, log=print, resume=False) -> dict:
    """Run the config's test and write its files into its run folder (``Config.run_dir``).

    The folder is checked for writing before any work and locked against a second live run;
    the files go through a staging folder and are published together (output.Staging). An
    interrupt (SIGINT, or SIGTERM through the CLI) anywhere writes what was computed, with
    status "interrupted"."""
    if resume and not case_for(cfg.test).resumable:
        raise ValueError(
            f"--resume: only capillary runs write checkpoints (this config's test is {cfg.test!r}; "
            f"its runs take seconds to a minute)"
        )

    if cfg.output.vtk and not pyvista_available():
        raise ConfigError(
            "config key 'output.vtk': the VTK files need pyvista, which is not importable here "
            "(pip install pyvista), or run with --set output.vtk=false"
        )
    packing = make_packing(cfg.specimen, log=log) if cfg.specimen.file else None  # a file: its own radii
    check_cost(cfg, packing, log=log)
    created = not Path(cfg.run_dir()).exists()
    out = check_run_dir(cfg.run_dir(), "output folder (--out or output.dir)")
    try:
        with RunLock(out):
            cfg.device = resolve_device(cfg.device)
            stage = Staging(out, keep=resume)
            return _run_locked(cfg, out, stage, log, resume, packing)
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):  # failed before writing anything
            out.rmdir()
        raise


def _run_locked(cfg, out, stage, log, resume, packing=None):
    """run_case in its locked run folder: an interrupt publishes what was computed, any other
    failure leaves the folder's previous files as they were."""
    progress = {"stage": "making the specimen", "save": None}
    try:
        try:
            return _run_case(cfg, out, stage, progress, log, resume, packing)
        except KeyboardInterrupt as exc:
            if stage.published:
                raise
            partial = getattr(exc, "partial", None)
            summary = {
                "test": cfg.test,
                "status": "interrupted",
                "stop_reason": getattr(exc, "reason", None) or f"interrupted while {progress['stage']}",
            }
            if isinstance(progress.get("summary"), dict):  # computed, then interrupted while writing
                summary = {**progress["summary"], "status": "interrupted", "stop_reason": summary["stop_reason"]}
            elif progress["save"] is not None:
                summary = progress["save"](
                    {**summary, **(partial[0] if partial else {})}, partial[1] if partial else {}
                )
            stage.publish(summary, keep_old=resume)
            log(f"{cfg.name}: {summary['stop_reason']}; wrote what was computed to {out}")
            return summary
    finally:
        if not stage.published:
            shutil.rmtree(stage.dir, ignore_errors=True)


def _run_case(cfg, out, stage, progress, log, resume, packing=None):
    """The specimen, its porosities and provenance; the config's case (experiments.CASES) run;
    results.h5, the case's figures and VTK written to the staging folder, published; its result lines."""
    folder = stage.dir  # every file but the checkpoint is written here, then published
    sp = cfg.specimen
    what = (
        f"{sp.width * 1e3:g} x {sp.height * 1e3:g} mm, aggregates {sp.grading.d_min * 1e3:g}-"
        f"{sp.grading.d_max * 1e3:g} mm at {sp.grading.fraction:.0%}"
        if sp.kind == "concrete"
        else f"{sp.n_spheres} spheres"
    )
    stage_line(log, "specimen", f"{sp.file}" if sp.file else f"generating {sp.kind}, {what}, seed {sp.seed}")
    if packing is None:
        packing = make_packing(cfg.specimen, log=log)
    porosity = measure_porosity(packing)
    region_porosity = {}
    if packing.phase.max() > 0:  # aggregate / ITZ specimens: the phases' own porosities
        region_porosity["porosity_mortar"] = measure_porosity(packing, region_mask=mortar_region(packing))
        if (packing.phase == 2).any():
            region_porosity["porosity_itz"] = measure_porosity(packing, region_mask=itz_region(packing))
    # which packing this is: generated ones follow the BLAS kernels (blas.py), files do not
    provenance = {
        "specimen_fingerprint": fingerprint(packing),
        "specimen_source": packing.info.get("source") or f"generated, seed {cfg.specimen.seed}",
        "specimen_blas": packing.info.get("blas", ""),
    }
    log(
        f"{cfg.name}: specimen {cfg.specimen.kind}, {packing.n} spheres, porosity {porosity:.4f}, "
        f"fingerprint {provenance['specimen_fingerprint']} -> {out}"
    )
    resolved = config_to_dict(cfg)
    specimen_arrays = {"x": packing.x, "y": packing.y, "r": packing.r, "phase": packing.phase, "clump": packing.clump}

    stage_line(log, f"{cfg.test} run", f"on {cfg.device}, {cfg.precision}")

    def save_results(summary, groups):
        """The summary with the specimen's porosities and the version; results.h5 written."""
        stage_line(
            log,
            "outputs",
            "results.h5, summary.json"
            + (", figures" if cfg.output.figures else "")
            + (", VTK" if cfg.output.vtk else "")
            + f" in {out}",
        )  # written to the staging folder, published there
        summary = {
            **summary,
            "porosity": porosity,
            **region_porosity,
            **provenance,
            "dempore_warp_version": __version__,
        }
        write_hdf5(
            folder / "results.h5",
            resolved,
            {"specimen": specimen_arrays, **groups},
            attrs={"summary": json_text(summary)},
        )
        progress.update(summary=summary, stage="writing the results and figures")
        return summary

    progress.update(stage=f"running the {cfg.test} test", save=save_results)
    ctx = CaseContext(
        log=log,
        folder=folder,
        run_folder=stage.folder,
        resume=resume,
        porosity=porosity,
        region_porosity=region_porosity,
        specimen_fingerprint=provenance["specimen_fingerprint"],
    )
    result = case_for(cfg.test).run(cfg, packing, ctx)
    result.summary = save_results(result.summary, result.groups)
    if cfg.output.figures:
        result.figures(cfg, folder)
    if cfg.output.vtk:
        result.write_vtk(folder)
    stage.publish(result.summary, keep_old=result.keep_old)
    result.published()
    for line in result.result_lines():
        log(line)
    return result.summary
