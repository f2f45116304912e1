"""CPU per IMU message of the fusion node's own work (issue 18/16: where the node's time goes).

``python -m mwcv_localization.testing.node_cpu BAG [--seconds 120] [--predict]``

The node is built in this process and its own subscriptions' callbacks are called in the bag's
receive order with what rclpy's take hands them (the CDR bytes for a ``raw=True``
subscription, else the message from rclpy's C deserialiser, as take builds it); its drain
runs after every IMU message (inside the IMU callback with ``drain_on_imu``, the default;
called here after it too, where it then finds nothing to do). Reported per IMU
message, CPU (``time.process_time``): take, callbacks, drain (of which the core's
``process_until``), total. The executor's dispatch and the DDS threads are not in it (a
replay measures the whole process: docs/fusion.md). The node's publishers are real: set
``ROS_DOMAIN_ID`` to a domain nobody else uses (and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
"""
from __future__ import annotations

import argparse
import time


def measure(bag: str, seconds: float = 120.0, predict: bool = False) -> dict:
    """The per-IMU-message CPU shares [s] over the bag's first ``seconds`` (see the module)."""
    import rclpy
    from rclpy.serialization import deserialize_message

    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import read_messages

    from ..node import FusionNode

    rclpy.init(args=["--ros-args", "-p", f"predict_to_newest_imu:={'true' if predict else 'false'}"])
    try:
        node = FusionNode()
        subs = {s.topic_name: s for s in node.subscriptions}
        msgs, t0 = [], None
        for topic, _ty, t, raw in read_messages(bag, decode=False):
            if topic not in subs:
                continue
            t0 = t if t0 is None else t0
            if t - t0 > seconds * 1e9:
                break
            msgs.append((topic, raw))
        pc = time.process_time
        core = [0.0]
        process_until = node.fusion.process_until

        def timed(t):
            a = pc()
            out = process_until(t)
            core[0] += pc() - a
            return out

        node.fusion.process_until = timed
        take = cb = drain = 0.0
        n_imu = 0
        for topic, raw in msgs:
            s = subs[topic]
            a = pc()
            arg = raw if s.raw else deserialize_message(raw, s.msg_type)
            b = pc()
            s.callback(arg)
            c = pc()
            if topic == C.IMU.name:
                n_imu += 1
                node._drain()
            d = pc()
            take += b - a
            cb += c - b
            drain += d - c
        node.destroy_node()
    finally:
        rclpy.shutdown()
    n = max(n_imu, 1)
    return {"imu_messages": n_imu, "take_s": take / n, "callbacks_s": cb / n, "drain_s": drain / n,
            "core_s": core[0] / n, "total_s": (take + cb + drain) / n}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bag")
    ap.add_argument("--seconds", type=float, default=120.0, help="the bag's first S seconds")
    ap.add_argument("--predict", action="store_true", help="predict_to_newest_imu on (the mission's setting)")
    a = ap.parse_args(argv)
    r = measure(a.bag, a.seconds, a.predict)
    print(f"{r['imu_messages']} IMU messages, predict={a.predict}; CPU per IMU message [us]: take "
          f"{1e6 * r['take_s']:.1f}, callbacks {1e6 * r['callbacks_s']:.1f}, drain {1e6 * r['drain_s']:.1f} "
          f"(core {1e6 * r['core_s']:.1f}), total {1e6 * r['total_s']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
