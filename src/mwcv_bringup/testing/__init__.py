"""pytest plugin for node-graph integration tests (what ``launch_testing`` gives ROS users).

Registered by the package (entry point ``pytest11: mwcv``), so any project that installs
``mwcv`` can use the fixtures:

* ``mwcv_domain``: a ROS_DOMAIN_ID no concurrently running test (xdist worker) uses.
* ``mwcv_graph``: a factory that starts a graph through the orchestrator in a fresh isolated
  domain, waits until every node is up, and returns a :class:`GraphHandle`. Every graph a test
  started is shut down afterwards, also when the test fails; on failure each node's log tail is
  attached to the test report.
* :func:`check_exit_codes`: the one exit-code policy at shutdown every test uses
  (:meth:`GraphHandle.assert_exit_codes`, :func:`assert_run_exit_codes` for ``mwcv up`` runs).

History is what arrived since the test asked for a topic: ``messages()``/``rate()`` on a topic
the test never watched raise, ``latest()`` waits for its first message (see
:meth:`GraphHandle.topic`).

Example::

    def test_heading_settles(mwcv_graph):
        g = mwcv_graph("heading_loop", rate=2.0, record=False)
        g.publish_heading_ref(deg=10.0)
        g.wait_for("/ground_truth/odom", lambda m: abs(yaw_deg(m) - 10.0) < 0.5, timeout=20.0)

Everything here imports rclpy lazily: loading the plugin costs nothing in test sessions that
do not use it.
"""
from __future__ import annotations

import itertools
import math
import os
import signal
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import pytest
import yaml

from mwcv_bringup.launch.domains import DOMAIN_RANGE, LEASES_PER_PROCESS, lease_domain_id  # noqa: F401 (re-exported)

_HANDLES = pytest.StashKey[list]()
_counter = itertools.count()


class GraphTestError(AssertionError):
    """A probe's expectation failed (clear message: topic, expectation, what arrived, time)."""


class NodeDied(GraphTestError):
    """A required node of the graph exited while the test was running."""


def _fmt_msg(msg: Any, limit: int = 300) -> str:
    s = repr(msg)
    return s if len(s) <= limit else s[:limit] + "..."


