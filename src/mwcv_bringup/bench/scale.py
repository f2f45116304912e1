"""The graph under load: CPU per node, real-time factor under ``/clock``, vehicles per machine.

Benchmarks for ``mwcv bench`` (``graph.*``); each starts real graphs with the orchestrator:

* ``graph.mission_cpu``: ``mwcv up mission`` as shipped (its rate, its recorder): CPU of every
  child process (user+sys from ``/proc/<pid>/stat``) per simulated second, over a window after
  every node is up, and the real-time factor reached against the one asked for; run with
  SingleThreadedExecutor and EventsExecutor in turn (``MWCV_EXECUTOR``), the ratio pair by pair.
* ``graph.mission_rtf``: the same graph asked to run 5x, 10x and 20x real time: the factor
  reached (sim seconds of ``/clock`` per wall second) and the ratio reached / asked.
* ``graph.vehicles``: N namespaced vehicles (``/v1``, ``/v2``, ...; one graph each: plant with
  sensors + fusion + heading_ctrl + planner, the mission's parameters) on one ``/clock`` at real
  time (v1's plant is the clock, the other plants step on its sim-time timer). Deadline metrics
  per N, over a window after every vehicle's controller is closing the loop:

  - ``clock_ratio``: sim seconds per wall second of ``/clock`` (1.0 = the clock keeps up);
  - ``stale_fraction``: share of the wheel commands (all vehicles) that are HOLD_STALE, i.e. the
    controller's fused heading was older than its ``stale_timeout_s`` (0.2 s);
  - ``cmd_rate_ratio``: wheel commands received per vehicle per sim second / the 100 Hz rate;
  - ``cmd_gap_p99_ms`` / ``cmd_gap_max_ms``: gaps between consecutive wheel-command stamps of
    one controller (sim ms; 10 = every tick on time): a controller that falls behind the clock
    skips ticks (rclpy timers do not catch up), so this is its deadline miss in sim time,
    independent of how late the benchmark's own probe sees the messages;
  - ``cmd_age_p99_ms`` (information only): sim time of arrival at the probe - stamp; it also
    holds the probe's own lag in the benchmark process, so it is not a criterion.

  A count N is *real time* when clock_ratio >= 0.95, stale_fraction <= 5 %, cmd_rate_ratio >=
  0.95 and cmd_gap_p99_ms <= 20 (two control periods); ``max_realtime_vehicles`` is the largest
  N such that every count tried up to it is real time (all counts are tried, upward, unless two
  in a row fail). The stale threshold is not 0: on this shared machine a 1-vehicle graph already
  sees fused-heading gaps of 0.2 s when other jobs load it (1-2 % HOLD_STALE at load 7).

Every figure comes with the load average of the machine before the run (other users share it).
Command line: ``python -m mwcv_bringup.bench.scale {mission,rtf,vehicles} [...]``.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mwcv_bringup.bench.executor import proc_cpu_s
from mwcv_bringup.graph import Graph, NodeSpec, load_graph
from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id

WHEEL_CMD_TYPE = "mwcv_msgs/msg/WheelCommands"


def _children_cpu(orch: Orchestrator) -> dict[str, float]:
    out = {}
    for name, p in orch.procs.items():
        if p.popen is not None and p.popen.poll() is None:
            try:
                out[name] = proc_cpu_s(p.popen.pid)
            except (FileNotFoundError, ProcessLookupError):
                pass
    return out


def _wait_sim(orch: Orchestrator, sim_s: float, wall_timeout_s: float, logs=()) -> None:
    """Until ``sim_s`` of sim time passed; ``logs``: polled logs (``watch(polled=True)``) taken
    every 50 ms of wall time meanwhile (their subscriptions hold at most 1000 messages)."""
    s0 = orch.monitor.now_s() or 0.0
    t_end = time.monotonic() + wall_timeout_s
    while time.monotonic() < t_end:
        for log in logs:
            log.refresh()
        s = orch.monitor.now_s()
        if s is not None and s - s0 >= sim_s:
            return
        time.sleep(0.05)


def window(orch: Orchestrator, sim_s: float, wall_timeout_s: float, logs=()) -> dict[str, Any]:
    """CPU of every child and the orchestrator, sim and wall time over a window (``logs``: see
    :func:`_wait_sim`)."""
    me = os.getpid()
    c0, m0 = _children_cpu(orch), proc_cpu_s(me)
    s0, w0 = orch.monitor.now_s() or 0.0, time.monotonic()
    _wait_sim(orch, sim_s, wall_timeout_s, logs)
    c1, m1 = _children_cpu(orch), proc_cpu_s(me)
    s1, w1 = orch.monitor.now_s() or 0.0, time.monotonic()
    dsim, dwall = s1 - s0, w1 - w0
    cpu = {n: c1[n] - c0[n] for n in c1 if n in c0}
    return {"sim_s": dsim, "wall_s": dwall, "realtime_factor": dsim / dwall if dwall > 0 else float("nan"),
            "cpu_s": cpu, "orchestrator_cpu_s": m1 - m0, "sim0": s0, "sim1": s1}


def _run_graph(g: Graph, work: Path, extra_env: dict[str, str] | None, tag: str) -> Orchestrator:
    run = work / f"{tag}_{time.time_ns()}"
    orch = Orchestrator(g, run, pick_domain_id(time.time_ns() % 100000), echo=False, print_fn=lambda _s: None,
                        extra_env=extra_env)
    return orch


def _sim_values(diag_msgs: list[tuple[float, Any]], t0: float, t1: float) -> dict[str, Any]:
    """The plant's ``simulation`` entry on ``/diagnostics`` (its lockstep: waits, waited_s,
    timeouts per input) over the sim window ``[t0, t1]``: the counters' increase between the
    first report at or after ``t0`` and the last at or before ``t1`` (reports every wall second)."""
    rows = []
    for t, arr in diag_msgs:
        for st in arr.status:
            if st.name.endswith(": simulation"):
                rows.append((t, {kv.key: kv.value for kv in st.values}))
    inside = [r for r in rows if t0 <= r[0] <= t1]
    if len(inside) < 2:
        return {}
    (ta, a), (tb, b) = inside[0], inside[-1]
    out: dict[str, Any] = {"lockstep_window_sim_s": tb - ta}
    for key, vb in b.items():
        if key.startswith("lockstep ") and key.rsplit(" ", 1)[-1] in ("waits", "waited_s", "timeouts"):
            try:
                out[key] = float(vb) - float(a.get(key, "0"))
            except ValueError:
                pass
        elif key.startswith("lockstep ") and key.endswith(" lead_ticks") and "lockstep_tick_s" in b:
            # the plant's lead over the input at each step in the window (the loop delay, graph13)
            from mwcv_bringup.launch.report import lead_figures
            cb = [int(c) for c in vb.split()]
            ca = [int(c) for c in a.get(key, "").split()] or [0] * len(cb)
            name = key[:-len(" lead_ticks")]
            out.update({f"{name} {k}": v for k, v in
                        lead_figures([y - x for x, y in zip(ca, cb)], float(b["lockstep_tick_s"])).items()})
    return out


def mission_graph(rate: float | None = None, record: bool = True, work: Path | None = None,
                  overrides: dict[str, dict[str, Any]] | None = None) -> Graph:
    """The shipped mission graph as ``mwcv up mission`` builds it (recorder included);
    ``overrides``: ``{node: {param: value}}`` on top (A/B runs, ``--set NODE.PARAM=VALUE``)."""
    g = load_graph("mission")
    if rate is not None:
        for n in g.nodes:
            if n.clock_source:
                n.parameters["realtime_factor"] = float(rate)
    if record and g.record:
        bag = (work or Path("bench/work")) / f"mission_bag_{time.time_ns()}"
        g.nodes.append(NodeSpec(name="recorder", node="recorder", required=True,
                                parameters={"topics": list(g.record), "output": str(bag.resolve())}))
    for n in g.nodes:
        n.parameters.update((overrides or {}).get(n.name, {}))
    g.duration_s = 0.0
    return g


def mission_cpu(work: Path, rate: float | None = None, sim_window_s: float = 20.0, warmup_sim_s: float = 2.0,
                extra_env: dict[str, str] | None = None, tracking_start: bool = False,
                overrides: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """CPU per node per sim second of the mission graph, and the real-time factor reached.
    ``tracking_start``: the window begins ``warmup_sim_s`` after the first wheel command that
    closes the loop (status OK or SATURATED) instead of after the start."""
    g = mission_graph(rate, work=work, overrides=overrides)
    asked = next(float(n.parameters.get("realtime_factor", 1.0)) for n in g.nodes if n.clock_source)
    orch = _run_graph(g, work, extra_env, "mission")
    load = os.getloadavg()[0]
    try:
        orch.start()
        # polled (no callback per command in this process, which shares the two cores with the
        # graph: 500 commands per wall s at 5x; graph12): taken every 50 ms, the window selected
        # by the commands' stamps (the controller's sim time when it computed them)
        cmds = orch.monitor.watch("/wheel_cmd", WHEEL_CMD_TYPE, keep=100_000, polled=True)
        diag = orch.monitor.watch("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", keep=20_000)
        from mwcv_msgs.msg import WheelCommands
        if tracking_start:  # the window starts once the controllers close the loop (the fusion aligned)
            active = (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED)
            t_end = time.monotonic() + 120.0
            while time.monotonic() < t_end and not any(m.status in active for m in cmds.messages()[-5:]):
                time.sleep(0.05)
        _wait_sim(orch, warmup_sim_s, 30.0, (cmds,))
        w = window(orch, sim_window_s, sim_window_s / max(asked, 0.1) * 4 + 10.0, (cmds,))
        exits = {n: p.exit_codes for n, p in orch.procs.items() if p.exit_codes}
        in_window = [m for m in cmds.messages()
                     if w["sim0"] <= m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 <= w["sim1"]]
        stale = sum(1 for m in in_window if m.status == WheelCommands.STATUS_HOLD_STALE)
        time.sleep(1.2)  # the plant's next report (every wall second) closes the window's lockstep figures
        lockstep = _sim_values(diag.stamped(), w["sim0"], w["sim1"] + 1.2 * asked)
    finally:
        orch.shutdown()
    per_sim = {n: c / w["sim_s"] for n, c in w["cpu_s"].items()}
    total = sum(per_sim.values())
    res: dict[str, Any] = {"asked_realtime_factor": asked, "realtime_factor": w["realtime_factor"],
                           "ratio_realtime_factor": w["realtime_factor"] / asked,
                           "window_sim_s": w["sim_s"], "window_sim_start_s": w["sim0"],
                           "load_avg_1m_before": load,
                           # issue 18 aim 4: "with the controllers never stale while tracking"
                           "wheel_cmds_in_window": len(in_window),
                           "stale_fraction": stale / len(in_window) if in_window else float("nan")}
    for n, v in sorted(per_sim.items()):
        res[f"cpu_s_per_sim_s.{n}"] = v
    res["cpu_s_per_sim_s.total"] = total
    res["cores_used"] = sum(w["cpu_s"].values()) / w["wall_s"]
    res["orchestrator_cpu_s_per_sim_s"] = w["orchestrator_cpu_s"] / w["sim_s"]
    res.update(lockstep)  # the plant's waits for the controller and the fusion in the window
    if exits:
        res["exits_during_window"] = exits
    return res


def mission_rtf(work: Path, rates=(5.0, 10.0, 20.0), sim_window_s: float = 40.0, warmup_sim_s: float = 1.0,
                extra_env: dict[str, str] | None = None, overrides: dict[str, dict[str, Any]] | None = None
                ) -> dict[str, Any]:
    """The mission asked for each of ``rates`` x real time: the factor reached, the cores used and
    the controllers' HOLD_STALE share, over the SAME part of the mission at every rate: from
    ``warmup_sim_s`` after the controllers first close the loop, ``sim_window_s`` long (the drive
    towards the goal). Until 2026-12-18 the window was a fixed wall time (8 s), i.e.
    sim 20-180 s at 20x: mostly the vehicle standing at the goal, with the planner and the
    controllers idle, so the rates were not compared on the same work.
    Since 2026-12-18 the plant steps in lockstep with the controller and the fusion
    (``mwcv_sim/core/lockstep.py``): an overloaded machine shows as a rate reached below the one
    asked, no longer as stale commands; ``overrides={"plant": {"lockstep": False}}`` (``--set
    plant.lockstep=false``) measures the former free-running clock."""
    out: dict[str, Any] = {"load_avg_1m_before": os.getloadavg()[0]}
    for r in rates:
        res = mission_cpu(work, rate=r, sim_window_s=sim_window_s, warmup_sim_s=warmup_sim_s, extra_env=extra_env,
                          tracking_start=True, overrides=overrides)
        out[f"rtf_at_{r:g}x"] = res["realtime_factor"]
        out[f"ratio_rtf_at_{r:g}x"] = res["ratio_realtime_factor"]
        out[f"cores_used_at_{r:g}x"] = res["cores_used"]
        out[f"stale_fraction_at_{r:g}x"] = res["stale_fraction"]
        for key in [k for k in res if k.startswith("lockstep ") and k.endswith(("waits", "waited_s", "lead_p99_s",
                                                                                  "lead_share_ge_50ms"))]:
            out[f"{key}_at_{r:g}x"] = res[key]
        out.setdefault("per_rate", {})[f"{r:g}"] = res
    return out


# ----------------------------------------------------------------------------- vehicles
def vehicles_graph(n: int, rate: float = 1.0) -> Graph:
    """``n`` copies of the mission's vehicle (plant, fusion, heading_ctrl, planner) in /v1.. /vn,
    v1's plant driving /clock; nodes named ``<node>_v<k>`` in namespace ``/v<k>``. No recorder, no ready topics (namespaced topics are not contract
    names): readiness is checked on every vehicle's wheel commands instead."""
    base = load_graph("mission")
    nodes = []
    for k in range(1, n + 1):
        for spec in base.nodes:
            s = copy.deepcopy(spec)
            s.namespace = f"v{k}"
            # the orchestrator keys processes, logs and parameter files by node name: one name
            # per vehicle (the topics are relative, so they stay /vK/wheel_cmd, ...)
            s.name = f"{spec.name}_v{k}"
            s.ready_topic = None
            s.respawn = False
            s.required = False
            if s.node == "plant":
                s.parameters["realtime_factor"] = float(rate)
                s.parameters["seed"] = k
                if k == 1:
                    s.clock_source = True
                    s.required = True
                else:
                    s.clock_source = False
                    s.parameters["publish_clock"] = False
                    s.parameters.pop("realtime_factor", None)
            nodes.append(s)
    return Graph(name=f"vehicles_{n}", nodes=nodes, use_sim_time=True, duration_s=0.0,
                 ready_timeout_s=60.0, record=[], progress={})


