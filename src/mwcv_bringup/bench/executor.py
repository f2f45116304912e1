"""Executor comparison for our node pattern (``mwcv bench --only graph.executors``).

The target is a node of our shape, run by :func:`mwcv_msgs_py.node_util.run` exactly as the
graph's nodes are (so the executor switch ``MWCV_EXECUTOR`` under test is the real one): with
``use_sim_time``, a 100 Hz timer on the ROS clock (driven by ``/clock``) that publishes a tick,
a 200 Hz IMU subscription that republishes each message's header (the latency path) and a
100 Hz odometry subscription. A driver in the benchmark process publishes ``/clock`` (100 Hz,
1x), the IMU and the odometry on the wall clock and receives the echoes and ticks.

Per executor (``single``, ``events``, ``multi``; interleaved, repeated, medians):

* ``cpu_us_per_msg``: the target's user+sys CPU (``/proc/<pid>/stat``) over the window divided
  by the callbacks it had to run (IMU + odometry + /clock messages + timer ticks);
* ``echo_p50_ms`` / ``echo_p99_ms``: IMU publish -> echo received, through DDS both ways;
* correctness under sim time: ``tick_fraction`` (timer ticks / sim seconds x 100; 1 = the timer
  follows /clock), ``tick_stamp_lag_ms`` (tick stamp behind the driver's sim time), the parameter
  service (``set_parameters`` answered and applied), and SIGINT (exit code, seconds to exit).

Command line: ``python -m mwcv_bringup.bench.executor [--seconds 8] [--repeats 3]``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from mwcv_bringup.launch.shm import remove_unheld, segments_of

IMU_HZ, ODOM_HZ, CLOCK_HZ, TIMER_HZ = 200.0, 100.0, 100.0, 100.0
KINDS = ("single", "events", "multi")
_TCK = os.sysconf("SC_CLK_TCK")


def proc_cpu_s(pid: int) -> float:
    """user + sys CPU seconds of a live process (fields 14 and 15 of /proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TCK


# ---------------------------------------------------------------------------- the target node
def _target_main() -> int:
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    from mwcv_msgs_py.node_util import run

    class Target(Node):
        def __init__(self) -> None:
            super().__init__("exec_target")
            self.declare_parameter("gain", 1.0)
            self.yaw = 0.0
            self.n = 0
            self.pub_echo = self.create_publisher(Imu, "bx/echo", qos_profile_sensor_data)
            self.pub_tick = self.create_publisher(Imu, "bx/tick", 10)
            self.create_subscription(Imu, "bx/imu", self._on_imu, qos_profile_sensor_data)
            self.create_subscription(Odometry, "bx/odom", self._on_odom, qos_profile_sensor_data)
            self.create_timer(1.0 / TIMER_HZ, self._tick)

        def _on_imu(self, msg) -> None:
            out = Imu()
            out.header = msg.header
            self.pub_echo.publish(out)

        def _on_odom(self, msg) -> None:
            self.yaw = msg.pose.pose.orientation.z

        def _tick(self) -> None:
            self.n += 1
            out = Imu()
            out.header.stamp = self.get_clock().now().to_msg()
            out.linear_acceleration.x = float(self.get_parameter("gain").value)
            self.pub_tick.publish(out)

    return run(Target)


# ---------------------------------------------------------------------------- the driver
class _Driver:
    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import qos_profile_sensor_data
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu

        from mwcv_msgs_py.contract import CLOCK
        from mwcv_msgs_py.qos import profile

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = Node("exec_driver", context=self.ctx)
        self.Imu, self.Odometry, self.Clock = Imu, Odometry, Clock
        self.pub_imu = self.node.create_publisher(Imu, "bx/imu", qos_profile_sensor_data)
        self.pub_odom = self.node.create_publisher(Odometry, "bx/odom", qos_profile_sensor_data)
        self.pub_clock = self.node.create_publisher(Clock, "/clock", profile(CLOCK))
        self.lock = threading.Lock()
        self.echo: list[tuple[float, float]] = []  # (sent wall s, received wall s)
        self.ticks: list[tuple[float, int]] = []   # (received wall s, stamp ns)
        self.gain_seen: float | None = None
        # a deep queue on the driver's side: a loss counted must be the target's, not the driver's
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        deep = QoSProfile(depth=500, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Imu, "bx/echo", self._on_echo, deep)
        self.node.create_subscription(Imu, "bx/tick", self._on_tick, 10)
        self.exec = SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.sim_ns = 0

    def _spin(self) -> None:
        while not self._stop.is_set() and self.ctx.ok():
            self.exec.spin_once(timeout_sec=0.05)

    def _on_echo(self, msg) -> None:
        t = time.time()
        with self.lock:
            self.echo.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, t))

    def _on_tick(self, msg) -> None:
        with self.lock:
            self.ticks.append((time.time(), msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
            self.gain_seen = msg.linear_acceleration.x

    def drive(self, seconds: float, until=None) -> dict:
        """Publish for ``seconds`` of wall time (or until ``until()``); returns message counts."""
        from builtin_interfaces.msg import Time
        period = 1.0 / IMU_HZ
        t0 = time.monotonic()
        k = 0
        n = {"imu": 0, "odom": 0, "clock": 0}
        while True:
            now = time.monotonic()
            if now - t0 >= seconds or (until is not None and until()):
                break
            tw = time.time()
            m = self.Imu()
            m.header.stamp = Time(sec=int(tw), nanosec=int((tw % 1.0) * 1e9))
            self.pub_imu.publish(m)
            n["imu"] += 1
            if k % 2 == 0:
                self.sim_ns += int(1e9 / CLOCK_HZ)
                self.pub_clock.publish(self.Clock(clock=Time(sec=self.sim_ns // 10**9, nanosec=self.sim_ns % 10**9)))
                o = self.Odometry()
                o.pose.pose.orientation.z = 0.001 * k
                self.pub_odom.publish(o)
                n["clock"] += 1
                n["odom"] += 1
            k += 1
            nxt = t0 + k * period
            d = nxt - time.monotonic()
            if d > 0:
                time.sleep(d)
        return n

    def set_gain(self, value: float, timeout_s: float = 5.0) -> bool:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        cli = self.node.create_client(SetParameters, "/exec_target/set_parameters")
        try:
            if not cli.wait_for_service(timeout_sec=timeout_s):
                return False
            req = SetParameters.Request()
            req.parameters = [Parameter(name="gain", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                                          double_value=value))]
            fut = cli.call_async(req)
            t_end = time.monotonic() + timeout_s
            while not fut.done() and time.monotonic() < t_end:
                time.sleep(0.01)
            return bool(fut.done() and fut.result() is not None and fut.result().results[0].successful)
        finally:
            self.node.destroy_client(cli)

    def reset(self) -> None:
        with self.lock:
            self.echo.clear()
            self.ticks.clear()

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.exec.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def measure_one(kind: str, driver: _Driver, env: dict, seconds: float, log_dir: Path) -> dict:
    cmd = [sys.executable, "-m", "mwcv_bringup.bench.executor", "--target", "--ros-args",
           "-p", "use_sim_time:=true"]
    e = dict(env)
    e["MWCV_EXECUTOR"] = kind
    log = open(log_dir / f"target_{kind}_{time.time_ns()}.log", "wb")
    proc = subprocess.Popen(cmd, env=e, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    res: dict = {"executor": kind}
    segments: set[str] = set()  # the target's own Fast DDS segments, removed if it has to be killed
    try:
        driver.reset()
        # up = echoes and ticks flowing (discovery done, timer follows /clock)
        driver.drive(20.0, until=lambda: len(driver.echo) > 20 and len(driver.ticks) > 20)
        segments |= segments_of(proc.pid)
        if not (driver.echo and driver.ticks):
            res["error"] = f"target not up (echoes {len(driver.echo)}, ticks {len(driver.ticks)})"
            return res
        driver.drive(0.5)
        driver.reset()
        c0, w0, s0 = proc_cpu_s(proc.pid), time.monotonic(), driver.sim_ns
        n = driver.drive(seconds)
        c1, w1, s1 = proc_cpu_s(proc.pid), time.monotonic(), driver.sim_ns
        time.sleep(0.05)
        with driver.lock:
            echo = list(driver.echo)
            ticks = list(driver.ticks)
        lat = np.array([(r - s) * 1e3 for s, r in echo])
        sim_s = (s1 - s0) / 1e9
        n_callbacks = n["imu"] + n["odom"] + n["clock"] + len(ticks)
        cpu = c1 - c0
        res.update({
            "window_wall_s": w1 - w0, "cpu_s": cpu, "cpu_fraction_of_core": cpu / (w1 - w0),
            "callbacks": n_callbacks, "cpu_us_per_msg": cpu / n_callbacks * 1e6,
            "imu_sent": n["imu"], "echo_fraction": len(echo) / max(1, n["imu"]),
            "echo_p50_ms": float(np.percentile(lat, 50)) if lat.size else float("nan"),
            "echo_p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
            "tick_fraction": len(ticks) / (sim_s * TIMER_HZ),
            "tick_stamp_lag_ms": float(np.median([(s1 - st) / 1e6 for _, st in ticks[-5:]])) if ticks else float("nan"),
        })
        # parameter service while the clock runs
        th = threading.Thread(target=lambda: driver.drive(1.5), daemon=True)
        th.start()
        res["param_service_ok"] = driver.set_gain(2.5)
        th.join()
        res["param_applied"] = driver.gain_seen == 2.5
        # clean shutdown on SIGINT while the clock is running
        th = threading.Thread(target=lambda: driver.drive(6.0, until=lambda: proc.poll() is not None), daemon=True)
        th.start()
        t_sig = time.monotonic()
        segments |= segments_of(proc.pid)
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=5.0)
            res["sigint_exit_code"] = rc
            res["sigint_exit_s"] = time.monotonic() - t_sig
        except subprocess.TimeoutExpired:
            res["sigint_exit_code"] = None
            res["sigint_exit_s"] = float("inf")
        th.join()
    finally:
        if proc.poll() is None:
            segments |= segments_of(proc.pid)
            proc.kill()
            proc.wait()
        if proc.returncode is not None and proc.returncode < 0:
            # killed by a signal: its segments stay behind; only those, each only if nobody holds
            # it (launch/shm.py; not the machine-wide `fastdds shm clean`, which can also take the
            # not-yet-locked segment of a participant starting in another run at that moment)
            remove_unheld(segments)
        log.close()
    return res


def compare(seconds: float = 8.0, repeats: int = 3, kinds=KINDS, work: Path | None = None,
            log=lambda s: None) -> dict:
    """Interleaved runs of every executor; medians and ratios against SingleThreadedExecutor."""
    from mwcv_bringup.launch.orchestrator import pick_domain_id, ros_env

    work = Path(work or Path("bench") / "work" / f"executors_{time.time_ns()}")
    work.mkdir(parents=True, exist_ok=True)
    dom = pick_domain_id(time.time_ns() % 100000)
    env = ros_env(dom, work / "ros")
    for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ[k] = env[k]
    driver = _Driver(dom)
    runs: dict[str, list[dict]] = {k: [] for k in kinds}
    try:
        for rep in range(repeats):
            for kind in kinds:
                r = measure_one(kind, driver, env, seconds, work)
                runs[kind].append(r)
                log(f"executors: rep {rep} {kind}: " + json.dumps({k: (round(v, 4) if isinstance(v, float) else v)
                                                                    for k, v in r.items()}))
    finally:
        driver.close()  # in this process: it exits cleanly, removing its own segments
    out: dict = {"imu_hz": IMU_HZ, "odom_hz": ODOM_HZ, "clock_hz": CLOCK_HZ, "timer_hz": TIMER_HZ,
                 "window_s": seconds, "repeats": repeats, "runs": runs}
    med = {}
    for kind, rs in runs.items():
        ok = [r for r in rs if "error" not in r]
        if not ok:
            continue
        m = {f: statistics.median(r[f] for r in ok) for f in
             ("cpu_us_per_msg", "cpu_fraction_of_core", "echo_p50_ms", "echo_p99_ms", "echo_fraction",
              "tick_fraction", "tick_stamp_lag_ms", "sigint_exit_s")}
        m["errors"] = len(rs) - len(ok)
        m["param_service_ok_all"] = all(r.get("param_service_ok") and r.get("param_applied") for r in ok)
        m["sigint_clean_all"] = all(r.get("sigint_exit_code") == 0 for r in ok)
        med[kind] = m
        for f in ("cpu_us_per_msg", "echo_p50_ms", "echo_p99_ms", "tick_fraction", "echo_fraction"):
            out[f"{kind}_{f}"] = m[f]
        # correct = functionally right under sim time (the timer follows /clock, the parameter
        # service answers and applies, SIGINT exits 0); losses are reported, not judged, here
        out[f"{kind}_correct"] = bool(m["errors"] == 0 and m["param_service_ok_all"] and m["sigint_clean_all"]
                                      and m["tick_fraction"] > 0.9)
    # ratios against SingleThreadedExecutor, pair by pair (same repeat), medians
    for kind in kinds:
        if kind == "single":
            continue
        for f in ("cpu_us_per_msg", "echo_p50_ms", "echo_p99_ms"):
            pairs = [b[f] / a[f] for a, b in zip(runs["single"], runs[kind])
                     if "error" not in a and "error" not in b and a[f] > 0]
            if pairs:
                out[f"{kind}_over_single_{f}"] = statistics.median(pairs)
    out["medians"] = med
    return out


def _bench_entry(ctx) -> dict:
    res = compare(seconds=3.0 if ctx.quick else 8.0, repeats=1 if ctx.quick else 3,
                  work=Path(ctx.work_dir) / f"executors_{time.time_ns()}",
                  log=lambda s: print(s, file=sys.stderr, flush=True))
    res["load_avg_1m_after"] = os.getloadavg()[0]
    return res


BENCHES = {"graph.executors": _bench_entry}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--target":
        return _target_main()
    ap = argparse.ArgumentParser(prog="python -m mwcv_bringup.bench.executor", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    res = compare(a.seconds, a.repeats, tuple(a.kinds.split(",")), log=lambda s: print(s, flush=True))
    print(json.dumps({k: v for k, v in res.items() if k != "runs"}, indent=1, default=float))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
