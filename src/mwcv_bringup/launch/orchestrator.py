"""Start a node graph as separate OS processes and supervise it (what ``ros2 launch`` does).

* every node is its own process (``python -m mwcv_bringup.cli node NAME --ros-args ...``), in its
  own session so a terminal Ctrl-C reaches only the orchestrator, which then shuts the graph
  down in order; children also get SIGTERM if the orchestrator itself dies (PR_SET_PDEATHSIG);
* a log file per node (``<run>/logs/<name>.log``) and the same lines on the console prefixed
  ``[name]``;
* readiness = a message actually seen on the node's ``ready_topic`` (not a sleep); a recorder
  has one too (:func:`recorder_readiness`): up once its bag holds the first message of each
  ready topic of the graph it records, so "the graph is up" includes "the bag listens";
* policy per node: ``required`` (its exit ends the run) and ``respawn`` (restarted after
  ``respawn_delay_s``, at most ``max_respawns`` times);
* fault injection: ``kill_schedule`` sends a signal to a node once the graph's time (sim time
  under use_sim_time) passes a given time (``mwcv up --faults``, :mod:`mwcv_bringup.faults.plan`);
* ordered shutdown like ros2 launch: SIGINT, then SIGTERM after ``sigint_timeout_s``, then
  SIGKILL after ``sigterm_timeout_s``; the recorder is stopped last so the bag holds the end;
* isolation: ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for every child,
  and a discovery profile (config/fastdds.xml) that makes late joiners match fast;
* hosts: a graph with a hosts layout (``hosts: two_hosts``, ``mwcv up --hosts``) runs split over
  network namespaces joined by a veth, DDS over UDP only (:mod:`mwcv_bringup.launch.placement`): each node
  is started with ``ip netns exec``, the monitor is created on the layout's orchestrator host,
  the namespaces are removed at shutdown;
* no shared-memory file left behind: a process that exits cleanly removes its Fast DDS
  segments itself; the orchestrator notes each node's own segments while it lives and, after a
  SIGKILL, removes those that no live process holds (:mod:`mwcv_bringup.launch.shm`; not the
  machine-wide ``fastdds shm clean``, which races with participants starting in other runs).

The orchestrator process hosts one small rclpy node (``mwcv_orchestrator``) in its own context
for readiness, the clock and progress; everything else runs in the children.
"""
from __future__ import annotations

import importlib.resources
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.launch.placement import placement_for
from mwcv_bringup.launch.preload import Zygote, ZygoteError, child_preexec, enabled, forkable
from mwcv_bringup.launch.shm import remove_unheld, segments_of
from mwcv_bringup.nodes.probe import Probe

_child_preexec = child_preexec  # runs in the child between fork and exec (or in a forked node)


def ros_env(domain_id: int, log_dir: Path | None = None, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a ROS process of the graph (inherits LD_LIBRARY_PATH untouched)."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env.get("MWCV_DISCOVERY_RANGE", "LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; conflicts with the range setting
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                   str(importlib.resources.files("mwcv_bringup").joinpath("config", "fastdds.xml")))
    env["PYTHONUNBUFFERED"] = "1"
    # nodes do small linear algebra at high rates: a multi-threaded BLAS only competes for the
    # two cores (measured: a 2000x51 least squares 60x slower with OpenBLAS threads under load)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.setdefault("RCUTILS_CONSOLE_OUTPUT_FORMAT", "[{severity}] [{time}] [{name}]: {message}")
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    return env


def pick_domain_id(seed: int | None = None) -> int:
    """A private domain id for this run, leased machine-wide (:mod:`mwcv_bringup.launch.domains`):
    the search starts at a point hashed from the pid (or ``seed``), and skips every id another run
    or test on this machine holds."""
    from mwcv_bringup.launch.domains import DOMAIN_RANGE, lease_domain_id
    s = os.getpid() if seed is None else seed
    return lease_domain_id(DOMAIN_RANGE.start + (s * 7919) % len(DOMAIN_RANGE))


