"""Signals on a small capillary run through the command line: SIGINT or SIGTERM stops the whole
run (the sorptivity stage included) with exit code 130 and status "interrupted", what was
computed is written, ``--resume`` reproduces the uninterrupted run, and a SIGKILL leaves the
folder's previous complete set of files."""

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

ROOT = Path(__file__).resolve().parents[2]
CAPILLARY = str(ROOT / "configs" / "capillary_mortar.yaml")
TINY = [
    "specimen.n_spheres=80",
    "specimen.width=4e-3",
    "specimen.height=4e-3",
    "output.vtk=false",
    "output.figures=false",
]
RUN = TINY + [
    "sorptivity.duration=1",
    "sorptivity.samples=6",
    "sorptivity.map_times=[1]",
    "sorptivity.fit_start=0",
    "capillary.samples=12",
    "capillary.map_times=[90]",
    "capillary.checkpoint_minutes=1e-9",
]


def start(out, sets, *extra):
    cmd = [sys.executable, "-m", "dempore_warp", "run", CAPILLARY, "--out", str(out), *extra]
    for s in sets:
        cmd += ["--set", s]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    # the run gets Ctrl-C's default action even where this test runs in a shell's background job,
    # which starts with SIGINT ignored (and a child that inherits that never sees KeyboardInterrupt)
    return subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def signal_when(proc, prefix, sig):
    """Send ``sig`` once a stdout line starts with ``prefix``; (exit code, stdout, stderr)."""
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith(prefix):
            proc.send_signal(sig)
            break
    out, err = proc.communicate(timeout=120)
    return proc.returncode, "".join(lines) + out, err


def summary(folder):
    return json.loads((Path(folder) / "summary.json").read_text())


def hashes(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in Path(folder).iterdir() if p.is_file()}


def test_sigint_in_the_sorptivity_stage_stops_the_run(tmp_path):
    slow = TINY + ["capillary.sorptivity_dt_max=0.01"]  # a stage that lasts past its first progress line
    rc, out, err = signal_when(start(tmp_path / "run", slow), "  sample", signal.SIGINT)
    assert "sorptivity stage" in out and rc == 130, err
    assert "Traceback" not in err
    s = summary(tmp_path / "run")
    assert s["status"] == "interrupted" and "sorptivity stage" in s["stop_reason"]
    assert s["sorptivity_test"]["status"] == "interrupted"
    with h5py.File(tmp_path / "run" / "results.h5") as f:  # what the stage computed is written
        assert len(f["sorptivity_curve/time_s"]) >= 2
    assert not (tmp_path / "run" / ".staging").exists() and not (tmp_path / "run" / ".lock").exists()


def test_sigterm_then_resume_gives_the_uninterrupted_run_and_sigkill_keeps_the_files(tmp_path):
    full = start(tmp_path / "full", RUN)
    _, err = full.communicate(timeout=300)
    assert full.returncode == 0, err
    rc, out, err = signal_when(start(tmp_path / "run", RUN), "checkpoint: ", signal.SIGTERM)
    assert rc == 130 and "Traceback" not in err, err
    cut = summary(tmp_path / "run")
    assert cut["status"] == "interrupted" and (tmp_path / "run" / "checkpoint.h5").exists()
    with h5py.File(tmp_path / "run" / "results.h5") as f:
        assert 1 <= len(f["curve/time_s"]) < 13
    moved = tmp_path / "moved"
    (tmp_path / "run").rename(moved)  # a run folder moved elsewhere resumes
    resumed = start(moved, RUN, "--resume")
    out, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0 and "resumed at" in out, err
    a, b = summary(tmp_path / "full"), summary(moved)
    assert b["status"] == "completed" and not (moved / "checkpoint.h5").exists()
    for k in ("absorbed_final_mm", "mean_saturation_final", "steps", "sorptivity_mm_per_sqrt_min"):
        assert b[k] == pytest.approx(a[k], rel=1e-9), k
    before = hashes(moved)
    killed = start(moved, RUN)
    rc, _, _ = signal_when(killed, "checkpoint: ", signal.SIGKILL)
    assert rc == -signal.SIGKILL
    after = hashes(moved)
    assert {k: after[k] for k in before} == before, "the previous complete set is untouched"
    assert set(after) - set(before) <= {"checkpoint.h5", ".lock"}  # the killed run's checkpoint and stale lock


