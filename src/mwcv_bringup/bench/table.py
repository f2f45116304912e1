"""The benchmark table a person reads (docs/benchmarks.md), built from a ``mwcv bench`` report.

``bench/report.json`` holds every figure of every benchmark (hundreds); this table holds the
headline figure of each package, at most 25 rows: the figure, the baseline measured in the same
run, their ratio, and the aim where an issue names one (met or not). The rows are
:data:`HEADLINES`; a row whose benchmark is not in the report says so (and which command
measures it) instead of disappearing, so the aims stay visible.

Pure: no rclpy, no benchmark is run here (``mwcv bench --from-json`` rebuilds the table from a
stored report).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

MAX_ROWS = 25  # issue 18: "a table a person reads (at most 25 rows)"
COLUMNS = ("package: benchmark", "figure", "value", "same-run baseline", "ratio", "aim")

# seconds -> the unit a row shows, for the calibration baseline (measured in seconds)
_UNIT_PER_S = {"us": 1e6, "ms": 1e3, "s": 1.0}


@dataclass(frozen=True)
class Headline:
    """One row. ``key`` is the figure's name in the benchmark's result (nested results by
    ``a.b``); the shown value is the JSON value times ``scale``, in ``unit``. ``baseline`` is
    ``"calibration"`` (the run's calibration unit), the key of another figure of the same
    result (shown in the same unit, so scaled alike), or a number in the row's unit (the
    requested speed, the control period). ``aim`` is ``(op, number, source)`` with op ``<=`` or
    ``>=``, checked on the value, or on the ratio when ``aim_on_ratio``."""
    package: str
    bench: str
    key: str
    label: str
    unit: str = ""
    scale: float = 1.0
    baseline: str | float | None = None
    baseline_label: str = ""
    aim: tuple[str, float, str] | None = None
    aim_on_ratio: bool = False


HEADLINES: tuple[Headline, ...] = (
    Headline("mwcv_sim", "control.cores", "plant_step_us", "plant core step (four ch.7 transfer functions)",
             "us", baseline="calibration", baseline_label="calibration unit"),
    Headline("mwcv_heading_ctrl", "control.cores", "alloc_step_us", "`alloc` controller step (the mission's)",
             "us", baseline="calibration", baseline_label="calibration unit"),
    Headline("mwcv_heading_ctrl", "control.cores", "pid_step_us", "PID bank step (Table 8-1)",
             "us", baseline="calibration", baseline_label="calibration unit"),
    Headline("mwcv_heading_ctrl", "control.mpc_qp", "qp_wall_p99_ms", "`mpc` QP per control step, p99",
             "ms", baseline=10.0, baseline_label="control period (100 Hz)"),
    Headline("mwcv_heading_ctrl", "control.dds_latency", "p50_ms", "heading -> wheel command over DDS, p50",
             "ms", baseline="control_period_ms", baseline_label="control period"),
    Headline("mwcv_heading_ctrl", "control.dds_latency", "p99_ms", "heading -> wheel command over DDS, p99",
             "ms", baseline="control_period_ms", baseline_label="control period", aim=("<=", 2.0, "issue 18")),
    Headline("mwcv_localization", "fusion.core_step", "cpu_seconds_per_imu_sample",
             "fusion core, CPU per IMU sample (car drive)", "us", scale=1e6,
             baseline="calibration", baseline_label="calibration unit"),
    Headline("mwcv_localization", "fusion.sim_drive", "realtime_factor",
             "`mwcv fuse`, simulated 10 min drive (100 Hz IMU, 1 Hz fixes)", "x",
             baseline=1.0, baseline_label="real time", aim=(">=", 100.0, "issue 18")),
    Headline("mwcv_localization", "fusion.sim_drive", "fixes.horizontal_rms_m",
             "same drive: horizontal RMS with 1 Hz RTK fixes", "m", aim=("<=", 0.10, "issue 15")),
    Headline("mwcv_localization", "fusion.offline_comma", "realtime_factor",
             "`mwcv fuse`, 60 s car recording (comma2k19)", "x", baseline=1.0, baseline_label="real time"),
    Headline("mwcv_localization", "fusion.offline_comma", "horizontal_rms_m",
             "same recording: horizontal RMS against its reference", "m"),
    Headline("mwcv_localization", "fusion.replay_dds", "highest_lossless_rate_x",
             "fusion node on a replayed bag: fastest rate equal to offline", "x",
             baseline=1.0, baseline_label="real time"),
    Headline("mwcv_localization", "fusion.tight", "walk.3sat.switching.rms_m",
             "real walk, 3 satellites: switching fusion, RMS", "m",
             baseline="walk.3sat.loose_raw.rms_m", baseline_label="loosely coupled only"),
    Headline("mwcv_planner", "planner.replan", "replan_median_s", "replan in the node (warm start), median",
             "s", baseline="cold_plan_s", baseline_label="cold plan, same problem", aim=("<=", 0.1, "issue 18")),
    Headline("mwcv_planner", "planner.cli", "direct_wall_max_s",
             "`mwcv plan --method direct`, whole command, slowest scenario", "s",
             baseline="startup_wall_s", baseline_label="`mwcv plan --help`", aim=("<=", 2.0, "issue 18")),
    Headline("mwcv_planner", "planner.thesis", "direct_solve_time_median_s",
             "direct collocation solve, median of the 6 thesis scenarios", "s",
             baseline="dp_solve_time_median_s", baseline_label="DP, same scenarios"),
    Headline("mwcv_planner", "planner.thesis", "pmp_solve_time_median_s", "PMP solve, median of the same",
             "s", baseline="dp_solve_time_median_s", baseline_label="DP, same scenarios",
             aim=("<=", 0.3, "thesis ch.5: ~70 % faster than DP"), aim_on_ratio=True),
    Headline("mwcv_planner", "planner.dp_unseen", "J_dp_over_J_direct_max",
             "DP cost / direct cost, worst unseen scenario", "", aim=("<=", 1.05, "issue 23")),
    Headline("mwcv_planner", "planner.dp_unseen", "dp_time_max_s", "DP solve, slowest unseen scenario",
             "s", aim=("<=", 30.0, "issue 23")),
    Headline("mwcv_planner", "planner.thesis", "ann_step_us", "ANN (5-20-1) step, ch.4", "us",
             baseline="calibration", baseline_label="calibration unit"),
    Headline("mwcv_bringup", "graph.mission_cpu", "cpu_s_per_sim_s.total",
             "mission, CPU s per sim s, all nodes (EventsExecutor)", "",
             baseline="single.cpu_s_per_sim_s.total", baseline_label="SingleThreadedExecutor"),
    Headline("mwcv_bringup", "graph.mission_rtf", "rtf_at_5x", "mission asked for 5x real time: reached",
             "x", baseline=5.0, baseline_label="asked", aim=(">=", 5.0, "issue 18")),
    Headline("mwcv_bringup", "graph.vehicles", "max_realtime_vehicles",
             "vehicles (plant, fusion, control, planner) held at real time", ""),
    Headline("mwcv_bringup", "graph.executors", "events_cpu_us_per_msg",
             "node pattern, CPU per message, EventsExecutor", "us",
             baseline="single_cpu_us_per_msg", baseline_label="SingleThreadedExecutor"),
    Headline("mwcv_bringup", "graph.foxglove", "latency_p50_ms", "Foxglove bridge: DDS -> WebSocket client, p50",
             "ms", baseline="dds_latency_p50_ms", baseline_label="plain DDS subscriber"),
)


def lookup(result: dict, key: str) -> Any:
    """``result[key]``; a dotted key also reaches into nested results (``fixes.horizontal_rms_m``)
    while names that themselves hold dots (``cpu_s_per_sim_s.total``) are found as they are."""
    if key in result:
        return result[key]
    parts = key.split(".")
    for i in range(1, len(parts)):
        head = ".".join(parts[:i])
        if isinstance(result.get(head), dict):
            found = lookup(result[head], ".".join(parts[i:]))
            if found is not None:
                return found
    return None


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def row(report: dict, h: Headline) -> dict[str, Any]:
    """The numbers of one row: value and baseline in the row's unit, ratio = value / baseline
    (None where there is none), whether the aim is met (None without an aim or a value)."""
    res = report.get("results", {}).get(h.bench)
    out: dict[str, Any] = {"headline": h, "present": res is not None, "value": None, "baseline": None,
                           "ratio": None, "aim_met": None}
    if res is None:
        return out
    v = _number(lookup(res, h.key))
    out["value"] = None if v is None else v * h.scale
    b: float | None = None
    if h.baseline == "calibration":  # the entry's own run's unit (a merged report holds several)
        cal = _number(res.get("measured", {}).get("calibration_s", report.get("calibration", {}).get("seconds")))
        b = None if cal is None else cal * _UNIT_PER_S[h.unit]
    elif isinstance(h.baseline, str):
        b = _number(lookup(res, h.baseline))
        b = None if b is None else b * h.scale
    elif h.baseline is not None:
        b = float(h.baseline)
    out["baseline"] = b
    if out["value"] is not None and b:
        out["ratio"] = out["value"] / b
    if h.aim is not None:
        x = out["ratio"] if h.aim_on_ratio else out["value"]
        if x is not None:
            op, limit, _src = h.aim
            out["aim_met"] = x <= limit if op == "<=" else x >= limit
    return out


def merge_reports(reports: list[dict], sources: list[str] | None = None) -> dict:
    """One report from several runs (``mwcv bench --only ...`` at different moments, e.g. the
    graph benchmarks on a quiet machine and the long offline ones later): a later report's entry
    replaces an earlier one's, and an error is kept only where no later run has the entry.

    Each entry keeps when, at which load and with which calibration unit it was measured
    (``measured``, written by ``run_benches``; filled in from its report's heading for reports
    written before that), so a ratio against the calibration unit stays a same-run ratio.
    The merged heading (``created``, ``machine``, ``calibration``) is the latest report's, and
    ``merged_from`` lists every run with the entries it still gives (a merged report given again
    brings its own runs, so merging stays associative)."""
    if not reports:
        raise ValueError("no bench report to merge")
    results: dict[str, Any] = {}
    errors: dict[str, str] = {}
    merged_from = []
    for i, rep in enumerate(reports):
        own = {"created": rep.get("created"), "load_avg_1m": rep.get("machine", {}).get("load_avg_1m"),
               "calibration_s": rep.get("calibration", {}).get("seconds")}
        names = []
        for name, res in rep.get("results", {}).items():
            res = dict(res)
            res["measured"] = {**own, **res.get("measured", {})}
            results[name] = res
            errors.pop(name, None)
            names.append(name)
        for name, err in (rep.get("errors") or {}).items():
            if name not in results:
                errors[name] = err
        if rep.get("merged_from"):  # an earlier merge: its runs, not one run dated by its heading
            merged_from.extend(dict(run) for run in rep["merged_from"])
        else:
            merged_from.append({"source": sources[i] if sources else None, **own, "quick": bool(rep.get("quick")),
                                "entries": names})
    # each run lists the entries that are still its own (a later run replaced the others)
    later: set[str] = set()
    for run in reversed(merged_from):
        run["entries"] = [n for n in run.get("entries", []) if n not in later]
        later.update(run["entries"])
    merged_from = [run for run in merged_from if run["entries"]]
    last = reports[-1]
    return {"created": last.get("created"), "machine": last.get("machine", {}),
            "quick": any(r.get("quick") for r in reports), "calibration": last.get("calibration", {}),
            "results": results, "errors": errors, "merged_from": merged_from}


def fmt(x: float | None, unit: str = "") -> str:
    """Three significant figures, no exponent for the sizes these tables hold."""
    if x is None:
        return "-"
    a = abs(x)
    if float(x).is_integer() and a < 1e6:
        s = f"{x:.0f}"
    elif a >= 100:
        s = f"{x:.0f}"
    elif a >= 10:
        s = f"{x:.1f}"
    elif a >= 1:
        s = f"{x:.2f}"
    else:
        s = f"{x:.3f}" if a >= 0.01 else f"{x:.2g}"
    if unit == "x":
        return f"{s}x"
    return f"{s} {unit}" if unit else s


def _aim_text(h: Headline, met: bool | None) -> str:
    if h.aim is None:
        return ""
    op, limit, src = h.aim
    what = "ratio " if h.aim_on_ratio else ""
    sym = {"<=": "≤", ">=": "≥"}[op]
    state = "" if met is None else (": **met**" if met else ": not met")
    unit = "" if h.aim_on_ratio else h.unit
    lim = f"{limit:g}x" if unit == "x" else f"{limit:g} {unit}".strip()
    return f"{what}{sym} {lim} ({src}){state}"


def markdown(report: dict, json_link: str = "../bench/report.json",
             headlines: tuple[Headline, ...] = HEADLINES) -> str:
    """The table with its heading line: when and where it was measured, and the link to the
    full JSON report."""
    if len(headlines) > MAX_ROWS:
        raise ValueError(f"{len(headlines)} headline rows; a table a person reads has at most {MAX_ROWS}")
    m = report.get("machine", {})
    cal = report.get("calibration", {}).get("seconds")
    load = m.get("load_avg_1m")
    lines = [f"Measured {report.get('created', '?')} on {m.get('cpus', '?')} CPUs "
             f"({m.get('processor', '?')}, Python {m.get('python', '?')}, load average "
             f"{'?' if load is None else f'{load:.2f}'} at the start); calibration unit "
             f"{'?' if cal is None else f'{cal * 1e6:.2f} us'}. Every figure of every benchmark: "
             f"[bench/report.json]({json_link})."]
    runs = report.get("merged_from")
    if runs:
        loads = [r["load_avg_1m"] for r in runs if r.get("load_avg_1m") is not None]
        stamps = sorted(r["created"] for r in runs if r.get("created"))
        lines[0] = (f"Merged from {len(runs)} runs measured {stamps[0] if stamps else '?'} to "
                    f"{stamps[-1] if stamps else '?'} on {m.get('cpus', '?')} CPUs ({m.get('processor', '?')}, "
                    f"Python {m.get('python', '?')}; load average "
                    f"{f'{min(loads):.2f}-{max(loads):.2f}' if loads else '?'} at their starts): each entry's time, "
                    f"load and calibration unit are in the JSON (`measured`), and its ratios are against its "
                    f"own run. Every figure of every benchmark: [bench/report.json]({json_link}).")
    if report.get("quick"):
        lines.append("")
        lines.append("**A `--quick` run**: shortened benchmarks, the figures are not comparable.")
    lines += ["", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    missing = []
    for h in headlines:
        r = row(report, h)
        if not r["present"]:
            missing.append(h.bench)
            cells = [f"{h.package}: `{h.bench}`", h.label, "not in this report", h.baseline_label or "-", "-",
                     _aim_text(h, None) or "-"]
        else:
            base = "-" if h.baseline is None else (
                f"{h.baseline_label} {fmt(r['baseline'], h.unit)}".strip())
            cells = [f"{h.package}: `{h.bench}`", h.label, fmt(r["value"], h.unit), base, fmt(r["ratio"]),
                     _aim_text(h, r["aim_met"]) or "-"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("ratio = value / same-run baseline; one benchmark alone: `mwcv bench --only NAME`.")
    if missing:
        lines.append("Not in this report: " + ", ".join(f"`{b}`" for b in dict.fromkeys(missing))
                     + " (added after it was measured, or left out with `--only`).")
    errors = report.get("errors") or {}
    if errors:
        lines.append("Failed in this run: " + "; ".join(f"`{k}`: {v}" for k, v in errors.items()) + ".")
    return "\n".join(lines)


BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def replace_between_markers(text: str, table: str) -> str:
    """``text`` with the part between the bench markers replaced by ``table``."""
    if BEGIN not in text or END not in text or text.index(END) < text.index(BEGIN):
        raise ValueError(f"no {BEGIN} ... {END} block")
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[:a] + "\n" + table + "\n" + text[b:]
