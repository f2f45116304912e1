"""ROS node: the optimal planner plus a path follower (thin wrapper over mwcv_planner.core).

Takes ``goal_pose`` and ``obstacles`` (mwcv_msgs/ObstacleArray, merged with the ``obstacles``
parameter), each from latched or volatile publishers (RViz's "2D Goal Pose" is volatile), and the
current pose ``odometry/local``. On each new goal it plans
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

Speed (issue 18): with ``direct`` or ``pmp`` the node builds the NLPs of its problems'
structure at start-up (``nlp_expand``: expanded, seconds once, then each solve ~2x faster), so
a goal only solves. With ``replan_on_obstacles``, obstacles on the topic that change while a plan
is followed trigger a replan to the same goal from the current pose, warm-started from the
current plan (``direct``: one NLP solve, no global stage; the vehicle keeps following the old
plan meanwhile; should the warm solve fail, a cold plan); the status reports ``start`` (warm or
cold) and the number of ``replans``.

It also publishes ``planner/markers`` (visualization_msgs/MarkerArray, latched: the obstacles,
the last plan and its goal, :mod:`mwcv_planner.markers`) for a 3D view.

Frames: the planner's x, y, psi (thesis eq. 3-12) are the map's east, north and yaw (ENU,
counter-clockwise from east): plans are made and published in ``map``. The follower closes its
loop on the continuous pose of ``odometry/local`` (REP-105 ``odom``): the plan is converted into
that frame with ``map -> odom`` from ``/tf`` once per correction (when the transform has moved by
``plan_reconvert_m`` / ``plan_reconvert_deg`` since the last conversion; a correction is applied
at most ``plan_correction_rate_*`` per second), so a GNSS update moves the plan in odom instead
of making the vehicle's pose jump; the heading reference goes out in the pose's frame with its
rate over the last follow period as ``yaw_rate_radps``. A pose already in ``map`` (e.g. the simulator's truth remapped onto
``odometry/local``) needs no transform. ``/diagnostics``: pose input and the last planning result.
"""
from __future__ import annotations

