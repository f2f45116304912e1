"""``mwcv bench``: every benchmark of the project, one JSON report, ratios against baselines.

Machines here are shared and noisy, so every speed figure is reported together with a
baseline measured in the same run, as a ratio: ``calibration`` is a fixed numpy/Python workload
(what one "unit" of this machine's speed is right now), and benchmarks whose natural reference
is something else (the control period, real time) report that ratio too.

Benchmarks come from ``<package>.bench`` modules that define ``BENCHES = {name: fn}`` with
``fn(ctx: BenchContext) -> dict``; this module owns the graph-level ones. ``--only`` selects by
name prefix, ``--quick`` shortens every benchmark (used by the tests of the harness).
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

PACKAGES = ("mwcv_heading_ctrl", "mwcv_sim", "mwcv_localization", "mwcv_planner", "mwcv_bringup")


@dataclass
class BenchContext:
    quick: bool = False
    work_dir: Path = field(default_factory=lambda: Path("bench") / "work")
    calibration_s: float = 0.0  # seconds per calibration unit, measured at the start of the run

    def per_call_s(self, fn: Callable[[], Any], n: int, repeats: int = 5) -> float:
        """Median over ``repeats`` of the mean time of ``n`` calls [s]."""
        if self.quick:
            n, repeats = max(1, n // 20), 2
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            times.append((time.perf_counter() - t0) / n)
        return statistics.median(times)

    def ratio(self, seconds: float) -> float:
        return seconds / self.calibration_s if self.calibration_s > 0 else float("nan")


def calibration_unit() -> Callable[[], None]:
    """The baseline workload: 4-vector numpy arithmetic and clipping, like one control step."""
    import numpy as np
    a = np.arange(4.0)
    b = np.ones(4)

    def unit() -> None:
        np.clip(a * 0.5 + b, -1.0, 1.0)

    return unit


def machine() -> dict[str, Any]:
    return {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "load_avg_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


def collect() -> dict[str, Callable[[BenchContext], dict]]:
    _more_benches()
    benches: dict[str, Callable] = {}
    for pkg in PACKAGES:
        try:
            mod = importlib.import_module(f"{pkg}.bench")
        except ModuleNotFoundError as exc:
            if exc.name == f"{pkg}.bench":
                continue
            raise
        for name, fn in getattr(mod, "BENCHES", {}).items():
            benches[name] = fn
    return benches


def run_benches(only: list[str] | None = None, quick: bool = False, out: Path | None = None,
                log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True)) -> dict[str, Any]:
    ctx = BenchContext(quick=quick)
    unit = calibration_unit()
    ctx.calibration_s = ctx.per_call_s(unit, 20000)
    report: dict[str, Any] = {"created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": machine(), "quick": quick,
                              "calibration": {"what": "np.clip(a*0.5+b) on 4-vectors", "seconds": ctx.calibration_s},
                              "results": {}, "errors": {}}
    for name, fn in sorted(collect().items()):
        if only and not any(name.startswith(o) for o in only):
            continue
        log(f"bench: {name} ...")
        measured = {"created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "load_avg_1m": machine()["load_avg_1m"],
                    "calibration_s": ctx.calibration_s}
        t0 = time.perf_counter()
        try:
            res = fn(ctx)
        except Exception as exc:  # a broken benchmark is reported, the others still run
            report["errors"][name] = f"{type(exc).__name__}: {exc}"
            log(f"bench: {name} FAILED: {exc}")
            continue
        res["bench_wall_s"] = round(time.perf_counter() - t0, 3)
        res["measured"] = measured  # when, at which load: kept when reports are merged (table.merge_reports)
        report["results"][name] = res
        log(f"bench: {name}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                          for k, v in res.items() if not isinstance(v, (dict, list))))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2, default=float))
    return report


def markdown(report: dict[str, Any]) -> str:
    m = report["machine"]
    lines = [f"Measured {report['created']} on {m['cpus']} CPUs ({m['processor']}, Python {m['python']}, "
             f"load {m['load_avg_1m']:.2f}); calibration unit {report['calibration']['seconds'] * 1e6:.2f} us.",
             "", "| benchmark | figure | value | ratio |", "|---|---|---|---|"]
    for name, res in report["results"].items():
        for k, v in res.items():
            if k.startswith("ratio_") or k in ("bench_wall_s", "tables_markdown") or isinstance(v, (dict, list)):
                continue
            ratio = res.get(f"ratio_{k}")
            val = f"{v:.4g}" if isinstance(v, float) else str(v)
            lines.append(f"| {name} | {k} | {val} | {'' if ratio is None else f'{ratio:.3g}'} |")
    for name, res in report["results"].items():  # benchmarks that bring their own tables
        if res.get("tables_markdown"):
            lines += ["", f"**{name}**", "", res["tables_markdown"]]
    return "\n".join(lines)


def update_doc(report: dict[str, Any], doc: Path, report_path: Path) -> None:
    """Write the headline table (:mod:`mwcv_bringup.bench.table`) between the bench markers of
    ``doc`` (docs/benchmarks.md), linking the full JSON report at ``report_path``."""
    from .table import markdown as headline_table, replace_between_markers
    link = os.path.relpath(Path(report_path).resolve(), Path(doc).resolve().parent)
    doc.write_text(replace_between_markers(doc.read_text(), headline_table(report, json_link=link)))


def bench_cmd(ns: argparse.Namespace) -> int:
    """``mwcv bench``: run the benchmarks (or, with ``--from-json``, take a stored report, or
    merge several into ``--out``), print every figure, and write the headline table into ``--doc``."""
    if ns.from_json:
        from .table import merge_reports
        reports = []
        for one in ns.from_json:
            try:
                reports.append(json.loads(Path(one).read_text()))
            except (OSError, ValueError) as exc:
                print(f"error: cannot read the bench report {one}: {exc}", file=sys.stderr)
                return 1
        path = Path(ns.from_json[0])
        if len(reports) == 1:
            report = reports[0]
        else:  # several runs of parts of the benchmarks: one report, written to --out
            report = merge_reports(reports, sources=list(ns.from_json))
            path = Path(ns.out)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(report, indent=2, default=float))
    else:
        path = Path(ns.out)
        report = run_benches(ns.only, ns.quick, path)
    print(markdown(report))
    if ns.doc:
        try:
            update_doc(report, Path(ns.doc), path)
        except (OSError, ValueError) as exc:
            print(f"error: cannot write the table into {ns.doc}: {exc}", file=sys.stderr)
            return 1
    return 1 if report.get("errors") and not ns.from_json else 0


# ---------------------------------------------------------------------- graph-level benchmarks
def _control_latency_ms(ctx: BenchContext, compute_on: str):
    """Latencies [ms] from each odometry message published by the probe to the first /wheel_cmd
    received after it, with the controller's ``compute_on`` mode."""
    import numpy as np
    from nav_msgs.msg import Odometry

    from mwcv_msgs_py.conv import yaw_to_quaternion
    from mwcv_bringup.graph import load_graph
    from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id

    tmp = ctx.work_dir / f"latency_{compute_on}_{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    gfile = tmp / "graph.yaml"
    gfile.write_text("name: latency\nnodes:\n  - {name: heading_ctrl, node: heading_ctrl, ready_topic: /wheel_cmd, "
                     f"parameters: {{compute_on: {compute_on}}}}}\n")
    orch = Orchestrator(load_graph(gfile), tmp / f"run_{time.time_ns()}", pick_domain_id(), echo=False,
                        print_fn=lambda _s: None)
    lat = []
    try:
        orch.start()
        probe = orch.monitor
        log = probe.watch("/wheel_cmd", keep=1_000_000)
        from mwcv_msgs.msg import HeadingReference
        ref = HeadingReference()
        ref.heading_rad = 0.1
        probe.publish("/heading_ref", ref)
        pub = probe.publisher("/odometry/local", "nav_msgs/msg/Odometry")
        probe.wait_subscribers("/odometry/local")
        n = 200 if ctx.quick else 2000
        sends = []
        for k in range(n):
            m = Odometry()
            m.header.stamp = probe.node.get_clock().now().to_msg()
            m.pose.pose.orientation = yaw_to_quaternion(0.001 * (k % 50))
            sends.append((time.time(), log.count))
            pub.publish(m)
            time.sleep(0.01)
        time.sleep(0.1)
        recv = [t for t, _ in log.stamped()]
        recv_np = np.array(recv)
        for t_send, _ in sends:
            i = np.searchsorted(recv_np, t_send)
            if i < len(recv_np):
                lat.append(recv_np[i] - t_send)
    finally:
        orch.shutdown()
    return np.array(lat) * 1e3