def recorder_readiness(graph: Graph) -> dict[str, str]:
    """Give every recorder of ``graph`` without a ``ready_topic`` its readiness; returns
    {ready topic: type} of the topics it added (not contract topics: the monitor needs the type).

    Decision (issue 18): a recorder used to have no ready topic, so a graph was "up" (and a test
    went on to publish its step) while the bag was not yet listening: under load its
    subscriptions matched 2 s later and the bag missed the saturation the test asserted. Now
    the recorder's ``ready_topics`` parameter gets the ready topics of the graph's other nodes
    that it records (the publishers the graph declares; a recorder selection that records none
    of them is ready as soon as it is built and subscribed), and its ``ready_topic`` is its
    ``~/_ready`` (:mod:`mwcv_bringup.nodes.recorder`), which it publishes only once each of those
    topics' first message is in the bag. :meth:`Orchestrator.wait_ready` then waits for it like
    for any node."""
    from mwcv_bringup.nodes.recorder import READY_NAME, READY_TYPE, records
    declared = [n.ready_topic for n in graph.nodes if n.node != "recorder" and n.ready_topic]
    added = {}
    for spec in graph.nodes:
        if spec.node != "recorder" or spec.ready_topic:
            continue
        spec.ready_topic = f"{spec.fqn}/{READY_NAME}"
        if not [t for t in spec.parameters.get("ready_topics", []) or [] if t]:
            spec.parameters["ready_topics"] = sorted({t for t in declared if records(spec.parameters, t)}) or [""]
        added[spec.ready_topic] = READY_TYPE
    return added


@dataclass
class Proc:
    spec: NodeSpec
    popen: subprocess.Popen | None = None
    log_path: Path | None = None
    starts: int = 0
    exit_codes: list[int] = field(default_factory=list)
    ready: bool = False
    stopping: bool = False
    next_start_at: float | None = None
    reader: threading.Thread | None = None
    recorded: bool = True  # the exit code of the current popen is in exit_codes
    shm: set = field(default_factory=set)  # Fast DDS segments its processes mapped (launch.shm)
    shm_seen_at: float = -math.inf  # monotonic time of the last look at its maps
    shm_period_s: float = 0.5  # until the next look: doubled (to 8 s) while a look finds nothing new

    def record_exit(self) -> int | None:
        rc = self.popen.poll() if self.popen is not None else None
        if rc is not None and not self.recorded:
            self.exit_codes.append(rc)
            self.recorded = True
        return rc

    @property
    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None


# graph ``progress`` keys: topic of the heading reference, the truth (odometry), the estimate
# (odometry), the fusion status and the planner status, shown on the 1 Hz progress line
PROGRESS_KEYS = ("reference", "heading", "estimate", "status", "planner")


#: whether nodes are forked by a preloading zygote (:mod:`mwcv_bringup.launch.preload`) unless
#: the orchestrator's ``preload`` argument or ``MWCV_PRELOAD`` (1/0) says otherwise.
#: Decision (issue 18, suite13): on. A forked node's start costs half the CPU of a fresh one and
#: its whole life less (the integration tests' CPU a third less in the same-run A/B of suite12,
#: 462 against 567-664 CPU s inside the tests of a fresh clone); what kept it off, the three
#: fault-relay tests failing together twice with it at load 16-25, is the load's: test processes
#: starved under autogroup scheduling (one session for pytest and all its workers against one per
#: node, now one per worker: mwcv_bringup.testing.own_session) and subscribers that lost what was
#: published while they were not scheduled, as often with Popen; the zygote holds no DDS state to
#: pass on (tests/unit/bringup/test_preload.py). Evidence in docs/testing.md, "(issue 18, suite13)".
#: ``MWCV_PRELOAD=0`` (or ``Orchestrator(preload=False)``) starts every node as a fresh process.
PRELOAD_DEFAULT = True


