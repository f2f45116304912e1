"""``mwcv hosts-latency``: publisher -> subscriber latency of a sensor message on one host (shared
memory, UDP) and across the veth of the two_hosts layout (a benchmark with its own node).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from mwcv_msgs_py.units import NS_PER_S, stamp_to_ns

from mwcv_bringup.launch.layout import load_layout, ros_env_overrides
from mwcv_bringup.launch.orchestrator import ros_env
from mwcv_bringup.launch.placement import Netns, netns_unavailable_reason


_LAT_TOPIC = "/mwcv_hosts_latency"


def _latency_role(role: str, seconds: float, rate_hz: float, executor: str) -> int:
    """One side of the latency probe: ``pub`` sends sensor_msgs/Imu stamped with the wall clock
    (CLOCK_REALTIME is the same in every namespace) at rate_hz; ``sub`` prints one JSON line."""
    import json
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node(f"mwcv_latency_{role}")
    if executor == "events":
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
    else:
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor()
    ex.add_node(node)
    lat: list[int] = []
    seqs: list[int] = []
    sent = [0]
    t_first = [None]
    if role == "pub":
        pub = node.create_publisher(Imu, _LAT_TOPIC, qos_profile_sensor_data)
        msg = Imu()
        msg.header.frame_id = "imu_link"

        def tick() -> None:
            if pub.get_subscription_count() == 0:
                return
            t = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, NS_PER_S)
            msg.angular_velocity.x = float(sent[0])  # sequence number: loss = gaps
            pub.publish(msg)
            sent[0] += 1
        node.create_timer(1.0 / rate_hz, tick)
    else:
        def on_msg(m) -> None:
            now = time.time_ns()
            if t_first[0] is None:
                t_first[0] = now
            if now - t_first[0] > NS_PER_S:  # after the first second (discovery, warm-up)
                lat.append(now - stamp_to_ns(m.header.stamp))
                seqs.append(int(m.angular_velocity.x))
        node.create_subscription(Imu, _LAT_TOPIC, on_msg, qos_profile_sensor_data)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    if role == "sub":
        lat.sort()
        q = (lambda f: lat[min(len(lat) - 1, int(f * len(lat)))] * 1e-6) if lat else (lambda f: float("nan"))
        print(json.dumps({"n": len(lat), "p50_ms": q(0.5), "p90_ms": q(0.9), "p99_ms": q(0.99),
                          "max_ms": lat[-1] * 1e-6 if lat else float("nan"),
                          "expected": (seqs[-1] - seqs[0] + 1) if seqs else 0}), flush=True)
    else:
        print(json.dumps({"sent": sent[0]}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def measure_latency(seconds: float = 10.0, rate_hz: float = 200.0, executor: str = "events",
                    domain_id: int | None = None) -> dict[str, dict]:
    """Publisher -> subscriber latency of a 100-byte-class sensor message in three placements:
    both in one namespace as a one-host graph runs them (LOCALHOST: shared memory), both in one
    namespace over UDP (the transport alone), and across the veth (sim -> autonomy, UDP)."""
    import json
    domain = domain_id if domain_id is not None else 1 + (os.getpid() * 7919) % 101
    net = Netns(load_layout("two_hosts"))
    layout_env = ros_env_overrides(net.layout)
    base = ros_env(domain, None)
    base.pop("ROS_LOG_DIR", None)
    udp = dict(base, **layout_env)
    cases = {"same host, default (LOCALHOST: shared memory)": ([], [], base),
             "same host, UDP only (one namespace, loopback)": (net.prefix("autonomy"), net.prefix("autonomy"), udp),
             "across the veth (sim -> autonomy, UDP)": (net.prefix("sim"), net.prefix("autonomy"), udp)}
    out = {}
    with net:
        for name, (pre_pub, pre_sub, env) in cases.items():
            cmd = [sys.executable, "-m", "mwcv_bringup.bench.hosts_latency", "_latency"]
            c0 = net.counters("autonomy")
            sub = subprocess.Popen([*pre_sub, *cmd, "sub", str(seconds + 2.0), str(rate_hz), executor], env=env,
                                   stdout=subprocess.PIPE, text=True)
            pub = subprocess.Popen([*pre_pub, *cmd, "pub", str(seconds + 2.5), str(rate_hz), executor], env=env,
                                   stdout=subprocess.PIPE, text=True)
            res = json.loads(sub.communicate(timeout=seconds + 60)[0].strip().splitlines()[-1])
            pub.communicate(timeout=60)
            c1 = net.counters("autonomy")
            res["veth_rx_bytes"] = c1["rx_bytes"] - c0["rx_bytes"]
            out[name] = res
    return out


def register(sub) -> None:
    p = sub.add_parser("hosts-latency", help="pub->sub latency: same host (SHM, UDP) vs across the two_hosts veth")
    p.add_argument("--seconds", type=float, default=10.0, help="measured window per case (default: %(default)s)")
    p.add_argument("--rate", type=float, default=200.0, help="messages per second (default: %(default)s)")
    p.add_argument("--executor", default="events", choices=("events", "single"))
    p.set_defaults(func=_latency_cmd)


def _latency_cmd(ns: argparse.Namespace) -> int:
    reason = netns_unavailable_reason()
    if reason:
        print(f"error: cannot create the hosts: {reason}", file=sys.stderr)
        return 2
    print(f"sensor_msgs/Imu at {ns.rate:g} Hz, best effort, {ns.executor} executor, {ns.seconds:g} s per case "
          "(after 1 s of warm-up); latency = receive wall time - stamp")
    for name, r in measure_latency(ns.seconds, ns.rate, ns.executor).items():
        print(f"  {name:48s} p50 {r['p50_ms']:6.3f} ms  p90 {r['p90_ms']:6.3f} ms  "
              f"p99 {r['p99_ms']:7.3f} ms  max {r['max_ms']:7.2f} ms  ({r['n']}/{r['expected']} received)  veth rx {r['veth_rx_bytes']} B")
    return 0


if __name__ == "__main__" and len(sys.argv) == 6 and sys.argv[1] == "_latency":
    sys.exit(_latency_role(sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), sys.argv[5]))
