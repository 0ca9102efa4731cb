"""Bad input through the command line, as a careless user gives it: every case stops with exit
code 2 (bad config, argument or output path) or 1 (the run cannot go on), a message naming the
key or file, no traceback, and no output file that existed before is changed."""

import hashlib
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIAXIAL = str(ROOT / "configs" / "uniaxial_mortar.yaml")
CAPILLARY = str(ROOT / "configs" / "capillary_mortar.yaml")
SMALL = [
    "specimen.width=0.004",
    "specimen.height=0.004",
    "specimen.n_spheres=64",
    "uniaxial.strain_rate=2.0",
    "output.figures=false",
    "output.vtk=false",
]


def cli(*args, sets=(), cwd=None, timeout=120):
    """(exit code, stdout, stderr) of ``python -m dempore_warp ARGS --set S...`` in a subprocess."""
    cmd = [sys.executable, "-m", "dempore_warp", *map(str, args)]
    for s in sets:
        cmd += ["--set", s]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run(cmd, cwd=cwd or ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def snapshot(folder):
    """{relative path: sha256} of every file below ``folder``."""
    folder = Path(folder)
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture()
def files(tmp_path):
    """Bad config files, an old run folder (a complete set of files) and a plain file."""
    (tmp_path / "syntax.yaml").write_text("name: x\ntest: uniaxial\nspecimen: {n_spheres: 64\n")
    (tmp_path / "suite.yaml").write_text("suite: s\ncases: [\n")
    (tmp_path / "latin1.yaml").write_bytes(b"name: x\n# caf\xe9\ntest: uniaxial\n")
    (tmp_path / "empty.yaml").write_text("# nothing but a comment\n")
    (tmp_path / "dup.yaml").write_text("name: x\ntest: uniaxial\ntest: capillary\n")
    (tmp_path / "folder.yaml").mkdir()
    old = tmp_path / "old_run"
    old.mkdir()
    (old / "summary.json").write_text('{"status": "completed"}\n')
    (old / "results.h5").write_bytes(b"previous results")
    (tmp_path / "afile").write_text("not a folder\n")
    (tmp_path / "packing.csv").write_text("x,y,r,phase,clump\n")
    return tmp_path


CASES = [  # (id, arguments ({t}: the fixture's folder), --set values, exit code, words of the message)
    ("yaml syntax", ["run", "{t}/syntax.yaml"], [], 2, ["syntax.yaml", "invalid YAML at line 4"]),
    ("yaml syntax, suite check", ["run", "{t}/suite.yaml"], [], 2, ["suite.yaml", "invalid YAML"]),
    ("yaml syntax, sweep", ["sweep", "{t}/syntax.yaml", "--seeds", "1"], [], 2, ["syntax.yaml", "invalid YAML"]),
    (
        "yaml syntax, calibrate",
        ["calibrate", "{t}/syntax.yaml", "--target", "permeability=1e-16"],
        [],
        2,
        ["syntax.yaml", "invalid YAML"],
    ),
    ("not UTF-8", ["run", "{t}/latin1.yaml"], [], 2, ["latin1.yaml", "not UTF-8", "line 2"]),
    ("a folder as config", ["run", "{t}/folder.yaml"], [], 2, ["folder.yaml", "is a folder"]),
    ("empty config", ["run", "{t}/empty.yaml", "--out", "{t}/old_run"], [], 2, ["empty.yaml", "is empty"]),
    (
        "duplicate key",
        ["run", "{t}/dup.yaml", "--out", "{t}/old_run"],
        [],
        2,
        ["dup.yaml", "'test' is given twice", "lines 2 and 3"],
    ),
    ("--jobs 0", ["run", UNIAXIAL, "--jobs", "0"], [], 2, ["--jobs", "0"]),
    (
        "n_spheres 4",
        ["run", UNIAXIAL, "--out", "{t}/old_run"],
        SMALL + ["specimen.n_spheres=4"],
        2,
        ["specimen.n_spheres", "specimen.porosity"],
    ),
    (
        "porosity 1e-6",
        ["run", UNIAXIAL, "--out", "{t}/old_run"],
        SMALL + ["specimen.porosity=1e-6"],
        2,
        ["specimen.porosity", "1e-06"],
    ),
    ("dem.dt 1e-15", ["run", UNIAXIAL, "--out", "{t}/old_run"], SMALL + ["dem.dt=1e-15"], 2, ["dem.dt"]),
    ("--out is a file", ["run", UNIAXIAL, "--out", "{t}/afile"], SMALL, 2, ["afile", "is a file, not a folder"]),
    ("--out below a file", ["run", UNIAXIAL, "--out", "{t}/afile/run"], SMALL, 2, ["afile", "is a file"]),
    ("specimen --out a folder", ["specimen", UNIAXIAL, "--out", "{t}/old_run"], SMALL, 2, ["old_run", "is a folder"]),
    (
        "specimen --out without its folder",
        ["specimen", UNIAXIAL, "--out", "{t}/nowhere/p.csv"],
        SMALL,
        2,
        ["nowhere", "does not exist"],
    ),
    ("specimen --out exists", ["specimen", UNIAXIAL, "--out", "{t}/packing.csv"], SMALL, 2, ["packing.csv", "--force"]),
    ("network --out a folder", ["network", UNIAXIAL, "--out", "{t}/old_run"], SMALL, 2, ["old_run", "is a folder"]),
    ("sweep --out a file", ["sweep", UNIAXIAL, "--seeds", "1", "--out", "{t}/afile"], SMALL, 2, ["afile", "is a file"]),
    (
        "calibrate --out a folder",
        ["calibrate", UNIAXIAL, "--target", "peak_stress=5e7", "--out", "{t}/old_run"],
        SMALL,
        2,
        ["old_run", "is a folder"],
    ),
]


@pytest.mark.parametrize("args, sets, code, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_stops_with_a_message(files, args, sets, code, words):
    before = snapshot(files)
    rc, _, err = cli(*[a.format(t=files) for a in args], sets=sets)
    assert rc == code, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert snapshot(files) == before, "no file that existed before is changed, none added"
    assert not (files / "nowhere").exists()


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder_is_refused_before_any_work(files):
    ro = files / "old_run"
    ro.chmod(0o555)
    try:
        rc, _, err = cli("run", UNIAXIAL, "--out", ro, sets=SMALL)
    finally:
        ro.chmod(0o755)
    assert rc == 2 and "cannot write into it" in err and "Traceback" not in err


def test_a_second_live_run_on_one_folder_is_refused(files):
    """A live holder of the folder's lock: refused with its pid (exit 1), the folder unchanged."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from dempore_warp.output import RunLock; "
            "RunLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(60)",
            str(files / "old_run"),
        ],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        before = snapshot(files / "old_run")
        rc, _, err = cli("run", UNIAXIAL, "--out", files / "old_run", sets=SMALL)
        assert rc == 1 and f"process {holder.pid} is running into it" in err and "Traceback" not in err
        assert snapshot(files / "old_run") == before
    finally:
        holder.kill()
        holder.wait()


def test_stale_lock_is_taken_over_and_files_follow_the_umask(files):
    """A lock file left by a killed run (its pid no longer runs) does not block the next run; the
    run's files replace the old set together, with the umask's modes, and no temporary is left."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = files / "old_run"
    (folder / ".lock").write_text(f"{dead.pid}\n")
    (folder / ".results.h5.999999.0000.tmp").write_bytes(b"left by a killed writer")
    (folder / ".staging").mkdir()
    (folder / ".staging" / "results.h5").write_bytes(b"half a run")
    old_mask = os.umask(0o027)
    try:
        rc, _, err = cli("run", UNIAXIAL, "--out", folder, "--quiet", sets=SMALL)
    finally:
        os.umask(old_mask)
    assert rc == 0, err
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "completed" and (folder / ".files").read_text() == "results.h5\n"
    assert sorted(p.name for p in folder.iterdir()) == [".files", "results.h5", "summary.json"]
    for name in ("results.h5", "summary.json"):
        assert (folder / name).stat().st_mode & 0o777 == 0o640


def test_crafted_or_damaged_checkpoint_is_refused(files):
    """--resume never loads a pickle: a crafted file gives a message and runs nothing; a
    truncated checkpoint is named as damaged."""
    folder = files / "cap"
    folder.mkdir()
    marker = files / "pwned"

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    (folder / "checkpoint.h5").write_bytes(pickle.dumps(Exploit()))
    tiny = [
        "specimen.n_spheres=80",
        "specimen.width=4e-3",
        "specimen.height=4e-3",
        "output.vtk=false",
        "output.figures=false",
    ]
    rc, _, err = cli("run", CAPILLARY, "--out", folder, "--resume", "--quiet", sets=tiny)
    assert rc == 1 and "checkpoint.h5" in err and "without --resume" in err and "Traceback" not in err
    assert not marker.exists()
    from dempore_warp.checkpoint import write_state

    write_state(folder / "checkpoint.h5", {"config": "x", "k": 3, "curve": {"t": [0.0, 1.0]}})
    data = (folder / "checkpoint.h5").read_bytes()
    (folder / "checkpoint.h5").write_bytes(data[: len(data) // 2])
    rc, _, err = cli("run", CAPILLARY, "--out", folder, "--resume", "--quiet", sets=tiny)
    assert rc == 1 and "damaged" in err and "Traceback" not in err