class Orchestrator:
    """Run a :class:`~mwcv_bringup.graph.Graph` in ``run_dir``.

    Use as a context manager, or call :meth:`start`, :meth:`wait` and :meth:`shutdown`.
    ``preload``: fork the nodes from a zygote that has their imports done (default
    ``MWCV_PRELOAD``, else :data:`PRELOAD_DEFAULT`); a node with a placement prefix (network
    namespace) is always a fresh process.
    """

    def __init__(self, graph: Graph, run_dir: Path, domain_id: int, echo: bool = True,
                 sigint_timeout_s: float = 5.0, sigterm_timeout_s: float = 5.0,
                 print_fn: Callable[[str], None] | None = None, extra_env: dict[str, str] | None = None,
                 preload: bool | None = None) -> None:
        self.graph = graph
        self.run_dir = Path(run_dir)
        self.domain_id = int(domain_id)
        self.echo = echo
        self.sigint_timeout_s = sigint_timeout_s
        self.sigterm_timeout_s = sigterm_timeout_s
        self._print = print_fn or (lambda s: print(s, flush=True))
        self._ready_types = recorder_readiness(graph)  # before the specs are used
        self.procs: dict[str, Proc] = {n.name: Proc(n) for n in graph.nodes}
        self.log_dir = self.run_dir / "logs"
        self.param_dir = self.run_dir / "params"
        self.env = ros_env(self.domain_id, self.log_dir / "ros")
        self.placement = placement_for(graph)  # one host, or split over network namespaces
        self.env.update(self.placement.env())
        self.env.update(extra_env or {})
        self.preload = enabled(self.env, PRELOAD_DEFAULT) if preload is None else bool(preload)
        self.zygote: Zygote | None = None
        self.monitor: Probe | None = None
        self.stop_reason: str | None = None
        self.failed: bool = False
        self._stop_flag = threading.Event()
        self._t0 = time.monotonic()
        # fault injection (mwcv_bringup.faults.plan): (at_s of elapsed_s(), node, signal), sent once when due
        self.kill_schedule: list[tuple[float, str, int]] = []

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "Orchestrator":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def say(self, msg: str) -> None:
        self._print(f"[mwcv] {msg}")

    def request_stop(self, reason: str = "stop requested") -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
        self._stop_flag.set()

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.param_dir.mkdir(parents=True, exist_ok=True)
        self.placement.up()
        if self.placement.summary():
            self.say(self.placement.summary())
        with self.placement.monitor(self.env):  # on its host, with the graph's DDS settings
            self.monitor = Probe(self.domain_id, self.graph.use_sim_time, name="mwcv_orchestrator")
        for key in PROGRESS_KEYS:
            if key in self.graph.progress:
                # polled: read by the 1 Hz progress line only, no callback per message (probe.watch)
                self.monitor.watch(self.graph.progress[key], keep=1, lazy=True, polled=True)
        # /diagnostics of every node (1 Hz each): the health part of the progress line
        self.monitor.watch("/diagnostics", keep=64)
        self.say(f"graph '{self.graph.name}': {len(self.procs)} nodes, ROS_DOMAIN_ID={self.domain_id}, "
                 f"run folder {self.run_dir}")
        if self.preload:  # first: its imports run while the orchestrator goes on
            self.start_zygote()
        for p in self.procs.values():
            if p.spec.ready_topic:
                self.monitor.watch(p.spec.ready_topic, self._ready_types.get(p.spec.ready_topic), decode=False)
            self._spawn(p)
        self.wait_ready(self.graph.ready_timeout_s)

    def wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        pending = [p for p in self.procs.values() if p.spec.ready_topic]
        while pending:
            self._poll_processes()
            if self._stop_flag.is_set():
                raise RuntimeError(f"graph stopped while starting: {self.stop_reason}")
            for p in list(pending):
                log = self.monitor.logs[p.spec.ready_topic]
                log.refresh()  # a ready topic that is also a (polled) progress topic
                if log.count > 0:
                    p.ready = True
                    pending.remove(p)
                    self.say(f"{p.spec.name} up ({p.spec.ready_topic} flowing, "
                             f"{time.monotonic() - self._t0:.2f} s)")
            if time.monotonic() > deadline:
                names = ", ".join(f"{p.spec.name} (no message on {p.spec.ready_topic})" for p in pending)
                self.request_stop(f"not ready after {timeout_s:g} s: {names}")
                self.failed = True
                # which phase each one is stuck in (process state, in the ROS graph or not, its
                # Python stack into its log: launch/hang.py), then the log tails with that stack
                from mwcv_bringup.launch.hang import report
                raise TimeoutError(self.stop_reason + report(pending, self.monitor)
                                   + self._log_tails([p.spec.name for p in pending], lines=40))
            time.sleep(0.02)
        for p in self.procs.values():
            p.ready = True
        # readiness is known: stop counting the (often 100 Hz) ready topics in this process
        for topic in {p.spec.ready_topic for p in self.procs.values() if p.spec.ready_topic}:
            if topic not in self.graph.progress.values():
                self.monitor.unwatch(topic)
        self.say(f"all {len(self.procs)} nodes up after {time.monotonic() - self._t0:.2f} s")

    def wait(self, duration_s: float | None = None, progress_period_s: float = 1.0,
             progress: Callable[["Orchestrator"], str] | None = None) -> str:
        """Supervise until the duration (sim s under use_sim_time) passes or a stop is requested."""
        duration_s = self.graph.duration_s if duration_s is None else duration_s
        t_wall0 = time.monotonic()
        sim0 = self.monitor.now_s() if self.graph.use_sim_time else None
        next_print = t_wall0
        while not self._stop_flag.is_set():
            self._poll_processes()
            elapsed = self.elapsed_s()
            if duration_s and elapsed is not None and elapsed >= duration_s:
                self.request_stop(f"scenario finished ({duration_s:g} {'sim ' if self.graph.use_sim_time else ''}s)")
                break
            now = time.monotonic()
            if progress_period_s and now >= next_print:
                next_print = now + progress_period_s
                line = progress(self) if progress else self.progress_line(t_wall0, sim0)
                if line:
                    self.say(line)
            self._stop_flag.wait(0.05)
        return self.stop_reason or "stopped"

    def elapsed_s(self) -> float | None:
        """Sim time under use_sim_time (None before the first /clock), else wall s since start."""
        if self.graph.use_sim_time:
            return self.monitor.now_s()
        return time.monotonic() - self._t0

    def progress_line(self, t_wall0: float, sim0: float | None) -> str:
        up = sum(p.alive for p in self.procs.values())
        parts = [f"nodes {up}/{len(self.procs)} up"]
        if self.graph.use_sim_time:
            sim = self.monitor.now_s()
            wall = time.monotonic() - t_wall0
            if sim is not None:
                rtf = f"{(sim - (sim0 or 0.0)) / wall:.1f}x" if wall > 0.5 else "--"
                parts.insert(0, f"t={sim:7.2f} s sim ({rtf})")
        else:
            parts.insert(0, f"t={time.monotonic() - self._t0:7.2f} s")
        from mwcv_msgs_py.conv import quaternion_to_yaw
        logs = self.monitor.logs
        ref = logs[self.graph.progress["reference"]].latest() if "reference" in self.graph.progress else None
        hdg = logs[self.graph.progress["heading"]].latest() if "heading" in self.graph.progress else None
        if ref is not None:
            parts.append(f"heading ref {math.degrees(ref.heading_rad):7.2f} deg")
        if hdg is not None:
            parts.append(f"measured {math.degrees(quaternion_to_yaw(hdg.pose.pose.orientation)):7.2f} deg")
        st = logs[self.graph.progress["status"]].latest() if "status" in self.graph.progress else None
        est = logs[self.graph.progress["estimate"]].latest() if "estimate" in self.graph.progress else None
        if st is not None:
            parts.append(f"fusion {st.mode_name} ({st.satellites_visible} sats)")
        if est is not None and hdg is not None:  # latest of each: stamps within a few ms
            e = math.hypot(est.pose.pose.position.x - hdg.pose.pose.position.x,
                           est.pose.pose.position.y - hdg.pose.pose.position.y)
            parts.append(f"est. error {e:5.2f} m")
        pl = logs[self.graph.progress["planner"]].latest() if "planner" in self.graph.progress else None
        if pl is not None:
            parts.append(f"planner: {pl.message}")
        if "/diagnostics" in logs:
            from mwcv_msgs_py.health import latest, summary_line
            diags = latest(logs["/diagnostics"].messages())
            if diags:
                parts.append(summary_line(diags, limit=2))
        return " | ".join(parts)

    # ------------------------------------------------------------------ processes
    def _param_file(self, spec: NodeSpec) -> Path:
        params = dict(spec.parameters)
        if self.graph.use_sim_time and not spec.clock_source:
            params["use_sim_time"] = True
        path = self.param_dir / f"{spec.name}.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
        return path

    def command(self, spec: NodeSpec) -> list[str]:
        cmd = [sys.executable, "-m", "mwcv_bringup.cli", "node", spec.node, *spec.args, "--ros-args",
               "-r", f"__node:={spec.name}"]
        if spec.namespace:
            cmd += ["-r", f"__ns:=/{spec.namespace.strip('/')}"]
        for f in spec.params_files:
            cmd += ["--params-file", str(f)]
        cmd += ["--params-file", str(self._param_file(spec))]
        for a, b in spec.remap.items():
            cmd += ["-r", f"{a}:={b}"]
        return self.placement.command_prefix(spec) + cmd

    def start_zygote(self) -> None:
        """Use this process's preloading zygote (:mod:`mwcv_bringup.launch.preload`, started on first
        use with every registered node kind's imports) if the graph has a node it can run (one not
        behind a placement prefix)."""
        from mwcv_bringup.registry import NODES
        cmds = [self.command(p.spec) for p in self.procs.values()]
        cmds = [cmd for cmd in cmds if forkable(cmd)]
        if cmds and self.zygote is None:
            # what the children run: the -m module of their command (the CLI) and every node kind's
            # module (the zygote is shared by the process's graphs: Zygote.shared)
            modules = list(dict.fromkeys([cmd[2] for cmd in cmds if cmd[1] == "-m"] + ["mwcv_bringup.cli"]
                                         + [target.split(":")[0] for target in NODES.values()]))
            self.zygote = Zygote.shared(modules, self.env, self.log_dir / "preload.log", preexec_fn=child_preexec)

    def _spawn(self, p: Proc) -> None:
        p.log_path = self.log_dir / f"{p.spec.name}.log"
        log = open(p.log_path, "ab", buffering=0)
        cmd = self.command(p.spec)
        p.popen = None
        if self.zygote is not None and forkable(cmd):
            try:  # the same command line (no placement prefix), run by a fork of the zygote (launch.preload)
                p.popen = self.zygote.spawn(cmd, self.env)
                log.write(f"# start {p.starts + 1}: {' '.join(cmd)} [forked by the preload zygote, "
                          f"pid {self.zygote.proc.pid}]\n".encode())
            except ZygoteError as exc:  # a fresh process, as without preload (the next graph starts a new zygote)
                self.say(f"preload zygote unusable ({exc}), starting nodes as fresh processes:\n{self.zygote.log_tail()}")
                self.zygote.close()
                self.zygote = None
                self.preload = False
        if p.popen is None:
            log.write(f"# start {p.starts + 1}: {' '.join(cmd)}\n".encode())
            p.popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                       env=self.env, start_new_session=True, preexec_fn=_child_preexec)
        p.starts += 1
        p.recorded = False
        p.next_start_at = None
        p.shm_seen_at, p.shm_period_s = -math.inf, 0.5  # a new process: its own new segment
        p.reader = threading.Thread(target=self._pump, args=(p, p.popen, log), daemon=True)
        p.reader.start()
        self.say(f"started {p.spec.name} (pid {p.popen.pid}{', respawn ' + str(p.starts - 1) if p.starts > 1 else ''})")

    def _pump(self, p: Proc, popen: subprocess.Popen, log) -> None:
        for raw in iter(popen.stdout.readline, b""):
            log.write(raw)
            if self.echo:
                self._print(f"[{p.spec.name}] {raw.decode(errors='replace').rstrip()}")
        popen.stdout.close()
        log.close()

    def _run_kill_schedule(self) -> None:
        """Fault injection: send each scheduled signal once the graph's time passes its at_s."""
        t = self.elapsed_s() if self.monitor is not None else None
        while self.kill_schedule and t is not None and not self._stop_flag.is_set():
            self.kill_schedule.sort()
            at, name, sig = self.kill_schedule[0]
            if t < at:
                break
            self.kill_schedule.pop(0)
            alive = self.procs[name].alive
            self.say(f"fault: {signal.Signals(sig).name} to {name} at t={t:.2f} s (scheduled {at:g} s)"
                     + ("" if alive else ": not running, nothing sent"))
            self.kill_node(name, sig)

    def _poll_processes(self) -> None:
        self._run_kill_schedule()
        now = time.monotonic()
        for p in self.procs.values():
            if p.alive and now - p.shm_seen_at > p.shm_period_s:  # its segments, for a cleanup after a SIGKILL
                # Decision (issue 18, suite12): one look costs the orchestrator 2-3 ms of CPU (the
                # kernel writes out 1000-1400 lines of maps of a node); every 0.5 s per node for a
                # graph's whole life was ~1 % of a core per 3-node graph while a test polls. A
                # node's own segment exists from its participant's creation on and the set only
                # grows as peers are matched (a reader maps its writers' segments), so looks back
                # off while they find nothing new; a respawn starts over, a kill looks first (graph12
                # measured the same cost at 5x: 5 nodes every 0.5 s were 2 % of a core)
                seen = segments_of(p.popen.pid)
                p.shm_period_s = min(8.0, 2.0 * p.shm_period_s) if seen and seen <= p.shm else 0.5
                p.shm |= seen
                p.shm_seen_at = now
            if p.popen is not None and not p.stopping and p.next_start_at is None:
                rc = p.record_exit()
                if rc is None:
                    continue
                if p.reader is not None:
                    p.reader.join(timeout=1.0)
                if p.spec.respawn and p.starts <= p.spec.max_respawns and not self._stop_flag.is_set():
                    self.say(f"{p.spec.name} exited with code {rc}; respawning in {p.spec.respawn_delay_s:g} s "
                             f"({p.starts}/{p.spec.max_respawns})")
                    p.next_start_at = now + p.spec.respawn_delay_s
                elif p.spec.required and rc == 0:
                    self.request_stop(f"required node '{p.spec.name}' finished (exit code 0)")
                elif p.spec.required:
                    self.failed = True
                    self.request_stop(f"required node '{p.spec.name}' exited with code {rc}"
                                      + self._log_tails([p.spec.name]))
                else:
                    self.say(f"{p.spec.name} exited with code {rc} (not required, not respawned)")
                    p.stopping = True
            elif p.next_start_at is not None and now >= p.next_start_at and not self._stop_flag.is_set():
                self._spawn(p)

    def _log_tails(self, names: list[str], lines: int = 15) -> str:
        out = []
        for n in names:
            path = self.procs[n].log_path
            if path and path.exists():
                tail = path.read_text(errors="replace").splitlines()[-lines:]
                out.append(f"\n--- last lines of {path} ---\n" + "\n".join(tail))
        return "".join(out)

    def kill_node(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to a running node (fault injection, tests)."""
        p = self.procs[name]
        if p.alive:
            p.shm |= segments_of(p.popen.pid)
            os.kill(p.popen.pid, sig)

    def _stop_group(self, procs: list[Proc]) -> None:
        live = [p for p in procs if p.alive]
        for p in procs:
            p.stopping = True
        for sig, timeout in ((signal.SIGINT, self.sigint_timeout_s), (signal.SIGTERM, self.sigterm_timeout_s),
                             (signal.SIGKILL, 5.0)):
            live = [p for p in live if p.alive]
            if not live:
                break
            if sig != signal.SIGINT:
                self.say(f"{', '.join(p.spec.name for p in live)} still running: sending {signal.Signals(sig).name}")
            if sig == signal.SIGKILL:
                self._dump_stacks(live)
                for p in live:  # what it maps now (the looks back off: launch.shm above)
                    p.shm |= segments_of(p.popen.pid)
            for p in live:
                try:
                    os.killpg(p.popen.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(p.alive for p in live):
                time.sleep(0.02)
        for p in procs:
            if p.popen is not None:
                p.popen.wait()
                p.record_exit()
                if p.reader is not None:
                    p.reader.join(timeout=2.0)

    def _dump_stacks(self, procs: list[Proc], wait_s: float = 1.0) -> None:
        """Before a SIGKILL: ask each hung node for its threads' Python stacks (SIGUSR1, which
        :func:`mwcv_msgs_py.node_util.run` registers with faulthandler; written to its log), so
        the log of a hung exit shows where it hung (issue 18: ``ctrl_scenario`` exited -9 in a CI
        run with nothing in its log to say why)."""
        from mwcv_bringup.launch.hang import catches
        from mwcv_msgs_py.signals import STACKS_SIGNAL
        sent = []
        for p in procs:
            if not catches(p.popen.pid, STACKS_SIGNAL):  # not (yet) in run(): SIGUSR1 would end it
                continue
            try:
                os.kill(p.popen.pid, STACKS_SIGNAL)
                sent.append(p)
            except ProcessLookupError:
                pass
        if sent:
            self.say(f"{', '.join(p.spec.name for p in sent)}: Python stacks requested (in the log) before the SIGKILL")
            time.sleep(wait_s)  # the dump is written by a signal handler in C: fast, but the node may be starved

    def shutdown(self) -> dict[str, list[int]]:
        """Ordered shutdown: every node but the recorders (reverse start order), then the recorders."""
        self._stop_flag.set()
        order = list(self.procs.values())[::-1]
        recorders = [p for p in order if p.spec.node == "recorder"]
        others = [p for p in order if p.spec.node != "recorder"]
        self._stop_group(others)
        self._stop_group(recorders)
        if self.zygote is not None:
            if not self.zygote.is_shared:  # after its children: waited for, so their CPU is ours (RUSAGE_CHILDREN)
                self.zygote.close()
            self.zygote = None
        if self.monitor is not None:
            self.monitor.close()
            self.monitor = None
        self.placement.down()
        if any(rc == -signal.SIGKILL for p in self.procs.values() for rc in p.exit_codes):
            removed, held = remove_unheld(set().union(*(p.shm for p in self.procs.values())))
            self.say(f"shared memory: {removed} segments of killed nodes removed, {held} still held")
        return {n: p.exit_codes for n, p in self.procs.items()}
