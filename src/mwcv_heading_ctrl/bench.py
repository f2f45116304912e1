"""Benchmarks of the heading-control package for ``mwcv bench`` (control section).

``control.mpc_qp``: the time of the mpc controller's QP per control step (OSQP update + solve,
warm-started), in closed loop on the plant core at 100 Hz through the limited 25 deg step and
the 35 deg sinusoid: p50 / p99 / max of the wall time (what the node's time budget is checked
against), the same of the thread's CPU time (insensitive to other processes taking the core,
which matters on a shared machine), OSQP's own run time, the fraction of the 10 ms period,
iterations, and how many steps the node's default budget would have sent to the fallback.

``control.node_path``: the heading node's own share of heading -> command (issue 18 aim 3): the
node built in a child process with its defaults, its odometry callback called with a fresh
heading every 10 ms, timed from the call to its ``publish`` (wall and thread CPU), no DDS in
between; ``control.dds_latency`` (mwcv_bringup) is the same path over DDS with both executors.
"""
from __future__ import annotations

import math
import time

import numpy as np


def _bench_mpc_qp(ctx) -> dict:
    from mwcv_msgs_py.plant_model import HeadingPlant

    from .core import designs, scenarios
    dt = 0.01
    budget = designs.DEFAULTS["mpc_time_budget_s"]
    wall, cpu, osqp_t, iters = [], [], [], []
    for name in ("step25", "sine35"):
        sc = scenarios.get(name)
        c = designs.build("mpc", mpc_time_budget_s=math.inf).make(dt, 3.0)
        solve = c._solver.solve

        def timed(**kw):
            t0 = time.thread_time()
            res = solve(**kw)
            cpu.append(time.thread_time() - t0)
            osqp_t.append(res.info.run_time)
            iters.append(res.info.iter)
            return res
        c._solver.solve = timed
        plant = HeadingPlant(dt_s=dt, actuator_limit=3.0)
        n = int(round((4.0 if ctx.quick else sc.duration_s) / dt))
        r = sc.reference_deg(np.arange(n) * dt)
        for k in range(n):
            plant.step(c.step(float(r[k]), plant.heading_deg))
            wall.append(c.last_solve_s)
    wall, cpu, osqp_t = (np.array(a) * 1e3 for a in (wall, cpu, osqp_t))
    out = {"steps": int(wall.size), "horizon_steps": designs.DEFAULTS["mpc_horizon_steps"]}
    for key, a in (("wall", wall), ("cpu", cpu), ("osqp", osqp_t)):
        out[f"qp_{key}_p50_ms"] = float(np.percentile(a, 50))
        out[f"qp_{key}_p99_ms"] = float(np.percentile(a, 99))
        out[f"qp_{key}_max_ms"] = float(a.max())
    out["qp_wall_p99_share_of_period"] = out["qp_wall_p99_ms"] / (dt * 1e3)
    out["ratio_qp_wall_p50_ms"] = ctx.ratio(out["qp_wall_p50_ms"] * 1e-3)
    out["iterations_p50"] = float(np.percentile(iters, 50))
    out["iterations_p99"] = float(np.percentile(iters, 99))
    out["late_at_default_budget"] = int(np.sum(wall > budget * 1e3))
    return out


def node_path_main(n: int, controller: str = "pid") -> None:
    """Child process of ``control.node_path``: prints the JSON of the timings."""
    import json

    import rclpy
    from mwcv_msgs.msg import HeadingReference
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from mwcv_msgs_py.conv import yaw_to_quaternion

    from .node import HeadingCtrlNode
    rclpy.init(args=["bench", "--ros-args", "-p", f"controller:={controller}"])
    node = HeadingCtrlNode()
    t_pub: list[int] = []
    publish = node.pub.publish

    def timed_publish(msg):
        t_pub.append(time.perf_counter_ns())
        publish(msg)
    node.pub.publish = timed_publish
    ref = HeadingReference()
    ref.heading_rad = 0.1
    node._on_ref(ref)
    wall, cpu = [], []
    for k in range(n + 50):
        m = Odometry()
        m.header.stamp = node.get_clock().now().to_msg()
        m.pose.pose.orientation = yaw_to_quaternion(0.001 * (k % 50))
        raw = serialize_message(m)  # the node's subscription takes the CDR bytes (node._on_odom_cdr)
        before = len(t_pub)
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        node._on_odom_cdr(raw)
        c1 = time.thread_time_ns()
        if k >= 50 and len(t_pub) > before:  # the first 50: warm-up (caches, the model's history)
            wall.append((t_pub[before] - t0) * 1e-6)
            cpu.append((c1 - c0) * 1e-6)
        time.sleep(0.01)
    node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps({"wall": wall, "cpu": cpu}))


def _bench_node_path(ctx) -> dict:
    import json
    import subprocess
    import sys
    n = 200 if ctx.quick else 1500
    r = subprocess.run([sys.executable, "-c", f"from mwcv_heading_ctrl.bench import node_path_main; node_path_main({n})"],
                       capture_output=True, text=True, timeout=120)
    if r.returncode:
        raise RuntimeError(f"control.node_path child failed: {r.stderr[-500:]}")
    d = json.loads(r.stdout.strip().splitlines()[-1])
    wall, cpu = np.array(d["wall"]), np.array(d["cpu"])
    out = {"samples": int(wall.size), "to_publish_p50_ms": float(np.percentile(wall, 50)),
           "to_publish_p99_ms": float(np.percentile(wall, 99)), "cpu_p50_ms": float(np.percentile(cpu, 50)),
           "cpu_p99_ms": float(np.percentile(cpu, 99))}
    out["ratio_to_publish_p50_ms"] = out["to_publish_p50_ms"] / 2.0  # against issue 18's 2 ms aim
    return out


BENCHES = {"control.mpc_qp": _bench_mpc_qp, "control.node_path": _bench_node_path}
