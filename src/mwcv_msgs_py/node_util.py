"""Small helpers shared by every node: the parameter table and the Jazzy ``main`` pattern.

Each node keeps its defaults once, in a table of :class:`Param` (name, default, unit,
description, range). :func:`declare_all` turns the table into ``declare_parameter`` calls with
descriptors, so an out-of-range value from a YAML file or ``-p`` is rejected by rclpy itself, and
the node's ``params/*.yaml`` is checked against the table by a test.
"""
from __future__ import annotations

import faulthandler
import math
import os
import sys
import threading
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node

from .param_table import Param  # noqa: F401  (re-exported: nodes import Param from here)
from .signals import STACKS_SIGNAL, StopFlag, install_stack_dump, release, signal_name, stop_flag  # noqa: F401


def descriptor(p: Param) -> ParameterDescriptor:
    """The ROS descriptor of a table row: description with its unit, read-only flag, range."""
    d = ParameterDescriptor(description=f"{p.description} [{p.unit}]" if p.unit else p.description,
                            read_only=p.read_only)
    if p.lo is not None or p.hi is not None:
        lo = -math.inf if p.lo is None else p.lo
        hi = math.inf if p.hi is None else p.hi
        if isinstance(p.default, bool):
            pass
        elif isinstance(p.default, int):
            d.integer_range = [IntegerRange(from_value=int(max(lo, -2**62)), to_value=int(min(hi, 2**62)), step=0)]
        elif isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def subscribe_latched(node: Node, msg_type, topic, callback: Callable, remember: int = 16) -> list:
    """Subscribe a latched contract topic so that *both* kinds of publisher reach ``callback``.

    A TRANSIENT_LOCAL subscription gets the last sample of a latched publisher when it (or the
    publisher) starts late (a restarted planner gets the goal), but DDS never matches it with a
    VOLATILE publisher (RViz2's "2D Goal Pose", ``ros2 topic pub`` by default). A VOLATILE
    subscription matches both but gets no history. So there are two, and a message from a
    latched publisher, which arrives on both, is passed on once: the last ``remember`` messages
    are kept and an equal one (same header stamp and content) is dropped. Consequence: publishing
    the very same message (same stamp) twice is one message.
    """
    from collections import deque

    from .qos import profile, volatile

    seen: deque = deque(maxlen=remember)

    def cb(msg) -> None:
        for old in seen:
            if old == msg:
                return
        seen.append(msg)
        callback(msg)

    name = topic.rel if hasattr(topic, "rel") else topic
    return [node.create_subscription(msg_type, name, cb, profile(topic)),
            node.create_subscription(msg_type, name, cb, volatile(topic))]


class ParamError(RuntimeError):
    """A parameter value was rejected at start-up."""


def take_node(node: Node, suffix: str = "take") -> Node:
    """A hidden helper node (``_<name>_<suffix>``) in ``node``'s context that no executor spins:
    its subscriptions are polled with :func:`take_all` on the owner's timer, with no executor
    callback per message.

    Decision (issue 18): a 1000 Hz raw Odometry cost the subscribing process 86-88 us of CPU per
    message through EventsExecutor callbacks and 34-36 us taken on a 50 Hz timer (its DDS threads
    included; /proc/<pid>/stat over 8 s, A B A B at load 2-4; docs/orchestration.md). For nodes
    that need a topic's messages at their own pace, not at its rate (the recorder, the planner's
    100 Hz pose read by its 20 Hz follower). Not for a control path: a message waits up to the
    poll period."""
    return Node(f"_{node.get_name()}_{suffix}", namespace=node.get_namespace(), context=node.context,
                use_global_arguments=False, start_parameter_services=False, enable_rosout=False)


def take_all(sub) -> list:
    """Every message queued on ``sub`` (a :func:`take_node` subscription), oldest first: the
    serialized bytes for a ``raw=True`` subscription, else the messages. The queue holds the
    subscription's QoS depth (KEEP_LAST drops the oldest beyond it)."""
    out = []
    with sub.handle:
        take = sub.handle.take_message
        while (got := take(sub.msg_type, sub.raw)) is not None:
            out.append(got[0])
    return out


def never_called(_msg) -> None:
    """The callback of a :func:`take_node` subscription (its node is in no executor)."""


def declare_all(node: Node, table: Sequence[Param]) -> dict[str, Any]:
    """Declare every parameter of ``table``; returns name -> value. Raises ParamError clearly."""
    values: dict[str, Any] = {}
    for p in table:
        try:
            values[p.name] = node.declare_parameter(p.name, p.default, descriptor(p)).value
        except Exception as exc:  # rclpy raises InvalidParameterValueException & co.
            rng = f" (allowed range [{p.lo}, {p.hi}])" if (p.lo is not None or p.hi is not None) else ""
            raise ParamError(f"parameter '{p.name}' of node '{node.get_name()}' rejected{rng}: {exc}") from exc
    return values