class GraphHandle:
    """A running graph: processes (via the orchestrator) and a probe node in the test process."""

    def __init__(self, orch) -> None:
        self.orch = orch
        self.probe = orch.monitor
        self.graph = orch.graph
        self.domain_id = orch.domain_id
        self.run_dir = orch.run_dir
        self._stopped = False
        self._watched: set[str] = set()  # topics the test asked for (history since then)
        self._reliable: set[str] = set()  # ... of them watched RELIABLE (topic(reliable=True))

    # ------------------------------------------------------------------ time
    @property
    def use_sim_time(self) -> bool:
        return self.graph.use_sim_time

    def now(self) -> float:
        """Sim seconds under use_sim_time (0 before the first /clock), else wall seconds."""
        t = self.probe.now_s()
        return 0.0 if t is None else t

    def sleep(self, seconds: float, clock: str = "auto", timeout: float | None = None) -> None:
        """Sleep ``seconds`` of sim time (under use_sim_time; ``clock='wall'`` for wall time)."""
        if clock == "wall" or (clock == "auto" and not self.use_sim_time):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                self.check_required()
                time.sleep(min(0.05, max(0.0, end - time.monotonic())))
            return
        t_end = self.now() + seconds
        wall_end = time.monotonic() + (timeout if timeout is not None else 10.0 + 10.0 * seconds)
        while self.now() < t_end:
            self.check_required()
            if time.monotonic() > wall_end:
                raise GraphTestError(f"sim time did not advance {seconds:g} s (now {self.now():.3f} s): "
                                     "is the clock source running?")
            time.sleep(0.01)

    # ------------------------------------------------------------------ topics
    # Decision (issue 22): history is only what arrived since the test asked for the topic
    # (``topic()``, ``wait_for()``); the orchestrator's own subscriptions do not count (ready
    # topics are dropped once the graph is up, progress topics keep one raw message). So
    # ``messages()`` and ``rate()`` on a topic the test never asked for raise, saying how to
    # watch it, instead of answering [] / 0.0 (an ``all(...)`` over [] is always true), and
    # ``latest()`` on such a topic starts watching and waits for its first message: "the latest
    # value" then means the value now, which is what a test asking for it wants.

    # Decision (issue 22, third pass): what a test watches is subscribed deep (KEEP_LAST
    # WATCH_DEPTH; the probe's own readiness subscriptions keep 50): the probe is one Python
    # thread in the test process, and on a loaded machine it is not scheduled for a second or
    # more, during which a 50-deep reader of a 100 Hz stream overwrote what it had not taken
    # yet (counts of what "the probe caught" were what load broke in fresh-clone runs). Depth
    # is not all: at load 18-24 the probe still caught 111-197 of 401 IMU samples (lost in the
    # transport), so a best-effort catch is a sample, never a count to assert on.
    # ``reliable=True`` (a topic whose publishers are RELIABLE: /wheel_cmd, /odometry/*, ...)
    # has lost samples repaired from the writer's history (KEEP_LAST 10: a reader starved past
    # that can still miss some): what an assertion about every message needs.
    WATCH_DEPTH = 2000  # 20 s of a 100 Hz stream
    RELIABLE_DEPTH = 20_000

    def topic(self, name: str, type: str | None = None, *, reliable: bool | None = None):
        """Start collecting ``name`` (idempotent); returns its log (count, messages(), latest()).

        ``reliable=True`` subscribes RELIABLE (publishers of ``name`` must be RELIABLE: the
        contract's RELIABLE class; a best-effort publisher would never match), so every message
        published after the match is caught; once asked for, later calls keep it."""
        from mwcv_msgs_py.contract import BY_NAME, QosClass
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        t = BY_NAME.get(name)
        if reliable is None:
            reliable = name in self._reliable
        if reliable and t is not None and t.qos in (QosClass.SENSOR, QosClass.CLOCK):
            raise GraphTestError(f"topic('{name}', reliable=True): {name} is published BEST_EFFORT "
                                 f"({t.qos.value}), a RELIABLE subscription would never match")
        if t is not None and t.qos == QosClass.LATCHED:
            qos = None  # the probe's TRANSIENT_LOCAL subscription (depth 50: latched topics are sparse)
        else:
            qos = QoSProfile(depth=self.RELIABLE_DEPTH if reliable else self.WATCH_DEPTH,
                             history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)
        if reliable:
            self._reliable.add(name)
        # lazy: each message kept as it came (CDR) and decoded when the test first reads it
        # (probe.TopicLog; issue 18, suite13: what a test never reads costs no decode)
        log = self.probe.watch(name, type, qos=qos, lazy=True)
        self._watched.add(name)
        return log

    def wait_matched(self, name: str, publishers: int = 1, timeout: float = 60.0) -> None:
        """Wait (wall ``timeout``) until the test's subscription of ``name`` (watched first, with
        :meth:`topic`) has matched ``publishers`` publishers: DDS's own count, not the graph's
        view (a publisher the graph shows matches a new subscriber seconds later under load, and
        a RELIABLE VOLATILE subscription gets nothing published before its match). Evidence to
        start a stimulus on (e.g. a paused player) when every output has to be caught."""
        if name not in self._watched:
            raise GraphTestError(f"wait_matched('{name}'): call g.topic('{name}') first")
        sub = self.probe._subs[name]
        t0 = time.monotonic()
        while sub.get_publisher_count() < publishers:
            self.check_required()
            if time.monotonic() - t0 > timeout:
                raise GraphTestError(f"{name}: {sub.get_publisher_count()} publisher(s) matched within "
                                     f"{timeout:g} s, expected {publishers}")
            time.sleep(0.02)

    def _history(self, name: str, what: str, type: str | None):
        if name not in self._watched:
            raise GraphTestError(
                f"{what}('{name}'): the test is not watching {name}, so there is no history to give; "
                f"call g.topic('{name}') before the messages you want arrive (e.g. right after "
                "mwcv_graph(...)); ready topics are not kept once the graph is up")
        return self.topic(name, type)

    def messages(self, name: str, type: str | None = None) -> list[Any]:
        """Every message on ``name`` since the test started watching it (``topic()``/``wait_for()``)."""
        return self._history(name, "messages", type).messages()

    def latest(self, name: str, type: str | None = None, timeout: float = 10.0) -> Any:
        """The last message on ``name``. On a topic not watched yet: watches it and waits up to
        ``timeout`` wall seconds for its first message (:class:`GraphTestError` if none comes)."""
        if name in self._watched:
            m = self.topic(name, type).latest()
            if m is not None:
                return m
        return self.wait_for(name, timeout=timeout, type=type, since_now=False,
                             description=f"a first message (latest('{name}'))")

    def wait_for(self, name: str, predicate: Callable[[Any], bool] | None = None, timeout: float = 10.0,
                 *, type: str | None = None, description: str | None = None, clock: str = "wall",
                 since_now: bool = True) -> Any:
        """Wait for a message on ``name`` that satisfies ``predicate``; returns it.

        ``timeout`` is in wall seconds (``clock='sim'``: sim seconds). With ``since_now`` only
        messages that arrive from now on count. Raises :class:`GraphTestError` with the topic,
        the expectation, how many messages arrived, the last one, and the time that passed.
        """
        log = self.topic(name, type)
        pred = predicate or (lambda _m: True)
        what = description or (getattr(predicate, "__name__", "a message") if predicate else "any message")
        checked = log.count if since_now else 0  # sequence number of the last message checked
        start_count = checked
        t0_wall, t0_sim = time.monotonic(), self.now()
        while True:
            # Decision (issue 18, suite12): only what arrived since the last look is copied (the
            # log is notified per message, and a copy of the whole history, up to WATCH_DEPTH or
            # RELIABLE_DEPTH items, per wake-up held the log's lock and the GIL against the probe
            # thread that appends: O(history) per message)
            # (suite13: decoded one at a time, a wait that matches decodes no further)
            total, new = log.since(checked)
            for item in new:  # oldest first
                m = log.value(item)
                if pred(m):
                    return m
            checked = total
            self.check_required()
            elapsed_wall = time.monotonic() - t0_wall
            elapsed = (self.now() - t0_sim) if clock == "sim" else elapsed_wall
            if elapsed > timeout or (clock == "sim" and elapsed_wall > 10.0 * timeout + 30.0):
                last = log.latest()
                n = total - start_count
                raise GraphTestError(
                    f"{name}: expected {what} within {timeout:g} {'sim ' if clock == 'sim' else ''}s; "
                    f"{n} message(s) arrived in {elapsed_wall:.2f} s wall"
                    + (f" / {self.now() - t0_sim:.2f} s sim" if self.use_sim_time else "")
                    + (f", none matched; last: {_fmt_msg(last)}" if n else
                       " (is the publisher running and matched? QoS?)"))
            with log.cond:
                log.cond.wait(timeout=0.05)

    def rate(self, name: str, window: float = 2.0, type: str | None = None) -> float:
        """Measured rate [Hz] over the last ``window`` seconds (probe clock: sim or wall) of a
        topic the test watches (raises otherwise, like :meth:`messages`)."""
        times = self._history(name, "rate", type).times()  # (nothing decoded)
        if len(times) < 2:
            return 0.0
        t_end = times[-1]
        ts = [t for t in times if t >= t_end - window]
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0

    def publish(self, name: str, msg: Any, wait_subscribers: int = 1, timeout: float = 10.0) -> None:
        """Publish ``msg`` on ``name`` (after waiting for ``wait_subscribers`` matches)."""
        pub = self.probe.publisher(name, self.probe._type_name_of_msg(msg))
        if wait_subscribers and not self.probe.wait_subscribers(name, wait_subscribers, timeout):
            raise GraphTestError(f"{name}: no subscriber matched within {timeout:g} s")
        pub.publish(msg)

    def publish_heading_ref(self, deg: float | None = None, rad: float | None = None) -> None:
        from mwcv_msgs.msg import HeadingReference
        from mwcv_msgs_py.contract import FRAME_MAP, HEADING_REF
        m = HeadingReference()
        m.header.stamp = self.probe.node.get_clock().now().to_msg()
        m.header.frame_id = FRAME_MAP
        m.heading_rad = float(rad if rad is not None else math.radians(deg))
        self.publish(HEADING_REF.name, m)

    def publish_goal(self, x: float, y: float, yaw: float = 0.0) -> None:
        from geometry_msgs.msg import PoseStamped
        from mwcv_msgs_py.contract import FRAME_MAP, GOAL
        from mwcv_msgs_py.conv import yaw_to_quaternion
        m = PoseStamped()
        m.header.stamp = self.probe.node.get_clock().now().to_msg()
        m.header.frame_id = FRAME_MAP
        m.pose.position.x, m.pose.position.y = float(x), float(y)
        m.pose.orientation = yaw_to_quaternion(yaw)
        self.publish(GOAL.name, m)

    # ------------------------------------------------------------------ /diagnostics
    def diagnostics(self, node: str | None = None) -> dict[str, Any]:
        """The latest ``DiagnosticStatus`` of every entry seen on /diagnostics so far, by name
        (``"<node>: <check>"``; levels ``mwcv_msgs_py.health`` OK 0 / WARN 1 / ERROR 2, as
        ``ord(status.level)``); ``node`` keeps that node's entries only. The first call starts
        collecting (call it early, e.g. right after the graph is up)."""
        from mwcv_msgs_py.health import latest
        out = latest(self.topic("/diagnostics").messages())  # the first call starts watching
        if node is not None:
            out = {n: st for n, st in out.items() if n.split(":", 1)[0] == node.lstrip("/")}
        return out

    def wait_for_diagnostic(self, name: str, level: int | Callable[[int], bool], timeout: float = 10.0,
                            message: str | None = None) -> Any:
        """Wait (wall ``timeout``) until entry ``name`` reports ``level`` (or ``level(l)`` is true)
        [and its message contains ``message``]; returns that status."""
        from mwcv_msgs_py.health import LEVEL_NAMES
        ok = level if callable(level) else (lambda lv, _want=level: lv == _want)
        want = getattr(level, "__name__", None) if callable(level) else LEVEL_NAMES.get(level, level)

        def pred(arr) -> bool:
            return any(st.name == name and ok(_level(st)) and (message is None or message in st.message)
                       for st in arr.status)

        arr = self.wait_for("/diagnostics", pred, timeout=timeout,
                            description=f"entry '{name}' at {want}" + (f" with '{message}'" if message else ""))
        return next(st for st in arr.status if st.name == name)

    def assert_diagnostics_ok(self, ignore: Iterable[str] = (), node: str | None = None, worst: int = 0) -> None:
        """Every entry's latest level is at most ``worst`` (default OK), except the entries whose
        name matches one of ``ignore`` (fnmatch patterns, e.g. ``"fusion: compass/*"``,
        ``"heading_ctrl: *"``). Raises GraphTestError listing each offending entry and message."""
        import fnmatch
        from mwcv_msgs_py.health import LEVEL_NAMES
        diags = self.diagnostics(node)
        if not diags:
            raise GraphTestError("no /diagnostics received (call g.diagnostics() early to start collecting)")
        bad = [(n, st) for n, st in sorted(diags.items())
               if _level(st) > worst and not any(fnmatch.fnmatchcase(n, pat) for pat in ignore)]
        if bad:
            raise GraphTestError("diagnostics not OK:\n" + "\n".join(
                f"  {n}: {LEVEL_NAMES.get(_level(st), _level(st))}: {st.message}" for n, st in bad))

    # ------------------------------------------------------------------ parameters
    def _fqn(self, node: str) -> str:
        try:
            return self.graph.node(node).fqn
        except KeyError:
            return node if node.startswith("/") else "/" + node

    def get_param(self, node: str, name: str, timeout: float = 10.0) -> Any:
        return self.probe.get_parameter(self._fqn(node), name, timeout)

    def set_param(self, node: str, name: str, value: Any, timeout: float = 10.0) -> tuple[bool, str]:
        """Set a parameter on a running node: (successful, reason) as the node answered."""
        return self.probe.set_parameter(self._fqn(node), name, value, timeout)

    # ------------------------------------------------------------------ processes
    def alive(self, node: str) -> bool:
        return self.orch.procs[node].alive

    def assert_alive(self, *nodes: str) -> None:
        for n in nodes or tuple(self.orch.procs):
            if not self.alive(n):
                raise GraphTestError(f"node '{n}' is not running (exit codes {self.orch.procs[n].exit_codes})"
                                     + self.orch._log_tails([n]))

    def kill(self, node: str, sig: int = signal.SIGKILL) -> None:
        self.orch.kill_node(node, sig)

    def pid(self, node: str) -> int:
        return self.orch.procs[node].popen.pid

    def check_required(self) -> None:
        """Raise :class:`NodeDied` (with the log tail) if a required node has exited."""
        self.orch._poll_processes()
        if self.orch.failed and not self._stopped:
            raise NodeDied(self.orch.stop_reason or "a required node died")

    def log(self, node: str) -> str:
        p = self.orch.procs[node].log_path
        return p.read_text(errors="replace") if p and p.exists() else ""

    def stop(self) -> dict[str, list[int]]:
        """Ordered shutdown (idempotent); returns each node's exit codes."""
        if not self._stopped:
            self._stopped = True
            self.orch.shutdown()
        return self.exit_codes

    @property
    def exit_codes(self) -> dict[str, list[int]]:
        return {n: list(p.exit_codes) for n, p in self.orch.procs.items()}

    def assert_exit_codes(self, killed: dict[str, int] | None = None) -> dict[str, list[int]]:
        """Stop the graph and check every node's exit codes with the suite's one policy
        (:func:`check_exit_codes`); ``killed``: {node: signal} the test sent. Returns the codes.

        (The former ``assert_exit_codes(allowed=(0,))`` form, a sequence of codes, is still
        accepted and means no kill: the policy, not the caller, decides what is allowed.)"""
        if killed is not None and not isinstance(killed, dict):
            killed = None
        codes = self.stop()
        logs = {n: self.log(n) for n in codes}
        problems = check_exit_codes(codes, logs, killed)
        if problems:
            raise GraphTestError("; ".join(problems) + self.orch._log_tails(sorted(
                n for n in codes if any(p.startswith(f"{n}:") for p in problems))))
        return codes