def test_resume_of_a_run_stopped_before_its_first_checkpoint_starts_over(tmp_path):
    from dempore_warp.config import load_config
    from dempore_warp.driver import run_case

    sets = [s for s in RUN if not s.startswith("capillary.samples")] + [
        "capillary.duration=1",
        "capillary.samples=4",
        "capillary.map_times=[1]",
        f"output.dir={tmp_path}",
    ]

    def stop(msg, *a, **k):
        if str(msg).startswith("== sorptivity stage"):
            raise KeyboardInterrupt

    cut = run_case(load_config(CAPILLARY, sets), log=stop)
    assert cut["status"] == "interrupted" and "running the capillary test" in cut["stop_reason"]
    assert summary(tmp_path)["status"] == "interrupted" and not (tmp_path / "checkpoint.h5").exists()
    lines = []
    done = run_case(load_config(CAPILLARY, sets), log=lambda *a, **k: lines.append(str(a[0])), resume=True)
    assert done["status"] == "completed" and done["sorptivity_mm_per_sqrt_min"] > 0
    assert any("stopped before its first checkpoint" in s for s in lines)
    fresh = run_case(load_config(CAPILLARY, sets[:-1] + [f"output.dir={tmp_path / 'fresh'}"]), log=lambda *a, **k: None)
    assert done["absorbed_final_mm"] == fresh["absorbed_final_mm"] and done["steps"] == fresh["steps"]


def test_interrupt_while_drawing_the_figures_publishes_the_set_as_interrupted(tmp_path, monkeypatch):
    from dempore_warp import plots
    from dempore_warp.cli import main

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "plot_stress_strain", interrupted)
    sets = [
        "specimen.width=0.004",
        "specimen.height=0.004",
        "specimen.n_spheres=64",
        "uniaxial.strain_rate=2.0",
        "output.vtk=false",
    ]
    args = ["run", str(ROOT / "configs" / "uniaxial_mortar.yaml"), "--quiet", "--out", str(tmp_path)]
    assert main(args + sum((["--set", s] for s in sets), [])) == 130
    s = summary(tmp_path)
    assert s["status"] == "interrupted" and "figures" in s["stop_reason"] and s["peak_stress_Pa"] > 0
    assert (tmp_path / ".files").read_text().split() == ["results.h5", "specimen.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".files", "results.h5", "specimen.png", "summary.json"]


def test_interrupted_sweep_writes_its_files_and_exits_130(tmp_path, monkeypatch):
    from dempore_warp.cli import main
    from dempore_warp.dem import step

    calls = {"n": 0}
    original = step.DemRunner.advance

    def advance(self, n_chunks=1):
        calls["n"] += 1
        if calls["n"] > 20:
            raise KeyboardInterrupt
        return original(self, n_chunks)

    monkeypatch.setattr(step.DemRunner, "advance", advance)
    sets = ["specimen.width=0.004", "specimen.height=0.004", "specimen.n_spheres=64", "uniaxial.strain_rate=2.0"]
    args = [
        "sweep",
        str(ROOT / "configs" / "uniaxial_mortar.yaml"),
        "--seeds",
        "1-2",
        "--quiet",
        "--out",
        str(tmp_path),
    ]
    assert main(args + sum((["--set", s] for s in sets), [])) == 130
    result = json.loads((tmp_path / "sweep.json").read_text())
    assert result["status"] == "interrupted" and len(result["runs"]) == 2
    assert (tmp_path / "sweep.csv").exists() and not (tmp_path / ".lock").exists()


def test_sigterm_to_a_suite_stops_its_workers_and_starts_no_queued_case(tmp_path):
    """SIGTERM to the parent of a `--jobs 2` suite alone (as `kill PID` sends it): the cases in
    the workers stop as interrupted, the cases still queued never start, no worker outlives the
    parent, and the exit code is 130."""
    import time

    cases = [("uniaxial_mortar", "a"), ("uniaxial_aggregate", "b"), ("uniaxial_itz", "c"), ("uniaxial_mortar", "d")]
    suite = tmp_path / "suite.yaml"
    suite.write_text(
        "suite: sig\ncases:\n"
        + "".join(
            f"  - config: {ROOT / 'configs' / c}.yaml\n    set: {{name: {n}, output.figures: false}}\n"
            for c, n in cases
        )
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dempore_warp", "run", str(suite), "--jobs", "2", "--out", str(tmp_path / "out")],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    started = set()
    for line in proc.stdout:
        if line.rstrip().endswith(": started"):
            started.add(line.split(":")[0])
        if len(started) == 2 and " step " in line:  # both workers are stepping their first cases
            break
    workers = [
        int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    ]
    assert workers, "the suite runs its cases in worker processes"
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert time.perf_counter() - t0 < 60, "the workers stopped their cases instead of finishing them"
    for name in ("c", "d"):  # queued behind the two running cases
        assert not (tmp_path / "out" / name / "summary.json").exists(), f"case {name} started after the interrupt"
    for name in ("a", "b"):
        assert json.loads((tmp_path / "out" / name / "summary.json").read_text())["status"] == "interrupted"
    time.sleep(1.0)
    alive = [
        p
        for p in workers
        if Path(f"/proc/{p}").exists() and "zombie" not in Path(f"/proc/{p}/status").read_text().lower()
    ]
    assert not alive, f"worker processes outlived the suite: {alive}"
