"""Post-run report of a graph run: a one-screen summary (``summary.txt``, and the same figures
as ``summary.json``) and a PNG plot, from the bag alone."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import bag_info, read_messages
from mwcv_msgs_py.units import quaternion_to_yaw


def _stamp(h) -> float:
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def ref_in_map(ref_rows, map_yaw_rows, map_frame: str = C.FRAME_MAP) -> np.ndarray:
    """Heading references ``[(t, yaw, frame_id), ...]`` as yaw in ``map`` (array (N, 2)).

    The follower publishes its reference in ``odom`` (REP-105, the controllers' frame); to
    compare it with the truth (in map) it is turned back with the yaw of ``map -> <frame>`` at
    or before its stamp, ``map_yaw_rows = {frame: [(t, yaw), ...]}`` (from /tf). References in
    ``map`` (or with no frame) are kept; one in a frame with no transform yet is left out.
    """
    out = []
    series = {f: np.asarray(sorted(rows)).reshape(-1, 2) for f, rows in map_yaw_rows.items()}
    for t, yaw, frame in ref_rows:
        if not frame or frame == map_frame:
            out.append((t, yaw))
            continue
        ser = series.get(frame)
        if ser is None or not len(ser) or t < ser[0, 0]:
            continue
        k = int(np.searchsorted(ser[:, 0], t, side="right")) - 1
        out.append((t, yaw + ser[k, 1]))
    return np.array(out).reshape(-1, 2)


def command_steps(cmd: np.ndarray, ref: np.ndarray, jump: float = 0.5, ref_step_deg: float = 1.0,
                  settle_s: float = 1.0, input_stamps: np.ndarray | None = None, input_gap_s: float = 0.025,
                  input_settle_s: float = 0.3, own_gap_s: float = 0.05) -> dict[str, Any]:
    """Per-step change of the wheel commands while tracking (issue 16).

    ``cmd`` rows ``(t, r1, r2, l1, l2, status)`` (sorted), ``ref`` rows ``(t, yaw_rad)``. A step is
    the largest change of the four commands between consecutive commands that both track (status
    OK or SATURATED: a HOLD_STALE/INVALID transition to zero is the safety behaviour, not a jump).
    ``command_step_p999`` is the 99.9th percentile over all tracking steps (``..._smooth_ref``: over
    those while the reference is smooth); ``command_jumps``
    counts steps above ``jump`` while the reference is smooth: no change of it above
    ``ref_step_deg`` within the last ``settle_s`` (a reference step, e.g. the goal heading at the
    goal, legitimately moves the commands).

    With ``input_stamps`` (the controller's heading input, e.g. ``/odometry/local`` stamps) also the
    figures over the smooth-reference steps while that input is on time: no stamp gap longer than
    ``input_gap_s`` from the gap's start to ``input_settle_s`` after it (``command_jumps_input_on_time``,
    ``command_step_p999_input_on_time``, ``command_steps_input_on_time``): what the controller
    answers for when a loaded machine starves the fusion. Nor is it on time from a gap of the
    controller's own output longer than ``own_gap_s`` (consecutive command stamps) to
    ``input_settle_s`` after it: the controller did not get or did not process its input then,
    although the bag's copy of the input shows no gap (``command_gaps_input_on_time`` counts such
    gaps that began while the input was on time, so a controller that stops publishing stays
    visible). Measured cause (issue 16, docs/controllers.md): under load the controller process
    itself stalls for 0.1-0.3 s; its keep-last-5 input queue drops the headings in between and
    its sim clock stands still, while the recorder gets every heading on time. 0.05 s: alloc's
    largest stable sample time with one sample of delay (50.3 ms); a loop that waited longer
    rings, whatever the controller does then (0.15 s stalls every 3 s: one step of 0.53 and
    p99.9 0.19 counted on time without this).
    """
    res: dict[str, Any] = {}
    if len(cmd) < 2:
        return res
    track = np.isin(cmd[:, 5], (0, 1))
    both = track[1:] & track[:-1]
    du = np.max(np.abs(np.diff(cmd[:, 1:5], axis=0)), axis=1)[both]
    t = cmd[1:, 0][both]
    if not len(du):
        return res
    smooth = np.ones(len(t), dtype=bool)
    if len(ref) > 1:
        dr = np.rad2deg(np.abs((np.diff(ref[:, 1]) + np.pi) % (2 * np.pi) - np.pi))
        t_steps = ref[1:, 0][dr > ref_step_deg]
        for ts in t_steps:
            smooth &= ~((t >= ts) & (t <= ts + settle_s))
    # the same percentile over the steps while the reference is smooth (issue 16's bound is about
    # GNSS updates; the goal heading, a commanded 5-10 deg step, alone gives ~10 steps > 0.2)
    if smooth.any():
        res["command_step_p999_smooth_ref"] = float(np.quantile(du[smooth], 0.999))
    if input_stamps is not None and len(input_stamps) > 1:
        st = np.sort(np.asarray(input_stamps, dtype=float))
        g = np.diff(st) > input_gap_s
        on_time = smooth.copy()
        for a, b in zip(st[:-1][g], st[1:][g]):
            on_time &= ~((t >= a) & (t <= b + input_settle_s))
        tc = cmd[:, 0]
        own = np.diff(tc) > own_gap_s
        n_own = 0
        for a, b in zip(tc[:-1][own], tc[1:][own]):
            k = int(np.searchsorted(st, a, side="right"))  # input on time at a: no stamp gap spans it
            if 0 < k < len(st) and st[k] - st[k - 1] <= input_gap_s:
                n_own += 1
            on_time &= ~((t >= a) & (t <= b + input_settle_s))
        res.update(command_steps_input_on_time=int(on_time.sum()), command_gaps_input_on_time=n_own,
                   command_jumps_input_on_time=int(np.sum((du > jump) & on_time)))
        if on_time.any():
            res["command_step_p999_input_on_time"] = float(np.quantile(du[on_time], 0.999))
    res.update(command_step_p999=float(np.quantile(du, 0.999)), command_step_max=float(du.max()),
               command_jumps=int(np.sum((du > jump) & smooth)), command_steps_counted=int(len(du)),
               command_steps_smooth_ref=int(smooth.sum()))
    return res


def load_heading_series(bag: Path) -> dict[str, np.ndarray]:
    """Arrays from a run bag: reference (yaw in map), truth heading/pose, wheel commands (header
    stamps, s); also ``diag``: the latest /diagnostics entry by name and each entry's worst level."""
    ref_rows, truth, cmd, map_yaw, odom = [], [], [], {}, []
    diag_last: dict[str, Any] = {}
    diag_worst: dict[str, int] = {}
    sim_rows: list[dict[str, str]] = []
    topics = [C.HEADING_REF.name, C.GROUND_TRUTH.name, C.WHEEL_CMD.name, C.TF.name, C.DIAGNOSTICS.name,
              C.ODOM_LOCAL.name]
    for topic, _t, _ns, m in read_messages(bag, topics):
        if topic == C.HEADING_REF.name:
            ref_rows.append((_stamp(m.header), m.heading_rad, m.header.frame_id))
        elif topic == C.GROUND_TRUTH.name:
            truth.append((_stamp(m.header), quaternion_to_yaw(m.pose.pose.orientation), m.pose.pose.position.x, m.pose.pose.position.y))
        elif topic == C.WHEEL_CMD.name:
            cmd.append((_stamp(m.header), m.r1, m.r2, m.l1, m.l2, m.status))
        elif topic == C.ODOM_LOCAL.name:
            odom.append(_stamp(m.header))
        elif topic == C.TF.name:
            for tr in m.transforms:
                if tr.header.frame_id == C.FRAME_MAP and not tr.child_frame_id.startswith(C.TRUTH_PREFIX):
                    map_yaw.setdefault(tr.child_frame_id, []).append((_stamp(tr.header), quaternion_to_yaw(tr.transform.rotation)))
        else:
            from mwcv_msgs_py.health import level_of
            for st in m.status:
                diag_last[st.name] = st
                diag_worst[st.name] = max(diag_worst.get(st.name, 0), level_of(st))
                if st.name.endswith(": simulation"):  # the clock source's 1 s reports
                    sim_rows.append({kv.key: kv.value for kv in st.values})
    ref_rows.sort(key=lambda r: r[0])
    out = {"ref": ref_in_map(ref_rows, map_yaw), "truth": np.array(truth).reshape(-1, 4),
           "cmd": np.array(cmd).reshape(-1, 6)}
    for k in out:
        if len(out[k]):
            out[k] = out[k][np.argsort(out[k][:, 0], kind="stable")]
    out["diag"] = {"last": diag_last, "worst": diag_worst}
    out["sim_reports"] = sim_rows
    out["odom_stamps"] = np.sort(np.array(odom, dtype=float))
    return out


