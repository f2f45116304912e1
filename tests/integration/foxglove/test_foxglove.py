"""The Foxglove bridge as a real process, seen by a real WebSocket client of the protocol
(``websockets``; mwcv_bringup.nodes.foxglove_client): advertisements with schemas, CDR frames
decoded with rosbags into what a DDS subscriber sees, a goal published through the client and
answered by the planner, DDS subscriptions only while a client subscribes; and ``mwcv replay
--foxglove`` streaming a bag's IMU at the bag rate."""
from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.typesys import get_types_from_msg

from mwcv_bringup.nodes.foxglove_client import FoxgloveClient
from mwcv_bringup.nodes.foxglove_core import wait_port_file
from mwcv_bringup.nodes.player import parse_schedule, scheduled_wall_ns
from mwcv_bringup.testing import next_domain_id
from mwcv_msgs_py.bag import read_messages, typestore

from .._graphs import heading_loop

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[3]


def _graph(tmp_path: Path) -> dict:
    """The heading loop (closed on the truth) with the planner giving its reference, plus the bridge."""
    g = heading_loop(reference=False, duration_s=0.0)
    g["nodes"] += [
        {"name": "planner", "node": "planner", "params_files": ["pkg://mwcv_planner/params/planner.yaml"],
         "parameters": {"speed_mps": 1.5, "speed_command_enabled": False, "obstacles": [10.0, -6.0, 1.0, 1.0]},
         "remap": {"odometry/local": "ground_truth/odom"}, "ready_topic": "/planner/status", "required": True},
        {"name": "foxglove", "node": "foxglove", "required": True, "params_files": ["pkg://mwcv_bringup/params/foxglove.yaml"],
         "parameters": {"port": 0, "port_file": str(tmp_path / "port"), "discovery_period_s": 0.5}},
    ]
    return g


def _bridge_subs(g, topic: str) -> int:
    """How many DDS subscriptions the bridge node holds on ``topic`` (seen from the graph)."""
    with g.probe._lock:
        return sum(i.node_name == "foxglove" for i in g.probe.node.get_subscriptions_info_by_topic(topic))


