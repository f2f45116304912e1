"""The plant's sensor emulators over DDS: rates, physics against the truth, the GNSS schedule."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import read_messages

from .._graphs import bag_so_far, heading_loop

pytestmark = pytest.mark.integration

SENSOR_TOPICS = [C.IMU.name, C.COMPASS.name, C.GNSS_RAW.name, C.GPS_FIX.name, C.GPS_VEL.name,
                 C.GROUND_TRUTH.name]


def _t(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


# IMU errors for this test: no bias (a random turn-on bias of 8.7e-4 rad/s / 0.05 m/s^2 would
# hide the effects checked: Earth rate 5.1e-5 rad/s, the turn's mean U r ~0.02 m/s^2, the
# latitude's 0.025 m/s^2 on gravity) and a tenth of the shipped white noise, so that the mean
# over ~1400 samples resolves them: 4 sigma of the mean is ~1e-5 rad/s and ~4e-4 m/s^2 (the
# Coriolis and Eotvos terms, 1.5e-4 m/s^2, are in the expectation but below that)
GYRO_N, ACCEL_N, IMU_HZ = 8.7e-6, 3.9e-4, 100.0
OMEGA_E = 7.2921151467e-5  # WGS-84 Earth rate [rad/s]
LAT, ALT = math.radians(43.9455), 84.0  # plant.yaml datum


def _gravity_1980(lat: float, h: float) -> float:
    """International gravity formula 1980 (GRS80) with the linear free-air term: an independent
    stand-in for the plant's WGS-84 Somigliana gravity (they differ by ~2e-6 m/s^2 here)."""
    return 9.780327 * (1 + 0.0053024 * math.sin(lat) ** 2 - 0.0000058 * math.sin(2 * lat) ** 2) - 3.086e-6 * h


def _recorded_so_far(bag) -> dict[str, list[int]]:
    """Header stamps per sensor topic in the bag the recorder is still writing."""
    from mwcv_msgs_py.bag import typestore

    ts, rec = typestore(), bag_so_far(bag)
    return {t: [_t(ts.deserialize_cdr(raw, C.BY_NAME[t].type)) for raw in rec.get(t, [])] for t in SENSOR_TOPICS}


def _enough(rec: dict[str, list[int]]) -> bool:
    """What the checks below need from the recording (the recorder's best-effort subscriptions
    lose a varying share under load: 111-401 of 401 IMU samples at load 9-24): > 500 IMU
    samples with the truth at their stamp over > 10 s, > 100 compass samples, 12 GNSS epochs,
    8 GNSS velocities, and every fix up to the schedule's end (10 s)."""
    imu, truth = rec[C.IMU.name], set(rec[C.GROUND_TRUTH.name])
    return (sum(t in truth for t in imu) > 500 and len(imu) > 1 and (imu[-1] - imu[0]) > 10 * 1_000_000_000
            and len(rec[C.COMPASS.name]) > 100 and len(rec[C.GNSS_RAW.name]) >= 12
            and len(rec[C.GPS_VEL.name]) >= 8)