def heading_metrics(s: dict[str, np.ndarray], limit: float | None) -> dict[str, Any]:
    """Tracking error of the truth heading against the (zero-order-held) reference."""
    ref, tr, cmd = s["ref"], s["truth"], s["cmd"]
    res: dict[str, Any] = {}
    if len(ref) and len(tr):
        t = tr[:, 0]
        mask = t >= ref[0, 0]
        idx = np.searchsorted(ref[:, 0], t[mask], side="right") - 1
        r = ref[idx, 1]
        e = np.rad2deg((r - tr[mask, 1] + np.pi) % (2 * np.pi) - np.pi)
        res.update(tracking_rms_deg=float(np.sqrt(np.mean(e ** 2))), tracking_max_abs_deg=float(np.max(np.abs(e))),
                   final_error_deg=float(e[-1]), final_reference_deg=float(np.rad2deg(r[-1])),
                   final_heading_deg=float(np.rad2deg(tr[-1, 1])))
    if len(cmd):
        u = cmd[:, 1:5]
        res.update(max_abs_command=float(np.max(np.abs(u))),
                   saturated_fraction=float(np.mean(cmd[:, 5] == 1)),
                   stale_fraction=float(np.mean(cmd[:, 5] == 2)))
        if len(ref):  # once there is a reference to track: stale = the heading input lapsed
            tracking = cmd[:, 0] > ref[0, 0] + 0.5
            if tracking.any():
                res["stale_fraction_while_tracking"] = float(np.mean(cmd[tracking, 5] == 2))
        if limit is not None:
            res["commands_within_limit"] = bool(np.max(np.abs(u)) <= limit + 1e-9)
        res.update(command_steps(cmd, ref, input_stamps=s.get("odom_stamps")))
    if len(tr):
        res["distance_travelled_m"] = float(np.sum(np.hypot(np.diff(tr[:, 2]), np.diff(tr[:, 3]))))
    return res


