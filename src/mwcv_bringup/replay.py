"""``mwcv replay IN_BAG``: play a bag into a live graph with the fusion node, like
``ros2 bag play`` next to ``ros2 run``, and record the outputs.

The graph is: ``player`` + ``fusion`` (unless ``--no-fusion``) + ``recorder`` (with ``--record``).
When the player has played the bag, the run waits ``grace_s`` (the fusion node processes its
queue once its inputs stop) and then shuts down in order. With ``--clock`` the player publishes ``/clock`` from the
bag time and the other nodes run on sim time. ``--foxglove`` adds the Foxglove bridge (live view).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from .graph import Graph, NodeSpec
from .orchestrator import Orchestrator, pick_domain_id

# every topic the fusion node subscribes (a bag plays those it has)
FUSION_INPUTS = ("/imu/data", "/gps/fix", "/gps/vel", "/compass/heading", "/gnss/raw", "/vehicle/speed")
OUTPUT_TOPICS = ["/odometry/filtered", "/gps/filtered", "/localization/status"]


def build_replay_graph(bag: Path, rate: float = 1.0, clock: bool = False, loop: bool = False,
                       start_offset_s: float = 0.0, topics: list[str] | None = None,
                       remap: list[str] | None = None, fusion: bool = True,
                       fusion_params: list[Path] | None = None, record: Path | None = None,
                       record_topics: list[str] | None = None) -> Graph:
    nodes = [NodeSpec(name="player", node="player", required=False, clock_source=clock,
                      parameters={"bag": str(Path(bag).resolve()), "rate": float(rate), "clock": bool(clock),
                                  "loop": bool(loop), "start_offset_s": float(start_offset_s),
                                  "topics": list(topics or [""]), "remap": list(remap or [""]),
                                  "start_delay_s": 0.5,
                                  # the fusion node subscribes late (imports): don't play into the void
                                  "wait_for_subscribers": list(FUSION_INPUTS) if fusion else [""]})]
    if fusion:
        from mwcv_localization.core.params import PARAMS_DIR
        files = [Path(f).resolve() for f in (fusion_params or [])] or [PARAMS_DIR / "fusion.yaml"]
        from mwcv_localization.core.params import load_params
        # The core's latency window is in stamp (bag) time, the arrival jitter it absorbs is in
        # wall time: scale it with the playback rate so a fast replay loses no late message.
        window = load_params(*files).latency_window_s * max(1.0, float(rate))
        nodes.append(NodeSpec(name="fusion", node="fusion", params_files=files, required=True,
                              parameters={"latency_window_s": window}))
    rec = list(record_topics or (OUTPUT_TOPICS if fusion else []))
    if record is not None:
        nodes.append(NodeSpec(name="recorder", node="recorder", required=True,
                              parameters={"topics": rec, "output": str(Path(record).resolve())}))
    return Graph(name="replay", nodes=nodes, use_sim_time=clock, record=rec if record else [])


def run_until_player_done(orch: Orchestrator, grace_s: float = 2.0) -> str:
    """Supervise until the player has exited, then ``grace_s`` more; returns the stop reason."""
    player = orch.procs["player"]
    done_at = None
    while not orch._stop_flag.is_set():
        orch._poll_processes()
        if done_at is None and not player.alive:
            done_at = time.monotonic()
            code = player.exit_codes[-1] if player.exit_codes else None
            if code not in (0, None):
                orch.failed = True
                orch.request_stop(f"player exited with code {code}" + orch._log_tails(["player"]))
                break
        if done_at is not None and time.monotonic() - done_at >= grace_s:
            orch.request_stop("end of the bag")
            break
        time.sleep(0.05)
    return orch.stop_reason or "stopped"


def replay_cmd(ns: argparse.Namespace) -> int:
    from mwcv_msgs_py.bag import BagError, bag_info
    try:
        info = bag_info(ns.bag, verify=False)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if ns.record and Path(ns.record).exists():
        print(f"error: {ns.record} exists; choose a new bag path", file=sys.stderr)
        return 2
    g = build_replay_graph(Path(ns.bag), ns.rate, ns.clock, ns.loop, ns.start_offset, ns.topics, ns.remap,
                           not ns.no_fusion, ns.params, Path(ns.record) if ns.record else None)
    run_dir = Path(ns.run_dir) if ns.run_dir else Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}_replay"
    if getattr(ns, "foxglove", False):
        from .foxglove_core import bridge_node
        g.nodes.append(bridge_node(ns.foxglove_port, port_file=run_dir.resolve() / "foxglove.port"))
    domain = ns.domain if ns.domain is not None else (pick_domain_id() if ns.isolated
                                                       else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    orch = Orchestrator(g, run_dir, domain, echo=not ns.quiet)
    orch.say(f"replaying {ns.bag} ({info['duration_s']:.1f} s, {info['message_count']} messages) at {ns.rate:g}x")

    def on_signal(signum, _frame):
        orch.request_stop(f"{signal.Signals(signum).name} from the user")

    prev = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            orch.start()
            if "foxglove" in orch.procs:
                from .foxglove_core import announce
                announce(orch)
            reason = run_until_player_done(orch)
        except (TimeoutError, RuntimeError) as exc:
            reason = str(exc)
        orch.say(f"stopping: {reason}")
    finally:
        orch.shutdown()
        for s, h in prev.items():
            signal.signal(s, h)
    if ns.record:
        orch.say(f"recorded {ns.record}")
    return 1 if orch.failed else 0


def register(sub) -> None:
    p = sub.add_parser("replay", help="play a bag into the live graph (with the fusion node) and record outputs")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed (default %(default)s)")
    p.add_argument("--clock", action="store_true", help="publish /clock from the bag; nodes use sim time")
    p.add_argument("--loop", action="store_true")
    p.add_argument("--start-offset", type=float, default=0.0, help="skip the first S seconds")
    p.add_argument("--topics", nargs="*", default=None, help="play only these topics")
    p.add_argument("--remap", nargs="*", default=None, help="from:=to topic remaps")
    p.add_argument("--record", default=None, help="record the outputs into this new bag")
    p.add_argument("--params", nargs="*", type=Path, default=None, help="fusion parameter YAML files")
    p.add_argument("--no-fusion", action="store_true", help="play only (no fusion node)")
    p.add_argument("--domain", type=int, default=None)
    p.add_argument("--isolated", action="store_true")
    p.add_argument("--run-dir", default=None)
    p.add_argument("--quiet", action="store_true")
    from .cli import add_foxglove_args
    add_foxglove_args(p)
    p.set_defaults(func=replay_cmd)
