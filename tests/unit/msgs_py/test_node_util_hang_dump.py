"""mwcv_msgs_py.node_util.run: MWCV_HANG_DUMP_S makes a node that does not get out of run()
after its stop signal write every thread's Python stack to stderr (how a hung exit, which the
orchestrator ends with SIGKILL, is diagnosed without py-spy); off, nothing is written."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from mwcv_bringup.launch.domains import lease_domain_id

_NODE = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from mwcv_msgs_py.node_util import run

    class Slow(Node):
        def __init__(self):
            super().__init__("slow_exit")
            print("built", flush=True)

        def close(self):
            stuck_in_close_for_a_while()

    def stuck_in_close_for_a_while():
        time.sleep(2.5)

    sys.exit(run(Slow, [sys.argv[0]]))
""")


def _run(tmp_path, env_extra):
    env = {k: v for k, v in os.environ.items() if k != "MWCV_HANG_DUMP_S"}
    env.update(ROS_DOMAIN_ID=str(lease_domain_id(200)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **env_extra)
    p = subprocess.Popen([sys.executable, "-c", _NODE], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        assert p.stdout.readline().strip() == "built" and time.monotonic() < deadline
        p.send_signal(signal.SIGINT)
        _out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, err


@pytest.mark.timeout(120)
def test_a_slow_exit_dumps_the_stacks_only_when_asked(tmp_path):
    code, err = _run(tmp_path, {"MWCV_HANG_DUMP_S": "0.5"})
    assert code == 0, err[-2000:]
    # the main thread's stack, where it is stuck (the node's close, inside run's shutdown path)
    assert "most recent call first" in err and "stuck_in_close_for_a_while" in err, err[-2000:]
    assert "in close" in err and "in run" in err
    code, err = _run(tmp_path, {})
    assert code == 0 and "most recent call first" not in err, err[-2000:]
