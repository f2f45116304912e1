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
import re
import signal
import sys
import threading
import time
from pathlib import Path

from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id

# every topic the fusion node subscribes (a bag plays those it has)
FUSION_INPUTS = ("/imu/data", "/gps/fix", "/gps/vel", "/compass/heading", "/gnss/raw", "/vehicle/speed")
OUTPUT_TOPICS = ["/odometry/filtered", "/gps/filtered", "/localization/status"]


def build_replay_graph(bag: Path, rate: float = 1.0, clock: bool | float = False, loop: bool = False,
                       start_offset_s: float = 0.0, topics: list[str] | None = None,
                       remap: list[str] | None = None, fusion: bool = True,
                       fusion_params: list[Path] | None = None, record: Path | None = None,
                       record_topics: list[str] | None = None, *, exclude: str = "", topics_regex: str = "",
                       delay_s: float | None = None, playback_duration_s: float = 0.0,
                       start_paused: bool = False, qos_overrides: Path | None = None,
                       progress_file: Path | None = None, control_file: Path | None = None) -> Graph:
    """The replay graph. ``clock``: False, True (40 Hz) or a rate in Hz.

    With the fusion running, the bag's recorded fusion outputs (``OUTPUT_TOPICS``, e.g. in a
    run bag of ``mwcv up``) are not played unless ``topics`` names them: the live fusion
    publishes those topics and a second copy would interleave with it.
    """
    excl = [exclude] if exclude else []
    if fusion:
        asked = set(topics or ())
        hidden = [re.escape(t) for t in OUTPUT_TOPICS if t not in asked]
        if hidden:
            excl.append("^(" + "|".join(hidden) + ")$")
    hz = 40.0 if clock is True else float(clock or 40.0)
    nodes = [NodeSpec(name="player", node="player", required=False, clock_source=bool(clock),
                      parameters={"bag": str(Path(bag).resolve()), "rate": float(rate), "clock": bool(clock),
                                  "clock_rate_hz": hz,
                                  "loop": bool(loop), "start_offset_s": float(start_offset_s),
                                  "topics": list(topics or [""]), "remap": list(remap or [""]),
                                  "topics_regex": topics_regex, "exclude_regex": "|".join(f"(?:{e})" for e in excl),
                                  "start_delay_s": 0.5 if delay_s is None else float(delay_s),
                                  "playback_duration_s": float(playback_duration_s),
                                  "start_paused": bool(start_paused),
                                  "qos_overrides_path": str(Path(qos_overrides).resolve()) if qos_overrides else "",
                                  "progress_file": str(progress_file or ""), "control_file": str(control_file or ""),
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
    return Graph(name="replay", nodes=nodes, use_sim_time=bool(clock), record=rec if record else [])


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


class _Console:
    """The terminal side of ``mwcv replay``: the player's progress line (from its progress file)
    and the keyboard (space, s, up/down arrows) forwarded into its control file. Does nothing
    when stdin/stdout is not a terminal."""

    KEYS = {" ": "toggle", "s": "next", "\x1b[A": "faster", "\x1b[B": "slower"}

    def __init__(self, progress: Path, control: Path, show: bool) -> None:
        self.progress, self.control = progress, control
        self.show = show and sys.stdout.isatty()
        self.keys = sys.stdin.isatty()
        self._stop = threading.Event()
        self._old = None
        self._threads = []
        if self.show:
            self._threads.append(threading.Thread(target=self._show, daemon=True))
        if self.keys:
            import termios
            import tty
            try:
                self._old = termios.tcgetattr(sys.stdin.fileno())
                tty.setcbreak(sys.stdin.fileno())
            except termios.error:
                self.keys = False
            else:
                self._threads.append(threading.Thread(target=self._read_keys, daemon=True))
        for t in self._threads:
            t.start()

    def _show(self) -> None:
        import json

        from tqdm import tqdm
        bar = None
        while not self._stop.wait(0.1):
            try:
                state = json.loads(self.progress.read_text())
            except (OSError, ValueError):
                continue
            if bar is None:  # the player's first state gives the bag's span
                bar = tqdm(total=round((state["end_ns"] - state["start_ns"]) * 1e-9, 1), desc="replay",
                           unit="s", bar_format="{desc} {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s bag "
                           "[{elapsed}<{remaining}]{postfix}", file=sys.stdout)
            bar.n = round(min(bar.total, (state["bag_time_ns"] - state["start_ns"]) * 1e-9), 1)
            bar.set_postfix_str(f"{'PAUSED' if state['paused'] else 'RUNNING'} {state['rate']:.3g}x")
        if bar is not None:
            bar.close()

    def _read_keys(self) -> None:
        import select
        fd = sys.stdin.fileno()
        while not self._stop.is_set():
            r, _, _ = select.select([fd], [], [], 0.1)
            if not r:
                continue
            word = self.KEYS.get(os.read(fd, 3).decode(errors="ignore"))
            if word:
                with open(self.control, "a") as f:
                    f.write(word + "\n")

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        if self._old is not None:
            import termios
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._old)
        if self.show:
            sys.stdout.flush()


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
    run_dir = Path(ns.run_dir) if ns.run_dir else Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}_replay"
    if ns.qos_profile_overrides_path is not None:
        from mwcv_bringup.nodes.player import load_qos_overrides
        try:
            load_qos_overrides(ns.qos_profile_overrides_path)  # a bad file is an error before any node starts
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    progress, control = run_dir.resolve() / "player_progress.json", run_dir.resolve() / "player_control"
    g = build_replay_graph(Path(ns.bag), ns.rate, ns.clock if ns.clock is not None else False, ns.loop,
                           ns.start_offset, ns.topics, ns.remap, not ns.no_fusion, ns.params,
                           Path(ns.record) if ns.record else None, exclude=ns.exclude or "",
                           topics_regex=ns.topics_regex or "", delay_s=ns.delay,
                           playback_duration_s=ns.playback_duration or 0.0, start_paused=ns.start_paused,
                           qos_overrides=ns.qos_profile_overrides_path, progress_file=progress,
                           control_file=control)
    if getattr(ns, "foxglove", False):
        from mwcv_bringup.nodes.foxglove_core import bridge_node
        g.nodes.append(bridge_node(ns.foxglove_port, port_file=run_dir.resolve() / "foxglove.port"))
    domain = ns.domain if ns.domain is not None else (pick_domain_id() if ns.isolated
                                                       else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    orch = Orchestrator(g, run_dir, domain, echo=not ns.quiet)
    orch.say(f"replaying {ns.bag} ({info['duration_s']:.1f} s, {info['message_count']} messages) at {ns.rate:g}x")

    def on_signal(signum, _frame):
        orch.request_stop(f"{signal.Signals(signum).name} from the user")

    prev = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    console = None
    try:
        try:
            orch.start()
            console = _Console(progress, control, show=not ns.quiet)
            if "foxglove" in orch.procs:
                from mwcv_bringup.nodes.foxglove_core import announce
                announce(orch)
            reason = run_until_player_done(orch)
        except (TimeoutError, RuntimeError) as exc:
            reason = str(exc)
        orch.say(f"stopping: {reason}")
    finally:
        if console is not None:
            console.close()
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
    p.add_argument("--clock", nargs="?", type=float, const=40.0, default=None, metavar="HZ",
                   help="publish /clock from the bag (at HZ, default 40; a recorded /clock is not played); "
                        "nodes use sim time")
    p.add_argument("-l", "--loop", action="store_true",
                   help="play again at the end (the fusion resets on the backward time jump)")
    p.add_argument("--start-offset", type=float, default=0.0, help="skip the first S seconds")
    p.add_argument("--playback-duration", type=float, default=None, metavar="S", help="play only S seconds")
    p.add_argument("-d", "--delay", type=float, default=None, metavar="S",
                   help="wall seconds before the first message (default 0.5)")
    p.add_argument("-p", "--start-paused", action="store_true",
                   help="start paused: space resumes/pauses, s plays one message, up/down arrows change the rate")
    p.add_argument("--topics", nargs="*", default=None,
                   help="play only these topics (naming /odometry/filtered, /gps/filtered or /localization/status "
                        "also plays the recorded fusion outputs, left out by default when the fusion runs)")
    p.add_argument("-e", "--topics-regex", "--regex", dest="topics_regex", default=None,
                   help="play topics matching this regex")
    p.add_argument("-x", "--exclude", "--exclude-regex", dest="exclude", default=None,
                   help="leave out topics matching this regex")
    p.add_argument("--qos-profile-overrides-path", type=Path, default=None, metavar="YAML",
                   help="per-topic publisher QoS in rosbag2's format")
    p.add_argument("--remap", nargs="*", default=None, help="from:=to topic remaps")
    p.add_argument("--record", default=None, help="record the outputs into this new bag")
    p.add_argument("--params", nargs="*", type=Path, default=None, help="fusion parameter YAML files")
    p.add_argument("--no-fusion", action="store_true", help="play only (no fusion node)")
    p.add_argument("--domain", type=int, default=None)
    p.add_argument("--isolated", action="store_true")
    p.add_argument("--run-dir", default=None)
    p.add_argument("--quiet", action="store_true")
    from mwcv_bringup.nodes.foxglove_core import add_foxglove_args
    add_foxglove_args(p)
    p.set_defaults(func=replay_cmd)
