"""``mwcv ctrl-eval``: run a heading controller on a scenario in-process or over DDS, and measure it.

In-process (``--mode inprocess``, default): the controller core on the plant core
(:func:`~mwcv_heading_ctrl.core.simulate.simulate`), ``--delay-steps 0`` by default (the
thesis's Simulink simulation). Over DDS (``--mode dds`` / ``--dds``): the plant, the
``heading_ctrl`` node and the scenario driver (``ctrl_scenario``) as separate processes in an
isolated ROS domain through the orchestrator - the analogue of the thesis's
processor-in-the-loop runs; ``--quantize-heading`` / ``--quantize-command`` add the integer
serial link. ``--compare`` runs both and prints them side by side.

Figures (:mod:`~mwcv_heading_ctrl.core.metrics`): rise time (10-90 %), settling time (2 %),
overshoot, steady-state error, RMS tracking error, time to reject 50 % / 95 % of the output
disturbance, control-effort variance, max |u|.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .core import designs, metrics, scenarios
from .core.simulate import simulate

#: Order and labels of the figures in tables.
FIGURES = [
    ("rise_time_s", "rise [s]"), ("settling_time_s", "settle 2% [s]"), ("overshoot_pct", "overshoot [%]"),
    ("steady_state_error_deg", "SSE [deg]"), ("rms_error_deg", "RMS err [deg]"),
    ("reject_50_s", "reject 50% [s]"), ("reject_95_s", "reject 95% [s]"),
    ("u_variance", "u variance"), ("max_abs_u", "max |u|"),
]
NO_LIMIT = 1e6  # the node's / plant's actuator_limit for "no limit" (their ranges end there)


@dataclass
class Result:
    controller: str
    scenario: str
    mode: str  # inprocess | dds
    rate_hz: float
    limit: float | None  # None: no limit
    delay_steps: int | None
    metrics: dict[str, Any]
    t: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return "never" if v > 0 else None
            return v
        return {"controller": self.controller, "scenario": self.scenario, "mode": self.mode,
                "rate_hz": self.rate_hz, "limit": self.limit, "delay_steps": self.delay_steps,
                "metrics": {k: clean(v) for k, v in self.metrics.items()}, "info": self.info}


def _limit(limit: float | None) -> float:
    return np.inf if limit is None else float(limit)


def run_inprocess(controller: str, scenario: str, rate_hz: float = 100.0, limit: float | None = 3.0,
                  delay_steps: int = 0, quantum_deg: float = 0.0, quantum_cmd: float = 0.0,
                  check_stability: bool = True, **options) -> Result:
    """The controller core on the plant core; raises ValueError if the sampled loop is unstable.

    ``mpc``: the in-process run is not real time, so unless ``mpc_time_budget_s`` is given no
    solve counts as late (the figures are then deterministic; the node keeps its budget);
    ``info["fallbacks"]`` counts the failed solves."""
    from .core.designs import check_stability as _check
    if controller == "mpc":
        options = {"mpc_time_budget_s": math.inf, **options}
    d = designs.build(controller, **options)
    dt = 1.0 / rate_hz
    info = dict(d.info)
    if check_stability:
        info["max_stable_dt_s"] = _check(d, rate_hz, delay_steps)
    sc = scenarios.get(scenario)
    lim = _limit(limit)
    core = d.make(dt, lim)
    run = simulate(core, sc, dt, lim, delay_steps, quantum_deg, quantum_cmd)
    if hasattr(core, "fallbacks"):
        info["fallbacks"] = core.fallbacks
    m = metrics.compute(sc, run.t, run.r, run.y, run.u)
    return Result(controller, scenario, "inprocess", rate_hz, limit, delay_steps, m, run.t, run.r, run.y, run.u, info)


def dds_graph(controller: str, scenario: str, rate_hz: float, limit: float | None, output: Path,
              realtime_factor: float = 2.0, quantum_deg: float = 0.0, quantum_cmd: float = 0.0,
              ctrl_params: dict | None = None, scenario_params: dict | None = None,
              plant_params: dict | None = None) -> dict:
    """Graph YAML content: plant (clock source), heading_ctrl, ctrl_scenario; ``*_params``
    merged into that node's parameters."""
    lim = NO_LIMIT if limit is None else float(limit)
    sc = scenarios.get(scenario)
    # the driver sits between plant and controller only when it must alter the heading
    # (disturbance, noise, faults); otherwise the controller reads the truth directly (one
    # DDS hop less, half the messages)
    through_driver = (sc.disturbance_time_s is not None or sc.noise_psd_deg2s > 0
                      or (scenario_params or {}).get("fault", "none") != "none")
    pub_hz = float(rate_hz)
    plant_hz = 2.0 * pub_hz  # two exact ZOH sub-steps per published heading (like the default graph)
    sc_params = {"scenario": scenario, "rate_hz": min(pub_hz, 100.0), "noise_sample_time_s": 1.0 / pub_hz,
                 "output": str(output), "republish": through_driver}
    sc_params.update(scenario_params or {})
    return {
        "name": f"ctrl_eval_{controller}_{scenario}", "use_sim_time": True, "duration_s": 0.0,
        "ready_timeout_s": 90.0,
        "progress": {"reference": "/heading_ref", "heading": "/ground_truth/odom"},
        "nodes": [
            {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
             "parameters": {"publish_clock": True, "realtime_factor": float(realtime_factor),
                            "actuator_limit": lim, "rate_hz": plant_hz, "publish_rate_hz": pub_hz,
                            **(plant_params or {})},
             "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom"},
            {"name": "heading_ctrl", "node": "heading_ctrl",
             "params_files": ["pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml"],
             "parameters": {"controller": controller, "rate_hz": float(rate_hz), "actuator_limit": lim,
                            "quantize_heading_deg": float(quantum_deg), "quantize_command": float(quantum_cmd),
                            **(ctrl_params or {})},
             "remap": {} if through_driver else {"odometry/local": "ground_truth/odom"},
             "required": True, "ready_topic": "/wheel_cmd"},
            {"name": "ctrl_scenario", "node": "ctrl_scenario", "parameters": sc_params,
             "required": True, "ready_topic": "/heading_ref"},
        ],
    }


