"""Command line: ``python -m dempore_warp run|specimen|network|calibrate|sweep CONFIG [--set key=value ...]``;
``python -m dempore_warp config`` lists every config key. It calls the Python API (``dempore_warp.api``)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

import yaml

from . import __version__, api
from .api import describe_config
from .calibrate import calibrate
from .cluster import Executor, check_scheduler
from .config import ConfigError
from .output import OutputError, check_file_out
from .progress import terminate as _terminate
from .specimen import fingerprint, save_csv
from .suite import _run_job, is_suite, run_suite
from .sweep import parse_param, parse_seeds, sweep


SCHEDULER_HELP = (
    "run the tasks on Dask: 'local' (a LocalCluster of --jobs workers, default the CPU count) or "
    "a scheduler's address tcp://host:8786 (docs/cluster.md); overrides the config's scheduler key"
)


def _parser():
    p = argparse.ArgumentParser(
        prog="python -m dempore_warp",
        description=__doc__,
        epilog="exit codes: 0 done, 1 the run failed, 2 bad config, argument or output path, "
        "130 interrupted by SIGINT or SIGTERM (what was computed is written, status "
        '"interrupted"; capillary runs continue with --resume). docs/robustness.md',
    )
    p.add_argument("--version", action="version", version=f"dempore_warp {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    k = sub.add_parser("config", help="list every config key with its type, default, unit and doc")
    k.add_argument("prefix", nargs="?", default="", help="only the keys starting with this, e.g. network")
    k.add_argument(
        "--format",
        choices=("text", "yaml", "markdown"),
        default="text",
        help="text (a table), yaml (a full config of the defaults, each key's doc as a comment) or markdown",
    )
    for name, helptext in (
        ("run", "run the case of a config"),
        ("specimen", "write the packing of a config as CSV"),
        ("network", "export the pore network of a config (OpenPNM naming, .npz)"),
    ):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("config", help="YAML config file (configs/<case>.yaml)")
        s.add_argument(
            "--set",
            dest="overrides",
            action="append",
            default=[],
            metavar="KEY.PATH=VALUE",
            help="override a config value, e.g. --set device=cuda:0 --set specimen.seed=7",
        )
        s.add_argument("--out", default=None, help="output folder (run), CSV file (specimen) or .npz (network)")
        s.add_argument("--quiet", action="store_true", help="no progress lines")
        if name == "specimen":
            s.add_argument("--force", action="store_true", help="overwrite an existing --out file")
            s.add_argument(
                "--image",
                default=None,
                metavar="FILE",
                help="also write a raster of the specimen (.npy bool array, True = void, as PoreSpy "
                "takes it; or .png / .tif)",
            )
            s.add_argument("--pixels", type=int, default=500, help="image pixels along the width (default 500)")
        if name == "run":
            s.add_argument(
                "--resume", action="store_true", help="continue from the run folder's checkpoint.h5 (capillary runs)"
            )
            s.add_argument(
                "--jobs",
                type=_positive_int,
                default=1,
                metavar="N",
                help="suites: run the cases in N worker processes (default 1)",
            )
            s.add_argument("--scheduler", default=None, metavar="ADDRESS", help=SCHEDULER_HELP)
    c = sub.add_parser("calibrate", help="find the value of a config key that hits a target (bracketing root finder)")
    c.add_argument("config", help="YAML config file")
    c.add_argument("--target", required=True, help="permeability=VALUE (m^2) or sorptivity=VALUE (mm/min^0.5)")
    c.add_argument("--param", default="network.ch", help="the config key to calibrate (default network.ch)")
    c.add_argument("--bracket", default=None, metavar="LO,HI", help="search interval of the parameter")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    c.add_argument("--out", default=None, help="calibrated YAML (default CONFIG.calibrated.yaml next to CONFIG)")
    c.add_argument(
        "--seeds", default=None, help="peak_stress, permeability: seeds whose mean is calibrated, e.g. 1-16 (batched)"
    )
    c.add_argument(
        "--batch",
        type=int,
        default=None,
        help="with --seeds: specimens per batched model (default all, or an equal share a worker)",
    )
    c.add_argument(
        "--jobs", type=_positive_int, default=1, metavar="N", help="run the trials in N local processes (default 1)"
    )
    c.add_argument("--scheduler", default=None, metavar="ADDRESS", help=SCHEDULER_HELP)
    c.add_argument("--quiet", action="store_true", help="no progress lines")
    w = sub.add_parser(
        "sweep",
        help="a test over seeds (and the values of a config key): the uniaxial and "
        "permeability tests as batched models",
    )
    w.add_argument("config", help="YAML config file of a case (uniaxial and permeability: batched models)")
    w.add_argument("--seeds", default="1-8", help="seeds, e.g. 1-64 or 1,5,9 (default 1-8)")
    w.add_argument(
        "--param",
        default=None,
        metavar="KEY=V1,V2",
        help="values of a config key, e.g. dem.tensile_strength=20e6,28e6 or specimen.porosity=0.05,0.1",
    )
    w.add_argument(
        "--batch",
        type=int,
        default=None,
        help="specimens per batched model (default all, or an equal share a worker with --jobs or "
        "--scheduler); it decides the numbers, where the batches run does not",
    )
    w.add_argument(
        "--jobs", type=_positive_int, default=1, metavar="N", help="run the tasks in N local processes (default 1)"
    )
    w.add_argument("--scheduler", default=None, metavar="ADDRESS", help=SCHEDULER_HELP)
    w.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    w.add_argument("--out", default=None, help="output folder (default runs/<name>_sweep)")
    w.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _positive_int(text):
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {n}")
    return n


def main(argv=None):
    """Exit codes: 0 done, 1 the run failed, 2 bad input (config, arguments or output path),
    130 interrupted (SIGINT or SIGTERM; what was computed is written, status "interrupted")."""
    args = _parser().parse_args(argv)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _dispatch(args):
    if getattr(args, "scheduler", None):
        try:
            check_scheduler(args.scheduler)
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if args.command == "config":
        try:
            return _config_keys(args)
        except BrokenPipeError:  # e.g. piped into head
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
    if args.command == "calibrate":
        return _calibrate(args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "run":

        def suite_or_none():
            return is_suite(args.config) if Path(args.config).exists() else False

        code, suite = _guarded(args, suite_or_none)
        if code:
            return code
        if suite:
            return _guarded(
                args,
                lambda: run_suite(
                    args.config,
                    args.overrides,
                    out=args.out,
                    log=_logger(args),
                    jobs=args.jobs,
                    quiet=args.quiet,
                    scheduler=args.scheduler,
                ),
            )[0]

    code, cfg = _guarded(args, lambda: api.load_config(args.config, args.overrides))
    if code:
        return code
    log = _logger(args)

    def work():
        if args.command in ("specimen", "network"):  # checked before the slow imports and any work
            default = f"{cfg.name}_specimen.csv" if args.command == "specimen" else f"{cfg.name}_network.npz"
            out = check_file_out(args.out or default, "--out", force=getattr(args, "force", True))

        if args.command == "specimen":
            if args.image and Path(args.image).suffix.lower() not in (".npy", ".png", ".tif", ".tiff"):
                raise ConfigError(f"--image {args.image}: the file name must end in .npy, .png or .tif")
            if args.image and args.pixels < 2:
                raise ConfigError(f"--pixels {args.pixels}: need at least 2")
            packing = api.specimen(cfg)
            save_csv(packing, out)
            log(
                f"wrote {out} ({packing.n} spheres, phases {sorted(set(packing.phase.tolist()))}, "
                f"fingerprint {fingerprint(packing)})"
            )
            if args.image:
                im = api.specimen_image(packing, pixels=args.pixels)
                api.save_image(im, args.image)
                log(
                    f"wrote {args.image}: {im.shape[1]} x {im.shape[0]} pixels of {packing.width / im.shape[1]:.3g} m, "
                    f"void (True / white) fraction {im.mean():.4f}"
                )
            return 0
        if args.command == "network":
            api.export_network(cfg, out, log=log, quiet=args.quiet)
            return 0
        scheduler = args.scheduler or cfg.scheduler
        if scheduler and not args.resume:  # the case as one task of the Dask cluster
            if args.out:
                cfg.output.dir = args.out
            cfg.output.dir = str(cfg.run_dir().resolve())
            with Executor(scheduler, log=log) as ex:
                log(f"{cfg.name}: one task in {ex.describe()} -> {cfg.output.dir}")
                summary = ex.map(_run_job, [(cfg, cfg.name, args.quiet, None)], [cfg.name])[0]
            return 130 if summary.get("status") == "interrupted" else 0
        res = api.run(cfg, out=args.out, log=log, quiet=args.quiet, resume=args.resume)
        return 130 if res.summary.get("status") == "interrupted" else 0

    code, result = _guarded(args, work)
    return code or result


def _logger(args):
    return (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, flush=True))


def _config_keys(args):
    """Print the schema's keys (``config`` command)."""
    rows = [r for r in describe_config() if r["key"].startswith(args.prefix)]
    if not rows:
        print(f"error: no config key starts with {args.prefix!r}", file=sys.stderr)
        return 2
    if args.format == "yaml":
        section = []  # the open (nested) sections
        for r in rows:
            head, _, name = r["key"].rpartition(".")
            parts = head.split(".") if head else []
            same = 0
            while same < min(len(parts), len(section)) and parts[same] == section[same]:
                same += 1
            for depth in range(same, len(parts)):  # open the sections this key needs
                print(f"{'  ' * depth}{parts[depth]}:")
            section = parts
            pad = "  " * len(parts)
            unit = f" [{r['unit']}]" if r["unit"] else ""
            value = yaml.safe_dump(r["default"], default_flow_style=True).strip().removesuffix("...").strip()
            print(f"{pad}{name}: {value}    # {r['doc']}{unit}; {r['allowed']}")
        return 0
    if args.format == "markdown":
        print("| key | type | default | unit | description (allowed) |")
        print("|---|---|---|---|---|")
        for r in rows:
            doc = f"{r['doc']} ({r['allowed']})".replace("|", "\\|")
            print(f"| `{r['key']}` | {r['type']} | `{r['default']!r}` | {r['unit']} | {doc} |")
        return 0
    width = max(len(r["key"]) for r in rows)
    for r in rows:
        unit = f" [{r['unit']}]" if r["unit"] else ""
        print(f"{r['key']:<{width}}  {r['type']:<13} default {r['default']!r}{unit}")
        print(f"{'':<{width}}  {r['doc']}; allowed: {r['allowed']}")
    print(f"{len(rows)} keys; every quantity in SI units")
    return 0


