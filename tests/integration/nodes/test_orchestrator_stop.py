"""The orchestrator's ordered shutdown: SIGINT, then SIGTERM after ``sigint_timeout_s``, then
SIGKILL after ``sigterm_timeout_s``, to each node's whole process group. The "nodes" here are
small Python processes that ignore SIGINT (and SIGTERM): no ROS node misbehaves on purpose, so
only stand-ins show what the escalation does with one that does.

Evidence channels (decision, from a diagnosed flake): each stand-in writes the signals it
handles to its own events file, one ``os.write`` per line on an O_APPEND descriptor, never to
its stdout. The first version parsed the node log, which the stand-in shares with its child
(same process group, same pipe): under load the child is still importing ``site`` when the
group's SIGINT arrives, and its "Fatal Python error: ... KeyboardInterrupt" report, written
unbuffered in pieces, landed in the middle of the "GOT SIGINT" line (seen: ``Fatal Python
error: GOT SIGINT at ...``), so the parser missed a SIGINT that was delivered and handled
(failed in 2 of 4 suite runs and 1 of 8 runs of this file with ``-n 2``). The stand-ins'
signal masks at READY were clear (SigBlk 0, SIGINT caught), and every test process spawns from
its main thread, so neither a blocked SIGINT nor PR_SET_PDEATHSIG played a part. With the events
file: 20 of 20 runs passed with ``-n 2`` beside two busy loops (load 8-14), the child's report
being in 13 of the 30 node logs of each 10 runs.

The signals the orchestrator sent, and when, are taken on the sender's side (``os.killpg``
wrapped in this process): the waits between stages are lower bounds there by construction (the
next stage is sent only after its deadline), so load can lengthen them but never fail the check."""
from __future__ import annotations

import os
import re
import signal
import sys
import textwrap
import time

import pytest

import mwcv_bringup.launch.orchestrator as orchestrator
from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.launch.orchestrator import Orchestrator
from mwcv_bringup.testing import next_domain_id

pytestmark = pytest.mark.integration
SIGINT_S, SIGTERM_S = 1.0, 1.0
READY_TIMEOUT_S = 60.0  # three Python start-ups on a loaded 2-core machine

STAND_IN = textwrap.dedent("""
    import os, signal, subprocess, sys, time
    ignore = sys.argv[1].split(",") if sys.argv[1] else []
    events = os.open(sys.argv[2], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    def event(line):
        os.write(events, (line + "\\n").encode())  # one write per line: never interleaved
    def note(sig, _frame):
        event("GOT " + signal.Signals(sig).name)
        if signal.Signals(sig).name in ignore:
            return
        if sig == signal.SIGINT:
            sys.exit(0)  # a clean stop, like a node's
        signal.signal(sig, signal.SIG_DFL)  # SIGTERM: die of it (exit code -15)
        os.kill(os.getpid(), sig)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, note)
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])  # same process group
    event("READY child=%d" % child.pid)
    while True:
        time.sleep(0.05)
""")


class _StandIns(Orchestrator):
    """Runs the stand-in script (args[0] = the signals it ignores) instead of a ROS node."""

    def command(self, spec):
        return [sys.executable, "-c", STAND_IN, spec.args[0], str(self.log_dir / f"{spec.name}.events")]


def _events(path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


def test_shutdown_escalates_sigint_sigterm_sigkill_to_the_process_group(tmp_path, monkeypatch):
    sent: list[tuple[int, int, float]] = []  # (process group, signal, time.monotonic() at sending)
    killpg = os.killpg

    def recording_killpg(pgid, sig):
        sent.append((pgid, int(sig), time.monotonic()))
        killpg(pgid, sig)

    monkeypatch.setattr(orchestrator.os, "killpg", recording_killpg)
    g = Graph(name="stop", nodes=[NodeSpec(name="polite", node="stand_in", args=[""]),
                                  NodeSpec(name="ignores_int", node="stand_in", args=["SIGINT"]),
                                  NodeSpec(name="ignores_both", node="stand_in", args=["SIGINT,SIGTERM"])])
    orch = _StandIns(g, tmp_path / "run", next_domain_id(), echo=False, print_fn=lambda _s: None,
                     sigint_timeout_s=SIGINT_S, sigterm_timeout_s=SIGTERM_S)
    events = {n: orch.log_dir / f"{n}.events" for n in orch.procs}
    orch.start()
    try:
        children = {}
        for name in orch.procs:  # wait until each stand-in has installed its handlers
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not children.get(name) and time.monotonic() < deadline:
                m = re.search(r"^READY child=(\d+)$", "\n".join(_events(events[name])), re.M)
                children[name] = int(m.group(1)) if m else None
                time.sleep(0.05)
            assert children[name], (f"stand-in {name} not ready after {READY_TIMEOUT_S:g} s "
                                    f"(no READY in {events[name]})" + orch._log_tails([name]))
        pgids = {n: p.popen.pid for n, p in orch.procs.items()}
    finally:
        codes = orch.shutdown()
    # the exit codes tell which signal ended each process
    assert codes == {"polite": [0], "ignores_int": [-signal.SIGTERM], "ignores_both": [-signal.SIGKILL]}, codes
    # what each one handled, in order (SIGKILL cannot be seen)
    got = {n: [e for e in _events(events[n]) if e.startswith("GOT ")] for n in orch.procs}
    assert got == {"polite": ["GOT SIGINT"], "ignores_int": ["GOT SIGINT", "GOT SIGTERM"],
                   "ignores_both": ["GOT SIGINT", "GOT SIGTERM"]}, got
    # the whole group went: the stand-ins' own children too (they got the same signals; one
    # that is still exiting, or dead but not yet reaped by init, counts as gone)
    for n, pid in children.items():
        deadline = time.monotonic() + 30.0
        while _running(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(pid), f"{n}'s child {pid} survived the shutdown (signals went to the pid, not the group?)"
    # what the orchestrator sent, to each whole process group, in order; each stage waited its
    # timeout before the next (sender side: a lower bound by construction)
    by_group = {n: [(s, t) for pg, s, t in sent if pg == pgids[n]] for n in orch.procs}
    assert {n: [s for s, _ in v] for n, v in by_group.items()} == {
        "polite": [signal.SIGINT], "ignores_int": [signal.SIGINT, signal.SIGTERM],
        "ignores_both": [signal.SIGINT, signal.SIGTERM, signal.SIGKILL]}, (sent, pgids)
    for n, waits in (("ignores_int", (SIGINT_S,)), ("ignores_both", (SIGINT_S, SIGTERM_S))):
        times = [t for _, t in by_group[n]]
        for stage, (wait, t0, t1) in enumerate(zip(waits, times, times[1:])):
            assert t1 - t0 >= wait, f"{n}: stage {stage + 2} sent {t1 - t0:.3f} s after stage {stage + 1}, " \
                                    f"before its {wait:g} s timeout"


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
