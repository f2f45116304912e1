"""The fusion node's polled wheel commands (mwcv_localization/node.py ``_take_inputs``, issue 18
aim 4): the CDR reader against rclpy's deserialisation, for every alignment of the frame id."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
from mwcv_msgs.msg import WheelCommands  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from mwcv_msgs_py.codec import wheel_cmd_from_cdr  # noqa: E402


@pytest.mark.parametrize("frame", ["", "b", "base_link", "v1/base_link", "x" * 8, "y" * 13])
def test_wheel_cmd_from_cdr_reads_what_rclpy_reads(frame):
    m = WheelCommands()
    m.header.stamp.sec, m.header.stamp.nanosec = 77, 123_456_789
    m.header.frame_id = frame
    m.r1, m.r2, m.l1, m.l2 = 0.25, -2.5, 3.0, -1e-12
    m.status, m.controller = WheelCommands.STATUS_SATURATED, "alloc"
    t, u = wheel_cmd_from_cdr(serialize_message(m))
    assert t == 77 * 1_000_000_000 + 123_456_789
    assert u == (m.r1, m.r2, m.l1, m.l2)
