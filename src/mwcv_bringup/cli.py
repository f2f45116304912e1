"""``mwcv``: the project's command line (what the ``ros2`` CLI would give, plus our tools).

Verbs: ``up`` (start a graph), ``node NAME`` (run one node in this process), ``record``,
``bag info``; the other packages add theirs through ``<pkg>.cli.register(subparsers)``.
Each verb is one function returning an exit code; heavy imports happen inside it.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from mwcv_msgs_py.cli_util import fail

PLUGIN_MODULES = ("mwcv_bringup.launch.replay", "mwcv_bringup.launch.placement", "mwcv_bringup.bench.hosts_latency", "mwcv_heading_ctrl.cli", "mwcv_sim.cli", "mwcv_localization.cli", "mwcv_planner.cli")


def _up(ns: argparse.Namespace) -> int:
    from mwcv_bringup.launch.up import up
    return up(ns)


def _node(ns: argparse.Namespace) -> int:
    return run_node(ns.name, ns.ros_args)


def run_node(name: str, ros_args: list[str]) -> int:
    """``mwcv node NAME ROS_ARGS...``: the registered node's main, in this process."""
    from mwcv_bringup.registry import resolve
    try:
        main = resolve(name)
    except KeyError as exc:
        return fail(exc.args[0])
    return int(main([f"mwcv-{name}", *ros_args]) or 0)


def _record(ns: argparse.Namespace) -> int:
    from mwcv_bringup.nodes.recorder import record_cmd
    return record_cmd(ns)


def _bag_info(ns: argparse.Namespace) -> int:
    import json
    from mwcv_msgs_py.bag import BagError, bag_info
    try:
        info = bag_info(ns.bag)
    except BagError as exc:
        return fail(exc, 1)
    if ns.json:
        print(json.dumps(info, indent=2))
        return 0
    # the fields and their order of `ros2 bag info`
    print(f"Files:             {', '.join(info['files'])}\n"
          f"Bag size:          {_size(info['size_bytes'])}\n"
          f"Storage id:        {info['storage']}\n"
          f"Duration:          {info['duration_s']:.3f} s")
    if info["message_count"]:
        print(f"Start:             {info['start_ns'] * 1e-9:.9f} s\n"
              f"End:               {info['end_ns'] * 1e-9:.9f} s")
    print(f"Messages:          {info['message_count']}")
    print("Topic information:")
    w = max([len(t) for t in info["topics"]] + [5])
    for t, d in info["topics"].items():
        print(f"  {t:<{w}}  {d['type']:<40} {d['count']:>8} msgs  {d['rate_hz']:8.2f} Hz  {d['qos']}")
    if info["custom_data"]:
        print("Custom data:")
        for k, v in info["custom_data"].items():
            print(f"  {k}: {v if len(v) <= 200 else v[:197] + '...'}")
    return 0


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return str(n)


def _bag_recover(ns: argparse.Namespace) -> int:
    from mwcv_msgs_py.bag import BagError, recover_bag
    try:
        rep = recover_bag(ns.bag)
    except BagError as exc:
        return fail(exc, 1)
    if not rep["changed"]:
        print(f"{ns.bag}: already complete ({rep['message_count']} messages), nothing to recover")
        return 0
    for f in rep["files"]:
        why = ""
        if f["stopped_by"]:
            why = (f"; {f['dropped_bytes']} bytes after the last complete chunk dropped ({f['stopped_by']})"
                   if f["dropped_bytes"] else "; the file ended after its last complete chunk (no index: writer died)")
        print(f"{f['path']}: {f['messages']} messages recovered{why}")
    print(f"{ns.bag}: recovered {rep['message_count']} messages on {len(rep['topics'])} topics: "
          + ", ".join(f"{k} {v}" for k, v in rep["topics"].items()))
    return 0


def _bag_filter(ns: argparse.Namespace) -> int:
    from mwcv_msgs_py.bag import BagError, filter_bag
    try:
        n = filter_bag(ns.input, ns.output, topics=ns.topics, start_s=ns.start, end_s=ns.end)
    except (BagError, FileExistsError) as exc:
        return fail(exc, 1)
    print(f"{ns.output}: {n} messages")
    return 0


