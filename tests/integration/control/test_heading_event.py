"""The heading controller as a real process over DDS, fed odometry by the test (issue 18 aim 3):
a command per new heading (decimated to rate_hz), nothing from the timer while the heading is
fresh, and the timer as the watchdog that publishes the safe command while it is stale.

A timer-driven controller fails the counts: at 100 Hz it publishes ~4 commands per 40 ms heading
period (and its own steps between headings); a controller that ignores the decimation publishes
one per duplicate-stamped heading."""
from __future__ import annotations

import math
import time

import pytest
from mwcv_msgs.msg import HeadingReference, WheelCommands
from nav_msgs.msg import Odometry

from mwcv_msgs_py.conv import yaw_to_quaternion

pytestmark = [pytest.mark.integration]

TRACKING = (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED)


def _stamp(ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


@pytest.mark.timeout(180)
def test_a_command_per_new_heading_and_the_timer_only_while_stale(mwcv_graph):
    g = mwcv_graph([{"name": "heading_ctrl", "node": "heading_ctrl", "ready_topic": "/wheel_cmd",
                     # predict_max_s 0: the watchdog's prediction through gaps (issue 16) would
                     # step between these 40 ms headings (from 25 ms on); this test is the event path
                     "parameters": {"controller": "pid", "rate_hz": 100.0, "stale_timeout_s": 1.0,
                                    "predict_max_s": 0.0}}],
                   use_sim_time=False, ready_timeout=60.0)
    log = g.topic("/wheel_cmd", reliable=True)  # every command: the counts below are the node's
    # no heading yet: the watchdog publishes the safe command at the control rate
    g.wait_for("/wheel_cmd", lambda m: m.status == WheelCommands.STATUS_HOLD_STALE, timeout=30.0)
    n0 = log.count
    g.wait_for("/wheel_cmd", lambda _m: log.count >= n0 + 20, timeout=30.0,
               description="20 watchdog commands before any heading")
    assert all(m.status == WheelCommands.STATUS_HOLD_STALE for m in g.messages("/wheel_cmd"))

    ref = HeadingReference()
    ref.header.frame_id = "odom"
    ref.header.stamp = _stamp(time.time_ns())
    ref.heading_rad = math.radians(5.0)
    g.publish("/heading_ref", ref)

    sent = 40
    odom = Odometry()
    odom.header.frame_id = "odom"
    start = log.count
    for k in range(sent):
        t = time.time_ns()
        for dup_ns in (0, 2_000_000):  # a second heading 2 ms later: stored, not stepped (decimation)
            odom.header.stamp = _stamp(t + dup_ns)
            odom.pose.pose.orientation = yaw_to_quaternion(math.radians(0.05 * k))
            g.publish("/odometry/local", odom)
        time.sleep(0.04)  # 40 ms between headings: fresh (stale after 1 s), 4 timer periods
    during = g.messages("/wheel_cmd")[start:]
    # the headings stop: within the stale timeout the watchdog publishes HOLD_STALE again
    g.wait_for("/wheel_cmd", lambda m: m.status == WheelCommands.STATUS_HOLD_STALE, timeout=30.0,
               description="the watchdog's safe command after the headings stopped")
    # at most one command per (deduplicated) heading, all tracking, none stale in between (exact:
    # the observer is RELIABLE). The lower bound is a share on purpose (issue 22): the headings
    # reach the controller over a RELIABLE KEEP_LAST 10 writer, which overwrites what a controller
    # starved for 10 of them (200 ms) had not taken, and the controller reports no count of the
    # headings it received; half of them rules out a controller that ignores the event path
    tracking = [m for m in during if m.status in TRACKING]
    first = next(i for i, m in enumerate(during) if m.status in TRACKING)
    between = during[first:len(during)]
    assert sent // 2 <= len(tracking) <= sent, (len(tracking), sent)
    assert len(between) == len(tracking), [m.status for m in between]  # no watchdog command while fresh
