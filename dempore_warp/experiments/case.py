"""The interface of a case: what the driver gives a test and what the test gives back.

A case is ``Case(run)`` with ``run(cfg, packing, ctx) -> CaseResult``; experiments/__init__.py
registers one per ``cfg.test`` in ``CASES``. The driver makes the specimen, runs the case, writes
results.h5 from ``CaseResult.groups``, then calls the result's ``figures``, ``write_vtk``,
publishes the staged folder, calls ``published`` and logs ``result_lines``."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable


@dataclasses.dataclass
class CaseContext:
    """What a case gets from the driver besides the config and the packing.

    folder: the staging folder every output file goes to; run_folder: the run folder itself
    (where a checkpoint lives); resume: the run continues from the run folder's checkpoint;
    porosity, region_porosity ({"porosity_mortar": ..., "porosity_itz": ...}) and
    specimen_fingerprint: the specimen's, as measured by the driver."""

    log: Callable
    folder: Path
    run_folder: Path
    resume: bool = False
    porosity: float = 0.0
    region_porosity: dict = dataclasses.field(default_factory=dict)
    specimen_fingerprint: str = ""


@dataclasses.dataclass
class CaseResult:
    """A test's outputs: ``summary`` (summary.json, before the driver adds the specimen's
    porosities, provenance and the version) and ``groups`` (results.h5's groups besides
    "specimen"). A case subclasses it for its figures, VTK and result lines; ``keep_old``:
    the publish keeps the run folder's files that this run did not write (a resumed run)."""

    summary: dict
    groups: dict
    keep_old: bool = False

    def figures(self, cfg, folder: Path):
        """Draw the test's figures into ``folder`` (with ``output.figures``)."""

    def write_vtk(self, folder: Path):
        """Write the test's ParaView files into ``folder`` (with ``output.vtk``)."""

    def published(self):
        """Run once the outputs are published (a capillary run drops its checkpoint)."""

    def result_lines(self) -> list:
        """The result lines the driver logs at the end (one, or one per run of a sweep)."""
        return [f"{self.summary.get('test')}: {self.summary.get('status')}"]


@dataclasses.dataclass(frozen=True)
class Case:
    """One test: ``run(cfg, packing, ctx) -> CaseResult``; ``resumable``: its runs write
    checkpoints that ``--resume`` continues from."""

    run: Callable
    resumable: bool = False


def fmt_optional(v):
    """A number of a result line, or "n/a" where the summary has none."""
    return "n/a" if v is None else f"{v:.4g}"
