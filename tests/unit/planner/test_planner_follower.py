"""Pure-pursuit follower: geometry against hand computations and a closed kinematic loop."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mwcv_planner.core.follower import PathFollower


def test_heading_points_at_the_lookahead_point_on_a_straight_path():
    xy = np.column_stack([np.linspace(0, 50, 501), np.zeros(501)])
    f = PathFollower(xy, goal_yaw_rad=0.0, lookahead_m=4.0)
    out = f.step(10.0, 1.0)  # 1 m left of the path: closest point (10, 0), target (14, 0)
    assert out.heading_rad == pytest.approx(math.atan2(-1.0, 4.0), abs=2e-3)
    assert out.cross_track_m == pytest.approx(1.0, abs=1e-6)
    assert not out.done


def test_goal_reached_holds_goal_heading():
    xy = np.column_stack([np.linspace(0, 10, 101), np.zeros(101)])
    f = PathFollower(xy, goal_yaw_rad=0.7, goal_tolerance_m=0.5)
    out = f.step(9.8, 0.1)
    assert out.done and out.heading_rad == 0.7
    assert f.step(0.0, 0.0).done  # stays done


def test_progress_never_runs_backwards_on_a_self_approaching_path():
    # a hairpin: out along y = 0, back along y = 2
    out_leg = np.column_stack([np.linspace(0, 20, 201), np.zeros(201)])
    back = np.column_stack([np.linspace(20, 0, 201), np.full(201, 2.0)])
    f = PathFollower(np.vstack([out_leg, back]), goal_yaw_rad=math.pi, lookahead_m=1.0)
    f.step(15.0, 0.0)
    k = f.k
    f.step(15.0, 1.2)  # closer to the return leg, but progress is on the out leg
    assert f.k >= k and f.xy[f.k][1] == 0.0


def test_closed_loop_unicycle_follows_an_s_curve_and_reaches_the_goal():
    s = np.linspace(0, 1, 400)
    xy = np.column_stack([40 * s, 6 * np.sin(2 * np.pi * s)])
    f = PathFollower(xy, goal_yaw_rad=0.0, lookahead_m=3.0, goal_tolerance_m=0.5)
    x, y, yaw, U, dt = 0.0, 0.0, math.atan2(xy[1, 1], xy[1, 0]), 2.0, 0.05
    max_cross = 0.0
    for _ in range(2000):
        out = f.step(x, y)
        if out.done:
            break
        max_cross = max(max_cross, out.cross_track_m)
        err = math.atan2(math.sin(out.heading_rad - yaw), math.cos(out.heading_rad - yaw))
        yaw += max(-0.6 * dt, min(0.6 * dt, err))  # heading loop with a yaw-rate limit [rad/s]
        x += U * dt * math.cos(yaw)
        y += U * dt * math.sin(yaw)
    assert f.done, "goal not reached"
    assert max_cross < 0.6


def test_bad_paths_rejected():
    with pytest.raises(ValueError, match="path"):
        PathFollower(np.zeros((1, 2)), 0.0)
    with pytest.raises(ValueError, match="lookahead"):
        PathFollower(np.zeros((3, 2)), 0.0, lookahead_m=0.0)


def test_stop_taper_brakes_to_zero_on_the_tolerance_circle():
    from mwcv_planner.core.follower import stop_taper_speed
    U, tol, a = 1.5, 1.0, 0.3
    assert stop_taper_speed(U, 50.0, tol, a) == U
    assert stop_taper_speed(U, tol, tol, a) == 0.0 and stop_taper_speed(U, 0.2, tol, a) == 0.0
    # integrate dv/dt = -a from the distance where the taper starts: it stops on the circle
    d0 = tol + U ** 2 / (2 * a)
    assert stop_taper_speed(U, d0, tol, a) == pytest.approx(U)
    d, v, dt = d0, U, 1e-4
    while v > 1e-3:
        v = stop_taper_speed(U, d, tol, a)
        d -= v * dt
    assert d == pytest.approx(tol, abs=0.01)


def test_plan_converted_into_odom_gives_the_same_heading_in_odom():
    """The follower in odom (plan converted with map -> odom) commands the same physical
    heading as in map: the odom heading plus the map -> odom yaw. A wrong conversion (inverse
    transform, yaw left out, progress reset) fails."""
    s = np.linspace(0, 1, 300)
    xy = np.column_stack([40 * s, 5 * np.sin(2 * np.pi * s)])
    f_map = PathFollower(xy, goal_yaw_rad=0.3, lookahead_m=4.0)
    f_odom = PathFollower(xy, goal_yaw_rad=0.3, lookahead_m=4.0)
    # map -> odom: odom's origin at (2, -1) in map, rotated by 0.4 rad
    mx, my, myaw = 2.0, -1.0, 0.4
    c, s_ = math.cos(myaw), math.sin(myaw)
    # odom <- map (the inverse), what set_frame takes
    ox, oy = -(c * mx + s_ * my), -(-s_ * mx + c * my)
    for k, (px, py) in enumerate([(1.0, 0.5), (10.0, 3.0), (20.0, -0.5), (30.0, -4.0)]):
        if k == 2:
            f_odom.set_frame(ox, oy, -myaw)  # converted late: progress is kept
        elif k == 0:
            f_odom.set_frame(ox, oy, -myaw)
        qx, qy = c * (px - mx) + s_ * (py - my), -s_ * (px - mx) + c * (py - my)  # the pose in odom
        a, b = f_map.step(px, py), f_odom.step(qx, qy)
        assert math.remainder(b.heading_rad + myaw - a.heading_rad, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert f_map.k == f_odom.k and b.distance_to_goal_m == pytest.approx(a.distance_to_goal_m)
    assert f_odom.goal_yaw == pytest.approx(0.3 - myaw)


def test_reference_is_continuous_along_a_coarse_path():
    """Points 2 m apart on a curve: driving along it in 1 cm steps, the reference never steps by
    more than the geometry allows (a vertex target would jump at every point: ~2 m / L of angle)."""
    s = np.linspace(0, 1, 26)  # 25 segments over ~50 m
    xy = np.column_stack([50 * s, 6 * np.sin(np.pi * s)])
    f = PathFollower(xy, goal_yaw_rad=0.0, lookahead_m=4.0)
    dense = np.linspace(0, 1, 4001)[:3000]
    path = np.column_stack([np.interp(dense, s, xy[:, 0]), np.interp(dense, s, xy[:, 1])])
    h = np.array([f.step(px, py + 0.3).heading_rad for px, py in path])
    assert np.max(np.abs(np.diff(h))) < math.radians(0.2)


def _plan_point_in_pose_frame(frame, q):
    """Where the plan point ``q`` (plan frame) lies in the pose's frame under ``frame`` (x, y, yaw)."""
    x, y, yaw = frame
    c, s_ = math.cos(yaw), math.sin(yaw)
    return np.array([c * q[0] - s_ * q[1] + x, s_ * q[0] + c * q[1] + y])


