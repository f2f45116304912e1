"""SIGINT/SIGTERM as a stop flag for the node processes (pure: no rclpy import, so the CLI can
install it before the heavy imports of a node).

Decision: a node process takes the two signals itself, as early as it can, instead of through
rclpy's handlers (``rclpy.init`` is called with ``SignalHandlerOptions.NO``, see
:func:`mwcv_msgs_py.node_util.run`). Measured with rclpy 7.1 on a loaded machine (load 18):

* a SIGINT that arrived after ``rclpy.init`` but before spinning (a node still constructing,
  seconds under load) was lost: the node spun on, ignoring it, until the orchestrator escalated
  to SIGTERM/SIGKILL (5 of 5 times with a SIGINT 2-6 s after the start);
* EventsExecutor does not return from ``spin()`` on a signal, and a KeyboardInterrupt raised in
  a callback is caught and logged by the executor, which goes on; raised inside a ``take`` it
  became "Unable to convert call argument" and exit 1.

So a signal only sets this flag, whenever it comes; a node whose flag is set before it is built
is not built, and :func:`mwcv_msgs_py.node_util.spin` loops ``spin_once`` until the flag is set.
Only the main thread can install it (elsewhere :func:`stop_flag` returns a flag no signal sets).
"""
from __future__ import annotations

import faulthandler
import signal
import sys
import threading


class StopFlag:
    """Set by SIGINT or SIGTERM once installed; :meth:`restore` puts the previous handlers back."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        self._prev: dict = {}
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._prev[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, _frame) -> None:
        self.signum = signum
        self.event.set()

    def is_set(self) -> bool:
        return self.event.is_set()

    def restore(self) -> None:
        for sig, h in self._prev.items():
            signal.signal(sig, h)
        self._prev.clear()


_FLAG: StopFlag | None = None


def signal_name(signum: int | None) -> str:
    """'SIGINT' for 2 (a signal's name; 'a signal' when unknown)."""
    try:
        return signal.Signals(signum).name
    except (TypeError, ValueError):
        return "a signal"


def stop_flag() -> StopFlag:
    """The process's stop flag, installed on the first call (idempotent)."""
    global _FLAG
    if _FLAG is None:
        _FLAG = StopFlag()
    return _FLAG


def release() -> None:
    """Restore the handlers that were there before :func:`stop_flag` and forget the flag."""
    global _FLAG
    if _FLAG is not None:
        _FLAG.restore()
        _FLAG = None


#: The signal on which a node process writes every thread's Python stack to its stderr (its
#: log) and goes on: installed by the CLI before a node's imports (:func:`install_stack_dump`)
#: and again by :func:`mwcv_msgs_py.node_util.run`; the orchestrator sends it to a node that is
#: not ready in time (``mwcv_bringup.launch.hang.report``) or still running after SIGINT and
#: SIGTERM, just before its SIGKILL.
STACKS_SIGNAL = signal.SIGUSR1


def install_stack_dump() -> None:
    """SIGUSR1 writes every thread's Python stack to stderr (the standard library's
    ``faulthandler``: it works while the main thread is blocked in C, e.g. inside the DDS
    participant's creation); idempotent."""
    faulthandler.register(STACKS_SIGNAL, file=sys.stderr, all_threads=True, chain=False)


def end_process(code: int) -> None:
    """End a node process now, with ``code``, without the interpreter's finalisation.

    Decision (a plant segfaulted in a loaded fresh-clone run, 2026-12-18, load 15-18:
    ``test_killing_a_required_node_ends_mwcv_up_cleanly_with_a_finalised_bag``, exit -11,
    faulthandler: "Current thread ... Garbage-collecting, <no Python frame>", the main thread
    alone): by the time a node's ``main`` returns, :func:`mwcv_msgs_py.node_util.run` has closed
    the node (bags finalised, files flushed), shut its executor down, destroyed the node and the
    rcl context; every thread a node starts is a daemon. What is left for ``sys.exit`` is the
    interpreter's finalisation: the last garbage collection and module teardown, which free the
    Python wrappers of already destroyed rclpy/rmw objects. No Python frame on the crashing
    thread means the crash was there, after ``main`` had returned (a crash inside ``run``'s
    teardown shows its frames, as the two earlier ones did: rclpy 7.1's EventsExecutor, the
    ros2/rclpy#1644 family; about once in 700 node runs on loaded machines). Nothing in that
    finalisation is ours, and it only can lose the exit code; so a node process skips it
    (``os._exit``) after flushing what finalisation would have flushed: Python's streams and
    ``logging`` (the only ``atexit`` callback a node process registers, checked for the plant,
    fusion, heading_ctrl, planner and recorder modules), then C stdio (rcutils and Fast DDS
    write there).
    """
    import ctypes
    import logging
    import os
    logging.shutdown()
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more to say there
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
    os._exit(int(code) & 0xFF)