def clock_metrics(rows: list[dict[str, str]]) -> dict[str, Any]:
    """The clock source's rate over the run, from its ``simulation`` reports on /diagnostics
    (``realtime_factor`` every wall second; issue 18 aim 4): the median and the target, and per
    lockstep input its waits, wall time waited and timeouts at the last report."""
    rtf = [float(r["realtime_factor"]) for r in rows if "realtime_factor" in r]
    res: dict[str, Any] = {}
    if rtf:
        res["realtime_factor_median"] = float(np.median(rtf))
        res["realtime_factor_target"] = float(rows[-1].get("realtime_factor_target", "nan"))
    last = rows[-1] if rows else {}
    for key, val in last.items():
        if key.startswith("lockstep ") and key.rsplit(" ", 1)[-1] in ("waits", "waited_s", "timeouts"):
            res[key.replace(" ", "_").replace("/", "")] = float(val)
        elif key.startswith("lockstep ") and key.endswith(" lead_ticks") and "lockstep_tick_s" in last:
            name = key[len("lockstep "):-len(" lead_ticks")].replace("/", "")
            res.update({f"lockstep_{name}_{k}": v for k, v in
                        lead_figures([int(c) for c in val.split()], float(last["lockstep_tick_s"])).items()})
    return res


def lead_figures(counts: list[int], tick_s: float) -> dict[str, float]:
    """The clock source's lead over a lockstep input at each step it took (the loop delay in sim
    time; issue 18 aim 4, graph13), from its histogram ``counts[k]`` = steps ``k`` ticks ahead of
    the input's newest stamp (the last bin: that many and more): the median and the 99th
    percentile [s] (a bin's lead, the last bin's as its lower edge) and the share of steps
    at least 0.05 s ahead (the mission controller's delay margin, docs/controllers.md)."""
    c = np.asarray(counts, dtype=float)
    n = c.sum()
    if not n:
        return {}
    cum = np.cumsum(c) / n
    k50, k99 = int(np.searchsorted(cum, 0.5)), int(np.searchsorted(cum, 0.99))
    over = int(math.ceil(0.05 / tick_s - 1e-9))
    return {"lead_p50_s": k50 * tick_s, "lead_p99_s": k99 * tick_s,
            "lead_share_ge_50ms": float(c[over:].sum() / n) if over < len(c) else 0.0, "lead_steps": float(n)}