#: The rclpy 7.1 race at SIGINT (see :func:`check_exit_codes`): the text of its exception.
RCLPY_SIGINT_RACE = "Unable to convert call argument"


def _start_logs(text: str) -> list[str]:
    """A node's log (the orchestrator appends ``# start N: cmd`` before each start) per start."""
    parts, cur = [], None
    for line in text.splitlines():
        if line.startswith("# start "):
            cur = []
            parts.append(cur)
        elif cur is not None:
            cur.append(line)
    return ["\n".join(p) for p in parts]


def check_exit_codes(codes: dict[str, list[int]], logs: dict[str, str] | None = None,
                     killed: dict[str, int] | None = None) -> list[str]:
    """The suite's one exit-code policy at shutdown; returns what breaks it (empty: all fine).

    Every test checks exit codes through this (:meth:`GraphHandle.assert_exit_codes`, or
    directly with the ``exit_codes`` of an ``mwcv up`` summary and its ``logs/`` texts).

    * A node the orchestrator stopped (SIGINT, ordered shutdown) exits **0**.
    * Exception, decided once here: rclpy 7.1 sometimes raises "Unable to convert call
      argument" from ``take_message`` when SIGINT lands in the middle of a take (seen in graphs
      with and without faults), and the node exits **1** with that traceback. Exit 1 is
      accepted only when that start's log carries :data:`RCLPY_SIGINT_RACE`; any other exit 1
      (an exception at shutdown, a failed close) fails. Without ``logs`` exit 1 always fails.
    * ``killed={node: sig}``: the test (or a fault plan) sent ``sig`` to ``node``: its first
      start ended with ``-sig``; a respawned node's later starts follow the rules above.
    * Every node ran at least once and none is left without an exit code.
    """
    logs = logs or {}
    killed = dict(killed or {})
    problems = []
    for name, c in codes.items():
        per_start = _start_logs(logs.get(name, ""))
        if not c:
            problems.append(f"{name}: no exit code (never started or still running)")
            continue
        rest = list(enumerate(c))
        if name in killed:
            sig = int(killed.pop(name))
            if c[0] != -sig:
                problems.append(f"{name}: first exit code {c[0]}, expected -{sig} (killed with "
                                f"{signal.Signals(sig).name})")
            rest = rest[1:]
        for i, code in rest:
            if code == 0:
                continue
            if code == 1 and i < len(per_start) and RCLPY_SIGINT_RACE in per_start[i]:
                continue
            problems.append(f"{name}: exit code {code} at start {i + 1} (allowed: 0, or 1 with the rclpy "
                            f"SIGINT race '{RCLPY_SIGINT_RACE}' in its log)")
    for name in killed:
        problems.append(f"{name}: expected to have been killed, but it is not in the graph")
    return problems


