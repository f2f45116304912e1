"""A readiness timeout says which phase the node is stuck in (mwcv_bringup/launch/hang.py): the
process facts, whether the orchestrator's probe sees the node in the ROS graph, the publishers of
its ready topic, and the node's Python stack (SIGUSR1 -> faulthandler) in its log tail."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import types

import pytest

from mwcv_bringup.testing import GraphTestError

pytestmark = pytest.mark.integration


def test_a_node_that_never_publishes_its_ready_topic_is_reported_spinning_with_its_stack(mwcv_graph):
    graph = {"name": "never_ready", "nodes": [
        {"name": "heading_reference", "node": "heading_reference", "ready_topic": "/localization/status",
         "parameters": {"step_times_s": [0.0], "step_values_deg": [1.0], "rate_hz": 5.0}}]}
    with pytest.raises(GraphTestError) as exc:
        mwcv_graph(graph, ready_timeout=8.0)
    msg = str(exc.value)
    assert re.search(r"--- heading_reference \(pid \d+\): state \S .*CPU s; in the ROS graph: yes; "
                     r"publishers of /localization/status: 0 -> in the ROS graph but no publisher", msg), msg
    # the stack the node wrote on SIGUSR1 (faulthandler), in the log tail: it is spinning
    assert "most recent call first" in msg and re.search(r"File \".*node_util\.py\", line \d+ in spin", msg), msg


def test_a_process_blocked_before_its_node_exists_is_reported_outside_the_ros_graph(tmp_path):
    from mwcv_bringup.launch.hang import report
    from mwcv_bringup.nodes.probe import Probe
    from mwcv_bringup.testing import next_domain_id

    script = tmp_path / "stuck.py"
    # blocked in C (as inside a DDS participant's creation), before any rclpy node exists
    script.write_text("import sys, time\nfrom mwcv_msgs_py.signals import install_stack_dump\n"
                      "install_stack_dump()\nprint('installed', flush=True)\n"
                      "def stuck_in_participant_creation():\n    time.sleep(120)\n"
                      "stuck_in_participant_creation()\n")
    log = tmp_path / "stuck.log"
    with open(log, "wb") as f:
        popen = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=f,
                                 env=dict(os.environ))
    probe = None
    try:
        assert popen.stdout.readline() == b"installed\n"
        probe = Probe(next_domain_id(), name="mwcv_orchestrator")
        proc = types.SimpleNamespace(spec=types.SimpleNamespace(name="fusion", ready_topic="/localization/status"),
                                     popen=popen)
        text = report([proc], probe)
        assert popen.poll() is None  # SIGUSR1 dumped the stack, the process goes on
    finally:
        popen.kill()
        popen.wait()
        if probe is not None:
            probe.close()
    assert re.search(r"--- fusion \(pid \d+\): state S \(sleeping\), wchan \S+, 1 threads, [\d.]+ CPU s; "
                     r"in the ROS graph: no; publishers of /localization/status: 0 -> its node is not in the "
                     r"ROS graph: .*participant's creation", text), text
    stack = log.read_text()
    assert re.search(r"line 6 in stuck_in_participant_creation", stack), stack
