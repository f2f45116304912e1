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

Frames (REP-105, issue 16; the bookkeeping is :mod:`mwcv_localization.core.frames`): with
``publish_tf`` it publishes ``map -> odom`` and ``odom -> base_link`` on ``/tf`` at every output
and ``base_link -> imu_link`` (``imu_mounting_rpy_deg``), ``base_link -> gps_link``
(``lever_arm_m``) once on ``/tf_static``; ``odometry/local`` is the continuous pose in ``odom``
that control loops close on. Frame names are robot_localization's parameters (``map_frame``,
``odom_frame``, ``base_link_frame``, ``world_frame``), so a vehicle's frames can be prefixed.
``set_pose`` (geometry_msgs/PoseWithCovarianceStamped in map) re-initialises the filter at that
pose, ``~/reset`` (std_srvs/Trigger) restarts its alignment; ``/diagnostics`` reports input
rates, the filter's mode, NIS against its gate, covariance health and rejected/late counts.

Outputs are built by the same functions as ``mwcv fuse`` (:mod:`mwcv_localization.msgconv` on
the message codec :mod:`mwcv_msgs_py.codec`, rosbags objects) and published as their CDR bytes,
so the offline and the live paths cannot drift apart.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped, TwistWithCovarianceStamped
from mwcv_msgs.msg import HeadingReference, LocalizationStatus, WheelCommands
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, NavSatFix
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from mwcv_msgs_py import contract as C
from mwcv_msgs_py import health as H
from mwcv_msgs_py.bag import typestore
from mwcv_msgs_py import codec
from mwcv_msgs_py.codec import rclpy_types, stamp_ns as header_ns
from mwcv_msgs_py.diagnostics import Updater
from mwcv_msgs_py.node_util import Param, declare_all, never_called, run, take_all, take_node
from mwcv_msgs_py.qos import profile

from . import msgconv as M
from .core.eskf import chi2_gate
from .core.factory import make_fusion
from .core.frames import ContinuousPrediction, OdomTracker, Pose, nav_at_map_pose
from .core.fusion import FusionOutput, FusionStatus, LooseFusion, Mode
from .core.rotation import quat_to_dcm, rpy_to_dcm
from .core.predict import PredictionGyro
from .core.params import PARAMS as CORE_PARAMS, FusionParams