def assert_run_exit_codes(codes: dict[str, list[int]], run_dir: str | Path,
                          killed: dict[str, int] | None = None) -> None:
    """:func:`check_exit_codes` for a run made outside the fixture (``mwcv up``, ``run_dds``):
    the codes of its summary and the node logs in ``run_dir/logs``."""
    logs = {n: p.read_text(errors="replace") for n in codes
            if (p := Path(run_dir) / "logs" / f"{n}.log").exists()}
    problems = check_exit_codes(codes, logs, killed)
    if problems:
        # the offending nodes' log tails in the message itself: a CI run's tmp folders are gone
        # by the time someone reads the failure (a hung node's stacks are there: orchestrator
        # ._dump_stacks before its SIGKILL)
        tails = "".join(f"\n--- last lines of {Path(run_dir) / 'logs' / f'{n}.log'} ---\n"
                        + "\n".join(logs[n].splitlines()[-40:])
                        for n in sorted(logs) if any(p.startswith(f"{n}:") for p in problems))
        raise GraphTestError("; ".join(problems) + f" (logs in {Path(run_dir) / 'logs'})" + tails)


def _level(status) -> int:
    """DiagnosticStatus.level (a one-byte ``bytes`` in rclpy) as an int."""
    from mwcv_msgs_py.health import level_of
    return level_of(status)