def vehicles_run(n: int, work: Path, sim_window_s: float = 15.0, ready_timeout_s: float = 90.0,
                 extra_env: dict[str, str] | None = None) -> dict[str, Any]:
    g = vehicles_graph(n)
    orch = _run_graph(g, work, extra_env, f"veh{n}")
    load = os.getloadavg()[0]
    res: dict[str, Any] = {"vehicles": n, "nodes": len(g.nodes), "load_avg_1m_before": load}
    try:
        orch.start()
        logs = {k: orch.monitor.watch(f"/v{k}/wheel_cmd", WHEEL_CMD_TYPE, keep=100_000) for k in range(1, n + 1)}
        # up = every vehicle's controller closing the loop (status OK or SATURATED)
        t_end = time.monotonic() + ready_timeout_s
        from mwcv_msgs.msg import WheelCommands
        active = (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED)
        while time.monotonic() < t_end:
            if all(any(m.status in active for m in lg.messages()[-5:]) for lg in logs.values()):
                break
            time.sleep(0.2)
        else:
            res["error"] = "not every vehicle closed its loop before the ready timeout"
        res["startup_wall_s"] = ready_timeout_s - (t_end - time.monotonic())
        _wait_sim(orch, 1.0, 10.0)
        counts0 = {k: lg.count for k, lg in logs.items()}
        w = window(orch, sim_window_s, sim_window_s * 4 + 10.0)
        stale = total = 0
        ages, gaps = [], []
        rates = []
        for k, lg in logs.items():
            items = [(t, m) for t, m in lg.stamped() if w["sim0"] <= t <= w["sim1"]]
            total += len(items)
            stale += sum(1 for _, m in items if m.status == WheelCommands.STATUS_HOLD_STALE)
            stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in items]
            ages += [(t - st) * 1e3 for (t, _), st in zip(items, stamps)]
            gaps += (np.diff(np.sort(stamps)) * 1e3).tolist()
            rates.append((lg.count - counts0[k]) / max(w["sim_s"], 1e-9) / 100.0)
    finally:
        orch.shutdown()
    ages_np = np.array(ages) if ages else np.array([np.nan])
    gaps_np = np.array(gaps) if gaps else np.array([np.nan])
    res.update({
        "clock_ratio": w["realtime_factor"], "stale_fraction": stale / max(1, total),
        "cmd_rate_ratio": float(np.min(rates)) if rates else float("nan"),
        "cmd_gap_p99_ms": float(np.nanpercentile(gaps_np, 99)), "cmd_gap_max_ms": float(np.nanmax(gaps_np)),
        "cmd_age_p50_ms": float(np.nanpercentile(ages_np, 50)), "cmd_age_p99_ms": float(np.nanpercentile(ages_np, 99)),
        "cores_used": sum(w["cpu_s"].values()) / w["wall_s"],
        "cpu_s_per_sim_s_per_vehicle": sum(w["cpu_s"].values()) / w["sim_s"] / n if w["sim_s"] > 0 else float("nan"),
        "window_sim_s": w["sim_s"]})
    res["realtime"] = bool("error" not in res and res["clock_ratio"] >= 0.95 and res["stale_fraction"] <= 0.05
                           and res["cmd_rate_ratio"] >= 0.95 and res["cmd_gap_p99_ms"] <= 20.0)
    return res