def test_plant_publishes_sensors_consistent_with_truth_and_schedule(mwcv_graph):
    g = mwcv_graph(heading_loop(reference=False, duration_s=0.0, sensors=True), record=SENSOR_TOPICS,
                   parameters={"plant": {"seed": 1, "gnss_schedule_times_s": [0.0, 6.0, 10.0],
                                         "gnss_schedule_counts": [-1, 4, 3],
                                         "imu_gyro_bias_sigma_radps": 0.0, "imu_accel_bias_sigma_mps2": 0.0,
                                         "imu_gyro_noise_density_radps_rthz": GYRO_N,
                                         "imu_accel_noise_density_mps2_rthz": ACCEL_N}})
    g.publish_heading_ref(deg=10.0)  # a turn, so that yaw rate and centripetal force show
    g.sleep(14.0)
    # then until the recording holds what the checks need (evidence, not a longer window): polled
    # on the bag being written, 120 s wall at most (the checks below then say what is missing)
    deadline = time.monotonic() + 120.0
    while not _enough(_recorded_so_far(g.run_dir / "bag")) and time.monotonic() < deadline:
        g.check_required()
        time.sleep(1.0)
    g.assert_exit_codes()

    by = {t: [] for t in SENSOR_TOPICS}
    for topic, _typ, _tr, msg in read_messages(g.run_dir / "bag"):
        by[topic].append(msg)
    imu, odom = by[C.IMU.name], {_t(m): m for m in by[C.GROUND_TRUTH.name]}
    span_s = (_t(imu[-1]) - _t(imu[0])) * 1e-9
    # 100 Hz of sim time: on the 10 ms grid, strictly increasing, mostly consecutive steps (the
    # recorder's subscription is best effort: under load it loses messages, so their share is no
    # check of the plant; a median of 10 ms is: a 50 Hz plant gives 20 ms)
    steps = np.diff([_t(m) for m in imu])
    assert span_s > 10.0, span_s  # (the recorded share is the transport's: n > 500 below is what the statistics need)
    assert all(_t(m) % 10_000_000 == 0 for m in imu)  # on the 10 ms grid of sim time
    assert np.all(steps > 0) and np.median(steps) == 10_000_000, (steps.min(), np.median(steps))

    # IMU against the truth at the same stamps (level vehicle, FLU body, ENU map): gyro z = yaw
    # rate + the Earth rate's up component; f_y = U r (centripetal) + 2 w U sin(lat) (Coriolis);
    # f_z = gravity - 2 w U cos(lat) cos(psi) (Eotvos)
    rz, fy, fz, centripetal = [], [], [], []
    for m in imu:
        o = odom.get(_t(m))
        if o is None:
            continue
        r, U = o.twist.twist.angular.z, o.twist.twist.linear.x
        q = o.pose.pose.orientation
        psi = math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z)
        rz.append(m.angular_velocity.z - r - OMEGA_E * math.sin(LAT))
        fy.append(m.linear_acceleration.y - U * r - 2 * OMEGA_E * U * math.sin(LAT))
        fz.append(m.linear_acceleration.z - _gravity_1980(LAT, ALT) + 2 * OMEGA_E * U * math.cos(LAT) * math.cos(psi))
        centripetal.append(U * r)
    n = len(rz)
    sg, sa = GYRO_N * math.sqrt(IMU_HZ), ACCEL_N * math.sqrt(IMU_HZ)  # per-sample white noise sigma
    assert n > 500
    # means within 4 sigma of the mean of white noise (the only error left), plus 2e-6 m/s^2 for
    # the gravity formulas' difference; spreads within 20 % (7 sigma of a sample std at n > 500)
    assert abs(np.mean(rz)) < 4 * sg / math.sqrt(n) and np.std(rz) == pytest.approx(sg, rel=0.2)
    assert abs(np.mean(fy)) < 4 * sa / math.sqrt(n) and np.std(fy) == pytest.approx(sa, rel=0.2)
    assert abs(np.mean(fz)) < 4 * sa / math.sqrt(n) + 2e-6 and np.std(fz) == pytest.approx(sa, rel=0.2)
    # the bounds resolve every term: each is at least twice the bound it is checked against
    assert OMEGA_E * math.sin(LAT) > 2 * 4 * sg / math.sqrt(n)
    assert np.mean(centripetal) > 2 * 4 * sa / math.sqrt(n)  # the turn's U r, on average
    assert _gravity_1980(LAT, ALT) - _gravity_1980(0.0, ALT) > 2 * 4 * sa / math.sqrt(n)
    assert max(abs(o.twist.twist.angular.z) for o in odom.values()) > 0.05  # it did turn

    # compass = truth yaw + 1 deg bias + 0.5 deg noise
    err = []
    for m in by[C.COMPASS.name]:
        o = odom.get(_t(m))
        if o is not None:
            q = o.pose.pose.orientation
            yaw = math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z)
            err.append(math.degrees(math.remainder(m.heading_rad - yaw, 2 * math.pi)))
    assert len(err) > 100 and abs(np.mean(err) - 1.0) < 4 * 0.5 / math.sqrt(len(err)) + 0.05

    # GNSS: 1 Hz epochs, tow from sim time, the schedule all / 4 / 3, no fix below four
    raw = by[C.GNSS_RAW.name]
    assert len(raw) >= 12
    for m in raw:
        t = _t(m) * 1e-9
        assert m.gps_week == 1987 and m.gps_tow_s == pytest.approx(585000.0 + t, abs=1e-6)
        n = len(m.measurements)
        assert (n >= 5) if t < 6.0 else (n == 4 if t < 10.0 else n == 3)
    fixes = by[C.GPS_FIX.name]
    for m in fixes:
        t = _t(m) * 1e-9
        vals = [m.latitude, m.longitude, m.altitude, *m.position_covariance]
        assert all(math.isfinite(v) for v in vals)
        if t < 10.0:
            assert m.status.status == 0 and m.position_covariance_type == 3
            assert abs(m.latitude - 43.9455) < 1e-3 and abs(m.longitude + 78.8964) < 1e-3
        else:
            assert m.status.status == -1
    assert all(_t(m) * 1e-9 < 10.0 for m in by[C.GPS_VEL.name]) and len(by[C.GPS_VEL.name]) >= 8