def _wait(pred, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"not within {timeout:g} s: {what}")
        time.sleep(0.05)


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_bridge_live_view_of_the_heading_loop(mwcv_graph, tmp_path):
    # Real time, not 2x (issue 18, itest13; docs/testing.md "(issue 18, itest13)"): this test
    # waits on wall-bound work, the planner's NLP build (5-29 s of wall time under load) and
    # solves and the client's pumps, never on an amount of sim time (its 50 odometry frames are
    # half a second of it), so the sim only has to run meanwhile, and at 2x the plant, the
    # controller, the bridge and the probe paid twice the messages per wall second of that wait
    # (and the vehicle had driven twice as far when the goals came). A B A B at load 9-21, CPU
    # s of the test and its nodes (pytest -n 0 under /usr/bin/time): 2x 26.0, 18.9, 19.1, 26.9;
    # 1x 14.3, 17.5, 13.0, 20.8 (lower in each of the four pairs)
    g = mwcv_graph(_graph(tmp_path), rate=1.0)
    port = wait_port_file(tmp_path / "port", 30.0)
    assert port, "the bridge did not write its port"
    truth = g.topic("/ground_truth/odom")
    g.topic("/cmd_vel")
    ts = typestore()
    c = FoxgloveClient(port)
    try:
        needed = {"/ground_truth/odom", "/wheel_cmd", "/goal_pose", "/heading_ref", "/clock", "/planner/status"}
        assert c.pump(30.0, until=lambda: c.server_info is not None and needed <= set(c.channels)), \
            f"advertised: {sorted(c.channels)}"
        assert {"clientPublish", "time"} <= set(c.server_info["capabilities"])
        assert "cdr" in c.server_info["supportedEncodings"]
        # discovered, not a list: a ROS topic no contract names is advertised too
        assert "/parameter_events" in c.channels
        odom_ch = c.channels["/ground_truth/odom"]
        assert (odom_ch["encoding"], odom_ch["schemaEncoding"], odom_ch["schemaName"]) == \
            ("cdr", "ros2msg", "nav_msgs/msg/Odometry")
        # the schema is the full definition: it parses, with every nested type, without the typestore
        parsed = get_types_from_msg(odom_ch["schema"], "nav_msgs/msg/Odometry")
        assert {"nav_msgs/msg/Odometry", "std_msgs/msg/Header", "geometry_msgs/msg/PoseWithCovariance",
                "geometry_msgs/msg/Quaternion", "builtin_interfaces/msg/Time"} <= set(parsed)
        # the project's own type, as its .msg file defines it
        wheel = get_types_from_msg(c.channels["/wheel_cmd"]["schema"], "mwcv_msgs/msg/WheelCommands")
        msg_file = (ROOT / "src/mwcv_msgs_py/interfaces/mwcv_msgs/msg/WheelCommands.msg").read_text()
        assert wheel["mwcv_msgs/msg/WheelCommands"] == get_types_from_msg(
            msg_file, "mwcv_msgs/msg/WheelCommands")["mwcv_msgs/msg/WheelCommands"]

        # idle: no DDS subscription on a topic nobody looks at
        assert _bridge_subs(g, "/ground_truth/odom") == 0
        sid = c.subscribe("/ground_truth/odom")
        assert c.pump(60.0, until=lambda: len(c.messages.get(sid, [])) >= 50), "no 50 odometry frames in 60 s"
        assert _bridge_subs(g, "/ground_truth/odom") == 1
        # the frames decode into what a DDS subscriber of the same topic received (same stamp).
        # Both sides are BEST_EFFORT (depth 5) and either may drop a sample on a loaded machine,
        # so the comparison runs until 20 frames met their DDS twin; every match must be exact.
        checked: set[int] = set()
        matched = 0

        def compare() -> bool:
            nonlocal matched
            dds = {_stamp_ns(m.header.stamp): m for m in truth.messages()}
            for log_ns, payload, _t in list(c.messages[sid]):
                m = ts.deserialize_cdr(payload, "nav_msgs/msg/Odometry")
                stamp = _stamp_ns(m.header.stamp)
                # logged at the graph's sim time (from /clock), not the wall clock
                assert 0 <= log_ns - stamp < 2_000_000_000, (log_ns, stamp)
                ref = dds.get(stamp)
                if ref is None or stamp in checked:
                    continue
                checked.add(stamp)
                matched += 1
                p, q = m.pose.pose, ref.pose.pose
                assert (p.position.x, p.position.y, p.orientation.z, p.orientation.w, m.twist.twist.angular.z) == \
                    (q.position.x, q.position.y, q.orientation.z, q.orientation.w, ref.twist.twist.angular.z)
                assert m.header.frame_id == ref.header.frame_id == "map"
            return matched >= 20

        end = time.monotonic() + 60.0
        while not compare() and time.monotonic() < end:
            c.pump(1.0)
        assert matched >= 20, (f"only {matched} of {len(c.messages[sid])} frames matched one of "
                               f"{len(truth.messages())} DDS messages by stamp")
        # the server's time messages carry the sim time: one within 5 sim s of the probe's clock
        # comes (waited for: the last one pumped may be seconds old on a loaded machine; a
        # wall-clock server time is ~1.8e9 s off)
        assert c.pump(60.0, until=lambda: bool(c.times) and abs(c.times[-1] * 1e-9 - g.now()) < 5.0), \
            f"server time is not the sim time: last {c.times[-1:] or None} ns, probe at {g.now():.2f} s"

        # a goal through the client: the planner plans to it
        c.advertise(1, "/goal_pose", "geometry_msgs/msg/PoseStamped")
        PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
        Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
        Pose, Point, Quat = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))
        yaw = math.radians(20.0)
        goal = PoseStamped(Header(Time(0, 0), "map"),
                           Pose(Point(20.0, 8.0, 0.0), Quat(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))))
        c.pump(0.5)
        c.publish(1, bytes(ts.serialize_cdr(goal, "geometry_msgs/msg/PoseStamped")))
        path = g.wait_for("/plan", lambda m: len(m.poses) > 10, timeout=60.0, description="a plan", since_now=False)
        last = path.poses[-1].pose.position
        assert math.hypot(last.x - 20.0, last.y - 8.0) < 0.1
        # the planner's scene, through the bridge: the obstacle's cylinder and the plan's line
        mid = c.subscribe("/planner/markers")  # latched: the last one arrives on subscription

        def scene():
            for _, raw, _t in c.messages.get(mid, []):
                ms = ts.deserialize_cdr(raw, "visualization_msgs/msg/MarkerArray").markers
                if any(m.ns == "plan" for m in ms):
                    return ms
            return None

        assert c.pump(10.0, until=lambda: scene() is not None), "no MarkerArray with the plan"
        ms = scene()
        cyl = [m for m in ms if m.ns == "obstacles"]
        assert len(cyl) == 1 and (cyl[0].pose.position.x, cyl[0].pose.position.y, cyl[0].scale.x) == (10.0, -6.0, 2.0)
        line = next(m for m in ms if m.ns == "plan")
        assert len(line.points) == len(path.poses)
        assert math.hypot(line.points[-1].x - 20.0, line.points[-1].y - 8.0) < 0.1

        # nothing else is writable: a refused channel gets a status, its data reaches nobody
        c.advertise(2, "/cmd_vel", "geometry_msgs/msg/TwistStamped")
        assert c.pump(5.0, until=lambda: any("/cmd_vel" in s["message"] for s in c.statuses)), c.statuses
        Twist, TwistStamped = ts.types["geometry_msgs/msg/Twist"], ts.types["geometry_msgs/msg/TwistStamped"]
        V3 = ts.types["geometry_msgs/msg/Vector3"]
        tw = TwistStamped(Header(Time(0, 0), "base_link"), Twist(V3(5.0, 0.0, 0.0), V3(0.0, 0.0, 0.0)))
        c.publish(2, bytes(ts.serialize_cdr(tw, "geometry_msgs/msg/TwistStamped")))
        # evidence that the bridge handled that data, instead of a wall-clock window: a second goal
        # sent after it on the same connection (handled in order) is planned
        goal.pose.position.x, goal.pose.position.y = 25.0, 12.0  # away from the obstacle at (10, -6)
        c.publish(1, bytes(ts.serialize_cdr(goal, "geometry_msgs/msg/PoseStamped")))
        g.wait_for("/plan", lambda m: len(m.poses) > 10 and math.hypot(m.poses[-1].pose.position.x - 25.0,
                                                                       m.poses[-1].pose.position.y - 12.0) < 0.1,
                   timeout=60.0, description="the plan to the goal sent after the refused data")
    finally:
        c.close()
    # refused: the bridge holds no /cmd_vel publisher (so nothing can reach anyone) and nothing came
    with g.probe._lock:
        cmd_pubs = [i.node_name for i in g.probe.node.get_publishers_info_by_topic("/cmd_vel")]
    assert "foxglove" not in cmd_pubs, cmd_pubs
    assert g.messages("/cmd_vel") == []
    # the client went away: the bridge drops its DDS subscription
    _wait(lambda: _bridge_subs(g, "/ground_truth/odom") == 0, 10.0, "the bridge unsubscribes /ground_truth/odom")
    g.assert_alive("foxglove")


