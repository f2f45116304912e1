"""ROS node: the optimal planner plus a path follower (thin wrapper over mwcv_planner.core).

Takes ``goal_pose`` (latched), ``obstacles`` (mwcv_msgs/ObstacleArray, latched, merged with the
``obstacles`` parameter) and the current pose ``odometry/filtered``. On each new goal it plans
from the current pose with the base scenario's vehicle and weights, in a worker thread (a plan
takes seconds: the executor keeps running), and publishes ``plan`` (nav_msgs/Path, stamped at
plan start + t) and ``planner/status`` (diagnostic_msgs/DiagnosticStatus: OK with method, J and
solve time, or ERROR with the planner's reason: never a partial path). While a plan is active,
a pure-pursuit follower publishes ``heading_ref`` at ``follow_rate_hz``; at the goal it holds
the goal heading and reports ``goal reached``.

With ``speed_command_enabled`` it also publishes ``cmd_vel`` (geometry_msgs/TwistStamped,
linear.x) at the same rate: the planning speed while following, tapered to reach zero at the
goal with ``stop_decel_mps2``, and zero otherwise (no plan yet, planning, failed, goal reached,
pose stale): the vehicle stands still until there is a plan to follow, and stops at the goal.

It also publishes ``planner/markers`` (visualization_msgs/MarkerArray, latched: the obstacles,
the last plan and its goal, :mod:`mwcv_planner.markers`) for a 3D view.

Frames: the planner's x, y, psi (thesis eq. 3-12) are the map's east, north and yaw (ENU,
counter-clockwise from east), so no conversion is needed.
"""
from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from mwcv_msgs.msg import HeadingReference, ObstacleArray
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from visualization_msgs.msg import MarkerArray

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.conv import ns_to_stamp, quaternion_to_yaw, stamp_to_ns, yaw_to_quaternion
from mwcv_msgs_py.node_util import Param, declare_all, run
from mwcv_msgs_py.qos import profile

from .core.errors import PlanningError, ScenarioError
from .core.follower import PathFollower, stop_taper_speed
from .core.planner import METHODS, plan
from .core.scenario import check_feasible, load_scenario
from .markers import planner_markers

PARAMS = [
    Param("scenario", "two_points_9kmh", "", "base scenario (vehicle, weights, fields): shipped name or path", read_only=True),
    Param("method", "direct", "", f"planning method: {' | '.join(METHODS)}"),
    Param("speed_mps", 0.0, "m/s", "planning speed U; 0 = the scenario's", 0.0, 40.0),
    Param("tf_s", 0.0, "s", "final time; 0 = the scenario's", 0.0, 3600.0),
    Param("keep_borders", False, "", "keep the scenario's border repulsors"),
    Param("obstacles", [0.0], "m", "extra obstacles, flat [x, y, sigma, c, ...]; [0.0] = none"),
    Param("lookahead_m", 3.0, "m", "pure-pursuit look-ahead", 0.1, 100.0),
    Param("goal_tolerance_m", 1.0, "m", "goal reached within this distance", 0.05, 50.0),
    Param("follow_rate_hz", 20.0, "Hz", "heading-reference rate while following", 0.5, 200.0, read_only=True),
    Param("odom_timeout_s", 1.0, "s", "pose older than this: no planning, no following", 0.01, 60.0),
    Param("speed_command_enabled", True, "", "publish cmd_vel: the plan's speed while following, 0 otherwise",
          read_only=True),
    Param("stop_decel_mps2", 0.3, "m/s^2", "deceleration of the speed taper before the goal", 0.01, 20.0),
    Param("initial_goal", [0.0], "m, m, deg", "[x, y, yaw_deg]: plan to this goal as soon as a pose arrives; [0.0] = none",
          read_only=True),
]


