"""``mwcv bench --only graph.foxglove``: what the Foxglove bridge costs and adds.

The shipped heading loop (plant as the /clock source at its 2x, controllers, reference) plus the
bridge on a free port, in two windows of the same run:

* idle: no client; the bridge's CPU (utime + stime of its process, /proc) per sim second;
* one client (:mod:`mwcv_bringup.nodes.foxglove_client`) subscribed to every advertised channel:
  the bridge's CPU per sim second again (``ratio_`` = client / idle), the graph's real-time
  factor in both windows (the loop must keep its asked rate with a client connected), and the
  latency through the bridge: this process publishes ``/bench/ping`` (sensor_msgs/Imu, 100 Hz,
  header stamp = the wall time of publishing); latency = the wall time the client got the frame
  minus that stamp (DDS -> bridge -> WebSocket -> client). ``ratio_`` = that over the latency of
  a plain DDS subscriber in this process for the same messages (what the bridge adds).

Decision: the reference is a stamp written at publishing, not the arrival at another subscriber in
this process: that one is itself late by the GIL (a first version gave a negative median).
"""
from __future__ import annotations

import os
import threading
import time

import numpy as np

from mwcv_msgs_py.units import NS_PER_S


def _cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _bench_foxglove(ctx) -> dict:
    from rclpy.qos import qos_profile_sensor_data

    from mwcv_bringup.faults.plan import header_stamp_ns
    from mwcv_bringup.nodes.foxglove_client import FoxgloveClient
    from mwcv_bringup.nodes.foxglove_core import bridge_node, wait_port_file
    from mwcv_bringup.graph import load_graph
    from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id
    from mwcv_bringup.nodes.probe import msg_class

    window = 4.0 if ctx.quick else 15.0
    g = load_graph("heading_loop")
    g.record = []
    g.duration_s = 0.0
    tmp = ctx.work_dir / f"foxglove_{time.time_ns()}"
    tmp.mkdir(parents=True, exist_ok=True)
    g.nodes.append(bridge_node(port=0, port_file=tmp / "port"))
    asked = float(next(n for n in g.nodes if n.clock_source).parameters["realtime_factor"])
    orch = Orchestrator(g, tmp / "run", pick_domain_id(time.time_ns() % 100000), echo=False, print_fn=lambda _s: None)
    dds_lat: list[int] = []
    try:
        orch.start()
        port = wait_port_file(tmp / "port", 30.0, alive=lambda: orch.procs["foxglove"].alive)
        if port is None:
            raise RuntimeError("the bridge did not come up" + orch._log_tails(["foxglove"]))
        pid = orch.procs["foxglove"].popen.pid
        probe = orch.monitor

        def measure(during) -> tuple[float, float]:
            c0, s0, w0 = _cpu_s(pid), probe.now_s(), time.monotonic()
            during(window)
            c1, s1, w1 = _cpu_s(pid), probe.now_s(), time.monotonic()
            return (c1 - c0) / (s1 - s0), (s1 - s0) / (w1 - w0)

        time.sleep(2.0)  # discovery settled
        cpu_idle, rtf_idle = measure(time.sleep)
        Imu = msg_class("sensor_msgs/msg/Imu")
        with probe._lock:  # the pings, and a plain DDS subscriber of them (the reference latency)
            ping = probe.node.create_publisher(Imu, "/bench/ping", qos_profile_sensor_data)
            probe.node.create_subscription(Imu, "/bench/ping",
                                           lambda raw: dds_lat.append(time.time_ns() - header_stamp_ns(raw)),
                                           qos_profile_sensor_data, raw=True)
        stop = threading.Event()

        def pinger() -> None:
            m = Imu()
            while not stop.wait(0.01):
                t = time.time_ns()
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, NS_PER_S)
                ping.publish(m)

        c = FoxgloveClient(port)
        th = threading.Thread(target=pinger, daemon=True)
        try:
            th.start()
            c.pump(10.0, until=lambda: "/bench/ping" in c.channels)
            subs = {c.subscribe(t): t for t in list(c.channels)}
            c.pump(2.0)
            n0 = sum(len(v) for v in c.messages.values())
            dds_lat.clear()
            k = next(k for k, t in subs.items() if t == "/bench/ping")
            p0 = len(c.messages.get(k, []))
            cpu_client, rtf_client = measure(lambda s: c.pump(s))
            frames = sum(len(v) for v in c.messages.values()) - n0
            lat = [t_ws - header_stamp_ns(p) * 1e-9 for _l, p, t_ws in c.messages.get(k, [])[p0:]]
        finally:
            stop.set()
            th.join(timeout=1.0)
            c.close()
    finally:
        orch.shutdown()
    if not lat or not dds_lat:
        raise RuntimeError(f"no pings: {len(lat)} through the bridge, {len(dds_lat)} over DDS")
    lat_ms = np.array(lat) * 1e3
    dds_ms = np.array(dds_lat) * 1e-6
    return {"window_wall_s": window, "asked_realtime_factor": asked,
            "cpu_s_per_sim_s_idle": float(cpu_idle), "cpu_s_per_sim_s_client": float(cpu_client),
            "ratio_cpu_s_per_sim_s_client": float(cpu_client / cpu_idle) if cpu_idle > 0 else float("nan"),
            "channels_subscribed": len(subs), "frames_per_sim_s": float(frames / (window * rtf_client)),
            "realtime_factor_idle": float(rtf_idle), "ratio_realtime_factor_idle": float(rtf_idle / asked),
            "realtime_factor_client": float(rtf_client), "ratio_realtime_factor_client": float(rtf_client / asked),
            "latency_samples": int(len(lat_ms)), "latency_p50_ms": float(np.percentile(lat_ms, 50)),
            "latency_p99_ms": float(np.percentile(lat_ms, 99)),
            "dds_latency_p50_ms": float(np.percentile(dds_ms, 50)),
            "dds_latency_p99_ms": float(np.percentile(dds_ms, 99)),
            "ratio_latency_p50_ms": float(np.percentile(lat_ms, 50) / np.percentile(dds_ms, 50)),
            "ratio_latency_p99_ms": float(np.percentile(lat_ms, 99) / np.percentile(dds_ms, 99))}


BENCHES = {"graph.foxglove": _bench_foxglove}