def _clock_plant_graph(name: str, parameters: dict) -> dict:
    """A graph of one plant as the clock source, its sensors off (the truth and /clock only),
    with ``parameters`` on top of its shipped YAML."""
    return {"name": name, "use_sim_time": True, "nodes": [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         "parameters": {"publish_clock": True, "imu_enabled": False, "compass_enabled": False,
                        "gnss_enabled": False, **parameters},
         "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom"}]}


def test_plant_brakes_to_a_stop_when_speed_commands_go_stale(mwcv_graph):
    """One speed command, never repeated: the plant accelerates towards it at max_accel_mps2
    while the command is fresh (its stamp at most speed_command_timeout_s old, sim time), then
    brakes at the same rate to a standstill. Asserted on the truth's sim stamps: a plant that
    keeps the last command (no timeout) reaches 2 m/s; one that holds speed_mps when stale, or
    stops at once, fails the ramp."""
    from geometry_msgs.msg import TwistStamped
    v0, accel, timeout, v_cmd = 0.5, 0.5, 0.5, 2.0
    graph = _clock_plant_graph("plant_speed", {
        "realtime_factor": 2.0, "speed_mps": v0, "max_accel_mps2": accel,
        "speed_command_enabled": True, "speed_command_timeout_s": timeout})
    g = mwcv_graph(graph)
    truth = g.topic(C.GROUND_TRUTH.name)
    g.sleep(0.5)
    m = TwistStamped()
    m.header.stamp = g.probe.node.get_clock().now().to_msg()  # sim time
    m.header.frame_id = C.FRAME_BASE
    m.twist.linear.x = v_cmd
    g.publish(C.CMD_VEL.name, m)
    t_c = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    t_end = t_c + timeout + (v0 + accel * timeout) / accel + 1.0  # past the latest possible stop
    g.wait_for(C.GROUND_TRUTH.name, lambda o: _t(o) * 1e-9 > t_end, timeout=t_end - t_c + 5.0, clock="sim",
               description=f"the truth past {t_end:.2f} s sim")
    g.assert_exit_codes()

    tv = np.array([(_t(o) * 1e-9, o.twist.twist.linear.x) for o in truth.messages()])
    period = 1.0 / 100.0  # publish_rate_hz: the command is held for a whole publish period
    before = tv[tv[:, 0] <= t_c]
    assert len(before) > 10 and np.all(before[:, 1] == v0)  # no command yet: speed_mps, unchanged
    k = int(np.argmax(tv[:, 1]))
    t_peak, v_peak = tv[k]
    # the ramp ends when the command turns stale, whenever it arrived (the later, the lower the peak)
    assert abs(t_peak - (t_c + timeout)) <= 2 * period, (t_peak, t_c)
    assert v0 + 0.5 * accel * timeout < v_peak <= v0 + accel * (timeout + period) + 1e-9, v_peak
    # then braking at max_accel_mps2 to zero, and standing still
    brake = tv[(tv[:, 0] > t_peak + period) & (tv[:, 1] > 0.0)]
    slope = np.polyfit(brake[:, 0], brake[:, 1], 1)[0]
    assert len(brake) > 50 and slope == pytest.approx(-accel, rel=0.02), slope
    t_stop = t_peak + v_peak / accel
    assert np.all(tv[tv[:, 0] > t_stop + 2 * period, 1] == 0.0) and tv[-1, 0] > t_stop + 0.5


