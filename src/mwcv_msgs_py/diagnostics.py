"""``/diagnostics`` for every node: a small ``diagnostic_updater`` (rclpy side of :mod:`.health`).

diagnostic_updater itself is C++/Python in a package that PyPI's ROS wheels do not carry; this
keeps its conventions: one ``diagnostic_msgs/DiagnosticArray`` per period (1 Hz) with one
``DiagnosticStatus`` per check, named ``"<node>: <check>"``, ``hardware_id`` the node's full
name, levels OK / WARN / ERROR and a human message. Usage in a node::

    self.diag = Updater(self)
    self.imu_rate = self.diag.rate(C.IMU.name, expected_hz=100.0)   # one entry per input topic
    ...in the subscription callback: self.imu_rate.tick(self.diag.now_ns())
    self.diag.add("filter", self._diag_filter)                      # fn(status: Status, now_ns)
"""
from __future__ import annotations

from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from . import contract as C
from .health import RateMonitor, Status
from .qos import profile


class Updater:
    def __init__(self, node: Node, period_s: float = 1.0) -> None:
        self.node = node
        self.prefix = node.get_fully_qualified_name().lstrip("/")
        self.pub = node.create_publisher(DiagnosticArray, C.DIAGNOSTICS.rel, profile(C.DIAGNOSTICS))
        self._tasks: list[tuple[str, Callable[[Status, int], None]]] = []
        self.last: list[Status] = []
        node.create_timer(period_s, self.update)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def add(self, check: str, fn: Callable[[Status, int], None]) -> None:
        """A check: ``fn(status, now_ns)`` fills the Status (level, message, values)."""
        self._tasks.append((check, fn))

    def rate(self, topic: str, expected_hz: float, **kw) -> RateMonitor:
        """Rate/staleness entry of a subscribed topic (:class:`~.health.RateMonitor` arguments)."""
        mon = RateMonitor(topic, expected_hz, **kw)
        self.add(topic.lstrip("/"), lambda st, now: mon.check(st, now))
        return mon

    def update(self) -> None:
        now = self.now_ns()
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        out = []
        for check, fn in self._tasks:
            st = Status(f"{self.prefix}: {check}")
            try:
                fn(st, now)
            except Exception as exc:  # a broken check must not take the node down; it is reported
                st.merge(2, f"check failed: {type(exc).__name__}: {exc}")
            out.append(st)
            arr.status.append(DiagnosticStatus(
                level=bytes([st.level]), name=st.name, message=st.message, hardware_id=self.prefix,
                values=[KeyValue(key=k, value=v) for k, v in st.values.items()]))
        self.last = out
        self.pub.publish(arr)
