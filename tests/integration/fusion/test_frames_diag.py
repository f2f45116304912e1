"""REP-105 frames and /diagnostics of the real nodes (issue 16).

* TF: at every output stamp ``map -> odom -> base_link`` composed from /tf equals
  /odometry/filtered (1e-6), /odometry/local is that odom pose, the odom track never moves
  further between two outputs than the vehicle can (its speed, from the truth, times the
  interval), and /tf_static carries the mounting and lever arm. A fusion that published its map
  pose as odom (no split) fails the jump bound at the GNSS updates; a wrong composition the 1e-6.
* Diagnostics: a stopped IMU turns the fusion's entry ERROR within 2 s; a controller driven into
  its limit reports WARN with the saturation share.
* A goal published VOLATILE (as RViz does) is planned.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from mwcv_localization.core.frames import Pose
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.health import ERROR, OK, WARN, level_of as _level

pytestmark = pytest.mark.integration

NS = 1_000_000_000
LEVER = [0.3, -0.1, 0.8]
MOUNT_DEG = [0.0, 0.0, 90.0]


def _ns(m) -> int:
    return m.header.stamp.sec * NS + m.header.stamp.nanosec


def _pose_of_odom(m) -> Pose:
    p, q = m.pose.pose.position, m.pose.pose.orientation
    return Pose.from_quat((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def _pose_of_tf(t) -> Pose:
    p, q = t.transform.translation, t.transform.rotation
    return Pose.from_quat((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def _loop_graph() -> dict:
    """Plant with sensors + fusion (mission settings) + controllers on odometry/local turning to a
    reference in map (converted with /tf by the controller)."""
    return {"name": "frames", "use_sim_time": True, "nodes": [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         "parameters": {"publish_clock": True, "realtime_factor": 1.0, "speed_mps": 1.5, "seed": 5,
                        "gnss_rate_hz": 5.0},
         "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom"},
        {"name": "fusion", "node": "fusion", "params_files": ["pkg://mwcv_localization/params/fusion.yaml"],
         "parameters": {"datum": "43.9455, -78.8964, 84.0", "output_rate_hz": 100.0, "predict_to_newest_imu": True,
                        "lever_arm_m": LEVER, "diag_gnss_hz": 5.0},
         "required": True, "ready_topic": "/localization/status"},
        {"name": "heading_ctrl", "node": "heading_ctrl", "params_files": ["pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml"],
         "parameters": {"controller": "alloc"}, "required": True, "ready_topic": "/wheel_cmd"},
    ]}


def _odom_resets(g) -> int:
    """The fusion's count of its odom track's resets from its next /diagnostics report."""
    st = g.wait_for_diagnostic("fusion: filter", lambda lv: True, timeout=30.0)
    vals = {kv.key: kv.value for kv in st.values}
    assert "odom_track_resets" in vals, sorted(vals)
    return int(vals["odom_track_resets"])


def test_tf_composes_to_the_fused_pose_and_odom_never_jumps(mwcv_graph):
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from tf2_msgs.msg import TFMessage

    g = mwcv_graph(_loop_graph(), ready_timeout=90.0)
    for t in (C.GROUND_TRUTH.name, C.TF_STATIC.name):
        g.topic(t)
    g.diagnostics()  # start collecting: the fusion counts its odom track's resets there
    # reliable, deep subscriptions of our own (the probe's are best effort): every output counts
    got: dict[str, list] = {C.TF.name: [], C.ODOM_FILTERED.name: [], C.ODOM_LOCAL.name: []}
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [g.probe.node.create_subscription(TFMessage if name == C.TF.name else Odometry, name,
                                             lambda m, _l=lst: _l.append(m), qos) for name, lst in got.items()]
    g.wait_for(C.LOC_STATUS.name, lambda s: s.mode_name == "LOOSE", timeout=60.0, description="the filter running")
    resets0 = _odom_resets(g)
    g.publish_heading_ref(deg=25.0)  # in map: the controllers turn the vehicle (a curved track)
    g.sleep(12.0)
    for sub in subs:
        g.probe.node.destroy_subscription(sub)
    resets = _odom_resets(g) - resets0  # a report after the window: every reset in it is counted
    filtered = {_ns(m): m for m in got[C.ODOM_FILTERED.name]}
    local = {_ns(m): m for m in got[C.ODOM_LOCAL.name]}
    tf = {}
    for arr in got[C.TF.name]:
        for t in arr.transforms:
            tf[(t.header.frame_id, t.child_frame_id, _ns(t))] = t
    # while both subscriptions were matched
    t_tf = [k[2] for k in tf if k[0] == C.FRAME_MAP]
    t0, t1 = max(min(filtered), min(t_tf)), min(max(filtered), max(t_tf))
    filtered = {s: m for s, m in filtered.items() if t0 <= s <= t1}
    stamps = sorted(s for s in filtered if (C.FRAME_MAP, C.FRAME_ODOM, s) in tf and (C.FRAME_ODOM, C.FRAME_BASE, s) in tf)
    missing = sorted(set(filtered) - set(stamps))
    # nearly every output stamp has its transforms (a reliable KEEP_LAST writer still overwrites
    # what a starved reader has not acknowledged: a few percent on the loaded 2-core machine).
    # Not exact, on purpose (issue 22): the node publishes the TF of every odometry/filtered it
    # publishes (node.py _publish_frames: the TF first, one per stamp), so a stamp without its TF
    # here is a sample lost to this reader, and no evidence of the node counts those: the fusion
    # reports no per-topic publish count, and Fast DDS raises no message-lost event for a
    # reliable reader whose writer overwrote unacknowledged samples (checked: 500 samples into a
    # depth-2 reliable pair, no event). The exact part is the composition below, on every stamp
    # that has both; the 0.95 only rules out a fusion that publishes TF for some outputs only.
    assert len(stamps) >= 0.95 * len(filtered) and len(stamps) > 100, (len(stamps), len(filtered), missing[:20])
    for s in stamps:
        comp = _pose_of_tf(tf[(C.FRAME_MAP, C.FRAME_ODOM, s)]) * _pose_of_tf(tf[(C.FRAME_ODOM, C.FRAME_BASE, s)])
        fused = _pose_of_odom(filtered[s])
        assert np.abs(comp.p - fused.p).max() < 1e-6 and np.abs(comp.R - fused.R).max() < 1e-6, s
        if s in local:  # odometry/local is the odom -> base_link transform
            lo = _pose_of_odom(local[s])
            ob = _pose_of_tf(tf[(C.FRAME_ODOM, C.FRAME_BASE, s)])
            assert np.abs(lo.p - ob.p).max() < 1e-9 and local[s].header.frame_id == C.FRAME_ODOM
    # the odom track: between consecutive outputs at most what the vehicle covers in that time
    # (speed from the truth, +5 % for the filter's velocity error) + 5 mm: the published pose is
    # carried ahead to the newest IMU sample (predict_to_newest_imu) and its track dead-reckoned
    # output to output, pulled towards the prediction at most odom_pull_mps (0.05 m/s: 0.5 mm per
    # 10 ms). Before that pull, a GNSS velocity update moved the prediction by dv x horizon: 7-25 mm
    # at load 15-20, where the horizon grows to 0.3-0.5 s (core/frames.py ContinuousPrediction)
    v_max = max(m.twist.twist.linear.x for m in g.messages(C.GROUND_TRUTH.name))
    slack = 5e-3

    def excess(track):
        return np.array([np.linalg.norm(b[1][:2] - a[1][:2]) - 1.05 * v_max * (b[0] - a[0]) / NS
                         for a, b in zip(track, track[1:]) if b[0] > a[0]])

    odom_excess = excess(sorted((s, _pose_of_odom(m).p) for s, m in local.items()))
    map_excess = excess(sorted((s, _pose_of_odom(m).p) for s, m in filtered.items()))
    # the odom track never jumps, but where the node itself says it re-initialised the track (its
    # diagnostic's odom_track_resets: a gap of the outputs, a prediction a reset away): at most
    # that many jumps, the largest, are excused. Nothing here re-initialises the filter, so with
    # the prediction consistent (core/predict.py PredictionGyro) there is none: before, a screened
    # yaw-rate step gave 3 jumps of up to 272 mm at load 15-22, uncounted by any report.
    jumps = np.sort(odom_excess[odom_excess > slack])[::-1]
    assert len(jumps) <= resets, (f"{len(jumps)} odom jumps ({resets} counted resets), largest "
                                  f"{jumps[0] * 1e3:.1f} mm beyond the motion (v_max {v_max:.2f} m/s)")
    # the map track does jump at the GNSS updates (else the bound above proves nothing)
    assert map_excess.max() > 2 * slack, (map_excess.max(), odom_excess.max())
    # the sensors on /tf_static: the lever arm and the mounting
    static = {t.child_frame_id: t for arr in g.messages(C.TF_STATIC.name) for t in arr.transforms}
    gps = static[C.FRAME_GPS].transform.translation
    assert [gps.x, gps.y, gps.z] == pytest.approx(LEVER) and static[C.FRAME_GPS].header.frame_id == C.FRAME_BASE
    assert static[C.FRAME_IMU].transform.rotation.w == pytest.approx(1.0)
    # the plant's truth is in its own frame
    assert g.latest(C.GROUND_TRUTH.name).child_frame_id == C.FRAME_TRUTH_BASE
    gpsf = g.wait_for(C.GPS_FILTERED.name, timeout=5.0)
    assert gpsf.header.frame_id == C.FRAME_BASE


def _pump(stop: threading.Event, fn, period_s: float) -> threading.Thread:
    def run() -> None:
        while not stop.is_set():
            fn()
            time.sleep(period_s)
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def _one_node_fed_by_the_probe(mwcv_graph, graph_name: str, node: str, params_file: str, topic):
    """A wall-clock graph of ``node`` alone (its shipped parameters), its diagnostics watched and
    the probe publishing its input ``topic`` (a contract Topic): (graph, publisher)."""
    g = mwcv_graph({"name": graph_name, "nodes": [
        {"name": node, "node": node, "params_files": [params_file], "required": True}]}, use_sim_time=False)
    g.diagnostics()
    pub = g.probe.publisher(topic.name, topic.type)
    assert g.probe.wait_subscribers(topic.name, 1, 60.0)
    return g, pub


def _stamped_now(g, m, frame_id: str):
    """``m`` with its header stamped now (the probe's clock) in ``frame_id``."""
    m.header.stamp = g.probe.node.get_clock().now().to_msg()
    m.header.frame_id = frame_id
    return m


def test_stopped_imu_turns_the_fusion_diagnostic_error_within_2_s(mwcv_graph):
    """Wall-clock graph of the fusion alone; the test is its IMU (100 Hz), then stops."""
    from sensor_msgs.msg import Imu

    g, pub = _one_node_fed_by_the_probe(mwcv_graph, "diag_imu", "fusion",
                                        "pkg://mwcv_localization/params/fusion.yaml", C.IMU)

    def imu() -> None:
        m = _stamped_now(g, Imu(), C.FRAME_IMU)
        m.linear_acceleration.z = 9.81
        pub.publish(m)

    stop = threading.Event()
    th = _pump(stop, imu, 0.01)
    try:
        g.wait_for_diagnostic("fusion: imu/data", OK, timeout=15.0)
    finally:
        stop.set()
        th.join()
    st = g.wait_for_diagnostic("fusion: imu/data", ERROR, timeout=30.0)
    assert "stopped" in st.message, st.message
    # "within 2 s" = the 1 s staleness (diag_imu_stale_s) + one 1 Hz report, on the node's clock.
    # Checked on the IMU ages the node reports, not on the test's wall clock (under load a report
    # comes late, the test's wait later still): every report of the entry is ERROR exactly when
    # its age is past the staleness (a longer staleness, or an ERROR without cause, fails)
    stale_s = 1.0
    reports = [(float(next(kv.value for kv in e.values if kv.key == "imu/data age [s]")), _level(e))
               for arr in g.messages("/diagnostics") for e in arr.status
               if e.name == "fusion: imu/data" and any(kv.key == "imu/data age [s]" for kv in e.values)]
    assert reports and reports[-1][1] == ERROR, reports[-5:]
    assert all((lv == ERROR) == (age > stale_s) for age, lv in reports), \
        [r for r in reports if (r[1] == ERROR) != (r[0] > stale_s)]
    assert "fusion: filter" in g.diagnostics("fusion")


def test_saturated_controller_warns(mwcv_graph):
    """Controllers alone; the test is the heading (0 rad, in odom) and asks for 90 deg: every
    command at its limit, so the control entry WARNs with the share, and odometry/local is OK."""
    from nav_msgs.msg import Odometry
    from mwcv_msgs.msg import HeadingReference

    g, pub = _one_node_fed_by_the_probe(mwcv_graph, "diag_ctrl", "heading_ctrl",
                                        "pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml", C.ODOM_LOCAL)

    def odom() -> None:
        m = _stamped_now(g, Odometry(), C.FRAME_ODOM)
        m.pose.pose.orientation.w = 1.0
        pub.publish(m)

    stop = threading.Event()
    th = _pump(stop, odom, 0.02)
    try:
        g.wait_for_diagnostic("heading_ctrl: control", WARN, timeout=10.0, message="holding")  # no reference yet
        ref = _stamped_now(g, HeadingReference(), C.FRAME_ODOM)
        ref.heading_rad = math.pi / 2
        g.publish(C.HEADING_REF.name, ref)
        st = g.wait_for_diagnostic("heading_ctrl: control", WARN, timeout=10.0, message="saturated")
        share = float({kv.key: kv.value for kv in st.values}["saturated_share"])
        assert share > 0.2
        g.assert_diagnostics_ok(ignore=["heading_ctrl: control"], node="heading_ctrl")
    finally:
        stop.set()
        th.join()


def test_goal_published_volatile_is_planned(mwcv_graph):
    """RViz's "2D Goal Pose" publishes VOLATILE, which a TRANSIENT_LOCAL subscription never
    matches: the planner subscribes both ways."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    g = mwcv_graph({"name": "volatile_goal", "nodes": [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         "parameters": {"speed_mps": 0.0, "imu_enabled": False, "gnss_enabled": False, "compass_enabled": False},
         "ready_topic": "/ground_truth/odom", "required": True},
        {"name": "planner", "node": "planner", "params_files": ["pkg://mwcv_planner/params/planner.yaml"],
         "parameters": {"speed_mps": 1.5}, "remap": {"odometry/local": "ground_truth/odom"},
         "ready_topic": "/planner/status", "required": True}]})
    g.topic(C.PLAN.name)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    pub = g.probe.node.create_publisher(PoseStamped, C.GOAL.name, qos)
    deadline = time.monotonic() + 10.0
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert pub.get_subscription_count() >= 1, "the planner has no subscription a VOLATILE publisher matches"
    m = _stamped_now(g, PoseStamped(), C.FRAME_MAP)
    m.pose.position.x, m.pose.position.y = 15.0, 5.0
    m.pose.orientation.w = 1.0
    pub.publish(m)
    path = g.wait_for(C.PLAN.name, lambda p: len(p.poses) > 10, timeout=60.0, since_now=False, description="a path")
    last = path.poses[-1].pose.position
    assert math.hypot(last.x - 15.0, last.y - 5.0) < 0.1
    assert len(g.messages(C.PLAN.name)) == 1  # planned once (the twin subscriptions deduplicate)


def test_set_pose_reinitialises_at_the_pose_and_reset_realigns(mwcv_graph):
    """set_pose: the next fused poses are at the given pose (+ the motion since), while the odom
    track goes on without a jump (map -> odom takes it); ~/reset: the filter aligns again."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from std_srvs.srv import Trigger

    g = mwcv_graph({"name": "set_pose", "use_sim_time": True, "nodes": [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         "parameters": {"publish_clock": True, "realtime_factor": 1.0, "speed_mps": 1.0, "seed": 7},
         "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom"},
        {"name": "fusion", "node": "fusion", "params_files": ["pkg://mwcv_localization/params/fusion.yaml"],
         "parameters": {"datum": "43.9455, -78.8964, 84.0"}, "required": True, "ready_topic": "/localization/status"},
    ]}, ready_timeout=90.0)
    for t in (C.ODOM_FILTERED.name, C.LOC_STATUS.name):
        g.topic(t)
    g.topic(C.ODOM_LOCAL.name, reliable=True)  # every odom pose: a lost one would look like a step
    g.wait_for(C.LOC_STATUS.name, lambda s: s.mode_name == "LOOSE", timeout=60.0)
    g.sleep(2.0)
    before = g.latest(C.ODOM_FILTERED.name)
    target = (before.pose.pose.position.x + 4.0, before.pose.pose.position.y - 3.0)
    m = PoseWithCovarianceStamped()
    m.header.frame_id = C.FRAME_MAP
    m.pose.pose.position.x, m.pose.pose.position.y = target
    m.pose.pose.orientation.w = 1.0  # yaw 0: the plant drives east from yaw 0 too
    n_local = len(g.messages(C.ODOM_LOCAL.name))
    g.publish(C.SET_POSE.name, m)
    near = g.wait_for(C.ODOM_FILTERED.name, lambda o: math.hypot(o.pose.pose.position.x - target[0],
                                                                 o.pose.pose.position.y - target[1]) < 0.5,
                      timeout=10.0, description="a fused pose at the set pose")
    assert near is not None
    g.sleep(0.5)
    local = g.messages(C.ODOM_LOCAL.name)[n_local - 1:]
    # no jump: each step of the odom track within the plant's 1 m/s (speed_mps, +5 % for the
    # filter's velocity error) over its stamps' interval, + 5 cm (was: < 0.1 m per step, 5 cm per
    # 20 Hz output, which a sample lost to a starved reader broke); set_pose moved map by 5 m
    steps = [math.hypot(b.pose.pose.position.x - a.pose.pose.position.x, b.pose.pose.position.y - a.pose.pose.position.y)
             - 1.05 * 1.0 * (_ns(b) - _ns(a)) / NS for a, b in zip(local, local[1:]) if _ns(b) > _ns(a)]
    assert steps and max(steps) < 0.05, max(steps)
    # ~/reset: a fresh alignment (INITIALIZING), then fused again
    cli = g.probe.node.create_client(Trigger, "/fusion/reset")
    assert cli.wait_for_service(timeout_sec=20.0)
    fut = cli.call_async(Trigger.Request())
    deadline = time.monotonic() + 20.0
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert fut.done() and fut.result().success, fut.result()
    g.wait_for(C.LOC_STATUS.name, lambda s: s.mode_name == "INITIALIZING", timeout=20.0)
    g.wait_for(C.LOC_STATUS.name, lambda s: s.mode_name == "LOOSE", timeout=60.0, description="aligned again")