PARAMS = [*CORE_PARAMS] + [
    Param("process_period_s", 0.01, "s", "how often the queue is drained and outputs published (node clock)",
          0.001, 1.0, read_only=True),
    # issue 18/16: each executor dispatch costs the node ~0.2 ms of CPU under load (node_util's
    # executor decision), as much as the filter step: a 100 Hz drain timer beside the 100 Hz IMU
    # doubled the dispatches. The IMU callback drains right after its push (outputs leave up to
    # one process period earlier) and the timer, at max(process_period_s, 0.1 s), only does what
    # no IMU message does: the idle flush and the GNSS-driven horizon of a silent IMU (outputs
    # come with IMU samples only). The outputs are the same: the core orders by stamp, whatever
    # the arrival or drain timing (module docstring).
    Param("drain_on_imu", True, "", "drain the queue in the IMU callback (the timer then runs at "
          "max(process_period_s, 0.1 s) for the idle flush and a silent IMU)", read_only=True),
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
    # REP-105 frames, named as robot_localization names them (a vehicle prefix goes here)
    Param("publish_tf", True, "", "publish map -> odom -> base_link on /tf and the sensor mounts on /tf_static",
          read_only=True),
    Param("map_frame", C.FRAME_MAP, "", "world-fixed frame of odometry/filtered (ENU at the datum)", read_only=True),
    Param("odom_frame", C.FRAME_ODOM, "", "continuous frame of odometry/local", read_only=True),
    Param("base_link_frame", C.FRAME_BASE, "", "vehicle body frame (FLU)", read_only=True),
    Param("world_frame", C.FRAME_MAP, "",
          "map_frame: /tf gets map -> odom and odom -> base_link; odom_frame: only odom -> base_link "
          "(another node owns map -> odom)", read_only=True),
    Param("imu_frame", C.FRAME_IMU, "", "IMU frame on /tf_static (rotation imu_mounting_rpy_deg)", read_only=True),
    Param("gps_frame", C.FRAME_GPS, "", "GNSS antenna frame on /tf_static (offset lever_arm_m)", read_only=True),
    Param("odom_max_gap_s", 1.0, "s", "outputs further apart than this are not dead-reckoned over (odom holds)",
          0.01, 60.0, read_only=True),
    # with predict_to_newest_imu: the published odom track is dead-reckoned output to output and
    # pulled towards the prediction at most this fast (core/frames.py ContinuousPrediction):
    # 0.05 m/s is 3 % of the mission's 1.5 m/s. The turn rate's pull 1 rad/s (0.6 deg per 10 ms):
    # the track's attitude follows the prediction (whose rotation in odom is the gyro's, continuous);
    # with 0.01 rad/s the track dead-reckoned on the output's rate, 0.1-0.5 s old under load, fell
    # 8-9 deg behind a step turn and map -> odom moved with it (test_two_hosts, fresh-clone runs)
    Param("odom_pull_mps", 0.05, "m/s", "predicted odom track: largest speed of its pull towards the prediction",
          1e-4, 10.0, read_only=True),
    Param("odom_pull_radps", 1.0, "rad/s", "predicted odom track: largest turn rate of its pull towards the "
          "prediction", 1e-5, 1.0, read_only=True),
    # /diagnostics (mwcv_msgs_py.health): expected input rates, tolerance, staleness
    Param("diag_imu_hz", 100.0, "Hz", "expected imu/data rate", 0.0, 10000.0, read_only=True),
    Param("diag_gnss_hz", 1.0, "Hz", "expected gps/fix (loose) or gnss/raw (raw modes) rate", 0.0, 100.0,
          read_only=True),
    Param("diag_rate_tolerance", 0.3, "", "relative band around an expected rate before WARN", 0.0, 0.99,
          read_only=True),
    Param("diag_imu_stale_s", 1.0, "s", "no IMU this long: ERROR", 0.01, 60.0, read_only=True),
    Param("diag_gnss_stale_s", 3.0, "s", "no GNSS this long: WARN (dead reckoning) / ERROR in loose mode", 0.01, 600.0,
          read_only=True),
    Param("diag_max_horizontal_std_m", 5.0, "m", "horizontal sigma above this: WARN", 0.001, 1e6, read_only=True),
]