#: Executors :func:`run` can spin a node with; ``MWCV_EXECUTOR`` (environment) picks one.
#:
#: Decision (issue 9): ``events`` (rclpy.experimental.EventsExecutor) is the default.
#: ``python -m mwcv_bringup.bench.executor`` (``mwcv bench --only graph.executors``) runs a node
#: of our pattern (use_sim_time, 100 Hz timer on /clock, 200 Hz IMU + 100 Hz odometry
#: subscriptions) under each executor in turn; 2-core machine, 8 s windows x 3, medians:
#: EventsExecutor 213 us of CPU per callback against 470 us (ratio 0.45), IMU->echo latency p50
#: 1.0 ms against 3.3 ms and p99 5.3 against 30 ms, no loss (single lost 3 %), timer ticks 99.9 %
#: of the /clock rate (single 93 %); parameter services and SIGINT (exit 0 in 0.2-0.3 s, driven
#: by spin_once, see :func:`spin`) correct with both. MultiThreadedExecutor: 3.9x the CPU and
#: 68 % loss: never the default. The mission graph (``python -m mwcv_bringup.bench.scale executors``,
#: ``graph.mission_cpu``; 5 nodes with the recorder, 12 sim s windows, A B A B at load 6-8):
#: 0.67 CPU s per sim s against 1.37 (ratio 0.49 pair by pair; recorder 0.23, heading_ctrl 0.51,
#: plant 0.56, planner 0.58, fusion 0.70), and 0.985x real time reached against 0.92x.
#: ``MWCV_EXECUTOR=single`` goes back to SingleThreadedExecutor for every node of a graph.
EXECUTORS = ("events", "single", "multi")
DEFAULT_EXECUTOR = "events"
EXECUTOR_ENV = "MWCV_EXECUTOR"


def executor_kind(kind: str | None = None) -> str:
    """The executor to use: ``kind``, else ``$MWCV_EXECUTOR``, else :data:`DEFAULT_EXECUTOR`."""
    k = (kind or os.environ.get(EXECUTOR_ENV) or DEFAULT_EXECUTOR).strip().lower()
    if k not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={k!r}: unknown executor (known: {', '.join(EXECUTORS)})")
    return k


def make_executor(kind: str | None = None, context=None):
    k = executor_kind(kind)
    if k == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if k == "multi":
        return MultiThreadedExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin(executor, stop: StopFlag, context=None) -> None:
    """Spin until ``stop`` is set (SIGINT/SIGTERM) or the context shuts down (any executor)."""
    ok = (lambda: context.ok()) if context is not None else rclpy.ok
    while not stop.is_set() and ok():
        executor.spin_once(timeout_sec=0.05)


#: ``MWCV_HANG_DUMP_S=<s>`` (environment): a node process that has not exited ``<s>`` wall
#: seconds after its stop was asked for (SIGINT/SIGTERM), or after :func:`run` returned, writes
#: the Python stacks of all its threads to stderr (its log), every ``<s>`` s until it exits
#: (or until the interpreter's own finalisation disables faulthandler), and SIGUSR1 writes them at
#: any time (:mod:`faulthandler`; py-spy is not installed here). For diagnosing a node the
#: orchestrator has to SIGKILL at shutdown; off by default (no thread, no timer).
#:
#: SIGUSR1 is registered in every node (no cost until it comes): the orchestrator sends it to a
#: node that is still running after SIGINT and SIGTERM, just before its SIGKILL, so the log of
#: every hung exit holds the stacks where it hung (``Orchestrator._stop_group``), also in CI runs
#: nobody set the variable for.
HANG_DUMP_ENV = "MWCV_HANG_DUMP_S"


def _hang_dump_s() -> float | None:
    v = os.environ.get(HANG_DUMP_ENV, "").strip()
    try:
        return float(v) if v and float(v) > 0 else None
    except ValueError:
        return None


def run(make_node: Callable[[], Node], args: list[str] | None = None, executor: str | None = None) -> int:
    """init, spin until SIGINT/SIGTERM, clean shutdown; returns the process exit code.

    ``executor`` (else ``$MWCV_EXECUTOR``, else :data:`DEFAULT_EXECUTOR`): ``events``,
    ``single`` or ``multi``. A signal during construction ends the node right after it (see
    :mod:`mwcv_msgs_py.signals`).
    """
    from rclpy.signals import SignalHandlerOptions
    stop = stop_flag()  # the CLI installed it before the node's imports; else now
    dump_s = _hang_dump_s()
    install_stack_dump()  # (the CLI did it already for `mwcv node`; again for a direct run())
    if dump_s is not None:
        def arm(ev=stop.event) -> None:  # also when the hang is inside spin, before `finally`
            ev.wait()
            faulthandler.dump_traceback_later(dump_s, repeat=True)
        threading.Thread(target=arm, name="hang-dump", daemon=True).start()
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = ex = None
    code = 0
    try:
        kind = executor_kind(executor)
        if stop.is_set():  # stopped before it was built: nothing to build or to close
            print(f"{signal_name(stop.signum)} before the node was built: not started", file=sys.stderr)
            return 0
        node = make_node()
        ex = make_executor(kind)
        ex.add_node(node)
        spin(ex, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if dump_s is not None:
            faulthandler.dump_traceback_later(dump_s, repeat=True)  # (re)armed: the stop is under way
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
        # The executor lets go of the node before either is torn down (rclpy 7.1 EventsExecutor,
        # segfaults at exit about once in 700 node runs on CI-like loads; upstream
        # ros2/rclpy#1644 is the same family): its destructor after destroy_node() called into a
        # destroyed QoS event handler, and destroy_node() after its shutdown() crashed in the
        # wake() it sends the node's executor. So: the node leaves the executor (remove_node,
        # and the node's weak reference is cleared: destroy_node wakes nobody), then the
        # executor shuts down, then the node is destroyed.
        if ex is not None:
            if node is not None:
                node.executor = None
            ex.shutdown(timeout_sec=1.0)
            del ex
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        release()
        if dump_s is not None:  # re-armed, not cancelled: a hang after run() (the interpreter's
            # exit: non-daemon threads joined, atexit, module teardown) dumps too, until
            # faulthandler itself is finalised
            faulthandler.dump_traceback_later(dump_s, repeat=True)
    return code
