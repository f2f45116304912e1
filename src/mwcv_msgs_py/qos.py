"""rclpy QoS profiles for the contract's QoS classes."""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from .contract import QosClass, Topic

_PROFILES = {
    QosClass.SENSOR: qos_profile_sensor_data,
    QosClass.RELIABLE: QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                  history=HistoryPolicy.KEEP_LAST,
                                  durability=DurabilityPolicy.VOLATILE),
    QosClass.LATCHED: QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 history=HistoryPolicy.KEEP_LAST,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL),
    QosClass.CLOCK: QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                               history=HistoryPolicy.KEEP_LAST,
                               durability=DurabilityPolicy.VOLATILE),
    QosClass.TF: QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                            history=HistoryPolicy.KEEP_LAST,
                            durability=DurabilityPolicy.VOLATILE),
}


def volatile(topic: Topic | QosClass) -> QoSProfile:
    """The contract profile with VOLATILE durability: the second subscription of a latched topic,
    which a VOLATILE publisher (RViz's "2D Goal Pose", ``ros2 topic pub`` defaults) matches while
    the TRANSIENT_LOCAL one does not (see :func:`mwcv_msgs_py.node_util.subscribe_latched`)."""
    p = profile(topic)
    return QoSProfile(depth=max(p.depth, 10), reliability=p.reliability, history=p.history,
                      durability=DurabilityPolicy.VOLATILE)


def profile(topic: Topic | QosClass) -> QoSProfile:
    """The rclpy QoSProfile for a contract topic (or QoS class)."""
    cls = topic.qos if isinstance(topic, Topic) else topic
    return _PROFILES[cls]