@pytest.mark.timeout(180)
def test_replay_streams_imu_at_the_bag_rate(tmp_path):
    """``mwcv replay BAG --foxglove``: a client subscribed to /imu/data gets the bag's IMU
    messages in order, none skipped, and none of them before the player's schedule."""
    bag = ROOT / "bags" / "comma2k19_seg40"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # --no-fusion: the fusion node is not what is tested here; with it this test took 37 s instead
    # of 23 (load average 12: its start and shutdown); the player and the bridge are the same
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "mwcv_bringup.cli", "replay", str(bag), "--no-fusion", "--foxglove",
           "--foxglove-port", "0", "--domain", str(next_domain_id()),
           "--run-dir", str(run_dir), "--quiet"]
    test_start_wall = time.time_ns()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)
    lines = []
    try:
        port = None
        for line in proc.stdout:
            lines.append(line)
            m = re.search(r"foxglove: ws://localhost:(\d+)", line)
            if m:
                port = int(m.group(1))
                break
        assert port, "".join(lines)
        c = FoxgloveClient(port)
        try:
            assert c.pump(20.0, until=lambda: "/imu/data" in c.channels), sorted(c.channels)
            sid = c.subscribe("/imu/data")
            assert c.pump(60.0, until=lambda: len(c.messages.get(sid, [])) >= 500), \
                f"{len(c.messages.get(sid, []))} IMU frames"
            got = list(c.messages[sid])
        finally:
            c.close()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    ts = typestore()
    stamps = [_stamp_ns(ts.deserialize_cdr(p, "sensor_msgs/msg/Imu").header.stamp) for _, p, _t in got]
    bag_imu = [(_stamp_ns(m.header.stamp), t_ns) for _, _, t_ns, m in read_messages(bag, ["/imu/data"])]
    bag_stamps = [s for s, _ in bag_imu]
    # a contiguous run of the bag's IMU messages: in order, none lost or duplicated
    i0 = bag_stamps.index(stamps[0])
    assert stamps == bag_stamps[i0:i0 + len(stamps)]
    bag_times = [t for _, t in bag_imu[i0:i0 + len(stamps)]]
    assert (bag_times[-1] - bag_times[0]) * 1e-9 > 4.0  # 500 messages of a 100 Hz IMU
    # paced, not dumped: each message reached the bridge no earlier than the player's schedule
    # (the anchor it logged: bag time b0 played at wall w0, rate r; the message of bag time t is
    # due at w0 + (t - b0) / r). Late is allowed (a loaded machine delays; the player catches up
    # after a stall, so a span of log times says nothing), early is not: a player that ignored
    # the bag's timing would deliver the 500 messages seconds before they were due. The bridge's
    # log time is its CLOCK_REALTIME receive time (time.time_ns(), no --clock), the anchor's wall
    # time is the same clock read before the player's monotonic anchor; the tolerance is the two
    # clocks' resolution plus NTP's largest slew of CLOCK_REALTIME against CLOCK_MONOTONIC
    # (500 ppm) over the time since the anchor.
    anchors = parse_schedule((run_dir / "logs" / "player.log").read_text())
    assert anchors and anchors[0][3] == "start", anchors
    # nothing paused, stepped or changed the rate: the one anchor of the pass
    assert [a[3] for a in anchors] == ["start"], anchors
    b0, w0, rate, _ = anchors[0]
    assert rate == 1.0
    # the anchor is the player's, of this run (not back-dated to before the test began) and the
    # bag's first played time
    assert w0 >= test_start_wall, (w0, test_start_wall)
    assert b0 <= bag_times[0], (b0, bag_times[0])
    resolution = 1e9 * (time.get_clock_info("time").resolution + time.get_clock_info("monotonic").resolution)
    early = []
    for (log_ns, _p, _t), t_bag in zip(got, bag_times):
        due = scheduled_wall_ns(anchors, t_bag)
        tol = resolution + 500e-6 * (due - w0)
        if log_ns < due - tol:
            early.append((t_bag, (due - log_ns) * 1e-9))
    assert not early, (f"{len(early)} of {len(got)} IMU messages reached the bridge before the player's "
                       f"schedule (bag ns, s early): first {early[:3]}, last {early[-1:]}")
    log_ns = [t for t, _p, _t in got]
    assert all(b >= a for a, b in zip(log_ns, log_ns[1:]))
