"""Pure-pursuit path follower: turns a planned path into the heading reference the four-wheel
heading controllers track (the link between the planner of ch.3 and the controllers of ch.8).

At each step the follower finds the closest path point ahead of its last progress (progress
never runs backwards, so a path that loops near itself is followed in order), projects the
vehicle on the segments next to it, takes the point ``lookahead_m`` further along the path
(interpolated between path points, so the target moves continuously), and commands the heading
from the vehicle to that point. Within ``goal_tolerance_m`` of the end it reports the goal reached and
commands the goal heading. :func:`stop_taper_speed` is the forward speed that goes with it: the
plan's speed, tapered so that braking at a constant deceleration ends at the goal tolerance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class FollowerOutput:
    heading_rad: float
    done: bool
    cross_track_m: float
    progress: float  # fraction of the path length covered, 0..1
    distance_to_goal_m: float


def stop_taper_speed(plan_speed_mps: float, distance_to_goal_m: float, goal_tolerance_m: float,
                     decel_mps2: float) -> float:
    """``min(U, sqrt(2 a d))`` with ``d`` the distance left to the goal tolerance circle [m/s]:
    a vehicle braking at ``decel_mps2`` from this speed stops on that circle (v^2 = 2 a d)."""
    d = max(distance_to_goal_m - goal_tolerance_m, 0.0)
    return min(float(plan_speed_mps), math.sqrt(2.0 * decel_mps2 * d))


class PathFollower:
    """Parameters
    ----------
    xy : ndarray (N, 2)
        Path points in the map frame [m], N >= 2.
    goal_yaw_rad : float
        Heading to command once the goal is reached.
    lookahead_m : float
        Pure-pursuit look-ahead distance along the path [m].
    goal_tolerance_m : float
        Distance to the last point at which the goal counts as reached [m].
    """

    def __init__(self, xy, goal_yaw_rad: float, lookahead_m: float = 3.0, goal_tolerance_m: float = 1.0) -> None:
        xy = np.asarray(xy, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2 or not np.all(np.isfinite(xy)):
            raise ValueError(f"path must be an (N >= 2, 2) array of finite points, got shape {xy.shape}")
        if not lookahead_m > 0 or not goal_tolerance_m > 0:
            raise ValueError(f"lookahead_m ({lookahead_m}) and goal_tolerance_m ({goal_tolerance_m}) must be > 0")
        self.xy = xy
        self.xy_plan, self.goal_yaw_plan = xy, float(goal_yaw_rad)  # as planned (map)
        self.frame = (0.0, 0.0, 0.0)
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        self.goal_yaw = float(goal_yaw_rad)
        self.L = float(lookahead_m)
        self.tol = float(goal_tolerance_m)
        self.k = 0
        self.done = False

    def set_frame(self, x: float, y: float, yaw_rad: float) -> None:
        """Follow the plan in another frame: ``(x, y, yaw_rad)`` is the plan frame's pose in the
        frame the vehicle's pose comes in (``odom <- map``, planar). The path and goal heading
        are converted once here (REP-105: the follower closes its loop on the continuous odom
        pose, and a GNSS correction moves the plan in odom, never the vehicle); the arc lengths,
        hence the progress so far, are unchanged by a rigid motion."""
        c, s_ = math.cos(yaw_rad), math.sin(yaw_rad)
        R = np.array([[c, -s_], [s_, c]])
        self.xy = self.xy_plan @ R.T + np.array([x, y])
        self.goal_yaw = self.goal_yaw_plan + yaw_rad
        self.frame = (float(x), float(y), float(yaw_rad))

    def frame_towards(self, x: float, y: float, yaw_rad: float, about_xy, max_shift_m: float,
                      max_turn_rad: float) -> tuple[float, float, float]:
        """A frame on the way from the current one (:attr:`frame`) to ``(x, y, yaw_rad)``, the plan
        moved at most ``max_shift_m`` and turned at most ``max_turn_rad`` *at the point* ``about_xy``
        (the vehicle, in the pose's frame); the target itself when within both (0: no limit).

        Decision (issue 16, measured in the mission): the correction used to be interpolated in the
        frame's own (x, y, yaw), i.e. turned about the odom origin, 27 m from the vehicle there; a
        0.05 deg yaw step then moved the path by 2.4 cm at the vehicle and its reference by 0.35 deg
        at once, the largest command steps left after each fix. Rate-limited about the vehicle,
        a yaw step turns the look-ahead direction by that step only."""
        fx, fy, fyaw = self.frame
        p = np.asarray(about_xy, dtype=float)
        dyaw = math.remainder(yaw_rad - fyaw, math.tau)
        # the correction as a rigid motion of the plan in the pose's frame: where the plan point
        # now at p goes (old frame inverse, then the new frame)
        c0, s0 = math.cos(fyaw), math.sin(fyaw)
        q = np.array([c0 * (p[0] - fx) + s0 * (p[1] - fy), -s0 * (p[0] - fx) + c0 * (p[1] - fy)])
        c1, s1 = math.cos(yaw_rad), math.sin(yaw_rad)
        shift = np.array([c1 * q[0] - s1 * q[1] + x, s1 * q[0] + c1 * q[1] + y]) - p
        d = float(np.hypot(*shift))
        if (max_shift_m <= 0.0 or d <= max_shift_m) and (max_turn_rad <= 0.0 or abs(dyaw) <= max_turn_rad):
            return float(x), float(y), float(yaw_rad)
        if max_shift_m > 0.0 and d > max_shift_m:
            shift = shift * (max_shift_m / d)
        turn = dyaw if max_turn_rad <= 0.0 else max(-max_turn_rad, min(max_turn_rad, dyaw))
        # the partial motion: turn about p, then shift; composed with the old frame
        c, s_ = math.cos(turn), math.sin(turn)
        r = np.array([fx, fy]) - p
        t = np.array([c * r[0] - s_ * r[1], s_ * r[0] + c * r[1]]) + p + shift
        return float(t[0]), float(t[1]), float(fyaw + turn)

    def _project(self, p: np.ndarray) -> float:
        """Arc length of ``p`` projected on the segments before and after vertex ``k``."""
        best_d, best_s = np.inf, float(self.s[self.k])
        for i in (self.k - 1, self.k):
            if i < 0 or i + 1 >= len(self.xy):
                continue
            a, b = self.xy[i], self.xy[i + 1]
            ab = b - a
            L2 = float(ab @ ab)
            u = 0.0 if L2 <= 0.0 else min(max(float((p - a) @ ab) / L2, 0.0), 1.0)
            d = float(np.hypot(*(a + u * ab - p)))
            if d < best_d:
                best_d, best_s = d, float(self.s[i] + u * (self.s[i + 1] - self.s[i]))
        return best_s

    def step(self, x: float, y: float) -> FollowerOutput:
        p = np.array([x, y])
        d_goal = float(np.hypot(*(self.xy[-1] - p)))
        if self.done or d_goal <= self.tol:
            self.done = True
            return FollowerOutput(self.goal_yaw, True, 0.0, 1.0, d_goal)
        # search forward from the last progress, within a window of 2 look-aheads + 10 m
        hi = int(np.searchsorted(self.s, self.s[self.k] + 2.0 * self.L + 10.0)) + 1
        seg = self.xy[self.k:hi]
        d = np.hypot(*(seg - p).T)
        self.k += int(np.argmin(d))
        cross = float(d.min())
        # Decision (issue 16, measured in the mission): the look-ahead point is taken at a
        # continuous arc length (the pose projected on the segments next to the closest vertex,
        # plus L, interpolated along the path), not at a vertex: with the plan's ~0.6 m point
        # spacing the vertex target jumped every 0.4 s at 1.5 m/s, a 0.6-0.9 deg step of the
        # reference and a 1-1.6 unit kick of the wheel commands each time.
        s_here = self._project(p)
        s_t = min(s_here + self.L, self.s[-1])
        target = np.array([np.interp(s_t, self.s, self.xy[:, 0]), np.interp(s_t, self.s, self.xy[:, 1])])
        v = target - p
        if np.hypot(*v) < 1e-6:
            heading = self.goal_yaw
        else:
            heading = math.atan2(v[1], v[0])
        return FollowerOutput(heading, False, cross, float(self.s[self.k] / self.s[-1]) if self.s[-1] > 0 else 1.0, d_goal)
