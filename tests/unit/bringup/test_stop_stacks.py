"""A node that hangs in its exit leaves its Python stacks in its log before the orchestrator's
SIGKILL (issue 18: ``ctrl_scenario`` exited -9 in a CI run, its log silent about where it hung):
the orchestrator sends SIGUSR1, which ``node_util.run`` registers with faulthandler, to each node
still running after SIGINT and SIGTERM, and only to those that catch it (its default action
would end a process that does not, with another exit code than the SIGKILL's)."""
import signal
import sys
import textwrap
import time

from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.launch.orchestrator import Orchestrator

STAND_IN = textwrap.dedent("""
    import faulthandler, signal, sys, time
    if sys.argv[1] == "dumps":
        faulthandler.register(signal.SIGUSR1, all_threads=True)  # as mwcv_msgs_py.node_util.run does
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: None)  # a node stuck in its teardown: neither ends it

    def hung_in_teardown():
        print("READY", flush=True)
        while True:
            time.sleep(0.05)

    hung_in_teardown()
""")


class _StandIns(Orchestrator):
    def command(self, spec):
        return [sys.executable, "-c", STAND_IN, spec.args[0]]


def test_a_hung_node_gets_asked_for_its_stacks_before_the_sigkill(tmp_path):
    g = Graph(name="hung", nodes=[NodeSpec(name="dumps", node="stand_in", args=["dumps"]),
                                  NodeSpec(name="plain", node="stand_in", args=["plain"])])
    said = []
    orch = _StandIns(g, tmp_path / "run", 0, echo=False, print_fn=said.append,
                     sigint_timeout_s=0.3, sigterm_timeout_s=0.3)
    orch.log_dir.mkdir(parents=True)
    for p in orch.procs.values():
        orch._spawn(p)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not all(
            "READY" in p.log_path.read_text().splitlines()[1:] for p in orch.procs.values()):
        time.sleep(0.05)
    codes = orch.shutdown()
    assert codes == {"dumps": [-signal.SIGKILL], "plain": [-signal.SIGKILL]}, codes  # not -SIGUSR1
    dumps = orch.procs["dumps"].log_path.read_text()
    assert "most recent call first" in dumps and "hung_in_teardown" in dumps, dumps[-2000:]
    assert "most recent call first" not in orch.procs["plain"].log_path.read_text()
    assert any("dumps: Python stacks requested" in s for s in said), said