@settings(max_examples=150, deadline=None)
@given(st.floats(-0.02, 0.02), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-40, 40), st.floats(-40, 40),
       st.floats(-math.pi, math.pi))
def test_a_rate_limited_correction_moves_the_plan_at_the_vehicle_by_the_limits_only(dyaw, dx, dy, px, py, yaw0):
    """Issue 16: a correction of map -> odom, stepped towards with frame_towards, moves the plan
    point under the vehicle by at most the shift limit and turns the plan by at most the turn limit,
    however far the vehicle is from the frame's origin (interpolating the frame's own x, y, yaw
    moved it by distance x yaw step: 2.4 cm at 27 m for 0.05 deg); repeated, it reaches the target
    exactly. The motion is checked on plan points transformed independently of the method."""
    xy = np.column_stack([np.linspace(0, 50, 51), np.zeros(51)])
    f = PathFollower(xy, goal_yaw_rad=0.0, lookahead_m=4.0)
    f.set_frame(1.0, -2.0, yaw0)
    target = (1.0 + dx, -2.0 + dy, yaw0 + dyaw)
    vmax, wmax = 0.005, math.radians(0.05)
    p = np.array([px, py])  # the vehicle in the pose's frame
    for _ in range(400):
        old = f.frame
        new = f.frame_towards(*target, p, vmax, wmax)
        # the plan point under the vehicle, and one 4 m ahead of it along any direction
        c, s_ = math.cos(old[2]), math.sin(old[2])
        q = np.array([c * (p[0] - old[0]) + s_ * (p[1] - old[1]), -s_ * (p[0] - old[0]) + c * (p[1] - old[1])])
        moved = np.hypot(*(_plan_point_in_pose_frame(new, q) - p))
        assert moved <= vmax + 1e-9
        turn = abs(math.remainder(new[2] - old[2], math.tau))
        assert turn <= wmax + 1e-12
        f.set_frame(*new)
        if new == (float(target[0]), float(target[1]), float(target[2])):
            break
    else:
        raise AssertionError(f"not at the target after 400 steps: {f.frame} vs {target}")


def test_a_correction_within_the_limits_is_taken_at_once():
    xy = np.column_stack([np.linspace(0, 50, 51), np.zeros(51)])
    f = PathFollower(xy, goal_yaw_rad=0.0, lookahead_m=4.0)
    assert f.frame_towards(0.001, -0.002, 1e-4, (27.0, -3.4), 0.005, math.radians(0.05)) == (0.001, -0.002, 1e-4)
    assert f.frame_towards(3.0, 1.0, 0.5, (27.0, -3.4), 0.0, 0.0) == (3.0, 1.0, 0.5)  # no limits
