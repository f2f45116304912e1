"""The orchestrator's ordered shutdown: SIGINT, then SIGTERM after ``sigint_timeout_s``, then
SIGKILL after ``sigterm_timeout_s``, to each node's whole process group. The "nodes" here are
small Python processes that ignore SIGINT (and SIGTERM): no ROS node misbehaves on purpose, so
only stand-ins show what the escalation does with one that does. Each writes the signals it
receives, with CLOCK_MONOTONIC (one clock for all processes), into its log."""
from __future__ import annotations

import os
import re
import signal
import sys
import textwrap
import time

import pytest

from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.orchestrator import Orchestrator
from mwcv_bringup.testing import next_domain_id

pytestmark = pytest.mark.integration
SIGINT_S, SIGTERM_S = 1.0, 1.0

STAND_IN = textwrap.dedent("""
    import os, signal, subprocess, sys, time
    ignore = sys.argv[1].split(",") if sys.argv[1] else []
    def note(sig, _frame):
        print("GOT %s at %.3f" % (signal.Signals(sig).name, time.monotonic()), flush=True)
        if signal.Signals(sig).name in ignore:
            return
        if sig == signal.SIGINT:
            sys.exit(0)  # a clean stop, like a node's
        signal.signal(sig, signal.SIG_DFL)  # SIGTERM: die of it (exit code -15)
        os.kill(os.getpid(), sig)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, note)
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])  # same process group
    print("READY child=%d" % child.pid, flush=True)
    while True:
        time.sleep(0.05)
""")


class _StandIns(Orchestrator):
    """Runs the stand-in script (node name = which signals it ignores) instead of a ROS node."""

    def command(self, spec):
        return [sys.executable, "-c", STAND_IN, spec.args[0]]


def _events(log: str) -> list[tuple[str, float]]:
    return [(m.group(1), float(m.group(2))) for m in re.finditer(r"^GOT (\w+) at ([\d.]+)", log, re.M)]


def test_shutdown_escalates_sigint_sigterm_sigkill_to_the_process_group(tmp_path):
    g = Graph(name="stop", nodes=[NodeSpec(name="polite", node="stand_in", args=[""]),
                                  NodeSpec(name="ignores_int", node="stand_in", args=["SIGINT"]),
                                  NodeSpec(name="ignores_both", node="stand_in", args=["SIGINT,SIGTERM"])])
    orch = _StandIns(g, tmp_path / "run", next_domain_id(), echo=False, print_fn=lambda _s: None,
                     sigint_timeout_s=SIGINT_S, sigterm_timeout_s=SIGTERM_S)
    orch.start()
    try:
        logs = {}
        for name, p in orch.procs.items():  # wait until each stand-in has installed its handlers
            for _ in range(600):
                logs[name] = p.log_path.read_text()
                if re.search(r"^READY child=\d+", logs[name], re.M):
                    break
                time.sleep(0.05)
            assert re.search(r"^READY child=\d+", logs[name], re.M), (name, logs[name])
        children = {n: int(re.search(r"^READY child=(\d+)", logs[n], re.M).group(1)) for n in orch.procs}
    finally:
        codes = orch.shutdown()
    logs = {n: p.log_path.read_text() for n, p in orch.procs.items()}
    ev = {n: _events(logs[n]) for n in orch.procs}
    # the exit codes tell which signal ended each process
    assert codes == {"polite": [0], "ignores_int": [-signal.SIGTERM], "ignores_both": [-signal.SIGKILL]}, codes
    # what each one received, in order, and that each stage waited its timeout (a lower bound on
    # the wall clock: load can only make it longer)
    assert [s for s, _ in ev["polite"]] == ["SIGINT"]
    assert [s for s, _ in ev["ignores_int"]] == ["SIGINT", "SIGTERM"]
    assert [s for s, _ in ev["ignores_both"]] == ["SIGINT", "SIGTERM"]  # SIGKILL cannot be seen
    for n in ("ignores_int", "ignores_both"):
        (_, t_int), (_, t_term) = ev[n]
        assert t_term - t_int >= SIGINT_S - 0.05, (n, t_int, t_term)
    # the whole group went: the stand-ins' own children too (they got the same signals; one
    # that is still exiting, or dead but not yet reaped by init, counts as gone)
    for n, pid in children.items():
        deadline = time.monotonic() + 10.0
        while _running(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(pid), f"{n}'s child {pid} survived the shutdown"


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