class FusionNode(Node):
    def __init__(self) -> None:
        super().__init__("fusion")
        p = declare_all(self, PARAMS)
        core_names = {q.name for q in CORE_PARAMS}  # the rest of PARAMS is the node's own
        core = {k: v for k, v in p.items() if k in core_names}
        self.predict = p["predict_to_newest_imu"]
        self.flush_after_s = p["flush_after_s"]
        self._last_rx = time.monotonic()
        self._flushed = True
        self.imu_stall_ns = int(p["imu_stall_s"] * 1e9)
        # mode loose: LooseFusion on gps/fix; loose_raw/tight/switching: TightFusion on gnss/raw
        self.fusion = make_fusion(FusionParams(**core))  # ValueError -> clear exit 2
        # the samples a prediction is carried over, screened as the filter screens them (core/predict.py)
        self._gyro = PredictionGyro(self.fusion.screen, self.fusion.R_mount)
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
        # Imu and NavSatFix taken as their CDR bytes (raw=True) and read by the codec's readers
        # (codec.imu_from_cdr / fix_from_cdr: the values rclpy's message would give; issue 18):
        # rclpy's message object per 100 Hz sample cost more CPU than the filter step under load
        # (the outputs then fell 0.2-0.5 s behind, issue 16); measured in docs/fusion.md
        self.create_subscription(Imu, C.IMU.rel, self._on_imu_cdr, imu_qos, raw=True)
        # the 10-40 Hz inputs too: the sensor-data depth 5 dropped 10-35 % of /vehicle/speed and
        # /gps/fix in a replay at 2x on a loaded machine (counted per pass of `mwcv replay --loop`)
        qos_in = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST, reliability=imu_qos.reliability,
                            durability=imu_qos.durability)
        self.create_subscription(NavSatFix, C.GPS_FIX.rel, self._on_fix_cdr, qos_in, raw=True)
        self.create_subscription(TwistWithCovarianceStamped, C.GPS_VEL.rel, lambda m: self._on(C.GPS_VEL.name, m),
                                 qos_in)
        if p["mode"] != "loose":  # raw epochs -> TightFusion.push_raw_epoch (via M.feed)
            from mwcv_msgs.msg import GnssRawEpoch

            self.create_subscription(GnssRawEpoch, C.GNSS_RAW.rel, lambda m: self._on(C.GNSS_RAW.name, m), qos_in)
        self.create_subscription(HeadingReference, C.COMPASS.rel, lambda m: self._on(C.COMPASS.name, m), qos_in)
        # forward speed (wheel odometer), optional: used whenever a source publishes (odom_* params)
        self.create_subscription(TwistWithCovarianceStamped, C.VEHICLE_SPEED.rel,
                                 lambda m: self._on(C.VEHICLE_SPEED.name, m), qos_in)
        # Wheel commands veto the standstill detector (non-zero steering = driven; optional input).
        # Polled (issue 18 aim 4, graph12): taken from a helper node no executor spins
        # (node_util.take_node) at the start of every IMU callback and drain timer call, not
        # through an executor callback each: 100 callbacks per sim s less (500 per wall s at 5x),
        # none of them queued ahead of an IMU sample (what the plant's lockstep waits for). The core
        # gets the same: the commands are looked up by stamp, not queued, and set no horizon
        # (push_wheel_cmd). Not the compass or the speed: they are measurements whose stamps move
        # the horizon, and taking every one queued at once can run it ahead of a lagging IMU queue
        # (tried: a start at load 15 with them polled never aligned, the IMU dropped as late for
        # 238 s of sim time, the failure the module docstring's IMU horizon is there to avoid);
        # measured in docs/orchestration.md (graph12).
        self._inputs = take_node(self, "inputs")
        wheel_qos = profile(C.WHEEL_CMD)
        wheel_qos = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=wheel_qos.reliability,
                               durability=wheel_qos.durability)
        self._wheel_sub = self._inputs.create_subscription(
            WheelCommands, self.resolve_topic_name(C.WHEEL_CMD.rel), never_called, wheel_qos, raw=True)
        self.pub_odom = self.create_publisher(Odometry, C.ODOM_FILTERED.rel, profile(C.ODOM_FILTERED))
        self.pub_fix = self.create_publisher(NavSatFix, C.GPS_FILTERED.rel, profile(C.GPS_FILTERED))
        self.pub_status = self.create_publisher(LocalizationStatus, C.LOC_STATUS.rel, profile(C.LOC_STATUS))
        self.drain_on_imu = p["drain_on_imu"]
        self.create_timer(max(p["process_period_s"], 0.1) if self.drain_on_imu else p["process_period_s"],
                          self._on_timer)
        self.core_params = core
        # REP-105 frames: the odom track and map -> odom (pure core: core/frames.py)
        self.frames = {k: p[k] for k in ("map_frame", "odom_frame", "base_link_frame", "imu_frame", "gps_frame")}
        if p["world_frame"] not in (p["map_frame"], p["odom_frame"]):
            raise ValueError(f"parameter 'world_frame' = {p['world_frame']!r} must be map_frame "
                             f"({p['map_frame']!r}) or odom_frame ({p['odom_frame']!r})")
        self.tf_map_odom = p["world_frame"] == p["map_frame"]
        self.publish_tf = p["publish_tf"]
        self.odom = OdomTracker(p["odom_max_gap_s"])
        self.odom_pub = ContinuousPrediction(p["odom_max_gap_s"], p["odom_pull_mps"], p["odom_pull_radps"])
        self._tf_last_ns: int | None = None
        self.pub_local = self.create_publisher(Odometry, C.ODOM_LOCAL.rel, profile(C.ODOM_LOCAL))
        if self.publish_tf:
            self.pub_tf = self.create_publisher(TFMessage, C.TF.name, profile(C.TF))
            self.pub_tf_static = self.create_publisher(TFMessage, C.TF_STATIC.name, profile(C.TF_STATIC))
            self.pub_tf_static.publish(self._static_tf())
        self.create_subscription(PoseWithCovarianceStamped, C.SET_POSE.rel, self._on_set_pose, profile(C.SET_POSE))
        self.create_service(Trigger, "~/reset", self._on_reset)
        # /diagnostics: one entry per input, one for the filter
        self.diag = Updater(self)
        tol = p["diag_rate_tolerance"]
        loose = p["mode"] == "loose"
        self._rates = {
            C.IMU.name: self.diag.rate(C.IMU.name, p["diag_imu_hz"], tolerance=tol, stale_s=p["diag_imu_stale_s"]),
            C.GPS_FIX.name: self.diag.rate(C.GPS_FIX.name, p["diag_gnss_hz"] if loose else 0.0, tolerance=tol,
                                           stale_s=p["diag_gnss_stale_s"], required=loose),
            C.GPS_VEL.name: self.diag.rate(C.GPS_VEL.name, 0.0, stale_s=p["diag_gnss_stale_s"], required=False),
            C.COMPASS.name: self.diag.rate(C.COMPASS.name, 0.0, required=False),
            C.VEHICLE_SPEED.name: self.diag.rate(C.VEHICLE_SPEED.name, 0.0, required=False),
        }
        if not loose:
            self._rates[C.GNSS_RAW.name] = self.diag.rate(C.GNSS_RAW.name, p["diag_gnss_hz"], tolerance=tol,
                                                          stale_s=p["diag_gnss_stale_s"])
        self.diag_max_hstd = p["diag_max_horizontal_std_m"]
        self._last_status: FusionStatus | None = None
        self._last_status_rx: int | None = None  # node time of the last FusionStatus
        self._status_period_s = 1.0 / core["status_rate_hz"]
        self.diag.add("filter", self._diag_filter)

    def close(self) -> None:
        """The polled inputs' helper node goes with this one (node_util.run calls this first)."""
        if self._inputs is not None:
            self._inputs.destroy_node()
            self._inputs = None

    def _take_inputs(self) -> None:
        """The wheel commands queued since the last call, into the core (the subscription's
        comment in ``__init__``)."""
        for raw in take_all(self._wheel_sub):
            if raw[1] == 1:
                t, u = codec.wheel_cmd_from_cdr(raw)
            else:  # big-endian: rclpy's deserialiser
                m = deserialize_message(raw, WheelCommands)
                t, u = header_ns(m.header), (m.r1, m.r2, m.l1, m.l2)
            self.fusion.push_wheel_cmd(t, u)

    def _on_timer(self) -> None:
        self._take_inputs()
        self._drain()

    def _on_imu_cdr(self, raw: bytes) -> None:
        """imu/data as CDR bytes: read by :func:`~mwcv_msgs_py.codec.imu_from_cdr` (a big-endian
        message, which no x86/ARM publisher sends, by rclpy's deserialiser). The polled wheel
        commands that came before it first (:meth:`_take_inputs`)."""
        self._take_inputs()
        if raw[1] != 1:
            self._on_imu(deserialize_message(raw, Imu))
            return
        self._rates[C.IMU.name].tick(self.diag.now_ns())
        t, w, f, gyro_cov, accel_cov = codec.imu_from_cdr(raw)
        if not self._accept(C.IMU.name, t):
            return
        self.fusion.push_imu(t, w, f, gyro_cov, accel_cov)  # as msgconv.feed_cdr (mwcv fuse)
        self._imu_fed(t, w, f)

    def _on_imu(self, msg: Imu) -> None:
        self._rates[C.IMU.name].tick(self.diag.now_ns())
        if not self._on(C.IMU.name, msg):
            return
        w, a = msg.angular_velocity, msg.linear_acceleration
        self._imu_fed(header_ns(msg.header), (w.x, w.y, w.z), (a.x, a.y, a.z))

    def _imu_fed(self, t: int, w, f) -> None:
        if self.predict:
            self._gyro.add(t, w, f)
        if self.newest_imu_ns is None or t > self.newest_imu_ns:
            self.newest_imu_ns = t
        if self.drain_on_imu:
            self._drain()

    def _on_fix_cdr(self, raw: bytes) -> None:
        """gps/fix as CDR bytes (:func:`~mwcv_msgs_py.codec.fix_from_cdr`)."""
        if raw[1] != 1:
            self._on(C.GPS_FIX.name, deserialize_message(raw, NavSatFix))
            return
        self._rates[C.GPS_FIX.name].tick(self.diag.now_ns())
        fix = codec.fix_from_cdr(raw)
        if self._accept(C.GPS_FIX.name, fix["stamp_ns"]):
            self.fusion.push_fix(**fix)

    def _on(self, topic: str, msg) -> bool:
        mon = self._rates.get(topic)
        if mon is not None and topic != C.IMU.name:
            mon.tick(self.diag.now_ns())
        if not self._accept(topic, header_ns(msg.header)):
            return False
        M.feed(self.fusion, topic, msg)
        return True

    def _accept(self, topic: str, t: int) -> bool:
        """The bookkeeping of an input stamped ``t`` before it is fed (False: dropped, the tail
        of the time before a reset): arrival time, backward time jumps, the newest stamp."""
        self._last_rx = time.monotonic()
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
        if self.newest_ns is None or t > self.newest_ns:
            self.newest_ns = t
        return True

    def _reset_on_jump(self, topic: str, t: int, last: int) -> None:
        """Input time jumped back: publish what the old filter holds, start a fresh one."""
        self._publish(self.fusion.flush())
        self.fusion = make_fusion(FusionParams(**self.core_params))  # the core's public API only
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
        return self._gyro.predict(out)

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
        if not items:  # most drains (one per IMU message: drain_on_imu) bring no output
            return
        f = self.frames
        outs = [(it, self._predicted(it) if self.predict else it) for it in items if isinstance(it, FusionOutput)]
        # several outputs of one drain carried to the same newest IMU sample: only the last (newest
        # filter state) is published as odometry and TF (one pose per stamp); all enter the odom track
        last_of_stamp = {id(it): k + 1 == len(outs) or outs[k + 1][1].stamp_ns != od.stamp_ns
                         for k, (it, od) in enumerate(outs)}
        predicted = {id(it): od for it, od in outs}
        for item in items:
            if isinstance(item, FusionOutput):
                odom = predicted[id(item)]
                # (a prediction not newer than the last one published is not published: the
                # outputs' time never goes back)
                # the outputs' CDR bytes written directly (msgconv.*_cdr: byte for byte rosbags'
                # serialisation of the msgconv messages, issue 18: a rosbags object plus its
                # Python CDR per message cost more than the filter step under load)
                if self._publish_frames(item, odom, last_of_stamp[id(item)]):
                    self.pub_odom.publish(M.odometry_cdr(odom, f["map_frame"], f["base_link_frame"]))
                self.pub_fix.publish(M.filtered_fix_cdr(item, f["base_link_frame"]))
            elif isinstance(item, FusionStatus):
                self._last_status = item
                self._last_status_rx = self.diag.now_ns()
                if self.resets:
                    item = dataclasses.replace(item, message=f"{item.message}; resets on time jump: {self.resets}"
                                               if item.message else f"resets on time jump: {self.resets}")
                self.pub_status.publish(bytes(self.ts.serialize_cdr(M.status_msg(item), C.LOC_STATUS.type)))


    # ------------------------------------------------------------------ frames (REP-105)
    def _publish_frames(self, item: FusionOutput, odom: FusionOutput, publish: bool) -> bool:
        """odom track from the filter's own output ``item``; the published (maybe predicted)
        pose ``odom`` goes out in odom, and map -> odom at its stamp is the fused pose times the
        published odom pose's inverse, so the TF composition is exactly odometry/filtered.
        Returns whether ``odom`` was published (a prediction not newer than the last is not)."""
        T_map_base = Pose.from_quat(item.position_map_m, item.orientation_map_xyzw)
        restarts = self.odom.restarts
        T_map_odom, T_odom_base = self.odom.update(item.stamp_ns, T_map_base, item.velocity_body_mps,
                                                   item.angular_velocity_body_radps)
        if self.odom.restarts != restarts:
            self.odom_pub.reset()  # time went back: the published track starts again too
        if not publish:
            return False
        if self.predict:  # the prediction in odom, its track kept continuous (core/frames.py)
            T_pred = Pose.from_quat(odom.position_map_m, odom.orientation_map_xyzw)
            resets = self.odom_pub.resets
            T_odom_base = self.odom_pub.step(odom.stamp_ns, self.odom.odom_pose(T_pred), odom.velocity_body_mps,
                                             odom.angular_velocity_body_radps)
            if self.odom_pub.resets != resets:  # the odom track jumped here: said, and counted in /diagnostics
                self.get_logger().warn(f"odom track reset at {odom.stamp_ns * 1e-9:.3f} s (prediction more than "
                                       f"{self.odom_pub.reset_m:g} m / {self.odom_pub.reset_rad:g} rad away, or a gap): "
                                       f"odom jumps ({self.odom_pub.resets} resets)", throttle_duration_sec=1.0)
            if T_odom_base is None:
                return False
            T_map_odom = T_pred * T_odom_base.inverse()
        f = self.frames
        # odometry/local: the published output with the pose in odom (its covariances and twist)
        q_odom_base = T_odom_base.quat_xyzw
        self.pub_local.publish(codec.odometry_cdr(
            odom.stamp_ns, f["odom_frame"], f["base_link_frame"], T_odom_base.p, q_odom_base,
            odom.velocity_body_mps, odom.angular_velocity_body_radps, odom.pose_covariance,
            odom.twist_covariance))
        if not self.publish_tf or (self._tf_last_ns is not None and odom.stamp_ns == self._tf_last_ns):
            return True  # one transform per stamp (tf2 warns about repeated data)
        self._tf_last_ns = odom.stamp_ns
        # /tf as its CDR bytes (codec.tf_message_cdr: rosbags' serialisation byte for byte)
        tfs = [(f["map_frame"], f["odom_frame"], T_map_odom.p, T_map_odom.quat_xyzw)] if self.tf_map_odom else []
        tfs.append((f["odom_frame"], f["base_link_frame"], T_odom_base.p, q_odom_base))
        self.pub_tf.publish(codec.tf_message_cdr(odom.stamp_ns, tfs))
        return True

    def _static_tf(self) -> TFMessage:
        f = self.frames
        R_mount = rpy_to_dcm(*(math.radians(a) for a in self.core_params.get("imu_mounting_rpy_deg", [0.0] * 3)))
        lever = np.asarray(self.core_params.get("lever_arm_m", [0.0] * 3), dtype=float)
        now = self.get_clock().now().nanoseconds
        return TFMessage(transforms=[_transform(now, f["base_link_frame"], f["imu_frame"], Pose(R_mount, np.zeros(3))),
                                     _transform(now, f["base_link_frame"], f["gps_frame"], Pose(np.eye(3), lever))])

    # ------------------------------------------------------------------ set_pose, reset
    def _on_set_pose(self, msg: PoseWithCovarianceStamped) -> None:
        """Re-initialise the filter at this map pose, at the filter's current time (velocity and
        biases kept when it runs; the odom track goes on, map -> odom takes the jump)."""
        fus = self.fusion
        pp, qq = msg.pose.pose.position, msg.pose.pose.orientation
        if msg.header.frame_id not in ("", self.frames["map_frame"]):
            self.get_logger().error(f"set_pose in frame '{msg.header.frame_id}' ignored: give it in "
                                    f"'{self.frames['map_frame']}'")
            return
        datum = getattr(fus, "datum", None)
        if datum is None:
            self.get_logger().error("set_pose ignored: no datum yet (set the 'datum' parameter or wait for "
                                    "the first fix)")
            return
        try:
            C_bm = quat_to_dcm(qq.x, qq.y, qq.z, qq.w)
            running = fus.nav is not None
            nav = nav_at_map_pose(datum, (pp.x, pp.y, pp.z), C_bm, fus.nav if running else None)
        except ValueError as exc:
            self.get_logger().error(f"set_pose ignored: {exc}")
            return
        cov = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
            self.get_logger().error("set_pose ignored: covariance must be finite with a non-negative diagonal")
            return
        n = 15
        if running:
            P0 = np.array(fus.P[:n, :n], dtype=float)
        else:
            cp = self.core_params
            P0 = np.diag(np.r_[np.zeros(3), np.full(3, 1.0), np.zeros(3),
                               np.full(3, cp.get("accel_bias_init_std", 0.15) ** 2),
                               np.full(3, cp.get("gyro_bias_init_std", 0.01) ** 2)])
        sel = np.r_[0:3, 6:9]  # pose rows of the error state: position, attitude
        floor = np.array([0.01, 0.01, 0.01, 1e-6, 1e-6, 1e-6])  # a zero covariance = "exact": 0.1 m, 1 mrad
        P0[sel, :] = 0.0
        P0[:, sel] = 0.0
        P0[np.ix_(sel, sel)] = 0.5 * (cov + cov.T) + np.diag(np.maximum(floor - np.diag(cov), 0.0))
        stamp = fus.time_ns if fus.time_ns is not None else header_ns(msg.header)
        fus.initialize(stamp, nav, P0)
        self.get_logger().info(f"set_pose: filter re-initialised at ({pp.x:.2f}, {pp.y:.2f}, {pp.z:.2f}) in "
                               f"{self.frames['map_frame']}")

    def _on_reset(self, _req, resp):
        """A new core: alignment from scratch on the inputs from now on (queued ones are dropped); the
        datum is kept so the map frame does not move; the odom track goes on."""
        core = dict(self.core_params)
        d = getattr(self.fusion, "datum", None)
        if d is not None and not core.get("datum"):
            core["datum"] = f"{math.degrees(d[0]):.10f}, {math.degrees(d[1]):.10f}, {d[2]:.4f}"
        self.fusion = make_fusion(FusionParams(**core))
        self.newest_ns = self.newest_imu_ns = None
        self._gyro.clear()
        resp.success = True
        resp.message = "fusion reset: aligning again on the next inputs"
        self.get_logger().info(resp.message)
        return resp

    # ------------------------------------------------------------------ /diagnostics
    def _diag_filter(self, st: H.Status, now_ns: int) -> None:
        s = self._last_status
        if s is None or self._last_status_rx is None:
            st.merge(H.WARN, "no filter output yet (waiting for the IMU)")
            return
        age = (now_ns - self._last_status_rx) / 1e9
        st.add("mode", s.mode.name)
        st.add("status age [s]", age)
        if age > max(1.0, 3 * self._status_period_s):
            st.merge(H.ERROR, f"filter stalled: no output for {age:.1f} s (inputs stopped?)")
        if s.mode == Mode.INITIALIZING:
            st.merge(H.WARN, f"initialising: {s.message}")
        elif s.mode == Mode.DEAD_RECKONING:
            st.merge(H.WARN, f"dead reckoning: no GNSS update for {s.time_since_gnss_s:.1f} s")
        H.nis_check(st, s.nis, s.nis_dof, chi2_gate(self.core_params.get("gate_probability", 0.9999), s.nis_dof)
                    if s.nis_dof > 0 else math.inf)
        st.add("horizontal_std_m", s.horizontal_std_m)
        st.add("yaw_std_deg", math.degrees(s.yaw_std_rad))
        if not s.covariance_ok:
            st.merge(H.WARN, "covariance repaired (lost symmetry / positive definiteness)")
        if s.mode != Mode.INITIALIZING and not s.horizontal_std_m <= self.diag_max_hstd:
            st.merge(H.WARN, f"horizontal sigma {s.horizontal_std_m:.2f} m above {self.diag_max_hstd:g} m")
        st.add("updates_accepted", s.updates_accepted)
        st.add("updates_rejected", s.updates_rejected)
        # what reached the node (the replay test explains any output it lacks against the offline
        # run by the IMU samples that did not arrive: best effort loses some on a loaded machine)
        st.add("imu_received", self._rates[C.IMU.name].count)
        c = getattr(self.fusion, "counters", None)
        if c is not None:
            st.add("late_dropped", getattr(c, "late", 0))
            st.add("latency_window_s", f"{getattr(self.fusion, 'latency_window_s', 0.0):.3f}")  # widens after late data
            st.add("reanchored", getattr(c, "reanchor", 0))
        # the published odom track's jumps (a re-initialisation, a gap: core/frames.py ContinuousPrediction)
        st.add("odom_track_resets", self.odom_pub.resets)
        if st.level == H.OK:
            st.message = f"{s.mode.name}, horizontal sigma {s.horizontal_std_m:.2f} m"


def _transform(stamp_ns: int, parent: str, child: str, T: Pose) -> TransformStamped:
    # rclpy message (serialised in C at publish): 22 us of CPU against 39 us for a rosbags object
    # plus its Python CDR (measured with time.process_time, /tmp micro-benchmark, issue 16)
    m = TransformStamped()
    m.header.stamp = codec.stamp(rclpy_types, stamp_ns)
    m.header.frame_id = parent
    m.child_frame_id = child
    tr, rot = m.transform.translation, m.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in T.p)
    rot.x, rot.y, rot.z, rot.w = (float(v) for v in T.quat_xyzw)
    return m


def main(args=None) -> int:
    return run(FusionNode, args)
