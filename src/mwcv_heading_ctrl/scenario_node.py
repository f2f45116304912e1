"""ROS node: the evaluation scenario's driver for the heading loop over DDS (``mwcv ctrl-eval --dds``).

Stands between the simulated plant and the controller, where a sensor would be: subscribes
``ground_truth/odom`` and republishes it on ``odometry/local`` (the controllers' input) with the scenario's output
disturbance d(t) and measurement noise added to the yaw; publishes the scenario's reference on
``heading_ref`` (relative to the initial yaw) at ``rate_hz``; records truth, disturbance, noise
and the ``wheel_cmd`` it sees, and writes them to ``output`` (npz) when the scenario is over (and
on shutdown, if it ended early). ``ref`` in the npz holds the references as published (scenario
time of each message, value [deg]): on a loaded machine the timer fires late, so a step reaches
the controller a tick or more after the scenario's nominal step time (measured: 30-75 ms at 1x
real time beside other tests), which a twin must be given to be comparable.

The scenario clock starts (t = 0) at the first tick after both a heading and a wheel command
have been seen, i.e. once plant and controller are talking; before that the heading passes
through unchanged and no reference is published (the controller holds zero).

With ``republish`` false (scenarios without disturbance and noise) the controller reads the
plant's truth directly and this node only publishes the reference and records.

Fault injection for tests (``fault``): ``nan_heading`` publishes a NaN yaw, ``stale_heading`` stops publishing
the heading, both for ``fault_start_s`` <= t < ``fault_end_s``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from mwcv_msgs.msg import HeadingReference, WheelCommands
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from mwcv_heading_ctrl.core import scenarios
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.conv import quaternion_to_yaw, stamp_to_ns, wrap_pi, yaw_to_quaternion
from mwcv_msgs_py.node_util import Param, declare_all, run
from mwcv_msgs_py.qos import profile

PARAMS = [
    Param("scenario", "step25", "", f"scenario: {' | '.join(scenarios.SCENARIOS)}", read_only=True),
    Param("rate_hz", 100.0, "Hz", "reference publish rate", 0.1, 2000.0, read_only=True),
    Param("noise_sample_time_s", 0.01, "s", "sample time the noise PSD is converted at (the heading period)",
          1e-5, 1.0, read_only=True),
    Param("output", "", "", "npz file written when the scenario is over ('' = none)", read_only=True),
    Param("republish", True, "", "republish the heading (with d, noise, faults) on odometry/local", read_only=True),
    Param("fault", "none", "", "none | nan_heading | stale_heading (heading faults, for tests)", read_only=True),
    Param("fault_start_s", 0.0, "s", "fault window start (scenario time)", 0.0, 1e6, read_only=True),
    Param("fault_end_s", 0.0, "s", "fault window end (scenario time)", 0.0, 1e6, read_only=True),
]


class ScenarioNode(Node):
    def __init__(self) -> None:
        super().__init__("ctrl_scenario")
        p = declare_all(self, PARAMS)
        self.sc = scenarios.get(p["scenario"])
        if p["fault"] not in ("none", "nan_heading", "stale_heading"):
            raise ValueError(f"parameter 'fault': must be none, nan_heading or stale_heading, got '{p['fault']}'")
        self.fault, self.f0, self.f1 = p["fault"], p["fault_start_s"], p["fault_end_s"]
        self.output = Path(p["output"]) if p["output"] else None
        self.republish = p["republish"]
        sigma = self.sc.noise_sigma_deg(p["noise_sample_time_s"])
        self._rng = np.random.default_rng(self.sc.noise_seed)
        self._sigma = sigma
        self.t0_ns: int | None = None
        self.yaw0: float | None = None
        self._yaw_unwrapped: float | None = None
        self._last_yaw = 0.0
        self._seen_cmd = False
        self._written = False
        self.rows: list[tuple[float, ...]] = []  # t, heading_deg (rel. initial), d, n, r
        self.cmds: list[tuple[float, ...]] = []  # t, r1, r2, l1, l2, status, fallback (mpc: 1 = alloc's)
        self.refs: list[tuple[float, float]] = []  # t, r [deg] as published
        self.pub_odom = self.create_publisher(Odometry, C.ODOM_LOCAL.rel, profile(C.ODOM_LOCAL))
        self.pub_ref = self.create_publisher(HeadingReference, C.HEADING_REF.rel, profile(C.HEADING_REF))
        self.create_subscription(Odometry, C.GROUND_TRUTH.rel, self._on_truth, qos_profile_sensor_data)
        self.create_subscription(WheelCommands, C.WHEEL_CMD.rel, self._on_cmd, profile(C.WHEEL_CMD))
        self.create_timer(1.0 / p["rate_hz"], self._tick)
        self.get_logger().info(f"scenario {self.sc.name}: {self.sc.description}, {self.sc.duration_s:g} s"
                               + (f", noise sigma {sigma:.3f} deg per heading sample" if sigma else ""))

    def _t(self, stamp_ns: int) -> float | None:
        return None if self.t0_ns is None else (stamp_ns - self.t0_ns) * 1e-9

    def _on_truth(self, msg: Odometry) -> None:
        yaw = quaternion_to_yaw(msg.pose.pose.orientation)
        if self.yaw0 is None:
            self.yaw0, self._yaw_unwrapped = yaw, yaw
        else:
            self._yaw_unwrapped += wrap_pi(yaw - self._last_yaw)
        self._last_yaw = yaw
        t = self._t(stamp_to_ns(msg.header.stamp))
        d = n = 0.0
        if t is not None and t >= 0.0:
            d = float(self.sc.disturbance(t))
            n = float(self._rng.normal(0.0, self._sigma)) if self._sigma else 0.0
            self.rows.append((t, math.degrees(self._yaw_unwrapped - self.yaw0), d, n,
                              float(self.sc.reference_deg(t))))
            if t >= self.sc.duration_s and not self._written:
                self.write()
            if self.fault != "none" and self.f0 <= t < self.f1:
                if self.fault == "stale_heading":
                    return
                yaw = math.nan
        if not self.republish:
            return
        out = Odometry()
        out.header = msg.header
        out.child_frame_id = msg.child_frame_id
        out.pose = msg.pose
        out.twist = msg.twist
        if math.isnan(yaw):
            out.pose.pose.orientation.x = out.pose.pose.orientation.y = math.nan
            out.pose.pose.orientation.z = out.pose.pose.orientation.w = math.nan
        else:
            out.pose.pose.orientation = yaw_to_quaternion(yaw + math.radians(d + n))
        self.pub_odom.publish(out)

    def _on_cmd(self, msg: WheelCommands) -> None:
        self._seen_cmd = True
        t = self._t(stamp_to_ns(msg.header.stamp))
        if t is not None and t >= 0.0:
            self.cmds.append((t, msg.r1, msg.r2, msg.l1, msg.l2, float(msg.status),
                              float(msg.controller.endswith(":fallback"))))

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.t0_ns is None:
            if self.yaw0 is None or not self._seen_cmd or now == 0:
                return
            self.t0_ns = now
        t = (now - self.t0_ns) * 1e-9
        m = HeadingReference()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = C.FRAME_MAP
        r = float(self.sc.reference_deg(t))
        m.heading_rad = float(self.yaw0 + math.radians(r))
        self.pub_ref.publish(m)
        self.refs.append((t, r))

    def write(self) -> None:
        if self.output is None:
            self._written = True
            return
        self.output.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.output.with_suffix(".tmp.npz")
        np.savez(tmp, truth=np.array(self.rows).reshape(-1, 5), cmd=np.array(self.cmds).reshape(-1, 7),
                 ref=np.array(self.refs).reshape(-1, 2),
                 scenario=self.sc.name, complete=bool(self.rows and self.rows[-1][0] >= self.sc.duration_s))
        tmp.replace(self.output)
        self._written = True
        self.get_logger().info(f"scenario {self.sc.name} over: {len(self.rows)} heading samples, "
                               f"{len(self.cmds)} commands -> {self.output}")

    def close(self) -> None:
        if not self._written:
            self.write()


def main(args=None) -> int:
    return run(ScenarioNode, args)
