"""Nodes started with bad parameters fail fast with a clear message and exit code 2."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def _node(mwcv_domain, name, *ros_args, timeout=60):
    env = dict(os.environ, ROS_DOMAIN_ID=str(mwcv_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([sys.executable, "-m", "mwcv_bringup.cli", "node", name, "--ros-args", *ros_args],
                          capture_output=True, text=True, timeout=timeout, env=env)


@pytest.mark.parametrize("node, args, words", [
    ("plant", ["-p", "rate_hz:=-5.0"], ["rate_hz", "allowed range [1.0, 10000.0]"]),
    ("plant", ["-p", "rate_hz:=abc"], ["rate_hz", "DOUBLE"]),
    ("plant", ["-p", "publish_rate_hz:=30.0"], ["publish_rate_hz", "must divide"]),
    ("heading_ctrl", ["-p", "rate_hz:=20.0"], ["unstable", "largest stable sample time"]),
    ("heading_ctrl", ["-p", "controller:=magic"], ["controller", "magic"]),
    ("heading_reference", ["-p", "step_times_s:=[0.0, 1.0]", "-p", "step_values_deg:=[1.0]"], ["equal length"]),
])
def test_bad_parameters_exit_2_with_clear_error(mwcv_domain, node, args, words):
    r = _node(mwcv_domain, node, *args)
    assert r.returncode == 2, r.stdout + r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def test_unknown_node_lists_known_ones():
    r = subprocess.run([sys.executable, "-m", "mwcv_bringup.cli", "node", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "known nodes:" in r.stderr and "heading_ctrl" in r.stderr and "plant" in r.stderr
