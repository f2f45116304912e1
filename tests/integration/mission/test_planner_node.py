"""The planner node as a real process: a goal is answered with a valid path and a heading
reference; an impossible goal is answered with a reason and no path."""
from __future__ import annotations

import math
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

pytestmark = pytest.mark.integration
LOOKAHEAD_M = 3.0  # planner.yaml
ODOM_TIMEOUT_S = 1.0  # planner.yaml
FOLLOW_RATE_HZ = 20.0  # planner.yaml
SPEED_MPS = 1.5  # the planner's speed_mps in GRAPH below


def _t(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _xy(path):
    return [(p.pose.position.x, p.pose.position.y) for p in path.poses]


def _pursuit_heading(path, pose_xy, lookahead_m: float) -> float:
    """Heading from ``pose_xy`` to the first path point ``lookahead_m`` along the path from the
    path point closest to the pose (the follower's rule, module docstring of core/follower.py)."""
    xy = _xy(path)
    k = min(range(len(xy)), key=lambda i: math.dist(xy[i], pose_xy))
    s = 0.0
    for i in range(k + 1, len(xy)):
        s += math.dist(xy[i - 1], xy[i])
        if s >= lookahead_m:
            return math.atan2(xy[i][1] - pose_xy[1], xy[i][0] - pose_xy[0])
    return math.atan2(xy[-1][1] - pose_xy[1], xy[-1][0] - pose_xy[0])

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
    # pure pursuit from the standing vehicle: the heading to the first path point LOOKAHEAD_M
    # along the path, computed here from the published path; the goal is north-east (ENU, CCW
    # from east), so a mirrored solution (y or the heading's sign flipped) gives about -expected
    expected = _pursuit_heading(path, (0.0, 0.0), LOOKAHEAD_M)
    assert 0.0 < expected < math.atan2(8.0, 20.0) + math.radians(20.0)
    assert abs(ref.heading_rad - expected) < math.radians(1.0), (math.degrees(ref.heading_rad), math.degrees(expected))


def test_impossible_goal_reports_a_reason_and_no_path(mwcv_graph):
    g = mwcv_graph(GRAPH, parameters={"planner": {"obstacles": [10.0, 0.0, 2.0, 1.0]}})
    g.topic("/plan")
    g.publish_goal(10.0, 0.0, 0.0)  # the goal is the centre of an obstacle
    st = g.wait_for("/planner/status", lambda s: s.level == DiagnosticStatus.ERROR, timeout=60.0, description="an ERROR status",
                    since_now=False)
    assert "failed" in st.message or "rejected" in st.message
    assert g.messages("/plan") == []


def test_second_goal_replans_and_a_stale_pose_stops_the_vehicle(mwcv_graph):
    """A second goal while following: a new path from the current pose to it, and the heading
    reference follows the new path. Then the pose goes stale (the plant, the only pose source,
    is killed): after odom_timeout_s (on the pose's own stamps) the planner commands zero speed
    and no heading reference at all."""
    graph = {**GRAPH, "nodes": [dict(GRAPH["nodes"][0], required=False,
                                     parameters={"speed_mps": 0.0, "speed_command_enabled": True, "imu_enabled": False,
                                                 "compass_enabled": False, "gnss_enabled": False}),
                                GRAPH["nodes"][1]]}
    g = mwcv_graph(graph)
    for t in ("/plan", "/heading_ref", "/ground_truth/odom"):
        g.topic(t)
    g.topic("/cmd_vel", reliable=True)  # every speed command (the assertion below is about all of them)
    g.publish_goal(20.0, 8.0, math.radians(20.0))
    first = g.wait_for("/plan", lambda m: len(m.poses) > 10, timeout=60.0, since_now=False, description="a first path")
    # far enough along the first plan that any pose the planner may still call fresh when the
    # second goal comes (at most ODOM_TIMEOUT_S old, at most SPEED_MPS) is away from the origin
    away_m = 0.9 + SPEED_MPS * ODOM_TIMEOUT_S
    g.wait_for("/ground_truth/odom", lambda m: math.hypot(m.pose.pose.position.x, m.pose.pose.position.y) > away_m,
               timeout=30.0, description=f"the vehicle {away_m:g} m along the first plan")
    # the goal's own stamp (the probe's clock; the plant's stamps are on the same wall clock here,
    # no /clock): the planner takes it later, with a pose at most ODOM_TIMEOUT_S older than then
    t_goal = g.probe.node.get_clock().now().nanoseconds * 1e-9
    g.publish_goal(12.0, -10.0, math.radians(-60.0))  # south-east: the other side of the first path
    second = g.wait_for("/plan", lambda m: math.dist(_xy(m)[-1], (12.0, -10.0)) < 0.1, timeout=60.0,
                        description="a path to the second goal")
    assert math.dist(_xy(first)[-1], (20.0, 8.0)) < 0.1 and _t(second) > _t(first)
    # the second path starts where the vehicle was when the goal came, not at the origin: at a
    # pose of the truth track (the planner's pose source here) the planner could hold fresh then,
    # stamped from ODOM_TIMEOUT_S before the goal's publication to the second plan's stamp,
    # however late the goal arrived under load
    start = second.poses[0].pose.position
    odom = g.messages("/ground_truth/odom")
    window = [m.pose.pose.position for m in odom if t_goal - ODOM_TIMEOUT_S <= _t(m) <= _t(second)]
    assert window, "no truth pose between the goal and the second plan"
    def seg(a, b) -> float:  # distance of the start to the track's segment a-b (the best-effort
        dx, dy = b.x - a.x, b.y - a.y  # probe may have missed samples between a and b)
        u = min(1.0, max(0.0, ((start.x - a.x) * dx + (start.y - a.y) * dy) / (dx * dx + dy * dy or 1.0)))
        return math.hypot(start.x - a.x - u * dx, start.y - a.y - u * dy)

    nearest = min([seg(a, b) for a, b in zip(window, window[1:])] or [seg(window[0], window[0])])
    assert math.hypot(start.x, start.y) > 0.9 and nearest < 0.05, (start, nearest)
    # the references after the new plan follow the new path: pure pursuit from the pose the
    # planner held then, one of the truth poses stamped in the ODOM_TIMEOUT_S before the
    # reference (which one depends on how far behind the loaded planner is); a reference on the
    # old path or a mirrored one is tens of degrees off every one of them
    ref = g.wait_for("/heading_ref", lambda m: _t(m) > _t(second), timeout=30.0,
                     description="a heading reference after the second plan")
    cands = [m for m in odom + g.messages("/ground_truth/odom") if _t(ref) - ODOM_TIMEOUT_S <= _t(m) <= _t(ref)]
    assert cands, "no truth pose in the reference's freshness window"
    errs = [math.remainder(ref.heading_rad - _pursuit_heading(second, (m.pose.pose.position.x, m.pose.pose.position.y),
                                                              LOOKAHEAD_M), 2 * math.pi) for m in cands]
    assert min(abs(e) for e in errs) < math.radians(2.0), (math.degrees(ref.heading_rad), [math.degrees(e) for e in errs][-5:])

    # the pose goes stale: no pose is stamped after the plant is dead, so from then on plus
    # odom_timeout_s (and one follow period for the timer's phase) every speed command is zero
    # and no heading reference is published
    t_last_seen = max(_t(m) for m in g.messages("/ground_truth/odom"))
    g.kill("plant")
    deadline = time.monotonic() + 30.0
    while g.alive("plant") and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not g.alive("plant"), "the plant survived SIGKILL"
    t_dead = g.probe.node.get_clock().now().nanoseconds * 1e-9  # no pose can carry a later stamp
    late = t_dead + ODOM_TIMEOUT_S + 1.0 / FOLLOW_RATE_HZ
    n_after = 10  # speed commands after that, however long the loaded planner takes to send them
    g.wait_for("/cmd_vel", lambda _m: sum(_t(c) > late for c in g.messages("/cmd_vel")) >= n_after, timeout=60.0,
               since_now=False, description=f"{n_after} speed commands stamped past the pose timeout")
    vels = [m for m in g.messages("/cmd_vel") if _t(m) > late]
    assert len(vels) >= n_after and all(m.twist.linear.x == 0.0 for m in vels), \
        [m.twist.linear.x for m in vels][:10]
    assert any(m.twist.linear.x > 0.5 for m in g.messages("/cmd_vel") if _t(m) < t_last_seen)  # it was driving
    assert not [m for m in g.messages("/heading_ref") if _t(m) > late], "heading references on a stale pose"
    g.assert_exit_codes(killed={"plant": signal.SIGKILL})


def test_new_obstacles_while_following_replan_warm_around_them(mwcv_graph):
    """Obstacles published while the vehicle follows a plan: a replan to the same goal from the
    current pose, warm-started from the current plan (status ``start = warm``), around them."""
    from mwcv_msgs.msg import Obstacle, ObstacleArray

    graph = {**GRAPH, "nodes": [dict(GRAPH["nodes"][0], parameters={
        "speed_mps": 0.0, "speed_command_enabled": True, "imu_enabled": False, "compass_enabled": False,
        "gnss_enabled": False}), GRAPH["nodes"][1]]}
    g = mwcv_graph(graph)
    for t in ("/plan", "/ground_truth/odom"):
        g.topic(t)
    g.publish_goal(30.0, 0.0, 0.0)
    first = g.wait_for("/plan", lambda m: len(m.poses) > 10, timeout=60.0, since_now=False, description="a first path")
    g.wait_for("/ground_truth/odom", lambda m: m.pose.pose.position.x > 1.0, timeout=30.0,
               description="the vehicle 1 m along the first plan")
    msg = ObstacleArray()
    msg.header.frame_id = "map"
    msg.obstacles = [Obstacle(x_m=16.0, y_m=0.3, sigma_m=2.0, c=1.0)]  # on the first path, ahead
    assert min(math.dist(p, (16.0, 0.3)) for p in _xy(first)) < 1.0
    g.publish("/obstacles", msg)
    second = g.wait_for("/plan", lambda m: _t(m) > _t(first), timeout=60.0, description="a replanned path")
    st = g.wait_for("/planner/status", lambda s: s.message == "following the plan"
                    and {kv.key: kv.value for kv in s.values}.get("replans") == "1", timeout=10.0,
                    since_now=False, description="the replan's status")
    values = {kv.key: kv.value for kv in st.values}
    assert values["start"] == "warm", values
    xy = _xy(second)
    assert math.dist(xy[-1], (30.0, 0.0)) < 0.1 and xy[0][0] > 0.9  # from the moving vehicle to the goal
    assert min(math.dist(p, (16.0, 0.3)) for p in xy) > 2.0  # outside the obstacle's sigma