def vehicles_scale(work: Path, counts=(1, 2, 3, 4), sim_window_s: float = 15.0,
                   extra_env: dict[str, str] | None = None, log=lambda s: None) -> dict[str, Any]:
    out: dict[str, Any] = {"load_avg_1m_before": os.getloadavg()[0], "criteria":
                           "clock_ratio >= 0.95, stale_fraction <= 0.05, cmd_rate_ratio >= 0.95, cmd_gap_p99_ms <= 20",
                           "runs": {}}
    best, failed_in_a_row, all_ok = 0, 0, True
    for n in counts:
        r = vehicles_run(n, work, sim_window_s, extra_env=extra_env)
        log(f"vehicles {n}: " + json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()}))
        out["runs"][str(n)] = r
        for f in ("clock_ratio", "stale_fraction", "cmd_rate_ratio", "cmd_gap_p99_ms", "cores_used"):
            out[f"{f}_{n}v"] = r.get(f)
        if r["realtime"]:
            failed_in_a_row = 0
            if all_ok:
                best = n
        else:
            all_ok = False
            failed_in_a_row += 1
            if failed_in_a_row >= 2:
                break
    out["max_realtime_vehicles"] = best
    return out


# ----------------------------------------------------------------------------- bench entries
def _log(s: str) -> None:
    print(s, file=sys.stderr, flush=True)


