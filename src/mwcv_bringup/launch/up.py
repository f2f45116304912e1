"""``mwcv up``: run a graph in a new run folder, then write the summary and the plot.

The run folder (``runs/<time>_<graph>/``) gets: ``bag/`` (rosbag2, MCAP), ``logs/<node>.log``,
``params/<node>.yaml`` (the overrides each node was started with), ``plot.png``,
``summary.txt`` and ``run.json`` (exit codes, stop reason).

``--hosts two_hosts`` runs the graph split over two network namespaces joined by a veth (DDS over
UDP; :mod:`mwcv_bringup.launch.placement`, docs/two_hosts.md); needs root.

``--foxglove [--foxglove-port 8765]`` adds the ``foxglove`` bridge node (live view in Foxglove,
:mod:`mwcv_bringup.nodes.foxglove_node`) and prints its URL once it listens.

``--faults FILE.yaml`` injects faults (:mod:`mwcv_bringup.faults.plan`; examples in
``config/faults/``): the file is checked before any node starts and copied to ``faults.yaml``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from mwcv_msgs_py.cli_util import fail

from mwcv_bringup.graph import GraphError, NodeSpec, load_graph
from mwcv_bringup.launch.hang import arm_exit_dump  # at import: its atexit cleanup runs last
from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id


def apply_override(graph, item: str) -> None:
    """``NODE.PARAM=VALUE`` (VALUE parsed as YAML) into that node's parameters."""
    import yaml
    key, sep, value = item.partition("=")
    node, dot, param = key.strip().partition(".")
    if not sep or not dot or not node or not param:
        raise GraphError("expected NODE.PARAM=VALUE")
    try:
        spec = graph.node(node)
    except KeyError:
        raise GraphError(f"no node '{node}' in graph '{graph.name}' "
                         f"(nodes: {', '.join(n.name for n in graph.nodes)})") from None
    try:
        v = yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise GraphError(f"value is not YAML: {exc}") from None
    # ROS parameters are typed: 1 for a double parameter would make the node refuse to start
    import importlib
    from mwcv_bringup.registry import NODES
    table = {q.name: q for q in getattr(importlib.import_module(NODES[spec.node].split(":")[0]), "PARAMS", [])}
    if table and param not in table:
        raise GraphError(f"node '{node}' ({spec.node}) has no parameter '{param}'")
    default = table[param].default if param in table else spec.parameters.get(param)
    if isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    elif isinstance(default, list) and default and isinstance(default[0], float) and isinstance(v, list):
        v = [float(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in v]
    spec.parameters[param] = v


def up(ns: argparse.Namespace) -> int:
    try:
        graph = load_graph(ns.config)
    except GraphError as exc:
        return fail(exc)
    if ns.duration is not None:
        graph.duration_s = ns.duration
    if ns.rate is not None:
        if ns.rate <= 0:
            return fail("--rate must be > 0")
        for n in graph.nodes:
            if n.clock_source:
                n.parameters["realtime_factor"] = float(ns.rate)
    for item in getattr(ns, "set", None) or []:
        try:
            apply_override(graph, item)
        except (GraphError, KeyError) as exc:
            return fail(f"--set {item}: {exc}")
    kills = []
    if getattr(ns, "faults", None):
        from mwcv_bringup.faults.plan import FaultError, apply_to_graph, load as load_faults
        try:
            plan = load_faults(ns.faults, [n.name for n in graph.nodes])
            kills = apply_to_graph(graph, plan)
        except FaultError as exc:
            return fail(exc)
    run_dir = Path(ns.run_dir) if ns.run_dir else Path(ns.runs_dir) / f"{time.strftime('%Y%m%d-%H%M%S')}_{graph.name}"
    if run_dir.exists() and any(run_dir.iterdir()):
        return fail(f"run folder {run_dir} exists and is not empty")
    bag_dir = run_dir / "bag"
    if graph.record and not ns.no_record:
        graph.nodes.append(NodeSpec(name="recorder", node="recorder", required=True,
                                    parameters={"topics": list(graph.record), "output": str(bag_dir.resolve())}))
    if getattr(ns, "foxglove", False):
        from mwcv_bringup.nodes.foxglove_core import bridge_node
        graph.nodes.append(bridge_node(ns.foxglove_port, port_file=run_dir.resolve() / "foxglove.port"))
    if ns.domain is not None:
        domain = ns.domain
    elif ns.isolated:
        domain = pick_domain_id()
    else:
        domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)

    if getattr(ns, "hosts", None):
        graph.hosts = str(Path(ns.hosts).resolve()) if Path(ns.hosts).is_file() else ns.hosts
    from mwcv_bringup.launch.layout import HostsError
    try:
        orch = Orchestrator(graph, run_dir, domain, echo=not ns.quiet)
    except HostsError as exc:
        return fail(exc)
    if getattr(ns, "faults", None):
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "faults.yaml").write_text(Path(plan.source).read_text())
        orch.kill_schedule = list(kills)
        orch.say(f"faults from {plan.source}: {plan.summary()}")
    prev = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum, _frame):
        orch.say(f"{signal.Signals(signum).name} received: shutting down")
        orch.request_stop(f"{signal.Signals(signum).name} from the user")

    for s in prev:
        signal.signal(s, on_signal)
    code = 0
    try:
        try:
            orch.start()
            if "foxglove" in orch.procs:
                from mwcv_bringup.nodes.foxglove_core import announce
                announce(orch)
            reason = orch.wait()
        except (TimeoutError, RuntimeError) as exc:
            reason = str(exc)
            code = 1
        orch.say(f"stopping: {reason}")
    finally:
        exits = orch.shutdown()
        for s, h in prev.items():
            signal.signal(s, h)
    if orch.failed:
        code = 1
    info = {"graph": graph.name, "source": str(graph.source), "domain_id": domain, "stop_reason": orch.stop_reason,
            "failed": orch.failed, "exit_codes": exits,
            "respawns": {n: max(0, p.starts - 1) for n, p in orch.procs.items()}}
    (run_dir / "run.json").write_text(json.dumps(info, indent=2))
    bad = {n: c for n, c in exits.items() if c and c[-1] not in (0, -2, 130)}
    if bad:
        orch.say(f"nodes that did not exit cleanly: {bad}")
    if bag_dir.exists():
        from mwcv_msgs_py.bag import BagError, recover_bag, unfinished_files
        from mwcv_bringup.launch.report import write_report
        if unfinished_files(bag_dir) or not (bag_dir / "metadata.yaml").exists():
            # the recorder died (SIGKILL, OOM): keep every chunk it wrote, as `mwcv bag recover` does
            try:
                rep = recover_bag(bag_dir)
                orch.say(f"the recorder did not finalise the bag: recovered {rep['message_count']} messages "
                         f"(`mwcv bag recover`)")
            except BagError as exc:
                orch.say(f"the recorder did not finalise the bag and it could not be recovered: {exc}")
        try:
            text = write_report(bag_dir, run_dir, graph, info)
            print(text, flush=True)
        except Exception as exc:  # the run itself is done; a report failure must not hide it
            print(f"error: could not write the report: {exc}", file=sys.stderr)
            code = code or 1
    orch.say(f"run folder: {run_dir}")
    arm_exit_dump(run_dir / "logs" / "exit_stacks.txt")  # a hang at exit leaves its stacks here
    return code