import dataclasses
import math
import os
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
from mwcv_msgs_py import health as H
from mwcv_msgs_py.diagnostics import Updater
from mwcv_msgs_py.node_util import Param, declare_all, never_called, run, subscribe_latched, take_all, take_node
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
    Param("map_frame", C.FRAME_MAP, "", "frame the plans are made in (goals, obstacles, /plan)", read_only=True),
    Param("plan_reconvert_m", 0.01, "m", "map -> odom moved this far since the plan was converted: convert again",
          0.0, 100.0),
    Param("plan_reconvert_deg", 0.05, "deg", "... or turned this much", 0.0, 180.0),
    Param("plan_correction_rate_mps", 0.1, "m/s", "a correction moves the plan in odom at most this fast (0: at once)",
          0.0, 100.0),
    Param("plan_correction_rate_dps", 1.0, "deg/s", "... and turns it at most this fast (0: at once)", 0.0, 360.0),
    Param("replan_on_obstacles", True, "", "obstacles on the topic changed while following: replan to the same goal, "
          "warm-started from the current plan (direct)"),
    Param("nlp_expand", True, "", "build the direct NLP expanded at start-up (seconds once; each solve ~2x faster)",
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
        self.pose: tuple[float, float, float] | None = None  # in map (planning)
        self.pose_local: tuple[float, float, float] | None = None  # in the pose's frame (following)
        self.pose_frame = ""
        self.pose_ns = 0
        self.map_frame = p["map_frame"]
        self.map_to: dict[str, tuple[float, float, float]] = {}  # child -> (x, y, yaw) of map -> child
        self._tf_sub = None
        self.plan_conversions = 0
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
        # raw (CDR) subscriptions, decoded at the follow rate only: the 100 Hz pose and /tf would
        # otherwise cost a deserialisation each (~0.5 ms in rclpy on the loaded 2-core machine).
        # Issue 18: taken by the follower (node_util.take_node: no executor callback per message,
        # ~50 us of CPU less each; the planner was 0.055 CPU s per sim s at 5x, mostly between
        # replans), the names resolved by this node (its namespace and remaps)
        self._inputs = take_node(self, "inputs")
        self._odom_raw: bytes | None = None
        self._odom_sub = self._inputs.create_subscription(Odometry, self.resolve_topic_name(C.ODOM_LOCAL.rel),
                                                          never_called, qos_profile_sensor_data, raw=True)
        subscribe_latched(self, PoseStamped, C.GOAL, self._on_goal)
        subscribe_latched(self, ObstacleArray, C.OBSTACLES, self._on_obstacles)
        self.create_timer(1.0 / p["follow_rate_hz"], self._follow)
        self.diag = Updater(self)
        self.rate_pose = self.diag.rate(C.ODOM_LOCAL.name, 0.0, stale_s=p["odom_timeout_s"])
        self._last_result = (DiagnosticStatus.OK, "waiting for a goal", {})
        self.diag.add("planning", self._diag_planning)
        ig = [float(v) for v in p["initial_goal"]]
        if ig != [0.0] and len(ig) != 3:
            raise ValueError(f"parameter 'initial_goal' must be [x, y, yaw_deg] or [0.0], got {ig}")
        self.initial_goal = (ig[0], ig[1], math.radians(ig[2])) if len(ig) == 3 else None
        self._goal: tuple[float, float, float] | None = None
        self._last_res = None  # the last direct plan (warm start of a replan)
        self.replans = 0
        self._status(DiagnosticStatus.OK, "waiting for a goal")
        if p["method"] in ("direct", "pmp"):
            threading.Thread(target=self._prepare, daemon=True).start()

    def _prepare(self) -> None:
        """Build the NLPs of the planning problems' structure once, at start-up (a first goal
        waits for it: the build holds the planning lock). Replans then only solve."""
        from .core.direct import prepare
        try:  # Linux: this thread only, niced: the build (seconds of CPU) yields to the control loop
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except (AttributeError, OSError):
            pass
        with self._busy:
            try:
                prob = self.problem((0.0, 0.0, 0.0), (1.0e3, 0.0, 0.0), check=False)
                t = prepare(prob, expand=self.p["nlp_expand"])
            except (PlanningError, ScenarioError, ValueError) as exc:  # the first goal reports it
                self.get_logger().warn(f"planner NLP not prepared: {exc}")
                return
            self.get_logger().info(f"planner NLP built in {t:.2f} s")

    def close(self) -> None:
        """The polled inputs' helper node goes with this one (node_util.run calls this first)."""
        if self._inputs is not None:
            self._inputs.destroy_node()
            self._inputs = None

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

    def _update_pose(self) -> None:
        """Take what arrived since the last call and decode the newest pose (and the newest
        map -> odom on /tf)."""
        from rclpy.serialization import deserialize_message
        odom = take_all(self._odom_sub)
        if odom:
            now = self.diag.now_ns()
            for _ in odom:
                self.rate_pose.tick(now)
            self._odom_raw = odom[-1]
        tf_raw = take_all(self._tf_sub) if self._tf_sub is not None else []
        if tf_raw:
            from tf2_msgs.msg import TFMessage
            while tf_raw:  # newest first: the first one with map -> <pose frame> is enough
                msg = deserialize_message(tf_raw.pop(), TFMessage)
                if self._on_tf(msg):
                    break
        if self._odom_raw is not None:
            raw, self._odom_raw = self._odom_raw, None
            self._on_odom(deserialize_message(raw, Odometry))

    def _on_odom(self, msg: Odometry) -> None:
        x, y = msg.pose.pose.position.x, msg.pose.pose.position.y
        yaw = quaternion_to_yaw(msg.pose.pose.orientation)
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw):
            frame = msg.header.frame_id
            self.pose_local, self.pose_frame = (x, y, yaw), frame
            if frame and frame != self.map_frame:
                if self._tf_sub is None:
                    from tf2_msgs.msg import TFMessage
                    self._tf_sub = self._inputs.create_subscription(TFMessage, self.resolve_topic_name(C.TF.name),
                                                                    never_called, profile(C.TF), raw=True)
                T = self.map_to.get(frame)
                if T is None:
                    return  # no map -> odom yet: the pose is not known in map
                c, s = math.cos(T[2]), math.sin(T[2])
                self.pose = (T[0] + c * x - s * y, T[1] + s * x + c * y, yaw + T[2])
            else:
                self.pose = (x, y, yaw)
            self.pose_ns = stamp_to_ns(msg.header.stamp)
            if self.initial_goal is not None:
                goal, self.initial_goal = self.initial_goal, None
                self._start_goal(*goal)

    def _on_tf(self, msg) -> bool:
        """Keep map -> child transforms; True when one for the pose's frame was in ``msg``."""
        hit = False
        for t in msg.transforms:
            if t.header.frame_id == self.map_frame:
                tr = t.transform.translation
                self.map_to[t.child_frame_id] = (tr.x, tr.y, quaternion_to_yaw(t.transform.rotation))
                hit = hit or t.child_frame_id == self.pose_frame
        return hit

    def _convert_plan(self, f: PathFollower) -> bool:
        """Put the plan into the pose's frame when map -> that frame moved by more than the
        re-conversion tolerance since the last conversion; False while no transform is known."""
        if not self.pose_frame or self.pose_frame == self.map_frame:
            return True
        T = self.map_to.get(self.pose_frame)
        if T is None:
            return False
        c, s = math.cos(T[2]), math.sin(T[2])
        inv = (-(c * T[0] + s * T[1]), -(-s * T[0] + c * T[1]), -T[2])  # pose frame <- map
        fx, fy, fyaw = f.frame
        dx, dy, dyaw = inv[0] - fx, inv[1] - fy, math.remainder(inv[2] - fyaw, 2 * math.pi)
        if not getattr(f, "_converted", False):
            f.set_frame(*inv)  # the first conversion at once (nothing followed yet)
            f._converted = True
            self.plan_conversions += 1
            return True
        if math.hypot(dx, dy) <= self.p["plan_reconvert_m"] and abs(dyaw) <= math.radians(self.p["plan_reconvert_deg"]):
            return True
        # Decision (measured in the mission): a 1 Hz GNSS correction of 5-10 cm moved the plan, so the
        # pure-pursuit reference, by 1-1.6 deg at once: a 1-2.5 unit kick of the wheel commands at
        # every fix. The correction is applied at most plan_correction_rate_* per second instead
        # (10 cm in 1 s: 0.07 deg per follow step); the plan still converges to map within ~1 s.
        # Both limits hold at the vehicle, not at the odom origin (PathFollower.frame_towards).
        dt = 1.0 / self.p["follow_rate_hz"]
        vmax, wmax = self.p["plan_correction_rate_mps"] * dt, math.radians(self.p["plan_correction_rate_dps"]) * dt
        f.set_frame(*f.frame_towards(*inv, self.pose_local[:2], vmax, wmax))
        self.plan_conversions += 1
        return True

    def _on_obstacles(self, msg: ObstacleArray) -> None:
        new = np.array([[o.x_m, o.y_m, o.sigma_m, o.c] for o in msg.obstacles]).reshape(-1, 4)
        changed = new.shape != self.topic_obstacles.shape or not np.array_equal(new, self.topic_obstacles)
        self.topic_obstacles = new
        self._markers()
        if changed and self.p["replan_on_obstacles"] and self.follower is not None and self._goal is not None \
                and not self._reached_reported:  # following, not at the goal yet
            self._start_goal(*self._goal, replan=True)

    def _pose_fresh(self) -> bool:
        now = self.get_clock().now().nanoseconds
        return self.pose is not None and now - self.pose_ns <= self.p["odom_timeout_s"] * 1e9

    def _on_goal(self, msg: PoseStamped) -> None:
        self._start_goal(msg.pose.position.x, msg.pose.position.y, quaternion_to_yaw(msg.pose.orientation))

    def _start_goal(self, gx: float, gy: float, gyaw: float, replan: bool = False) -> None:
        if not all(math.isfinite(v) for v in (gx, gy, gyaw)):
            self._status(DiagnosticStatus.ERROR, "goal rejected: non-finite pose")
            return
        self._update_pose()
        if not self._pose_fresh():
            # planned as soon as a pose arrives (a goal may come before the first odometry)
            self.initial_goal = (gx, gy, gyaw)
            self._status(DiagnosticStatus.WARN, "goal received: waiting for a current pose on odometry/local "
                         "(and map -> odom on /tf)")
            return
        self.goal_seq += 1
        seq = self.goal_seq
        start = self.pose
        self._goal = (gx, gy, gyaw)
        if not replan:
            self.follower = None  # a new goal: stop following the old path (a replan follows it meanwhile)
        self._status(DiagnosticStatus.OK, f"{'replanning' if replan else 'planning'} to ({gx:.2f}, {gy:.2f}, "
                     f"{math.degrees(gyaw):.1f} deg) with {self.p['method']}")
        threading.Thread(target=self._plan, args=(seq, start, (gx, gy, gyaw), replan), daemon=True).start()

    # ------------------------------------------------------------------ planning
    def problem(self, start, goal, check: bool = True):
        """The base scenario from ``start`` to ``goal`` (x, y, yaw) with the current obstacles
        (``check=False``: without the feasibility checks, for the NLP's structure only)."""
        prob = self.base
        if self.p["speed_mps"] > 0:
            prob = prob.with_speed(float(self.p["speed_mps"]))
        if not self.p["keep_borders"]:
            prob = dataclasses.replace(prob, borders=np.zeros((0, 6)))
        # the goal yaw is taken on the branch nearest the start yaw (the model's psi is continuous)
        gyaw = start[2] + math.atan2(math.sin(goal[2] - start[2]), math.cos(goal[2] - start[2]))
        obstacles = np.vstack([self.param_obstacles, self.topic_obstacles])
        if not check:
            X0, Xf = prob.X0.copy(), prob.Xf.copy()
            X0[2:5], Xf[2:5] = (start[2], start[0], start[1]), (gyaw, goal[0], goal[1])
            return dataclasses.replace(prob, obstacles=obstacles, X0=X0, Xf=Xf,
                                       tf=float(self.p["tf_s"]) if self.p["tf_s"] > 0 else prob.tf)
        prob = prob.with_obstacles([tuple(o) for o in obstacles]).with_goal(goal[0], goal[1], gyaw)
        prob = prob.with_start(start[0], start[1], start[2])  # validates the whole problem
        if self.p["tf_s"] > 0:
            prob = dataclasses.replace(prob, tf=float(self.p["tf_s"]))
        check_feasible(prob)
        return prob

    def _plan(self, seq: int, start, goal, replan: bool = False) -> None:
        # issue 18 aim 4: the solve (seconds of CPU for a first plan under load) at a lower OS
        # priority, as the build: on the 2 cores it took the fusion's and the controller's CPU at 5x
        # ("no GNSS update for 11 s" while it solved); Linux: this thread only
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except (AttributeError, OSError):
            pass
        with self._busy:
            if seq != self.goal_seq:
                return  # a newer goal (or replan) is queued behind this one
            try:
                prob = self.problem(start, goal)
                res, how = None, "cold"
                expand = bool(self.p["nlp_expand"])
                prev = self._last_res
                if replan and prev is not None and self.p["method"] == "direct":
                    # warm start from the current plan, from its point closest to the start pose
                    k = int(np.argmin(np.hypot(prev.X[:, 3] - start[0], prev.X[:, 4] - start[1])))
                    try:
                        res, how = plan(prob, "direct", warm_start=(prev, float(prev.t_s[k])), expand=expand), "warm"
                    except PlanningError as exc:  # e.g. the obstacle sits on the old path: the global stage
                        self.get_logger().warn(f"warm replan failed ({exc.reason}), planning cold")
                if res is None:
                    res = plan(prob, self.p["method"], expand=expand)
            except (PlanningError, ScenarioError, ValueError) as exc:
                reason = getattr(exc, "reason", type(exc).__name__)
                self._status(DiagnosticStatus.ERROR, f"planning failed ({reason}): {exc}")
                self.get_logger().error(f"planning failed ({reason}): {exc}")
                return
            if seq != self.goal_seq:
                return  # a newer goal arrived meanwhile
            self._last_res = res if res.method == "direct" else None
            self.replans += int(replan)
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
                         solve_time_s=f"{res.solve_time_s:.3f}", points=str(len(path.poses)), start=how,
                         replans=str(self.replans), **extra)
            self.get_logger().info(f"plan: {res.method}, J={res.J:.4g}, {res.solve_time_s:.2f} s, "
                                   f"{len(path.poses)} points")

    # ------------------------------------------------------------------ following
    def _follow(self) -> None:
        self._update_pose()
        f = self.follower
        stamp = self.get_clock().now().to_msg()
        if f is None or not self._pose_fresh() or not self._convert_plan(f):
            self._speed(stamp, 0.0)
            return
        out = f.step(self.pose_local[0], self.pose_local[1])
        m = HeadingReference()
        m.header.stamp = stamp
        m.header.frame_id = self.pose_frame or self.map_frame
        m.heading_rad = float(out.heading_rad)
        # the reference's rate over the last follow period (0 at the goal): the controllers carry
        # the reference forward with it between two follow steps (a ramp instead of a 20 Hz staircase)
        prev = getattr(f, "_last_heading", None)
        f._last_heading = None if out.done else out.heading_rad
        m.yaw_rate_radps = 0.0 if out.done or prev is None else \
            float(math.remainder(out.heading_rad - prev, 2 * math.pi) * self.p["follow_rate_hz"])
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

    def _diag_planning(self, st: H.Status, _now_ns: int) -> None:
        level, message, values = self._last_result
        st.merge(H.ERROR if level == DiagnosticStatus.ERROR else H.WARN if level == DiagnosticStatus.WARN else H.OK,
                 message)
        if level == DiagnosticStatus.OK:
            st.message = message
        for k, v in values.items():
            st.add(k, v)
        st.add("plan_conversions", self.plan_conversions)
        if self.follower is not None and self.pose_frame and self.pose_frame != self.map_frame \
                and self.pose_frame not in self.map_to:
            st.merge(H.WARN, f"no {self.map_frame} -> {self.pose_frame} on /tf: cannot follow")

    def _status(self, level, message: str, **values) -> None:
        self._last_result = (level, message, dict(values))
        s = DiagnosticStatus(level=level, name="planner", message=message, hardware_id="")
        s.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self.pub_status.publish(s)


def main(args=None) -> int:
    return run(PlannerNode, args)