def mission_executors(work: Path, kinds=("single", "events"), repeats: int = 2, sim_window_s: float = 12.0,
                      log=lambda s: None) -> dict[str, Any]:
    """:func:`mission_cpu` with each executor in turn (A B A B ...): per-node CPU per sim second
    (median of the repeats) for every executor, and the ratio of each to the first, pair by pair."""
    runs: dict[str, list[dict]] = {k: [] for k in kinds}
    for rep in range(repeats):
        for k in kinds:
            r = mission_cpu(work, sim_window_s=sim_window_s, extra_env={"MWCV_EXECUTOR": k})
            log(f"mission_cpu {k} rep {rep}: total {r['cpu_s_per_sim_s.total']:.3f} cpu s/sim s, "
                f"rtf {r['realtime_factor']:.3f}, load {r['load_avg_1m_before']:.2f}")
            runs[k].append(r)
    from mwcv_msgs_py.node_util import executor_kind
    default = executor_kind()
    first = kinds[0]
    out: dict[str, Any] = {"default_executor": default, "repeats": repeats,
                           "load_avg_1m_before": min(r["load_avg_1m_before"] for rs in runs.values() for r in rs)}
    keys = sorted({key for rs in runs.values() for r in rs for key in r if key.startswith("cpu_s_per_sim_s.")})
    for k in kinds:
        for key in keys + ["realtime_factor", "ratio_realtime_factor", "cores_used"]:
            vals = [r[key] for r in runs[k] if key in r]
            if vals:
                name = f"{key}" if k == default else f"{k}.{key}"
                out[name] = float(np.median(vals))
    for k in kinds[1:]:
        for key in keys:
            pairs = [b[key] / a[key] for a, b in zip(runs[first], runs[k]) if key in a and key in b and a[key] > 0]
            if pairs:
                out[f"{k}_over_{first}.{key}"] = float(np.median(pairs))
    out["asked_realtime_factor"] = runs[first][0]["asked_realtime_factor"]
    out["runs"] = runs
    return out