def series_from_npz(path: Path) -> dict[str, np.ndarray]:
    """t, y (= heading + d), r, u (zero-order held onto the heading samples), status."""
    with np.load(path) as z:
        truth, cmd = z["truth"], z["cmd"]
    if not len(truth) or not len(cmd):
        raise RuntimeError(f"{path}: no samples recorded (heading {len(truth)}, commands {len(cmd)})")
    t = truth[:, 0]
    y = truth[:, 1] + truth[:, 2]
    cmd = cmd[np.argsort(cmd[:, 0], kind="stable")]
    idx = np.clip(np.searchsorted(cmd[:, 0], t, side="right") - 1, 0, len(cmd) - 1)
    return {"t": t, "y": y, "r": truth[:, 4], "u": cmd[idx, 1:5], "status": cmd[:, 5], "cmd_t": cmd[:, 0]}


def _dds_runner(ns):
    """The over-DDS runner the launcher hands in (``mwcv_bringup.ctrl_dds.run_dds``, set by the
    ``mwcv`` CLI): this package's evaluation does not import the launcher above it (issue 19)."""
    run = getattr(ns, "run_dds", None)
    if run is None:
        raise RuntimeError("over-DDS runs are started through the `mwcv` command (mwcv_bringup), "
                           "which hands in its runner")
    return run


# ---------------------------------------------------------------------------------------- output
def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isinf(v):
            return "never"
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        return f"{v:.3g}" if abs(v) >= 0.01 or v == 0 else f"{v:.1e}"
    return str(v)


