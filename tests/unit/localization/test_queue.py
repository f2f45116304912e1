"""The time-ordered measurement buffer (core/queue.py): order by stamp, then kind (the IMU
first), then arrival; the processed horizon; late and duplicated inputs refused."""
from __future__ import annotations

from mwcv_localization.core.queue import (KIND_FIX, KIND_IMU, KIND_ODOM, KIND_RAW, KIND_VEL,
                                          MeasurementQueue)


def test_order_is_stamp_then_kind_then_arrival():
    q = MeasurementQueue()
    pushed = [(30, KIND_FIX, "fix30"), (20, KIND_ODOM, "odom20"), (20, KIND_FIX, "fix20a"),
              (20, KIND_IMU, "imu20"), (20, KIND_FIX, "fix20b"), (10, KIND_RAW, "raw10"),
              (20, KIND_VEL, "vel20")]
    for s, k, p in pushed:
        assert q.push(s, k, p) is None
    assert len(q) == 7 and q.last_stamp() == 30
    got = [p for _, _, p in q.pop_until(25)]
    assert got == ["raw10", "imu20", "vel20", "fix20a", "fix20b", "odom20"]
    assert q.horizon_ns == 25 and len(q) == 1  # the horizon reaches the limit


def test_late_and_duplicated_inputs_are_refused_not_replayed():
    q = MeasurementQueue()
    q.push(100, KIND_IMU, "a")
    assert [p for *_, p in q.pop_until(100)] == ["a"]
    assert q.push(100, KIND_IMU, "again", last_imu_ns=100) == "imu_duplicate"
    assert q.push(99, KIND_FIX, "old") == "late"
    assert q.push(100, KIND_FIX, "same stamp, other kind") is None  # at the horizon: still on time
    assert q.push(101, KIND_IMU, "b") is None
    assert [p for *_, p in q.pop_until(200)] == ["same stamp, other kind", "b"]
    assert q.horizon_ns == 200 and q.last_stamp() is None