def test_plant_clock_at_a_bounded_wall_rate_faster_than_real_time(mwcv_graph):
    """At 5x real time the clock source publishes /clock on every 3rd tick (clock_max_rate_hz
    200: 500 ticks per wall second / 3 = 167 messages), each advancing sim time by 3 publish
    periods (30 ms), while the truth still comes every 10 ms of sim time (no tick skipped).
    A plant that publishes /clock every tick (10 ms increments) or skips the truth with it fails."""
    graph = _clock_plant_graph("plant_clock", {"realtime_factor": 5.0, "clock_max_rate_hz": 200.0})
    g = mwcv_graph(graph)
    clock = g.topic(C.CLOCK.name)
    truth = g.topic(C.GROUND_TRUTH.name)
    g.wait_for(C.CLOCK.name, lambda _m: clock.count >= 150, timeout=60.0, description="150 /clock messages")
    g.wait_for(C.GROUND_TRUTH.name, lambda _m: truth.count >= 300, timeout=60.0, description="300 truths")
    g.assert_exit_codes()
    clk = np.array([int(m.clock.sec) * 1_000_000_000 + int(m.clock.nanosec) for m in clock.messages()])
    d_clk = np.diff(clk)
    # best effort: a lost message doubles one increment, but every increment is whole 30 ms
    assert len(d_clk) >= 100 and np.all(d_clk > 0) and np.all(d_clk % 30_000_000 == 0), np.unique(d_clk)
    assert np.median(d_clk) == 30_000_000
    d_truth = np.diff(np.array([_t(m) for m in truth.messages()]))
    assert np.all(d_truth > 0) and np.all(d_truth % 10_000_000 == 0) and np.median(d_truth) == 10_000_000


def _cmd(stamp_s: float, status: int):
    from mwcv_msgs.msg import WheelCommands
    m = WheelCommands()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(round(stamp_s * 1e9)), 1_000_000_000)
    m.header.frame_id = C.FRAME_BASE
    m.status = status
    m.controller = "test"
    return m


def _held_then_free(g, clock, s: float) -> dict:
    """With a lockstep input stamped ``s`` (and lockstep_max_wait_s 3 s): the clock reaches ``s``,
    stays within 0.07 s past it for a wall second (the bound: 0.05 s + 2 ticks of /clock
    granularity at 5x), then runs free past ``s + 3``; returns the plant's simulation
    diagnostics as key -> value."""
    g.wait_for(C.CLOCK.name, lambda _m: g.now() >= s - 0.03, timeout=60.0, description="the clock at the stamp")
    t_held = time.monotonic()
    g.sleep(1.0, clock="wall")  # within the 3 s wait
    held = max(int(c.clock.sec) + int(c.clock.nanosec) * 1e-9 for c in clock.messages())
    if time.monotonic() - t_held < 2.5:  # (a test process stalled longer than the wait proves nothing)
        assert s - 0.03 <= held <= s + 0.07 + 1e-9, (held, s)
    g.wait_for(C.CLOCK.name, lambda _m: g.now() > s + 3.0, timeout=60.0, description="running free after the wait")
    st = g.wait_for_diagnostic("plant: simulation", lambda _lv: True, timeout=30.0)
    return {v.key: v.value for v in st.values}