def _worker_index() -> int:
    wid = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(wid[2:]) if wid.startswith("gw") and wid[2:].isdigit() else 0


def next_domain_id() -> int:
    """A ROS domain id no other test on this machine uses at the same time.

    Decision: ids are leased machine-wide (:mod:`mwcv_bringup.launch.domains`, the same lease
    files as ``mwcv up --isolated`` and the benchmarks), so xdist workers, suites of other
    checkouts running beside this one (CI jobs, a developer's second ``make test``) and a
    developer's own runs never share a domain, without anyone choosing ranges by hand. The
    lease ends with the process, even a killed one. The search starts at
    ``MWCV_TEST_DOMAIN_BASE`` (default 2) plus a per-worker offset, so parallel workers rarely
    contend for the same file.
    """
    first = int(os.environ.get("MWCV_TEST_DOMAIN_BASE", "2"))
    return lease_domain_id(first + (_worker_index() % 8) * 12 + next(_counter))


def _build_graph(spec, tmp_path: Path, **overrides):
    from mwcv_bringup.graph import load_graph
    if isinstance(spec, (list, tuple)):
        spec = {"name": "test_graph", "nodes": list(spec)}
    if isinstance(spec, dict):
        # relative parameter files of an in-code graph are relative to the working directory
        spec = dict(spec, nodes=[dict(n, params_files=[f if str(f).startswith("pkg://") or Path(f).is_absolute()
                                                       else str(Path(f).resolve()) for f in n.get("params_files", [])])
                                 for n in spec.get("nodes", [])])
        p = tmp_path / "graph.yaml"
        p.write_text(yaml.safe_dump(spec, sort_keys=False))
        spec = p
    return load_graph(spec, {k: v for k, v in overrides.items() if v is not None})