def _bench_mission_cpu(ctx) -> dict:
    return mission_executors(Path(ctx.work_dir), repeats=1 if ctx.quick else 2,
                             sim_window_s=4.0 if ctx.quick else 12.0, log=_log)


def _bench_mission_rtf(ctx) -> dict:
    return mission_rtf(Path(ctx.work_dir), rates=(5.0,) if ctx.quick else (5.0, 10.0, 20.0),
                       sim_window_s=10.0 if ctx.quick else 40.0)


def _bench_vehicles(ctx) -> dict:
    return vehicles_scale(Path(ctx.work_dir), counts=(1,) if ctx.quick else (1, 2, 3, 4, 5),
                          sim_window_s=5.0 if ctx.quick else 15.0, log=_log)


BENCHES = {"graph.mission_cpu": _bench_mission_cpu, "graph.mission_rtf": _bench_mission_rtf,
           "graph.vehicles": _bench_vehicles}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mwcv_bringup.bench.scale", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("mission", "executors", "rtf", "vehicles"))
    ap.add_argument("--rate", type=float, nargs="*")
    ap.add_argument("--counts", type=int, nargs="*", default=[1, 2, 3, 4])
    ap.add_argument("--window", type=float, default=None, help="sim seconds (default 15; rtf: 40)")
    ap.add_argument("--executor", help="MWCV_EXECUTOR for the graph's nodes")
    ap.add_argument("--json")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="mission, rtf: a node parameter on top of the graph's (YAML value), e.g. plant.clock_max_rate_hz=1e4")
    ap.add_argument("--tracking", action="store_true", help="mission: the window starts once the controllers track")
    a = ap.parse_args(argv)
    import yaml
    overrides: dict[str, dict[str, Any]] = {}
    for item in a.set:
        key, _, value = item.partition("=")
        node, _, param = key.partition(".")
        if not (node and param and _):
            ap.error(f"--set {item!r}: expected NODE.PARAM=VALUE")
        overrides.setdefault(node, {})[param] = yaml.safe_load(value)
    work = Path("bench") / "work"
    env = {"MWCV_EXECUTOR": a.executor} if a.executor else None
    if a.what == "mission":
        res = mission_cpu(work, rate=a.rate[0] if a.rate else None, sim_window_s=a.window or 15.0, extra_env=env,
                          tracking_start=a.tracking, overrides=overrides)
    elif a.what == "executors":
        res = mission_executors(work, repeats=int(a.counts[0]) if a.counts else 2, sim_window_s=a.window or 15.0, log=print)
    elif a.what == "rtf":
        res = mission_rtf(work, rates=tuple(a.rate or (5.0, 10.0, 20.0)), sim_window_s=a.window or 40.0, extra_env=env,
                          overrides=overrides)
    else:
        res = vehicles_scale(work, counts=tuple(a.counts), sim_window_s=a.window or 15.0, extra_env=env, log=print)
    print(json.dumps(res, indent=1, default=float))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
