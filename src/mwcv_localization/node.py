"""ROS node: the GPS/INS fusion (thin wrapper over :class:`mwcv_localization.core.fusion.LooseFusion`).

Subscribes ``imu/data``, ``gps/fix``, ``gps/vel``, ``compass/heading`` and ``vehicle/speed`` (sensor-data QoS) and
pushes every message into the core's time-ordered queue by its *header stamp*; a timer drains
the queue up to the newest *IMU* stamp seen (minus the core's ``latency_window_s``), so the node
gives the same result whatever the arrival timing, with wall time, sim time or a replayed bag.
The IMU is the horizon because rclpy's executor takes one message per ready subscription per
cycle: under load the 100-500 Hz IMU queue lags the 1-10 Hz GNSS one, and a horizon driven by
GNSS stamps would declare the lagging IMU samples late. When the IMU stops for longer than
``imu_stall_s`` (of GNSS stamp time), the newest stamp of any input drives the horizon.
Publishes ``odometry/filtered``, ``gps/filtered`` and ``localization/status``.

Outputs are built by the same functions as ``mwcv fuse`` (:mod:`mwcv_localization.msgconv`,
rosbags objects) and published as their CDR bytes, so the offline and the live paths cannot
drift apart.
"""
from __future__ import annotations

import collections
import dataclasses
import math
import time

import numpy as np

from geometry_msgs.msg import TwistWithCovarianceStamped
from mwcv_msgs.msg import HeadingReference, LocalizationStatus, WheelCommands
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Imu, NavSatFix

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore
from mwcv_msgs_py.node_util import Param, declare_all, run
from mwcv_msgs_py.qos import profile

from . import msgconv as M
from .core.fusion import FusionOutput, FusionStatus, LooseFusion
from .offline import make_fusion
from .core.predict import extrapolate
from .core.params import PARAMS as CORE_PARAMS, FusionParams

PARAMS = [*CORE_PARAMS] + [
    Param("process_period_s", 0.01, "s", "how often the queue is drained and outputs published (node clock)",
          0.001, 1.0, read_only=True),
    Param("imu_stall_s", 1.0, "s", "IMU silent this long (in other inputs' stamp time): process by them", 0.01, 60.0),
    # 2 s: a loaded 2-core machine stalls every input for 0.5 s now and then (measured in the
    # mission), and what arrives after a flush with older stamps is dropped; a bag's end waits 2 s
    Param("flush_after_s", 2.0, "s", "no input for this long (wall): process what is queued (end of a bag)", 0.01, 60.0),
    # robot_localization's reset_on_time_jump: a looped bag (`mwcv replay --loop`) or a restarted
    # source sends stamps from the past, which the running filter would all drop as late. 1 s is
    # far beyond the out-of-order spread the queue absorbs (latency_window_s) and far below a loop.
    Param("reset_on_time_jump_s", 1.0, "s",
          "an input stamp this much older than the newest of its topic: input time jumped back, start a fresh "
          "filter from the same parameters (0: never)", 0.0, 1e6, read_only=True),
    Param("predict_to_newest_imu", False, "",
          "publish odometry/filtered carried forward to the newest IMU sample (low latency for control loops; "
          "the offline fuse writes the un-predicted output)", read_only=True),
]