def _bench_dds_control_latency(ctx: BenchContext) -> dict:
    """Heading message -> wheel command through DDS: the controller process alone, fed by a
    probe publishing odometry at 100 Hz; latency = first /wheel_cmd received after each odometry
    message was published. The controller computes on each heading (``compute_on: odometry``,
    issue 18: the aim is p99 <= 2 ms); the same run measures the timer-driven version
    (``compute_on: timer``, up to one 10 ms period plus transport) as the baseline of the ratios."""
    import numpy as np
    ev = _control_latency_ms(ctx, "odometry")
    tm = _control_latency_ms(ctx, "timer")
    period_ms = 10.0
    p50, p99 = float(np.percentile(ev, 50)), float(np.percentile(ev, 99))
    t50, t99 = float(np.percentile(tm, 50)), float(np.percentile(tm, 99))
    return {"samples": int(len(ev)), "p50_ms": p50, "p99_ms": p99, "max_ms": float(ev.max()),
            "control_period_ms": period_ms, "ratio_p50_ms": p50 / period_ms, "ratio_p99_ms": p99 / period_ms,
            "timer_samples": int(len(tm)), "timer_p50_ms": t50, "timer_p99_ms": t99, "timer_max_ms": float(tm.max()),
            "event_over_timer_p50": p50 / t50, "event_over_timer_p99": p99 / t99}


