"""What a node that never became ready was doing: the report a readiness timeout adds.

Decision (2026-12-18, issue 18): two fresh-clone ``make test`` runs at ``-n 3`` failed with
``not ready after 60 s: fusion (no message on /localization/status)`` and nothing else: the
fusion's log held only its start line, which is also what a healthy fusion's log holds (it logs
nothing until something goes wrong), so the failure could not tell a process stuck in its DDS
participant's creation from one that ran without inputs. Now every node process (``mwcv node``)
dumps the Python stack of each of its threads on SIGUSR1 (:func:`mwcv_msgs_py.signals.install_stack_dump`, the
standard library's ``faulthandler``, into its stderr, i.e. its log), and on a readiness timeout
the orchestrator asks each node that is not ready for it and adds, per node (:func:`report`):

* alive or not, its state and kernel wait channel (``/proc/<pid>/status``, ``wchan``) and the CPU
  seconds it used (blocked, or busy?);
* whether the orchestrator's probe sees it in the ROS graph (its participant was created and
  discovered) and how many publishers of its ready topic it sees (its constructor got that far);
* the phase those imply, in one line (which the stack then shows in detail).

The node's own log tail, with the stack, follows in the error (``Orchestrator._log_tails``).
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from mwcv_msgs_py.signals import STACKS_SIGNAL

_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler installed for ``sig`` (``SigCgt`` of
    ``/proc/<pid>/status``): a signal it does not catch may end it (SIGUSR1's default action)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (int(sig) - 1) & 1)
    except (OSError, ValueError):
        pass
    return False


def _proc_facts(pid: int) -> str:
    try:
        status = dict(line.split(":\t", 1) for line in open(f"/proc/{pid}/status").read().splitlines()
                      if ":\t" in line)
        stat = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        wchan = open(f"/proc/{pid}/wchan").read().strip() or "-"
    except OSError as exc:
        return f"/proc/{pid} unreadable ({exc.strerror})"
    cpu = (int(stat[11]) + int(stat[12])) / _CLK_TCK  # utime + stime (fields 14, 15)
    return (f"state {status.get('State', '?').strip()}, wchan {wchan}, {status.get('Threads', '?').strip()} "
            f"threads, {cpu:.1f} CPU s")


def _phase(alive: bool, in_graph: bool | None, publishers: int | None) -> str:
    if not alive:
        return "the process has exited"
    if in_graph is None:
        return "the ROS graph could not be read"
    if not in_graph:
        return ("its node is not in the ROS graph: still importing, or stuck in rclpy.init / its DDS "
                "participant's creation, or its participant is not discovered (see the stack)")
    if not publishers:
        return ("in the ROS graph but no publisher of its ready topic: its constructor has not got there, or it "
                "does not publish that topic (see the stack)")
    return "its ready topic's publisher is discovered but nothing arrived: the node runs but has not published (inputs?)"


def report(procs, probe, ask_stack: bool = True, settle_s: float = 1.0) -> str:
    """One block per not-ready node of ``procs`` (the orchestrator's :class:`Proc` objects):
    its process facts, whether ``probe`` sees it, the phase. With ``ask_stack`` each live one is
    sent SIGUSR1 first and given ``settle_s`` to write its stack into its log."""
    procs = list(procs)
    asked = False
    for p in procs:
        # only to a process that catches it (a node not yet past the CLI's start: SIGUSR1 would end it)
        if ask_stack and p.popen is not None and p.popen.poll() is None and catches(p.popen.pid, STACKS_SIGNAL):
            try:
                os.kill(p.popen.pid, STACKS_SIGNAL)
                asked = True
            except ProcessLookupError:
                pass
    names: set[str] | None
    try:
        names = {n.lstrip("/") for n, ns in probe.node.get_node_names_and_namespaces()} if probe else None
    except Exception:  # noqa: BLE001 - a diagnosis must not hide the timeout it explains
        names = None
    if asked:
        time.sleep(settle_s)
    lines = []
    for p in procs:
        pid = p.popen.pid if p.popen is not None else None
        alive = p.popen is not None and p.popen.poll() is None
        in_graph = None if names is None else p.spec.name in names
        pubs = None
        if probe is not None and p.spec.ready_topic:
            try:
                pubs = probe.node.count_publishers(p.spec.ready_topic)
            except Exception:  # noqa: BLE001
                pubs = None
        facts = _proc_facts(pid) if alive else f"exit code {p.popen.poll() if p.popen else None}"
        lines.append(f"\n--- {p.spec.name} (pid {pid}): {facts}; in the ROS graph: "
                     f"{'?' if in_graph is None else 'yes' if in_graph else 'no'}; publishers of "
                     f"{p.spec.ready_topic}: {'?' if pubs is None else pubs} -> {_phase(alive, in_graph, pubs)}"
                     + ("; its Python stack is in its log below (SIGUSR1)" if alive and ask_stack else ""))
    return "".join(lines)


__all__ = ["catches", "report"]


_EXIT_DUMP: list = []  # the open file of arm_exit_dump (kept until the process ends)


def arm_exit_dump(path: Path, after_s: float = 20.0) -> None:
    """If this process is still alive ``after_s`` wall seconds from now, write the Python stacks
    of all its threads into ``path`` (and again every ``after_s`` s); ``path`` is removed at a
    normal exit.

    Decision (issue 18, suite12): once, at load 16-18 with the preload zygote, ``mwcv up`` (the
    kill test of ``test_faults.py``) did not exit within the test's 150 s after it had written
    its report, and the test's timeout SIGKILL left nothing that said where it hung (the exit:
    non-daemon threads, atexit handlers such as the zygote's close, module teardown). ``mwcv up``
    arms this when its run is done (``<run>/logs/exit_stacks.txt``). The cleanup is registered
    at import, before any atexit handler of a graph, so it runs after them (atexit is last in,
    first out): a hang in one of them is dumped before it could be removed."""
    import faulthandler
    f = open(path, "w")
    _EXIT_DUMP.append((f, Path(path)))
    faulthandler.dump_traceback_later(after_s, repeat=True, file=f)


def _remove_exit_dump() -> None:
    import faulthandler
    for f, path in _EXIT_DUMP:
        faulthandler.cancel_dump_traceback_later()
        f.close()
        try:
            if path.stat().st_size == 0:
                path.unlink()
        except OSError:
            pass


import atexit  # noqa: E402  (registered at import: see arm_exit_dump)
atexit.register(_remove_exit_dump)
