"""The planner node as a real process: a goal is answered with a valid path and a heading
reference; an impossible goal is answered with a reason and no path."""
from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

pytestmark = pytest.mark.integration

GRAPH = {"name": "planner", "nodes": [
    {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
     "parameters": {"speed_mps": 0.0}, "ready_topic": "/ground_truth/odom", "required": True},
    {"name": "planner", "node": "planner", "params_files": ["pkg://mwcv_planner/params/planner.yaml"],
     "parameters": {"speed_mps": 1.5}, "remap": {"odometry/local": "ground_truth/odom"},
     "ready_topic": "/planner/status", "required": True},
]}


def test_planner_answers_a_goal_with_a_path(mwcv_graph):
    g = mwcv_graph(GRAPH)
    g.topic("/heading_ref")
    g.publish_goal(20.0, 8.0, math.radians(20.0))
    path = g.wait_for("/plan", lambda m: len(m.poses) > 10, timeout=60.0, description="a path")
    first, last = path.poses[0].pose.position, path.poses[-1].pose.position
    assert math.hypot(first.x, first.y) < 0.05  # starts at the current pose (the plant at the origin)
    assert math.hypot(last.x - 20.0, last.y - 8.0) < 0.1  # ends at the goal
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in path.poses]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    st = g.wait_for("/planner/status", lambda s: s.message == "following the plan", timeout=10.0, since_now=False)
    assert st.level == DiagnosticStatus.OK and {kv.key for kv in st.values} >= {"method", "J", "solve_time_s"}
    ref = g.wait_for("/heading_ref", timeout=5.0, since_now=False)
    assert abs(ref.heading_rad) < math.radians(60)  # towards the goal, north-east of the origin


def test_impossible_goal_reports_a_reason_and_no_path(mwcv_graph):
    g = mwcv_graph(GRAPH, parameters={"planner": {"obstacles": [10.0, 0.0, 2.0, 1.0]}})
    g.topic("/plan")
    g.publish_goal(10.0, 0.0, 0.0)  # the goal is the centre of an obstacle
    st = g.wait_for("/planner/status", lambda s: s.level == DiagnosticStatus.ERROR, timeout=60.0, description="an ERROR status",
                    since_now=False)
    assert "failed" in st.message or "rejected" in st.message
    assert g.messages("/plan") == []