def _bench_graph_realtime_factor(ctx: BenchContext) -> dict:
    """The default heading-loop graph under /clock as fast as it keeps up: asked 20x, measured."""
    from mwcv_bringup.graph import load_graph
    from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id
    g = load_graph("heading_loop")
    asked = 20.0
    for n in g.nodes:
        if n.clock_source:
            n.parameters["realtime_factor"] = asked
    g.record = []
    tmp = ctx.work_dir / f"rtf_{time.time_ns()}"
    orch = Orchestrator(g, tmp, pick_domain_id(), echo=False, print_fn=lambda _s: None)
    try:
        orch.start()
        s0, w0 = orch.monitor.now_s() or 0.0, time.monotonic()
        time.sleep(3.0 if ctx.quick else 10.0)
        s1, w1 = orch.monitor.now_s() or 0.0, time.monotonic()
        cmd = orch.monitor.watch("/wheel_cmd", decode=False)
    finally:
        orch.shutdown()
    rtf = (s1 - s0) / (w1 - w0)
    return {"asked_realtime_factor": asked, "realtime_factor": float(rtf), "ratio_realtime_factor": float(rtf / asked)}


def _bench_cores(ctx: BenchContext) -> dict:
    """Per-step cost of the plant core and of every heading controller design (the
    control-rate hot path): ``<controller>_step_us`` with its ratio to the calibration unit, and
    ``<controller>_share_of_period`` = step cost / the 10 ms control period."""
    from mwcv_heading_ctrl.core import designs
    from mwcv_msgs_py.plant_model import HeadingPlant
    plant = HeadingPlant(dt_s=0.005)
    u = [0.0, 0.0, 0.0, 0.0]
    t_plant = ctx.per_call_s(lambda: plant.step(u), 5000)
    out = {"plant_step_us": t_plant * 1e6, "ratio_plant_step_us": ctx.ratio(t_plant)}
    for name in designs.CONTROLLERS:
        bank = designs.build(name).make(0.01, 3.0)
        k = [0]

        def step(bank=bank, k=k):  # a moving measurement, so no branch is always the same
            k[0] += 1
            bank.step(10.0, 0.01 * (k[0] % 1000))

        t = ctx.per_call_s(step, 3000)
        out[f"{name}_step_us"] = t * 1e6
        out[f"ratio_{name}_step_us"] = ctx.ratio(t)
        out[f"{name}_share_of_period"] = t / 0.01
    return out


