"""``mwcv`` verbs of the localization package: ``import``, ``fuse``, ``eval-fusion``.

``register(subparsers)`` adds the verbs; each sets ``func(args) -> int`` and imports its
heavy modules only when run.

Examples::

    mwcv import comma --out bags/comma2k19_seg40          # data from ../shared/data
    mwcv import walk --out bags/walk_0827 --data-dir /work/shared/data
    mwcv fuse bags/comma2k19_seg40 --out /tmp/fused --params \\
        src/mwcv_localization/params/comma.yaml --gps-rate 1 --outage 20:10
    mwcv eval-fusion /tmp/fused --reference bags/comma2k19_seg40
"""
from __future__ import annotations

import argparse
import sys


def run_import(which: str, out, data_dir=None, quiet: bool = False):
    """One of the importers (importers.py: walk, comma; importers_rinex.py: walk-raw, built on
    importers.py) into the bag ``out``; the dispatch lives here so that importers.py does not
    import the RINEX importer that imports it (issue 19)."""
    from pathlib import Path

    from .importers import default_data_dir, import_comma, import_walk
    from .importers_rinex import import_walk_raw
    from tqdm import tqdm

    importers = {"walk": import_walk, "walk-raw": import_walk_raw, "comma": import_comma}
    data = Path(data_dir) if data_dir else default_data_dir()
    # drawn on stderr only when it is a terminal (disable=None)
    bar = None if quiet else tqdm(desc=f"import {which}", unit="msg", unit_scale=True, disable=None)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        rep = importers[which](data, Path(out), progress=progress if bar is not None else None)
        if bar is not None:
            progress(bar.total or bar.n, bar.total or bar.n)
    finally:
        if bar is not None:
            bar.close()
    return rep


def _import_cmd(args: argparse.Namespace) -> int:
    try:
        rep = run_import(args.which, args.out, args.data_dir, quiet=args.quiet)
    except (FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"mwcv import {args.which}: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {rep.out}: " + ", ".join(f"{k} {v}" for k, v in rep.counts.items()))
    return 0


def _fuse_cmd(args: argparse.Namespace) -> int:
    from .offline import fuse_cmd

    return fuse_cmd(args)


def _eval_cmd(args: argparse.Namespace) -> int:
    from .evaluate import eval_cmd

    return eval_cmd(args)


def register(subparsers) -> None:
    """Add ``import``, ``fuse`` and ``eval-fusion`` to an argparse subparsers object."""
    p = subparsers.add_parser("import", help="convert a real GNSS/IMU recording into a bag",
                              description="Convert one of the recordings of shared/data into a "
                                          "rosbag2 (MCAP) bag by the interface contract.")
    sub = p.add_subparsers(dest="which", metavar="{walk,walk-raw,comma}", required=True)
    for name, text in (("walk", "rtklibexplorer 134 s walk (u-blox X20 RTK + TDK ICM45686)"),
                       ("walk-raw", "the same walk's raw GPS observations (RINEX) as /gnss/raw, "
                                    "with the IMU and the RTK reference (tightly coupled mode)"),
                       ("comma", "comma2k19 60 s highway segment (u-blox M8 + phone IMU)")):
        q = sub.add_parser(name, help=text, description=text)
        q.add_argument("--out", required=True, help="bag directory to create (must not exist)")
        q.add_argument("--data-dir", default=None,
                       help="folder holding the recordings (default: <repo>/../shared/data, "
                            "else /work/shared/data)")
        q.add_argument("--quiet", action="store_true", help="no progress bar")
        q.set_defaults(func=_import_cmd)

    f = subparsers.add_parser("fuse", help="run the GPS/INS fusion over a bag (offline)",
                              description="Loosely coupled GPS/INS fusion of a bag, "
                                          "deterministic, without DDS.")
    f.add_argument("in_bag", help="input bag (/imu/data, /gps/fix, [/gps/vel], [/compass/heading])")
    f.add_argument("--out", required=True, help="output bag directory to create")
    f.add_argument("--params", action="append", default=None, metavar="YAML",
                   help="ROS parameter file(s) 'fusion: ros__parameters:' applied over the "
                        "defaults, in order (e.g. params/comma.yaml)")
    f.add_argument("--outage", action="append", default=None, metavar="START:LEN",
                   help="drop GNSS fixes/velocities in [START, START+LEN) s from the bag start "
                        "(repeatable)")
    f.add_argument("--gps-rate", type=float, default=None, metavar="HZ",
                   help="decimate GNSS to this rate (e.g. 1 Hz as in the thesis field test)")
    f.add_argument("--mode", choices=("loose", "loose_raw", "tight", "switching"), default=None,
                   help="GNSS coupling (overrides the parameter 'mode'): loose = gps/fix; the "
                        "others read /gnss/raw (thesis ch.6 GPS KF, tightly coupled, switching)")
    f.add_argument("--exclude-sv", default=None, metavar="PRNS[@S]",
                   help="GPS PRNs not used, e.g. '27' or '10,27'; '27@20': from 20 s after the "
                        "first raw epoch (withhold satellites after the initialisation)")
    f.add_argument("--json", action="store_true", help="print the run summary as JSON")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(func=_fuse_cmd)

    e = subparsers.add_parser("eval-fusion", help="score a fused bag against a reference",
                              description="Horizontal/vertical error statistics of a fused bag "
                                          "against /reference/fix or /ground_truth/odom.")
    e.add_argument("fused_bag", help="output bag of 'mwcv fuse'")
    e.add_argument("--reference", required=True, help="bag with /reference/fix or "
                                                      "/ground_truth/odom (e.g. the input bag)")
    e.add_argument("--max-gap", type=float, default=1.0, metavar="S",
                   help="do not interpolate the reference across gaps longer than this [s]")
    e.add_argument("--json", action="store_true", help="print the statistics as JSON")
    e.set_defaults(func=_eval_cmd)


def main(argv=None) -> int:
    """Stand-alone entry for these verbs (the lead's ``mwcv`` collects :func:`register`)."""
    ap = argparse.ArgumentParser(prog="mwcv")
    register(ap.add_subparsers(dest="verb", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