def _flat_obstacles(v) -> np.ndarray:
    v = [float(x) for x in v]
    if v == [0.0] or not v:
        return np.zeros((0, 4))
    if len(v) % 4:
        raise ValueError(f"parameter 'obstacles' must be a flat list of [x, y, sigma, c] quadruples, got {len(v)} numbers")
    return np.array(v).reshape(-1, 4)


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("planner")
        p = declare_all(self, PARAMS)
        if p["method"] not in METHODS:
            raise ValueError(f"parameter 'method' = {p['method']!r} must be one of {METHODS}")
        try:
            self.base = load_scenario(p["scenario"])
        except ScenarioError as exc:
            raise ValueError(f"parameter 'scenario': {exc}") from None
        self.p = p
        self.param_obstacles = _flat_obstacles(p["obstacles"])
        self.topic_obstacles = np.zeros((0, 4))
        self.pose: tuple[float, float, float] | None = None
        self.pose_ns = 0
        self.follower: PathFollower | None = None
        self.plan_t0_ns = 0
        self.goal_seq = 0
        self._busy = threading.Lock()
        self._reached_reported = False
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_plan = self.create_publisher(Path, C.PLAN.rel, profile(C.PLAN))
        self.pub_status = self.create_publisher(DiagnosticStatus, C.PLANNER_STATUS.rel, profile(C.PLANNER_STATUS))
        self.pub_ref = self.create_publisher(HeadingReference, C.HEADING_REF.rel, profile(C.HEADING_REF))
        self.pub_vel = (self.create_publisher(TwistStamped, C.CMD_VEL.rel, profile(C.CMD_VEL))
                        if p["speed_command_enabled"] else None)
        self.plan_speed = 0.0
        self.pub_markers = self.create_publisher(MarkerArray, C.PLANNER_MARKERS.rel, profile(C.PLANNER_MARKERS))
        self._last_path = None
        self._markers()
        self.create_subscription(Odometry, C.ODOM_FILTERED.rel, self._on_odom, qos_profile_sensor_data)
        self.create_subscription(PoseStamped, C.GOAL.rel, self._on_goal, profile(C.GOAL))
        self.create_subscription(ObstacleArray, C.OBSTACLES.rel, self._on_obstacles, profile(C.OBSTACLES))
        self.create_timer(1.0 / p["follow_rate_hz"], self._follow)
        ig = [float(v) for v in p["initial_goal"]]
        if ig != [0.0] and len(ig) != 3:
            raise ValueError(f"parameter 'initial_goal' must be [x, y, yaw_deg] or [0.0], got {ig}")
        self.initial_goal = (ig[0], ig[1], math.radians(ig[2])) if len(ig) == 3 else None
        self._status(DiagnosticStatus.OK, "waiting for a goal")

    # ------------------------------------------------------------------ inputs
    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for prm in params:
            if prm.name == "method" and prm.value not in METHODS:
                return SetParametersResult(successful=False, reason=f"method must be one of {METHODS}")
            if prm.name == "obstacles":
                try:
                    self.param_obstacles = _flat_obstacles(prm.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self._markers()
        for prm in params:
            self.p[prm.name] = prm.value
        return SetParametersResult(successful=True)

    def _on_odom(self, msg: Odometry) -> None:
        x, y = msg.pose.pose.position.x, msg.pose.pose.position.y
        yaw = quaternion_to_yaw(msg.pose.pose.orientation)
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw):
            self.pose = (x, y, yaw)
            self.pose_ns = stamp_to_ns(msg.header.stamp)
            if self.initial_goal is not None:
                goal, self.initial_goal = self.initial_goal, None
                self._start_goal(*goal)

    def _on_obstacles(self, msg: ObstacleArray) -> None:
        self.topic_obstacles = np.array([[o.x_m, o.y_m, o.sigma_m, o.c] for o in msg.obstacles]).reshape(-1, 4)
        self._markers()

    def _pose_fresh(self) -> bool:
        now = self.get_clock().now().nanoseconds
        return self.pose is not None and now - self.pose_ns <= self.p["odom_timeout_s"] * 1e9

    def _on_goal(self, msg: PoseStamped) -> None:
        self._start_goal(msg.pose.position.x, msg.pose.position.y, quaternion_to_yaw(msg.pose.orientation))

    def _start_goal(self, gx: float, gy: float, gyaw: float) -> None:
        if not all(math.isfinite(v) for v in (gx, gy, gyaw)):
            self._status(DiagnosticStatus.ERROR, "goal rejected: non-finite pose")
            return
        if not self._pose_fresh():
            # planned as soon as a pose arrives (a goal may come before the first odometry)
            self.initial_goal = (gx, gy, gyaw)
            self._status(DiagnosticStatus.WARN, "goal received: waiting for a current pose on odometry/filtered")
            return
        self.goal_seq += 1
        seq = self.goal_seq
        start = self.pose
        self.follower = None  # replanning: stop following the old path
        self._status(DiagnosticStatus.OK, f"planning to ({gx:.2f}, {gy:.2f}, {math.degrees(gyaw):.1f} deg) "
                     f"with {self.p['method']}")
        threading.Thread(target=self._plan, args=(seq, start, (gx, gy, gyaw)), daemon=True).start()

    # ------------------------------------------------------------------ planning
    def problem(self, start, goal):
        """The base scenario from ``start`` to ``goal`` (x, y, yaw) with the current obstacles."""
        prob = self.base
        if self.p["speed_mps"] > 0:
            prob = prob.with_speed(float(self.p["speed_mps"]))
        if not self.p["keep_borders"]:
            prob = dataclasses.replace(prob, borders=np.zeros((0, 6)))
        # the goal yaw is taken on the branch nearest the start yaw (the model's psi is continuous)
        gyaw = start[2] + math.atan2(math.sin(goal[2] - start[2]), math.cos(goal[2] - start[2]))
        obstacles = np.vstack([self.param_obstacles, self.topic_obstacles])
        prob = prob.with_obstacles([tuple(o) for o in obstacles]).with_goal(goal[0], goal[1], gyaw)
        prob = prob.with_start(start[0], start[1], start[2])  # validates the whole problem
        if self.p["tf_s"] > 0:
            prob = dataclasses.replace(prob, tf=float(self.p["tf_s"]))
        check_feasible(prob)
        return prob

    def _plan(self, seq: int, start, goal) -> None:
        with self._busy:
            try:
                prob = self.problem(start, goal)
                res = plan(prob, self.p["method"])
            except (PlanningError, ScenarioError, ValueError) as exc:
                reason = getattr(exc, "reason", type(exc).__name__)
                self._status(DiagnosticStatus.ERROR, f"planning failed ({reason}): {exc}")
                self.get_logger().error(f"planning failed ({reason}): {exc}")
                return
            if seq != self.goal_seq:
                return  # a newer goal arrived meanwhile
            t0 = self.get_clock().now().nanoseconds
            path = Path()
            path.header.stamp = ns_to_stamp(t0)
            path.header.frame_id = C.FRAME_MAP
            for t, X in zip(res.t_s, res.X):
                ps = PoseStamped()
                ps.header.stamp = ns_to_stamp(t0 + int(t * 1e9))
                ps.header.frame_id = C.FRAME_MAP
                ps.pose.position.x, ps.pose.position.y = float(X[3]), float(X[4])
                ps.pose.orientation = yaw_to_quaternion(float(X[2]))
                path.poses.append(ps)
            self.pub_plan.publish(path)
            self._markers(path)
            self.plan_speed = float(prob.U)  # the forward speed of the plan (constant in ch.3)
            self.follower = PathFollower(res.X[:, 3:5], goal[2], self.p["lookahead_m"], self.p["goal_tolerance_m"])
            self._reached_reported = False
            extra = {}
            if len(res.min_obstacle_distance_m):
                extra["min_obstacle_distance_m"] = f"{min(res.min_obstacle_distance_m):.3f}"
            self._status(DiagnosticStatus.OK, "following the plan", method=res.method, J=f"{res.J:.6g}",
                         solve_time_s=f"{res.solve_time_s:.3f}", points=str(len(path.poses)), **extra)
            self.get_logger().info(f"plan: {res.method}, J={res.J:.4g}, {res.solve_time_s:.2f} s, "
                                   f"{len(path.poses)} points")

    # ------------------------------------------------------------------ following
    def _follow(self) -> None:
        f = self.follower
        stamp = self.get_clock().now().to_msg()
        if f is None or not self._pose_fresh():
            self._speed(stamp, 0.0)
            return
        out = f.step(self.pose[0], self.pose[1])
        m = HeadingReference()
        m.header.stamp = stamp
        m.header.frame_id = C.FRAME_MAP
        m.heading_rad = float(out.heading_rad)
        self.pub_ref.publish(m)
        self._speed(stamp, 0.0 if out.done else stop_taper_speed(
            self.plan_speed, out.distance_to_goal_m, self.p["goal_tolerance_m"], self.p["stop_decel_mps2"]))
        if out.done and not self._reached_reported:
            self._reached_reported = True
            self._status(DiagnosticStatus.OK, "goal reached", distance_to_goal_m=f"{out.distance_to_goal_m:.3f}")

    def _speed(self, stamp, v: float) -> None:
        if self.pub_vel is not None:
            m = TwistStamped()
            m.header.stamp = stamp
            m.header.frame_id = C.FRAME_BASE
            m.twist.linear.x = float(v)
            self.pub_vel.publish(m)

    def _markers(self, path=None) -> None:
        """planner/markers: the obstacles (parameter + topic) and the last plan (mwcv_planner.markers)."""
        self._last_path = path if path is not None else self._last_path
        obstacles = np.vstack([self.param_obstacles, self.topic_obstacles])
        self.pub_markers.publish(planner_markers(obstacles, self._last_path, self.get_clock().now().to_msg()))

    def _status(self, level, message: str, **values) -> None:
        s = DiagnosticStatus(level=level, name="planner", message=message, hardware_id="")
        s.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self.pub_status.publish(s)


def main(args=None) -> int:
    return run(PlannerNode, args)