BENCHES = {
    "control.cores": _bench_cores,
    "control.dds_latency": _bench_dds_control_latency,
    "graph.realtime_factor": _bench_graph_realtime_factor,
}


def replay_agreement(bag: Path, params: Path, rate: float, work: Path) -> dict:
    """Replay ``bag`` through the fusion node at ``rate`` and compare with the offline fuse.

    Returns the fraction of offline outputs seen live, the largest live-offline position
    difference [m] and the core's late counter from the last status.
    """
    import math

    from mwcv_localization.core.params import load_params
    from mwcv_localization.offline import fuse_bag
    from mwcv_msgs_py.bag import read_messages
    from mwcv_bringup.launch.replay import FUSION_INPUTS, build_replay_graph, run_until_player_done
    from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id

    def positions(b):
        return {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: (m.pose.pose.position.x, m.pose.pose.position.y)
                for *_x, m in read_messages(b, ["/odometry/filtered"])}

    offline = work / f"offline_{time.time_ns()}"
    fuse_bag(bag, offline, load_params(params), progress=False)
    live_bag = work / f"live_{rate:g}_{time.time_ns()}"
    g = build_replay_graph(bag, rate=rate, topics=list(FUSION_INPUTS), fusion_params=[params],
                           record=live_bag, record_topics=["/odometry/filtered", "/localization/status"])
    orch = Orchestrator(g, work / f"run_{time.time_ns()}", pick_domain_id(time.time_ns() % 100000), echo=False,
                        print_fn=lambda _s: None)
    try:
        orch.start()
        run_until_player_done(orch)
    finally:
        orch.shutdown()
    live, ref = positions(live_bag), positions(offline)
    common = set(live) & set(ref)
    d = max((math.dist(live[t], ref[t]) for t in common), default=math.inf)
    status = [m for *_x, m in read_messages(live_bag, ["/localization/status"])]
    late = 0
    if status and "late=" in status[-1].message:
        late = int(status[-1].message.split("late=")[1].split(",")[0])
    return {"matched_fraction": len(common) / max(1, len(ref)), "max_diff_m": d, "late": late}


def _bench_replay_dds(ctx: BenchContext) -> dict:
    """Replay of the first 20 s of the car recording through DDS into the fusion node, at
    increasing rates: the highest rate at which the live output equals the offline one
    (>= 99 % of the outputs, within 5 cm, no late measurement)."""
    from mwcv_msgs_py.bag import copy_bag
    root = Path(__file__).resolve().parents[3]
    work = ctx.work_dir / f"replay_{time.time_ns()}"
    work.mkdir(parents=True, exist_ok=True)
    bag = work / "comma20"
    copy_bag(root / "bags" / "comma2k19_seg40", bag, duration_s=20.0)
    params = root / "src" / "mwcv_localization" / "params" / "comma.yaml"
    rates = [1.0, 4.0] if ctx.quick else [1.0, 2.0, 4.0, 8.0, 16.0]
    res: dict[str, Any] = {}
    best = 0.0
    for r in rates:
        a = replay_agreement(bag, params, r, work)
        res[f"rate_{r:g}x"] = a
        ok = a["matched_fraction"] >= 0.99 and a["max_diff_m"] <= 0.05 and a["late"] == 0
        if ok:
            best = r
        else:
            break
    return {"highest_lossless_rate_x": best, "ratio_highest_lossless_rate_x": best, "runs": res}


BENCHES["fusion.replay_dds"] = _bench_replay_dds


def _more_benches() -> None:  # issue 9: executors (executor.py) and the graph at scale (scale.py)
    """Called by :func:`collect`, not at import: the modules of this package also run as scripts
    (``python -m mwcv_bringup.bench.executor``), which an import from here would run twice."""
    from mwcv_bringup.bench import executor as bench_executor, foxglove as foxglove_bench, scale
    BENCHES.update(bench_executor.BENCHES)
    BENCHES.update(scale.BENCHES)
    BENCHES.update(foxglove_bench.BENCHES)  # issue 17: the Foxglove bridge
