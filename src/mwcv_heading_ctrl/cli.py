"""``mwcv`` verbs of the heading-control package: ctrl-eval, ctrl-stability, ctrl-report."""
from __future__ import annotations

import argparse


def _eval(ns: argparse.Namespace) -> int:
    from .eval import ctrl_eval
    return ctrl_eval(ns)


def _stability(ns: argparse.Namespace) -> int:
    from .eval import ctrl_stability
    return ctrl_stability(ns)


def _report(ns: argparse.Namespace) -> int:
    from .eval import ctrl_report
    return ctrl_report(ns)


def register(sub) -> None:
    p = sub.add_parser("ctrl-eval", help="evaluate a heading controller on a scenario (in-process or over DDS)",
                       description="Run heading controller(s) on scenario(s) and print rise/settling time, "
                                   "overshoot, steady-state error, RMS error, disturbance rejection times, "
                                   "control-effort variance and max |u|.")
    p.add_argument("--controller", default="pid",
                   help="pid | fuzzy | hinf_published | hinf_synth | alloc | mpc, a comma list, or all (default: %(default)s)")
    p.add_argument("--scenario", default="step25",
                   help="step25 | sine35 | circle | impulse | noise, a comma list, or all (default: %(default)s)")
    p.add_argument("--limit", default="3.0",
                   help="actuator limit per wheel, 'none' for no limit, or a comma list (default: %(default)s)")
    p.add_argument("--rate", type=float, default=None,
                   help="control rate [Hz] (default: 100, hinf_*: 500; the loop is checked and refused if unstable)")
    p.add_argument("--mode", choices=("inprocess", "dds"), default="inprocess",
                   help="inprocess: the cores alone; dds: plant and controller as processes over DDS")
    p.add_argument("--dds", action="store_true", help="same as --mode dds")
    p.add_argument("--compare", action="store_true",
                   help="run in-process (delay 0 and 1 sample) and over DDS, side by side")
    p.add_argument("--delay-steps", type=int, default=None, help="in-process transport delay [samples] (default 0)")
    p.add_argument("--quantize-heading", type=float, default=0.0, help="heading quantum [deg] (serial link), 0 = off")
    p.add_argument("--quantize-command", type=float, default=0.0, help="command quantum, 0 = off")
    p.add_argument("--realtime-factor", type=float, default=1.0,
                   help="dds: sim seconds per wall second (default 1; faster loses samples on a loaded machine)")
    p.add_argument("--domain", type=int, default=None, help="dds: ROS_DOMAIN_ID (default: a private one)")
    p.add_argument("--run-dir", default=None, help="dds: keep graph, logs and records under this folder")
    p.add_argument("--json", default=None, help="write the results (metrics per run) as JSON")
    p.add_argument("--plot", default=None, help="write a PNG: heading vs reference and max |u| of every run")
    p.add_argument("--verbose", action="store_true", help="dds: echo the nodes' output")
    p.set_defaults(func=_eval)

    p = sub.add_parser("ctrl-stability", help="largest stable sample time of every heading controller")
    p.add_argument("--json", default=None)
    p.set_defaults(func=_stability)

    p = sub.add_parser("ctrl-report", help="regenerate the controller comparison tables and plots (docs)")
    p.add_argument("--out", default="docs", help="folder for controllers_tables.md and img/ (default: %(default)s)")
    p.add_argument("--rate", type=float, default=500.0, help="control rate of the main table [Hz]")
    p.add_argument("--no-dds", action="store_true", help="skip the over-DDS comparison")
    p.add_argument("--run-dir", default=None, help="dds: keep each run's graph, logs and record here")
    p.add_argument("--realtime-factor", type=float, default=1.0, help="dds: sim seconds per wall second")
    p.add_argument("--bound-only", action="store_true",
                   help="only the minimum-time bound section (OCP, every controller's limited step, plot)")
    p.set_defaults(func=_report)