def load_mission_series(bag: Path) -> dict[str, Any]:
    """Fused pose, localization modes, the plan and the planner's statuses from a run bag."""
    est, modes, plan, pstat = [], [], None, []
    for topic, _t, ns, m in read_messages(bag, [C.ODOM_FILTERED.name, C.LOC_STATUS.name, C.PLAN.name,
                                                C.PLANNER_STATUS.name]):
        if topic == C.ODOM_FILTERED.name:
            est.append((_stamp(m.header), m.pose.pose.position.x, m.pose.pose.position.y, quaternion_to_yaw(m.pose.pose.orientation)))
        elif topic == C.LOC_STATUS.name:
            modes.append((_stamp(m.header), m.mode, m.mode_name))
        elif topic == C.PLAN.name:
            plan = np.array([(p.pose.position.x, p.pose.position.y) for p in m.poses]).reshape(-1, 2)
        else:
            pstat.append((ns * 1e-9, m.message, {kv.key: kv.value for kv in m.values}))
    return {"est": np.array(est).reshape(-1, 4), "modes": modes, "plan": plan, "planner": pstat}


def estimation_errors(s: dict[str, np.ndarray], ms: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal position error [m] and yaw error [deg] of each fused output against the truth."""
    tr, est = s["truth"], ms["est"]
    xt = np.interp(est[:, 0], tr[:, 0], tr[:, 2])
    yt = np.interp(est[:, 0], tr[:, 0], tr[:, 3])
    yaw_t = np.interp(est[:, 0], tr[:, 0], np.unwrap(tr[:, 1]))
    return (np.hypot(est[:, 1] - xt, est[:, 2] - yt),
            np.rad2deg((est[:, 3] - yaw_t + np.pi) % (2 * np.pi) - np.pi))


def mission_metrics(s: dict[str, np.ndarray], ms: dict[str, Any], goal_xy=None, obstacles=()) -> dict[str, Any]:
    """Estimation error of the fused pose against the truth, time per mode, goal reached,
    clearance from the obstacles (truth), final speed."""
    res: dict[str, Any] = {}
    tr, est = s["truth"], ms["est"]
    if len(tr) and len(est):
        e, eyaw = estimation_errors(s, ms)
        res.update(estimation_rms_m=float(np.sqrt(np.mean(e ** 2))), estimation_max_m=float(e.max()),
                   estimation_final_m=float(e[-1]), heading_estimation_rms_deg=float(np.sqrt(np.mean(eyaw ** 2))))
    if ms["modes"]:
        t = np.array([m[0] for m in ms["modes"]])
        dt = np.diff(np.append(t, t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0)))
        for (_, _, name), d in zip(ms["modes"], dt):
            res[f"time_{name.lower()}_s"] = res.get(f"time_{name.lower()}_s", 0.0) + float(d)
    if ms["planner"]:
        res["planner_last_status"] = ms["planner"][-1][1]
        res["goal_reached_reported"] = any(p[1] == "goal reached" for p in ms["planner"])
    if goal_xy is not None and len(tr):
        d = np.hypot(tr[:, 2] - goal_xy[0], tr[:, 3] - goal_xy[1])
        res["closest_approach_to_goal_m"] = float(d.min())
        res["final_distance_to_goal_m"] = float(d[-1])
    if len(tr) > 1:
        dt = np.diff(tr[-20:, 0])
        v = np.hypot(np.diff(tr[-20:, 2]), np.diff(tr[-20:, 3]))
        res["final_speed_mps"] = float(np.sum(v) / max(np.sum(dt), 1e-9))
    for k, (ox, oy, sigma, _c) in enumerate(obstacles):
        d = float(np.min(np.hypot(tr[:, 2] - ox, tr[:, 3] - oy))) if len(tr) else math.nan
        res[f"obstacle{k}_clearance_m"] = d  # closest approach of the truth to the centre
        res[f"obstacle{k}_clearance_sigmas"] = d / sigma
    return res


def planner_obstacles(graph) -> list[tuple[float, float, float, float]]:
    """The obstacles given to the graph's planner as parameters: [(x, y, sigma, c), ...]."""
    for n in graph.nodes:
        if n.node == "planner":
            obs = [float(v) for v in n.parameters.get("obstacles", [])]
            return [tuple(obs[k:k + 4]) for k in range(0, len(obs) - 3, 4)]
    return []


def write_report(bag: Path, run_dir: Path, graph, info: dict[str, Any]) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    binfo = bag_info(bag)
    s = load_heading_series(bag)
    limit = None
    for n in graph.nodes:
        if n.node == "heading_ctrl":
            limit = float(n.parameters.get("actuator_limit", 3.0))
    m = heading_metrics(s, limit)
    m.update(clock_metrics(s["sim_reports"]))
    ms = load_mission_series(bag)
    goal = None
    for n in graph.nodes:
        if n.node == "planner" and len(n.parameters.get("initial_goal", [])) == 3:
            goal = n.parameters["initial_goal"][:2]
    mission = len(ms["est"]) > 0
    obstacles = planner_obstacles(graph)
    if mission:
        m.update(mission_metrics(s, ms, goal, obstacles))
    fig, ax = plt.subplots(4 if mission else (3 if len(s["truth"]) else 2), 1, figsize=(9, 12 if mission else 9),
                           constrained_layout=True)
    if len(s["ref"]):
        ax[0].step(s["ref"][:, 0], np.rad2deg(s["ref"][:, 1]), where="post", label="reference", color="k", lw=1)
    if len(s["truth"]):
        ax[0].plot(s["truth"][:, 0], np.rad2deg(s["truth"][:, 1]), label="driven (ground truth)", color="C0")
    if mission:
        ax[0].plot(ms["est"][:, 0], np.rad2deg(ms["est"][:, 3]), label="estimated (fusion: the controllers' input)",
                   color="C1", lw=0.8, ls="--")
    ax[0].set(ylabel="heading [deg]", title=f"{graph.name}: heading tracking")
    ax[0].legend(loc="best")
    if len(s["cmd"]):
        for i, w in enumerate(C.WHEELS):
            ax[1].plot(s["cmd"][:, 0], s["cmd"][:, 1 + i], label=w.upper(), lw=0.8)
        if limit is not None:
            for sgn in (1, -1):
                ax[1].axhline(sgn * limit, color="r", ls="--", lw=0.8)
        ax[1].legend(loc="best", ncol=4)
    ax[1].set(ylabel="wheel command [unit]", xlabel="time [s]")
    if len(s["truth"]):
        ax[2].plot(s["truth"][:, 2], s["truth"][:, 3], color="C0", label="driven (truth)")
        if mission:
            ax[2].plot(ms["est"][:, 1], ms["est"][:, 2], color="C1", ls="--", label="estimated (fusion)")
        if ms["plan"] is not None and len(ms["plan"]):
            ax[2].plot(ms["plan"][:, 0], ms["plan"][:, 1], color="k", lw=1, label="planned")
        for ox, oy, sigma, _c in obstacles:  # the 1-sigma disc of each Gaussian field
            ax[2].add_patch(plt.Circle((ox, oy), sigma, color="0.6"))
        if goal is not None:
            ax[2].plot(*goal, "r*", ms=12, label="goal")
        ax[2].set(xlabel="east [m]", ylabel="north [m]", title="path", aspect="equal")
        ax[2].legend(loc="best", fontsize=8)
    if mission and len(s["truth"]):
        tr, est = s["truth"], ms["est"]
        e, _ = estimation_errors(s, ms)
        ax[3].plot(est[:, 0], e, color="C1", label="horizontal estimation error")
        ax[3].set(xlabel="time [s]", ylabel="error [m]", title="fusion error and mode")
        if ms["modes"]:
            a2 = ax[3].twinx()
            a2.step([x[0] for x in ms["modes"]], [x[1] for x in ms["modes"]], where="post", color="C2", lw=0.8)
            a2.set_yticks([0, 1, 2, 3], ["INIT", "LOOSE", "TIGHT", "DR"])
        ax[3].legend(loc="upper left")
    fig.savefig(run_dir / "plot.png", dpi=90)
    plt.close(fig)

    lines = [f"=== run summary: {graph.name} ===",
             f"stop reason : {info.get('stop_reason')}",
             f"bag         : {bag} ({binfo['message_count']} msgs, {binfo['duration_s']:.1f} s)"]
    for t, d in binfo["topics"].items():
        lines.append(f"   {t:<22} {d['count']:>7} msgs {d['rate_hz']:8.1f} Hz")
    for k, v in m.items():
        lines.append(f"{k:<26}: {v:.3f}" if isinstance(v, float) else f"{k:<26}: {v}")
    from mwcv_msgs_py.health import LEVEL_NAMES, level_of, summary_line
    diag = s["diag"]
    if diag["last"]:
        lines.append(f"diagnostics : at the end {summary_line(diag['last'], limit=5)}")
        worst = {n: lv for n, lv in diag["worst"].items() if lv > 0}
        if worst:
            lines.append("   worst during the run: " + ", ".join(f"{n} {LEVEL_NAMES.get(lv, lv)}"
                                                          for n, lv in sorted(worst.items())))
    lines.append("exit codes  : " + ", ".join(f"{n}={c}" for n, c in info.get("exit_codes", {}).items()))
    lines.append(f"plot        : {run_dir / 'plot.png'}")
    text = "\n".join(lines)
    (run_dir / "summary.txt").write_text(text + "\n")
    diag_json = {"final": {n: {"level": LEVEL_NAMES.get(level_of(st), level_of(st)), "message": st.message}
                           for n, st in sorted(diag["last"].items())},
                 "worst": {n: LEVEL_NAMES.get(lv, lv) for n, lv in sorted(diag["worst"].items())}}
    (run_dir / "summary.json").write_text(json.dumps({"graph": graph.name, "stop_reason": info.get("stop_reason"),
                                                      "exit_codes": info.get("exit_codes", {}), **m,
                                                      "diagnostics": diag_json}, indent=2) + "\n")
    return text