class FusionNode(Node):
    def __init__(self) -> None:
        super().__init__("fusion")
        p = declare_all(self, PARAMS)
        node_only = ("process_period_s", "imu_stall_s", "flush_after_s", "predict_to_newest_imu",
                     "reset_on_time_jump_s")
        core = {k: v for k, v in p.items() if k not in node_only}
        self.predict = p["predict_to_newest_imu"]
        self._gyro: collections.deque = collections.deque(maxlen=2000)  # (stamp_ns, omega base_link)
        self.flush_after_s = p["flush_after_s"]
        self._last_rx = time.monotonic()
        self._flushed = True
        self.imu_stall_ns = int(p["imu_stall_s"] * 1e9)
        # mode loose: LooseFusion on gps/fix; loose_raw/tight/switching: TightFusion on gnss/raw
        self.core_params = FusionParams(**core)
        self.fusion = make_fusion(self.core_params)  # ValueError -> clear exit 2
        self.jump_ns = int(p["reset_on_time_jump_s"] * 1e9)
        self.resets = 0  # fresh cores after a backward time jump (in the status message)
        self._stale: dict[str, int] = {}  # topics whose messages may still be of the time before a reset
        self._newest_in: dict[str, int] = {}  # newest stamp per input topic since the last reset
        self.ts = typestore()
        self.newest_ns: int | None = None
        self.newest_imu_ns: int | None = None
        self._last_warning = ""
        # IMU at up to 500 Hz: a deeper queue than the sensor-data default (5) so a busy
        # executor does not drop samples; still BEST_EFFORT to match any sensor publisher.
        imu_qos = QoSProfile(depth=200, history=HistoryPolicy.KEEP_LAST,
                             reliability=qos_profile_sensor_data.reliability,
                             durability=qos_profile_sensor_data.durability)
        self.create_subscription(Imu, C.IMU.rel, self._on_imu, imu_qos)
        # the 10-40 Hz inputs too: the sensor-data depth 5 dropped 10-35 % of /vehicle/speed and
        # /gps/fix in a replay at 2x on a loaded machine (counted per pass of `mwcv replay --loop`)
        qos_in = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST, reliability=imu_qos.reliability,
                            durability=imu_qos.durability)
        self.create_subscription(NavSatFix, C.GPS_FIX.rel, lambda m: self._on(C.GPS_FIX.name, m), qos_in)
        self.create_subscription(TwistWithCovarianceStamped, C.GPS_VEL.rel, lambda m: self._on(C.GPS_VEL.name, m),
                                 qos_in)
        self.create_subscription(HeadingReference, C.COMPASS.rel, lambda m: self._on(C.COMPASS.name, m), qos_in)
        if p["mode"] != "loose":  # raw epochs -> TightFusion.push_raw_epoch (via M.feed)
            from mwcv_msgs.msg import GnssRawEpoch

            self.create_subscription(GnssRawEpoch, C.GNSS_RAW.rel, lambda m: self._on(C.GNSS_RAW.name, m), qos_in)
        # wheel commands veto the standstill detector (non-zero steering = driven); optional input
        self.create_subscription(WheelCommands, C.WHEEL_CMD.rel,
                                 lambda m: self.fusion.push_wheel_cmd(M.stamp_ns(m.header), (m.r1, m.r2, m.l1, m.l2)),
                                 profile(C.WHEEL_CMD))
        # forward speed (wheel odometer), optional: used whenever a source publishes (odom_* params)
        self.create_subscription(TwistWithCovarianceStamped, C.VEHICLE_SPEED.rel,
                                 lambda m: self._on(C.VEHICLE_SPEED.name, m), qos_in)
        self.pub_odom = self.create_publisher(Odometry, C.ODOM_FILTERED.rel, profile(C.ODOM_FILTERED))
        self.pub_fix = self.create_publisher(NavSatFix, C.GPS_FILTERED.rel, profile(C.GPS_FILTERED))
        self.pub_status = self.create_publisher(LocalizationStatus, C.LOC_STATUS.rel, profile(C.LOC_STATUS))
        self.create_timer(p["process_period_s"], self._drain)

    def _on_imu(self, msg: Imu) -> None:
        if not self._on(C.IMU.name, msg):
            return
        t = M.stamp_ns(msg.header)
        if self.predict:
            w = msg.angular_velocity
            if math.isfinite(w.x) and math.isfinite(w.y) and math.isfinite(w.z):  # the core drops the others too
                self._gyro.append((t, self.fusion.R_mount @ np.array((w.x, w.y, w.z))))
        if self.newest_imu_ns is None or t > self.newest_imu_ns:
            self.newest_imu_ns = t

    def _on(self, topic: str, msg) -> bool:
        self._last_rx = time.monotonic()
        t = M.stamp_ns(msg.header)
        if self.jump_ns:
            last = self._newest_in.get(topic)
            if topic in self._stale:  # its first message since a reset: the old time base's tail?
                if self.newest_ns is not None and t > self.newest_ns + self.jump_ns:
                    return False  # yes (queued behind the jump on a lagging subscription): dropped
                del self._stale[topic]  # per-topic delivery is in order: the rest is new
            elif last is not None and t < last - self.jump_ns:
                self._reset_on_jump(topic, t, last)
                last = None
            self._newest_in[topic] = t if last is None or t > last else last
        self._flushed = False
        M.feed(self.fusion, topic, msg)
        if self.newest_ns is None or t > self.newest_ns:
            self.newest_ns = t
        return True

    def _reset_on_jump(self, topic: str, t: int, last: int) -> None:
        """Input time jumped back: publish what the old filter holds, start a fresh one."""
        self._publish(self.fusion.flush())
        self.fusion = make_fusion(self.core_params)  # the core's public API only
        self.resets += 1
        self._stale = {k: v for k, v in self._newest_in.items() if k != topic}
        self._newest_in.clear()
        self._gyro.clear()
        self.newest_ns = self.newest_imu_ns = None
        self._last_warning = ""
        self.get_logger().warn(f"{topic} stamp {t * 1e-9:.3f} s is {(last - t) * 1e-9:.3f} s older than its newest: "
                               f"input time jumped back, fusion reset (reset {self.resets})")

    def _predicted(self, out: FusionOutput) -> FusionOutput:
        """``out`` carried forward over the IMU samples received after it (core.predict)."""
        g = self._gyro  # in arrival (= stamp) order; older samples are no longer needed
        while g and g[0][0] < out.stamp_ns:
            g.popleft()
        if not g or g[0][0] != out.stamp_ns:
            return out
        return extrapolate(out, g, g[0][1] - np.asarray(out.angular_velocity_body_radps))

    def horizon_ns(self) -> int | None:
        if self.newest_imu_ns is None or self.newest_ns - self.newest_imu_ns > self.imu_stall_ns:
            return self.newest_ns
        return self.newest_imu_ns

    def _drain(self) -> None:
        if self.newest_ns is None:
            return
        if not self._flushed and time.monotonic() - self._last_rx > self.flush_after_s:
            items = self.fusion.flush()  # inputs stopped (end of a bag): nothing later can arrive
            self.get_logger().info(f"inputs idle for {self.flush_after_s:g} s: queue flushed ({len(items)} outputs)")
            self._flushed = True
        else:
            items = self.fusion.process_until(self.horizon_ns())
        self._publish(items)
        w = self.fusion.last_warning
        if w and w != self._last_warning:
            self.get_logger().warn(w, throttle_duration_sec=2.0)
            self._last_warning = w

    def _publish(self, items) -> None:
        for item in items:
            if isinstance(item, FusionOutput):
                odom = self._predicted(item) if self.predict else item
                self.pub_odom.publish(bytes(self.ts.serialize_cdr(M.odometry_msg(odom), C.ODOM_FILTERED.type)))
                self.pub_fix.publish(bytes(self.ts.serialize_cdr(M.filtered_fix_msg(item), C.GPS_FILTERED.type)))
            elif isinstance(item, FusionStatus):
                if self.resets:
                    item = dataclasses.replace(item, message=f"{item.message}; resets on time jump: {self.resets}"
                                               if item.message else f"resets on time jump: {self.resets}")
                self.pub_status.publish(bytes(self.ts.serialize_cdr(M.status_msg(item), C.LOC_STATUS.type)))


def main(args=None) -> int:
    return run(FusionNode, args)
