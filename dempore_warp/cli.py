"""Command line: ``python -m dempore_warp run|specimen CONFIG [--set key=value ...] [--out DIR]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .config import ConfigError, load_config


def _parser():
    p = argparse.ArgumentParser(prog="python -m dempore_warp", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    for name, helptext in (("run", "run the case of a config"), ("specimen", "write the packing of a config as CSV"),
                           ("network", "export the pore network of a config (OpenPNM naming, .npz)")):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("config", help="YAML config file (configs/<case>.yaml)")
        s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                       help="override a config value, e.g. --set device=cuda:0 --set specimen.seed=7")
        s.add_argument("--out", default=None, help="output folder (run), CSV file (specimen) or .npz (network)")
        s.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv=None):
    args = _parser().parse_args(argv)
    try:
        cfg = load_config(args.config, args.overrides)
    except ConfigError as e:
        print(f"error: {args.config}: {e}", file=sys.stderr)
        return 2
    log = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, flush=True))
    from .specimen import save_csv
    from .driver import export_network, make_packing, run_case

    try:
        if args.command == "specimen":
            packing = make_packing(cfg.specimen)
            out = Path(args.out or f"{cfg.name}_specimen.csv")
            save_csv(packing, out)
            log(f"wrote {out} ({packing.n} spheres, phases {sorted(set(packing.phase.tolist()))})")
            return 0
        if args.command == "network":
            export_network(cfg, args.out or f"{cfg.name}_network.npz", log=log)
            return 0
        if args.out:
            cfg.output.dir = args.out
        summary = run_case(cfg, log=log)
        return 0 if summary.get("status", "completed") == "completed" else 130
    except (ValueError, RuntimeError, FloatingPointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