@pytest.fixture
def mwcv_domain() -> int:
    return next_domain_id()


@pytest.fixture
def mwcv_graph(request, tmp_path_factory):
    """Factory: ``mwcv_graph(graph, *, parameters=None, remap=None, record=None, replay=None,
    replay_rate=1.0, rate=None, use_sim_time=None, ready_timeout=60.0) -> GraphHandle``.

    ``graph``: a graph YAML path, the name of a shipped graph, a dict with the YAML's content, or
    a list of node dicts. ``parameters``/``remap``: ``{node_name: {...}}`` merged into the nodes.
    ``record``: topics to record into ``<run>/bag`` (default: none). ``replay``: a bag played into
    the graph by the ``player`` node (its clock drives the graph when the graph uses sim time).
    ``rate``: sim speed of the clock source. ``faults``: a fault file (path, shipped name or dict
    with its content, :mod:`mwcv_bringup.faults.plan`): relayed topics, the plant's satellite schedule
    and the orchestrator's kill schedule, as ``mwcv up --faults``.
    """
    from mwcv_bringup.graph import NodeSpec
    from mwcv_bringup.launch.orchestrator import Orchestrator

    handles: list[GraphHandle] = []
    request.node.stash[_HANDLES] = handles

    def start(graph, *, parameters: dict | None = None, remap: dict | None = None, record: list | None = None,
              replay: str | Path | None = None, replay_rate: float = 1.0, rate: float | None = None,
              use_sim_time: bool | None = None, ready_timeout: float = 60.0, echo: bool = False,
              faults: str | Path | dict | None = None) -> GraphHandle:
        tmp = tmp_path_factory.mktemp("mwcv_graph")
        g = _build_graph(graph, tmp, use_sim_time=use_sim_time)
        g.ready_timeout_s = ready_timeout
        if rate is not None:
            for n in g.nodes:
                if n.clock_source:
                    n.parameters["realtime_factor"] = float(rate)
        if replay is not None:
            g.nodes.insert(0, NodeSpec(name="player", node="player", required=False, clock_source=g.use_sim_time,
                                       parameters={"bag": str(Path(replay).resolve()), "rate": float(replay_rate),
                                                   "clock": bool(g.use_sim_time)}))
        own = {"recorder": {}} if record else {}  # nodes the fixture adds: their parameters once added
        for name, params in (parameters or {}).items():
            (own[name] if name in own else g.node(name).parameters).update(params)
        for name, rm in (remap or {}).items():
            g.node(name).remap.update(rm)
        kills = []
        if faults is not None:
            from mwcv_bringup.faults.plan import apply_to_graph, load as load_faults
            kills = apply_to_graph(g, load_faults(faults, [n.name for n in g.nodes]))
        if record:
            # up (orchestrator.recorder_readiness) once its bag has the first message of each
            # ready topic it records: what the graph publishes after mwcv_graph() returns is recorded
            g.record = list(record)
            g.nodes.append(NodeSpec(name="recorder", node="recorder", required=True,
                                    parameters={"topics": list(record), "output": str(tmp / "run" / "bag"),
                                                **own["recorder"]}))
        orch = Orchestrator(g, tmp / "run", next_domain_id(), echo=echo, print_fn=lambda _s: None)
        orch.kill_schedule = list(kills)
        handle = GraphHandle(orch)
        handles.append(handle)
        try:
            orch.start()
        except Exception as exc:
            raise GraphTestError(f"graph '{g.name}' did not come up: {exc}") from None
        handle.probe = orch.monitor
        return handle

    yield start
    errors = []
    for h in handles:
        try:
            h.stop()
        except Exception as exc:  # keep tearing the others down
            errors.append(exc)
        for name, p in h.orch.procs.items():
            if p.alive:
                errors.append(RuntimeError(f"node {name} (pid {p.popen.pid}) survived the shutdown"))
    if errors:
        raise errors[0]


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    handles = item.stash.get(_HANDLES, None)
    if rep.failed and handles:
        for h in handles:
            for name, p in h.orch.procs.items():
                if p.log_path and p.log_path.exists():
                    tail = "\n".join(p.log_path.read_text(errors="replace").splitlines()[-40:])
                    rep.sections.append((f"mwcv node log: {name} ({p.log_path})", tail))


