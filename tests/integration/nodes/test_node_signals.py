"""How a node process (``mwcv_msgs_py.node_util.run``) ends on SIGINT/SIGTERM: exit 0, whenever
the signal comes: while it spins, and while it is still being built (seconds on a loaded machine;
with rclpy's own handlers such a SIGINT killed it with -2, or was lost after ``rclpy.init`` and
the node spun on until SIGKILL)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.integration

#: a node whose construction takes 3 s and says when it starts and ends
_SLOW_NODE = textwrap.dedent("""
    import sys, time
    from mwcv_msgs_py.node_util import run
    from rclpy.node import Node

    class Slow(Node):
        def __init__(self):
            print("building", flush=True)
            time.sleep(3.0)
            super().__init__("slow")
            self.create_timer(0.01, lambda: None)
            print("built", flush=True)

        def close(self):
            print("closed", flush=True)

    sys.exit(run(Slow))
""")


def _start(mwcv_domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(mwcv_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    # default dispositions in the child, as the orchestrator gives them (a test runner may ignore SIGINT)
    pre = lambda: [signal.signal(s, signal.SIG_DFL) for s in (signal.SIGINT, signal.SIGTERM)]  # noqa: E731
    return subprocess.Popen([sys.executable, "-c", _SLOW_NODE], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, preexec_fn=pre)


def _wait_line(p, word: str) -> list[str]:
    lines = []
    for line in p.stdout:
        lines.append(line.rstrip())
        if line.strip() == word:
            return lines
    raise AssertionError(f"no '{word}' line before the process ended: {lines}")


def _finish(p, timeout: float = 60.0) -> tuple[int, str]:
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
        raise AssertionError(f"the node did not end within {timeout:g} s of the signal: {out}")
    return p.returncode, out


def _signal_after(mwcv_domain, sig, line: str) -> tuple[int, str]:
    """Start the slow node, send ``sig`` once it printed ``line``; its exit code and later output."""
    p = _start(mwcv_domain)
    try:
        _wait_line(p, line)
        p.send_signal(sig)
        return _finish(p)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_construction_ends_the_node_with_exit_0_once_built(mwcv_domain, sig):
    code, out = _signal_after(mwcv_domain, sig, "building")
    assert code == 0, out
    # the constructor ran to its end (nothing half-built is torn down), then the node closed at once
    assert "built" in out.split() and "closed" in out.split(), out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_spinning_ends_the_node_with_exit_0(mwcv_domain, sig):
    code, out = _signal_after(mwcv_domain, sig, "built")
    assert code == 0, out
    assert "closed" in out.split(), out