def test_plant_lockstep_waits_for_a_fresh_command_then_runs_free(mwcv_graph):
    """Lockstep (mwcv_sim/core/lockstep.py) at 5x: a HOLD_STALE command holds nothing; a fresh
    (OK) command stamped S holds the clock at most the bound (0.05 s + 2 ticks of /clock
    granularity = 0.07 s) past S for lockstep_max_wait_s of wall time, then the plant runs free
    (one timeout, no second wait without a newer command). A plant without the lockstep runs on
    past S at once; one that never gives up deadlocks; one that waits per step never reaches S + 3."""
    from mwcv_msgs.msg import WheelCommands
    graph = _clock_plant_graph("plant_lockstep", {"realtime_factor": 5.0, "lockstep_max_wait_s": 3.0})
    g = mwcv_graph(graph)
    g.diagnostics()
    clock = g.topic(C.CLOCK.name)
    g.wait_for(C.CLOCK.name, lambda _m: g.now() > 1.0, timeout=60.0, description="1 s of sim time")
    # matched both ways first (a sample published the moment the writer sees the reader can miss it)
    g.publish(C.WHEEL_CMD.name, _cmd(0.0, WheelCommands.STATUS_HOLD_STALE), timeout=30.0)
    g.sleep(1.0, clock="wall")
    # not fresh: ignored (the clock passes its stamp + 1 s with no wait)
    s0 = g.now() + 1.0
    g.publish(C.WHEEL_CMD.name, _cmd(s0, WheelCommands.STATUS_HOLD_STALE))
    g.wait_for(C.CLOCK.name, lambda _m: g.now() > s0 + 1.0, timeout=60.0, description="past a stale command")
    # fresh, stamped ahead of the clock so that it has caught up when it arrives (locks at once;
    # the publisher is matched already: the stamp is taken just before the publish)
    s = g.now() + 5.0
    g.publish(C.WHEEL_CMD.name, _cmd(s, WheelCommands.STATUS_OK))
    kv = _held_then_free(g, clock, s)
    assert kv["lockstep /wheel_cmd timeouts"] == "1" and kv["lockstep /wheel_cmd waits"] == "1", kv
    assert kv["lockstep /wheel_cmd state"] == "free", kv
    assert 3.0 <= float(kv["lockstep /wheel_cmd waited_s"]) < 30.0, kv
    g.assert_exit_codes()


def test_plant_lockstep_on_an_odometry_topic(mwcv_graph):
    """``lockstep_odometry_topic``: the plant also waits for that Odometry's stamps (the mission's
    odometry/local, the fusion's output), every message counting: one stamped S holds the clock
    at most the bound past S, then after lockstep_max_wait_s it runs free (one timeout on that
    input, the wheel-command input untouched). A plant that ignores the topic runs on at once."""
    from nav_msgs.msg import Odometry
    topic = "/test/odometry"
    graph = _clock_plant_graph("plant_lockstep_odom", {
        "realtime_factor": 5.0, "lockstep_max_wait_s": 3.0, "lockstep_odometry_topic": topic})
    g = mwcv_graph(graph)
    g.diagnostics()
    clock = g.topic(C.CLOCK.name)
    g.wait_for(C.CLOCK.name, lambda _m: g.now() > 1.0, timeout=60.0, description="1 s of sim time")
    # matched both ways before the stamp is taken (a VOLATILE sample published the moment the
    # writer sees the reader can miss a reader that has not matched the writer yet): a first one
    # stamped 0, too old to lock anything, then a second of wall time
    m = Odometry()
    m.header.frame_id = C.FRAME_ODOM
    g.publish(topic, m, timeout=30.0)
    g.sleep(1.0, clock="wall")
    s = g.now() + 5.0
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(round(s * 1e9)), 1_000_000_000)
    g.publish(topic, m)
    kv = _held_then_free(g, clock, s)
    assert kv[f"lockstep {topic} timeouts"] == "1" and kv[f"lockstep {topic} state"] == "free", kv
    assert kv["lockstep /wheel_cmd waits"] == "0" and kv["lockstep /wheel_cmd state"] == "free", kv
    g.assert_exit_codes()