def pytest_configure(config):
    config.addinivalue_line("markers", "mwcv_graph: the test starts a node graph (mwcv_graph fixture)")
    if hasattr(config, "workerinput"):
        own_session()


def own_session(env: dict | None = None) -> bool:
    """Make this process (an xdist worker) the leader of a session of its own, unless
    ``MWCV_TEST_SESSION=0``; returns whether it now leads one.

    Decision (issue 18, suite13): with the kernel's autogroup scheduling on (Linux's default on
    desktops and this machine: ``/proc/sys/kernel/sched_autogroup_enabled`` 1, ``/proc/<pid>/autogroup``)
    CPU is shared fairly between *sessions* first, and nice counts only inside one. Every node a
    test starts is a session of its own (``start_new_session``, ``os.setsid`` in a forked one:
    the orchestrator signals its process group), while pytest's controller and all its workers
    were one session: a worker's probe thread (what the test takes in), its orchestrator (kill
    schedules, respawns) and the unit tests of the other workers shared one session's share
    against one share per node, so a loaded machine starved the test processes first (the probe
    of the NaN test took 0 of 401 relayed IMU samples while the fusion took them, docs/testing.md).
    Each worker its own session: one share per worker, as a node has. Ctrl-C at a terminal now
    reaches the controller alone, which ends its workers (xdist's teardown, a SIGKILL after 10 s);
    their nodes end with them (PR_SET_PDEATHSIG)."""
    env = os.environ if env is None else env
    if env.get("MWCV_TEST_SESSION", "1").strip() == "0":
        return False
    try:
        os.setsid()
    except OSError:  # already a process group leader (its own session, or a group of its own)
        return os.getsid(0) == os.getpid()
    return True


_sessions = [0]  # pytest sessions open in this process (pytester's in-process runs nest one)


def pytest_sessionstart(session):
    _sessions[0] += 1


@pytest.hookimpl(tryfirst=True)
def pytest_sessionfinish(session):
    """End this process's preload zygote (:mod:`mwcv_bringup.launch.preload`) and wait for it
    when the process's outermost session ends, not at the interpreter's exit.

    Decision (issue 18, suite12): its close is where its forked nodes' CPU reaches this
    process's ``RUSAGE_CHILDREN`` (the zygote reaped them), and so ``/usr/bin/time`` of a suite.
    At exit (atexit) an xdist worker is not sure to get there: the controller SIGKILLs a worker
    that has not exited 10 s after it was told to (execnet ``Group.terminate(EXIT_TIMEOUT)``),
    and the zygote then dies of its PDEATHSIG, unwaited, with the CPU of every node it forked.
    Here, first among the session-finish hooks, it is before the worker reports that it has
    finished. A nested session (pytester in-process) leaves it to the outer one."""
    _sessions[0] -= 1
    if _sessions[0] <= 0:
        from mwcv_bringup.launch import preload
        preload.close_shared()