def table(results: list[Result], markdown: bool = False) -> str:
    head = ["controller", "scenario", "mode", "limit", *[lab for _, lab in FIGURES]]
    rows = [[r.controller, r.scenario, r.mode + (f" d{r.delay_steps}" if r.delay_steps is not None else ""),
             "none" if r.limit is None else f"{r.limit:g}", *[_fmt(r.metrics.get(k)) for k, _ in FIGURES]]
            for r in results]
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    w = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{x}}}" for x in w)
    return "\n".join([fmt.format(*head), *(fmt.format(*row) for row in rows)])


def _label(r: Result) -> str:
    mode = r.mode + (f" d{r.delay_steps}" if r.delay_steps else "")
    return f"{r.controller} ({mode}, limit {'none' if r.limit is None else f'{r.limit:g}'})"


def plot(results: list[Result], path: Path, title: str = "", columns: list[list[Result]] | None = None,
         column_titles: list[str] | None = None, xlim: tuple[float, float] | None = None) -> None:
    """Heading vs reference (top) and the largest |u_i| (bottom), one column per result group."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = columns or [results]
    fig, axes = plt.subplots(2, len(cols), figsize=(6.5 * len(cols), 6.5), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [2, 1]})
    for j, group in enumerate(cols):
        a1, a2 = axes[0, j], axes[1, j]
        if group:
            a1.plot(group[0].t, group[0].r, "k--", lw=1.2, label="reference")
        same_ctrl = len({r.controller for r in group}) == 1
        for r in group:
            if columns is None:
                lab = _label(r)
            elif same_ctrl:
                lab = r.mode + (f", delay {r.delay_steps}" if r.delay_steps is not None else "")
            else:
                lab = r.controller
            a1.plot(r.t, r.y, lw=1.1, label=lab)
            a2.plot(r.t, np.max(np.abs(r.u), axis=1), lw=0.9, label=lab)
        a1.set_ylabel("heading y = psi + d [deg]")
        a1.grid(alpha=0.3)
        a1.legend(fontsize=7, loc="best")
        if column_titles:
            a1.set_title(column_titles[j], fontsize=10)
        a2.set_ylabel("max_i |u_i| [unit]")
        a2.set_xlabel("t [s]")
        a2.set_yscale("symlog", linthresh=3.0)
        a2.grid(alpha=0.3)
        if xlim:
            a1.set_xlim(*xlim)
    fig.suptitle(title or (results[0].scenario if results else ""))
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------------------- CLI
def ctrl_eval(ns) -> int:
    import sys
    ctrls = list(designs.CONTROLLERS) if ns.controller == "all" else ns.controller.split(",")
    scs = list(scenarios.SCENARIOS) if ns.scenario == "all" else ns.scenario.split(",")
    for c in ctrls:
        if c not in designs.CONTROLLERS:
            print(f"error: --controller: unknown controller '{c}' (available: {', '.join(designs.CONTROLLERS)}, all)",
                  file=sys.stderr)
            return 2
    for s in scs:
        if s not in scenarios.SCENARIOS + scenarios.EXTRA_SCENARIOS:
            print(f"error: --scenario: unknown scenario '{s}' "
                  f"(available: {', '.join(scenarios.SCENARIOS + scenarios.EXTRA_SCENARIOS)}, all)",
                  file=sys.stderr)
            return 2
    if ns.rate is not None and not (1.0 <= ns.rate <= 2000.0):
        print(f"error: --rate must be in [1, 2000] Hz, got {ns.rate:g}", file=sys.stderr)
        return 2
    limits: list[float | None] = []
    for tok in ns.limit.split(","):
        if tok.strip().lower() in ("none", "inf", "0"):
            limits.append(None)
        else:
            try:
                v = float(tok)
            except ValueError:
                v = -1.0
            if not (0.0 < v <= 1e5):
                print(f"error: --limit: '{tok}' is not a limit in (0, 1e5] or 'none'", file=sys.stderr)
                return 2
            limits.append(v)
    modes = ["inprocess", "dds"] if ns.compare else ["dds" if (ns.dds or ns.mode == "dds") else "inprocess"]
    results: list[Result] = []
    failed = 0
    for c in ctrls:
        rate = ns.rate if ns.rate is not None else (500.0 if c.startswith("hinf") else 100.0)
        for s in scs:
            for lim in limits:
                for mode in modes:
                    try:
                        if mode == "inprocess":
                            delays = [0, 1] if ns.compare and ns.delay_steps is None else [ns.delay_steps or 0]
                            for dl in delays:
                                results.append(run_inprocess(c, s, rate, lim, dl, ns.quantize_heading,
                                                             ns.quantize_command))
                        else:
                            results.append(_dds_runner(ns)(c, s, rate, lim, ns.realtime_factor, ns.quantize_heading,
                                                   ns.quantize_command, ns.domain,
                                                   Path(ns.run_dir) / f"{c}_{s}_{lim}" if ns.run_dir else None,
                                                   echo=ns.verbose))
                    except (ValueError, RuntimeError) as exc:
                        failed += 1
                        print(f"error: {c} / {s} / limit {lim} / {mode}: {exc}", file=sys.stderr)
    if results:
        print(table(results))
    if ns.json:
        Path(ns.json).write_text(json.dumps([r.to_json() for r in results], indent=2))
        print(f"wrote {ns.json}")
    if ns.plot and results:
        plot(results, Path(ns.plot))
        print(f"wrote {ns.plot}")
    return 1 if failed else 0


def stability_table(rates=(100.0, 200.0, 500.0), delays=(0, 1)) -> list[dict[str, Any]]:
    """Largest stable sample time of every design (four wheels together), with/without delay."""
    rows = []
    for c in designs.CONTROLLERS:
        d = designs.build(c)
        row: dict[str, Any] = {"controller": c}
        for dl in delays:
            row[f"max_dt_ms_delay{dl}"] = d.max_stable_dt(delay_steps=dl) * 1e3
        row["accepted_at_hz"] = [r for r in rates if 1e3 / r < row[f"max_dt_ms_delay{max(delays)}"]]
        rows.append(row)
    return rows


def single_wheel_table() -> str:
    """Each H-infinity controller on its own wheel (the loop the thesis designed, continuous):
    python-control step_info (2 % band) and margins, published vs re-synthesised (markdown)."""
    import warnings

    import control as ct

    from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS

    from .core import hinf
    warnings.filterwarnings("ignore", category=FutureWarning)
    claims = {"r1": (0.5, 0.95), "r2": (20.0, 60.0), "l1": (0.33, 0.48), "l2": (0.35, 0.5)}
    syn = {x.wheel: x for x in hinf.synthesized()}
    lines = ["| wheel | controller | rise [s] | settle 2% [s] | overshoot [%] | undershoot [%] | GM | PM [deg] | "
             "gamma | thesis rise / settle [s] |", "|" + "---|" * 10]
    for w in WHEELS:
        g = ct.tf(*THESIS_TFS[w])
        for name, k in (("published", ct.tf(*hinf.PUBLISHED[w])), ("mixsyn", ct.ss(*syn[w].controller))):
            T = ct.feedback(g * k, 1)
            info = ct.step_info(T, T=np.linspace(0, 120, 240001), SettlingTimeThreshold=0.02)
            gm, pm, _, _ = ct.margin(g * k)
            lines.append(f"| {w.upper()} | {name} | {_fmt(info['RiseTime'])} | {_fmt(info['SettlingTime'])} | "
                         f"{_fmt(info['Overshoot'])} | {_fmt(info['Undershoot'])} | "
                         f"{'inf' if not np.isfinite(gm) else _fmt(float(gm))} | "
                         f"{_fmt(float(pm))} | {_fmt(syn[w].gamma) if name == 'mixsyn' else '-'} | "
                         f"{claims[w][0]:g} / {claims[w][1]:g} |")
    return "\n".join(lines)


def ctrl_stability(ns) -> int:
    rows = stability_table()
    print(f"{'controller':<16}{'max dt, no delay':>18}{'max dt, 1 step delay':>22}   node accepts (1 step delay)")
    for r in rows:
        print(f"{r['controller']:<16}{r['max_dt_ms_delay0']:>15.2f} ms{r['max_dt_ms_delay1']:>19.2f} ms   "
              f"{', '.join(f'{x:g} Hz' for x in r['accepted_at_hz']) or 'none of 100/200/500 Hz'}")
    if ns.json:
        Path(ns.json).write_text(json.dumps(rows, indent=2))
    return 0


#: Plot windows of the docs figures [s].
_XLIM = {"step25": (0.0, 8.0), "impulse": (0.5, 3.0), "sine35": None, "circle": None, "noise": (5.0, 8.0)}

#: Compact table: (scenario, figure, column label).
SUMMARY = [
    ("step25", "rise_time_s", "step rise [s]"), ("step25", "settling_time_s", "step settle 2% [s]"),
    ("step25", "overshoot_pct", "step OS [%]"), ("step25", "steady_state_error_deg", "step SSE [deg]"),
    ("step25", "max_abs_u", "step max abs u"),
    ("sine35", "rms_error_deg", "sine RMS [deg]"), ("circle", "rms_error_deg", "circle RMS [deg]"),
    ("impulse", "reject_50_s", "dist. 50% [s]"), ("impulse", "reject_95_s", "dist. 95% [s]"),
    ("impulse", "u_variance", "dist. u var"),
    ("noise", "u_variance", "noise u var"), ("noise", "rms_error_deg", "noise RMS [deg]"),
]

#: What the thesis claims (Sec. 8.5-8.6, 9.2-9.5; "-": not given). Two values: ch.8 / ch.9.
THESIS_CLAIMS = {
    "pid": {"step settle 2% [s]": "0.1", "step SSE [deg]": "0", "dist. 50% [s]": "0.06 / 0.05",
            "dist. 95% [s]": "0.1 / 0.1", "dist. u var": "18.8", "noise u var": "4.81"},
    "fuzzy": {"step settle 2% [s]": "0.03", "step SSE [deg]": "0", "dist. 50% [s]": "0.03 / 0.01",
              "dist. 95% [s]": "0.05 / 0.018", "dist. u var": "193.4", "noise u var": "57.4"},
    "hinf_published": {"step rise [s]": "per wheel 0.33-20", "step settle 2% [s]": "0.12", "step SSE [deg]": "0",
                       "dist. 50% [s]": "0.04 / 0.016", "dist. 95% [s]": "0.076 / 0.04", "dist. u var": "7.04",
                       "noise u var": "0.212"},
}


def bound(step_deg: float = 25.0, limit: float = 3.0) -> dict[str, Any]:
    """The physical limit of the step (:mod:`.core.min_time`): least 2 % settling time and least
    time to an exact equilibrium, with the optimal trajectory (exact ZOH, 1 ms) for the plot."""
    from scipy import signal as _sig

    from mwcv_msgs_py.plant_model import PlantModel

    from .core.min_time import min_settling_time
    r = min_settling_time(step_deg, limit)
    eq = min_settling_time(step_deg, limit, exact=True)
    A, B, C = PlantModel().state_space()
    x, ts, ys, t = np.zeros(A.shape[0]), [0.0], [0.0], 0.0
    for u, d in zip(r.u, np.diff(r.t_s)):
        m = max(1, int(np.ceil(d / 0.001)))
        Ad, Bd, _, _, _ = _sig.cont2discrete((A, B, C, np.zeros((1, 4))), d / m, method="zoh")
        for _ in range(m):
            x = Ad @ x + Bd @ u
            t += d / m
            ts.append(t)
            ys.append(float(C[0] @ x))
    return {"settling_s": r.T_s, "equilibrium_s": eq.T_s, "band_violation_deg": r.band_violation_deg,
            "t": np.array(ts), "y": np.array(ys), "u": r.u, "t_u": r.t_s, "step_deg": step_deg, "limit": limit}


def bound_plot(b: dict, runs: list[Result], path: Path, t_step: float = 1.0, xlim=(0.0, 2.5)) -> None:
    """The limited step of each run against the minimum-time trajectory, with the 2 % band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    s = b["step_deg"]
    a1.axhspan(0.98 * s, 1.02 * s, color="0.85", label="2 % band")
    a1.plot(b["t"] + t_step, b["y"], "k", lw=1.6, label=f"minimum time (OCP): settles in {b['settling_s']:.3f} s")
    a1.axvline(t_step + b["settling_s"], color="k", ls=":", lw=1)
    for r in runs:
        a1.plot(r.t, r.y, lw=1.1, label=f"{r.controller}: {_fmt(r.metrics['settling_time_s'])} s")
        a2.plot(r.t, np.max(np.abs(r.u), axis=1), lw=0.9, label=r.controller)
    a2.step(b["t_u"][:-1] + t_step, np.max(np.abs(b["u"]), axis=1), "k", where="post", lw=1.2, label="OCP")
    a1.set_ylabel("heading [deg]")
    a1.set_ylim(-0.1 * s, 1.15 * s)
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8, loc="lower right")
    a2.set_ylabel("max_i |u_i|")
    a2.set_xlabel("t [s]")
    a2.grid(alpha=0.3)
    a1.set_xlim(*xlim)
    fig.suptitle(f"{s:g} deg step at limit {b['limit']:g} against the physical limit (in-process; "
                 f"{', '.join(f'{r.controller} {r.rate_hz:g} Hz' for r in runs)})", fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def bound_section(out: Path, rate: float = 100.0) -> tuple[list[str], dict]:
    """Markdown: the bound, each controller's limited step against it, and the plot; the bound."""
    b = bound()
    # each design at its own rate (hinf_*: 500 Hz, as the node needs; the others ``rate``)
    runs = [run_inprocess(c, "step25", 500.0 if c.startswith("hinf") else rate, 3.0, 0, check_stability=False)
            for c in designs.CONTROLLERS]
    bound_plot(b, [r for r in runs if r.controller in ("pid", "alloc", "mpc", "hinf_synth")],
               out / "img" / "ctrl_step25_bound.png")
    lines = [f"Minimum-time OCP (`core/min_time.py`): least 2 % settling time **{b['settling_s']:.3f} s** "
             f"(exact heading outside the band between the nodes: {b['band_violation_deg']:.1e} deg), "
             f"least time to an exact equilibrium {b['equilibrium_s']:.2f} s.", "",
             "| controller | rate [Hz] | settle 2% [s] | / bound | overshoot [%] |", "|---|---|---|---|---|",
             f"| *minimum time (OCP)* | - | {b['settling_s']:.3f} | 1 | 0 |"]
    for r in runs:
        st = r.metrics["settling_time_s"]
        lines.append(f"| {r.controller} | {r.rate_hz:g} | {_fmt(st)} | "
                     f"{_fmt(st / b['settling_s']) if np.isfinite(st) else '-'} | {_fmt(r.metrics['overshoot_pct'])} |")
    return lines, b


def summary_table(results: list[Result], claims: bool = True, bound_s: float | None = None) -> str:
    """One row per controller and limit, key figures of every scenario (markdown); ``bound_s``:
    a row with the minimum-time bound of the limited step's settling time."""
    head = ["controller", "limit", *[lab for _, _, lab in SUMMARY]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if bound_s is not None:
        lines.append("| " + " | ".join(["*minimum time (OCP)*", "3", *[
            _fmt(bound_s) if lab == "step settle 2% [s]" else ("0" if lab == "step OS [%]" else "-")
            for _, _, lab in SUMMARY]]) + " |")
    for c in designs.CONTROLLERS:
        for lim in (3.0, None):
            row = [c, "3" if lim else "none"]
            for sc, key, _ in SUMMARY:
                r = next((x for x in results if x.controller == c and x.scenario == sc and x.limit == lim), None)
                row.append(_fmt(r.metrics.get(key)) if r else "")
            lines.append("| " + " | ".join(row) + " |")
        if claims and c in THESIS_CLAIMS:
            lines.append("| " + " | ".join([f"*{c}: thesis*", "(none)",
                                             *[THESIS_CLAIMS[c].get(lab, "-") for _, _, lab in SUMMARY]]) + " |")
    return "\n".join(lines)


def ctrl_report(ns) -> int:
    """The docs: full in-process matrix at one rate (limit and none), PIL comparison, plots."""
    out = Path(ns.out)
    img = out / "img"
    rate = ns.rate
    if getattr(ns, "bound_only", False):
        lines, _ = bound_section(out)
        print("\n".join(lines))
        return 0
    all_res: list[Result] = []
    for s in scenarios.SCENARIOS:
        per = [run_inprocess(c, s, rate, lim, 0) for c in designs.CONTROLLERS for lim in (3.0, None)]
        all_res += per
        plot(per, img / f"ctrl_{s}.png", f"{s}: {scenarios.get(s).description} (in-process, {rate:g} Hz)",
             columns=[[r for r in per if r.limit is not None], [r for r in per if r.limit is None]],
             column_titles=["actuator limit 3", "no limit"], xlim=_XLIM[s])
    bsec, b = bound_section(out)
    lines = [f"<!-- generated by `mwcv ctrl-report --out {ns.out} --rate {rate:g}` -->", "",
             "## Summary", "", summary_table(all_res, bound_s=b["settling_s"]), "",
             "## The physical limit (25 deg step, limit 3, 100 Hz)", "", *bsec, "",
             "## Every run", "", table(all_res, markdown=True)]
    pil: list[Result] = []
    if not ns.no_dds:
        for c in designs.CONTROLLERS:
            r_hz = 500.0 if c.startswith("hinf") else 100.0
            for dl in (0, 1):
                pil.append(run_inprocess(c, "step25", r_hz, 3.0, dl))
            pil.append(_dds_runner(ns)(c, "step25", r_hz, 3.0, ns.realtime_factor * (0.5 if r_hz > 100 else 1.0),
                               run_dir=Path(ns.run_dir) / c if ns.run_dir else None))
        lines += ["", "## In-process vs over DDS (25 deg step, limit 3)", "", table(pil, markdown=True)]
        plot(pil, img / "ctrl_pil_step25.png", "25 deg step, limit 3: in-process (delay 0 / 1 sample) vs over DDS",
             columns=[[r for r in pil if r.controller == c] for c in ("pid", "alloc", "hinf_published")],
             column_titles=["pid (100 Hz)", "alloc (100 Hz)", "hinf_published (500 Hz)"], xlim=(0.0, 8.0))
    lines += ["", "## H-infinity: each controller on its own wheel (continuous)", "", single_wheel_table()]
    lines += ["", "## Largest stable sample time (four wheels together)", "",
              "| controller | no delay [ms] | 1 sample delay [ms] |", "|---|---|---|"]
    lines += [f"| {r['controller']} | {r['max_dt_ms_delay0']:.2f} | {r['max_dt_ms_delay1']:.2f} |"
              for r in stability_table()]
    (out / "controllers_tables.md").write_text("\n".join(lines) + "\n")
    (out / "controllers_results.json").write_text(json.dumps([r.to_json() for r in all_res + pil], indent=2))
    print("\n".join(lines))
    return 0
