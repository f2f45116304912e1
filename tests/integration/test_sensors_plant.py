"""The plant's sensor emulators over DDS: rates, physics against the truth, the GNSS schedule."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import read_messages

from ._graphs import heading_loop

pytestmark = pytest.mark.integration

SENSOR_TOPICS = [C.IMU.name, C.COMPASS.name, C.GNSS_RAW.name, C.GPS_FIX.name, C.GPS_VEL.name,
                 C.GROUND_TRUTH.name]


def _t(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def test_plant_publishes_sensors_consistent_with_truth_and_schedule(mwcv_graph):
    g = mwcv_graph(heading_loop(reference=False, duration_s=0.0, sensors=True), record=SENSOR_TOPICS,
                   parameters={"plant": {"seed": 1, "gnss_schedule_times_s": [0.0, 6.0, 10.0],
                                         "gnss_schedule_counts": [-1, 4, 3]}})
    g.publish_heading_ref(deg=10.0)  # a turn, so that yaw rate and centripetal force show
    g.sleep(14.0)
    g.assert_exit_codes()

    by = {t: [] for t in SENSOR_TOPICS}
    for topic, _typ, _tr, msg in read_messages(g.run_dir / "bag"):
        by[topic].append(msg)
    imu, odom = by[C.IMU.name], {_t(m): m for m in by[C.GROUND_TRUTH.name]}
    span_s = (_t(imu[-1]) - _t(imu[0])) * 1e-9
    assert span_s > 10.0 and len(imu) >= 0.95 * (100 * span_s + 1)  # 100 Hz, best effort
    assert all(_t(m) % 10_000_000 == 0 for m in imu)  # on the 10 ms grid of sim time

    # IMU against the truth at the same stamps: gyro z = yaw rate + Earth rate, f = [0, U r, g]
    lat = math.radians(43.9455)
    rz, fy, fz = [], [], []
    for m in imu:
        o = odom.get(_t(m))
        if o is None:
            continue
        r, U = o.twist.twist.angular.z, o.twist.twist.linear.x
        rz.append(m.angular_velocity.z - r - 7.2921151467e-5 * math.sin(lat))
        fy.append(m.linear_acceleration.y - U * r)
        fz.append(m.linear_acceleration.z - 9.8030)  # normal gravity at the datum
    assert len(rz) > 500
    assert abs(np.mean(rz)) < 4 * 8.7e-4 and 0.5 * 8.7e-4 < np.std(rz) < 2 * 8.7e-4
    assert abs(np.mean(fy)) < 4 * 0.05 and abs(np.mean(fz)) < 4 * 0.05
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