def _bench(ns: argparse.Namespace) -> int:
    from mwcv_bringup.bench import bench_cmd
    return bench_cmd(ns)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole parser; given the command line ``argv``, the ``record`` verb's options (whose
    module imports rclpy, ~0.3 s) are added only when that verb is asked for (issue 18: a
    `mwcv plan` needs no rclpy)."""
    from mwcv_bringup.nodes.foxglove_core import add_foxglove_args
    ap = argparse.ArgumentParser(prog="mwcv", description="MWCV node graph: run, record, replay, evaluate.")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True

    p = sub.add_parser("up", help="start a node graph against the simulated plant")
    p.add_argument("config", nargs="?", default="mission",
                   help="graph YAML file, or the name of a shipped graph (default: %(default)s)")
    p.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or 0)")
    p.add_argument("--isolated", action="store_true", help="pick a private ROS domain for this run")
    p.add_argument("--duration", type=float, default=None, help="override the graph's duration_s")
    p.add_argument("--rate", type=float, default=None, help="simulation speed: sim seconds per wall second")
    p.add_argument("--runs-dir", default="runs", help="parent folder of the run folder (default: %(default)s)")
    p.add_argument("--run-dir", default=None, help="exact run folder (must not exist)")
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--quiet", action="store_true", help="do not echo node output on the console")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one node parameter of the graph (VALUE in YAML: 1.5, true, [1, 2]); repeatable, "
                        "e.g. --set plant.gnss_pr_correlated_sigma_m=1.5")
    p.add_argument("--hosts", default=None, metavar="LAYOUT",
                   help="run split over network namespaces joined by a veth, DDS over UDP (root only): a hosts "
                        "layout file or a shipped one, e.g. two_hosts (docs/two_hosts.md)")
    p.add_argument("--faults", default=None, metavar="FILE.yaml",
                   help="inject faults (GNSS outages, satellite schedule, IMU spikes/NaN, frozen, dropped or "
                        "delayed topics, node kills at a sim time): a fault file, or the name of one shipped in "
                        "mwcv_bringup/config/faults (checked before any node starts)")
    add_foxglove_args(p)
    p.set_defaults(func=_up)

    p = sub.add_parser("node", help="run one node in this process: mwcv node NAME [--ros-args ...]")
    p.add_argument("name")
    p.add_argument("ros_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=_node)

    p = sub.add_parser("record", help="record topics into a rosbag2 (MCAP) bag until Ctrl-C, like ros2 bag record")
    if not argv or argv[0] == "record":
        from mwcv_bringup.nodes.recorder import register_args
        register_args(p)
    p.set_defaults(func=_record)

    p = sub.add_parser("bag", help="bag tools")
    bsub = p.add_subparsers(dest="bag_verb", metavar="BAG_VERB")
    bsub.required = True
    q = bsub.add_parser("info", help="duration, topics, counts and rates of a bag")
    q.add_argument("bag")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_bag_info)
    q = bsub.add_parser("recover", help="make a bag whose recorder died complete and readable, in place")
    q.add_argument("bag")
    q.set_defaults(func=_bag_recover)
    q = bsub.add_parser("filter", help="copy some topics / a time window of a bag into a new bag")
    q.add_argument("input")
    q.add_argument("output")
    q.add_argument("--topics", nargs="+", default=None, help="keep only these topics (default: all)")
    q.add_argument("--start", type=float, default=0.0, help="seconds from the bag start (default 0)")
    q.add_argument("--end", type=float, default=None, help="seconds from the bag start (default: the end)")
    q.set_defaults(func=_bag_filter)

    p = sub.add_parser("bench", help="run the benchmarks, write a JSON report (make bench)")
    p.add_argument("--out", default="bench/report.json")
    p.add_argument("--only", nargs="*", default=None, help="benchmark name prefixes")
    p.add_argument("--quick", action="store_true", help="short runs (for testing the harness)")
    p.add_argument("--doc", default=None, help="write the headline table between the bench markers of "
                   "this file (make bench: docs/benchmarks.md)")
    p.add_argument("--from-json", nargs="+", default=None, metavar="REPORT",
                   help="run nothing: rebuild the output and --doc's table from a stored report; "
                   "several (runs of parts, e.g. `--only` at quiet moments) are merged into --out, "
                   "a later report's entry replacing an earlier one")
    p.set_defaults(func=_bench)

    for mod in PLUGIN_MODULES:
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name == mod:
                continue
            raise
        m.register(sub)
    # the heading-control verbs run over DDS through the launcher's runner (handed in, so that
    # mwcv_heading_ctrl does not import mwcv_bringup)
    for verb in ("ctrl-eval", "ctrl-report"):
        if verb in sub.choices:
            sub.choices[verb].set_defaults(run_dds=_run_ctrl_dds)
    return ap


def _run_ctrl_dds(*args, **kwargs):
    from mwcv_bringup.bench.ctrl_dds import run_dds
    return run_dds(*args, **kwargs)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["node"], ["record"]):  # a node process: SIGINT/SIGTERM stop it from here on, even mid-import
        # and it ends without the interpreter's finalisation (end_process: a segfault there)
        from mwcv_msgs_py.signals import end_process, stop_flag
        stop_flag()
        from mwcv_msgs_py.signals import install_stack_dump
        install_stack_dump()  # SIGUSR1: its threads' stacks into its log (a readiness timeout asks)
    if argv[:1] == ["node"] and len(argv) > 1 and not argv[1].startswith("-"):
        # Decision (issue 18 aim 4): a node process goes straight to its node. build_parser
        # imports every verb's module (the plugins, the orchestrator, the graph, yaml: 319
        # modules, 0.11-0.12 CPU s measured at load 7-10) that `node` never uses, and every node
        # start of the suite (~157 a run) paid it. What argparse would give: NAME, then the
        # rest verbatim (REMAINDER); `mwcv node`, `mwcv node --help` still go through the parser.
        end_process(run_node(argv[1], argv[2:]))
    ap = build_parser(argv)
    ns = ap.parse_args(argv)
    code = int(ns.func(ns) or 0)
    if argv[:1] == ["record"]:
        end_process(code)  # a node process too (the recorder): mwcv_msgs_py.signals.end_process
    return code


if __name__ == "__main__":
    sys.exit(main())