def _guarded(args, work):
    """(exit code, ``work()``): a bad config or output path exits 2, a failed run 1, each with
    its message on stderr (no traceback)."""
    try:
        return 0, work()
    except OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2, None
    except ConfigError as e:
        where = "" if str(args.config) in str(e) else f"{args.config}: "
        print(f"error: {where}{e}", file=sys.stderr)
        return 2, None
    except (ValueError, RuntimeError, FloatingPointError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1, None


def _calibrate(args):
    def work():
        bracket = None
        if args.bracket:
            try:
                bracket = tuple(float(v) for v in args.bracket.split(","))
            except ValueError:
                raise ConfigError(f"--bracket {args.bracket!r}: expected LO,HI") from None
            if len(bracket) != 2:
                raise ConfigError(f"--bracket {args.bracket!r}: expected LO,HI")
        seeds = parse_seeds(args.seeds) if args.seeds else None
        calibrate(
            args.config,
            args.target,
            args.param,
            bracket,
            args.overrides,
            args.out,
            log=_logger(args),
            seeds=seeds,
            batch=args.batch,
            scheduler=args.scheduler,
            jobs=args.jobs,
        )

    return _guarded(args, work)[0]


def _sweep(args):
    def work():
        param = parse_param(args.param) if args.param else None
        sweep(
            args.config,
            parse_seeds(args.seeds),
            param,
            args.overrides,
            args.out,
            args.batch,
            log=_logger(args),
            scheduler=args.scheduler,
            jobs=args.jobs,
        )

    return _guarded(args, work)[0]


if __name__ == "__main__":
    sys.exit(main())
