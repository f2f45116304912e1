"""Benchmark of the planner for docs/planner.md / ``make bench``.

:func:`run_bench` plans the thesis scenarios with every method, writes PNG figures into a
folder and returns a dict of the numbers; :func:`markdown_tables` turns that dict into the
docs/planner.md tables. Command line::

    python -m mwcv_planner.bench OUT_DIR [--quick]

What it reports:

* per scenario and method: J (the common evaluator), solve time, final time, final pose
  error, closest approach to each obstacle;
* DP against PMP: cost ratio and time ratio, next to the thesis's claim (ch.5: PMP "can save
  up to 70 % of the time of DP" at near-equal cost). The DP time depends entirely on its
  grid, reported alongside;
* ANN against the optimal (PMP) path from start points not in its training grid: cost
  ratio, final error, largest distance between the paths, inference time per step;
* the speed effect of thesis sec. 4.4.3: optimal paths at 2, 4, 8 and 10 m/s and the ANN's
  (trained at 2 m/s), with each path's largest distance from the 2 m/s optimal path.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

THESIS_SCENARIOS = ("two_points_9kmh", "one_obstacle_9kmh", "two_obstacles_9kmh",
                    "two_points_28kmh", "one_obstacle_28kmh", "two_obstacles_28kmh")
SPEEDS_MPS = (2.0, 4.0, 8.0, 10.0)
THESIS_CLAIM = "PMP saves up to 70 % of the DP time at near-equal cost (thesis ch.5)"


def _max_distance(A: np.ndarray, B: np.ndarray) -> float:
    """Largest distance from a point of path A (K, 2) to path B (M, 2) [m]."""
    d = np.min(np.hypot(A[:, None, 0] - B[None, :, 0], A[:, None, 1] - B[None, :, 1]), axis=1)
    return float(d.max())


def _row(r) -> dict:
    return {"J": r.J, "solve_time_s": r.solve_time_s, "tf_s": r.tf_s,
            "position_error_m": r.position_error_m, "heading_error_deg": r.heading_error_deg,
            "min_obstacle_distance_m": [round(v, 3) for v in r.min_obstacle_distance_m]}


def run_bench(out_dir: str | Path, quick: bool = False, log=print,
              scenarios: tuple[str, ...] | None = None, n_ann_starts: int | None = None) -> dict:
    """Run the benchmark, write PNGs into ``out_dir`` and return the numbers.

    Parameters
    ----------
    out_dir : folder for the figures (created).
    quick : coarse DP grid, the 9 km/h scenarios only, two ANN test starts, two speeds.
    log : callable for progress lines (``print`` by default; ``None`` for silence).
    scenarios, n_ann_starts : a smaller input than ``quick``'s (a subset of
        :data:`THESIS_SCENARIOS`, the first ``n_ann_starts`` ANN test starts); ``None`` keeps
        the mode's. Decision: for the unit test only, which checks that every part of the
        bench and of :func:`markdown_tables` runs and writes its figure (issue 18: the quick
        bench took 100-300 s of the suite); the numbers of the full bench are ``mwcv bench``'s.
    """
    from .core import ann as ann_mod
    from .core.dp import DPGrid
    from .core.errors import PlanningError
    from .core.planner import plan
    from .core.scenario import load_scenario
    from .plots import plot_paths, plot_results

    log = log or (lambda *a, **k: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grid = DPGrid.coarse() if quick else DPGrid()
    if scenarios is None:
        scenarios = THESIS_SCENARIOS[:3] if quick else THESIS_SCENARIOS
    elif not set(scenarios) <= set(THESIS_SCENARIOS):
        raise ValueError(f"scenarios must be among {', '.join(THESIS_SCENARIOS)}: {scenarios}")
    res: dict = {"scenarios": {}, "dp_vs_pmp": {}, "ann_vs_optimal": [], "speed_effect": {},
                 "figures": [], "thesis_claim": THESIS_CLAIM, "quick": quick}
    t_start = time.perf_counter()
    for name in scenarios:
        p = load_scenario(name)
        runs, rows = [], {}
        for method in ("pmp", "direct", "dp"):
            try:
                r = plan(p, method, dp_grid=grid)
            except PlanningError as exc:
                rows[method] = {"error": str(exc)}
                log(f"{name:22s} {method:6s} FAILED {exc}")
                continue
            runs.append(r)
            rows[method] = _row(r)
            if method == "dp":
                rows[method]["grid"] = r.diagnostics["grid"]["shape_delta_x_y_psi"]
                rows[method]["n_states"] = r.diagnostics["grid"]["n_states"]
                rows[method]["grid_description"] = r.diagnostics["grid_description"]
                rows[method]["memory_mb"] = r.diagnostics["memory_mb"]
                rows[method]["n_states_all_levels"] = r.diagnostics["n_states_all_levels"]
                rf = r.diagnostics["grid"].get("refine") or {}
                # the DP's own path (before the NLP refinement): the grid's precision
                rows[method]["J_dp_path"] = rf.get("J_dp_path")
                rows[method]["end_error_dp_path_m"] = rf.get("end_error_dp_path_m")
                rows[method]["refine_time_s"] = rf.get("time_s")
            if method == "pmp":
                rows[method]["hamiltonian_drift_rel"] = r.diagnostics["hamiltonian_drift_rel"]
            log(f"{name:22s} {method:6s} J = {r.J:9.3f}  t = {r.solve_time_s:6.2f} s  "
                f"err = {r.position_error_m:.3f} m")
        res["scenarios"][name] = rows
        if "pmp" in rows and "dp" in rows and "J" in rows["pmp"] and "J" in rows["dp"]:
            pm, dp = rows["pmp"], rows["dp"]
            res["dp_vs_pmp"][name] = {
                "J_dp_over_J_pmp": dp["J"] / pm["J"],
                "time_pmp_over_time_dp": pm["solve_time_s"] / dp["solve_time_s"],
                "pmp_time_saving": 1.0 - pm["solve_time_s"] / dp["solve_time_s"],
                "dp_grid": dp["grid"], "dp_states": dp["n_states"],
                "dp_grid_description": dp["grid_description"], "dp_memory_mb": dp["memory_mb"],
                "dp_states_all_levels": dp["n_states_all_levels"],
                "J_dp_path_over_J_pmp": (dp["J_dp_path"] / pm["J"] if dp.get("J_dp_path")
                                         else None),
                "dp_path_end_error_m": dp.get("end_error_dp_path_m"),
                "dp_refine_time_s": dp.get("refine_time_s")}
            if "J" in rows.get("direct", {}):
                res["dp_vs_pmp"][name]["J_direct_over_J_pmp"] = rows["direct"]["J"] / pm["J"]
        if runs:
            f = plot_results(p, runs, out / f"{name}.png")
            res["figures"].append(f.name)

    # ANN against the optimal path, unseen start points
    pa = load_scenario("ann_ch4_2mps")
    starts = ann_mod.TEST_STARTS[:2] if quick else ann_mod.TEST_STARTS
    if n_ann_starts is not None:
        starts = starts[:n_ann_starts]
    try:
        net = ann_mod.load_shipped()
    except PlanningError as exc:
        net = None
        res["ann_vs_optimal"] = [{"error": str(exc)}]
    paths = {}
    if net is not None:
        for x0, y0 in starts:
            q = pa.with_start(x0, y0)
            try:
                ro = plan(q, "pmp")
                ra = plan(q, "ann", ann=net)
            except PlanningError as exc:
                res["ann_vs_optimal"].append({"start": [x0, y0], "error": str(exc)})
                log(f"ann from ({x0:g}, {y0:g}) FAILED {exc}")
                continue
            row = {"start": [x0, y0], "J_ann": ra.J, "J_opt": ro.J, "J_ratio": ra.J / ro.J,
                   "position_error_m": ra.position_error_m,
                   "heading_error_deg": ra.heading_error_deg,
                   "max_distance_to_optimal_m": _max_distance(ra.X[:, 3:5], ro.X[:, 3:5]),
                   "inference_time_per_step_us":
                       ra.diagnostics["inference_time_per_step_s"] * 1e6,
                   "pmp_solve_time_s": ro.solve_time_s}
            res["ann_vs_optimal"].append(row)
            paths[f"optimal from ({x0:g}, {y0:g})"] = ro.X[:, 3:5]
            paths[f"ANN from ({x0:g}, {y0:g})"] = ra.X[:, 3:5]
            log(f"ann from ({x0:g}, {y0:g}): J ratio {row['J_ratio']:.4f}, error "
                f"{row['position_error_m']:.3f} m")
        if paths:
            f = plot_paths(pa, paths, out / "ann_vs_optimal.png",
                           "ANN (5-20-1) vs optimal, start points not in the training grid")
            res["figures"].append(f.name)

    # speed effect, thesis sec. 4.4.3 (from the Fig. 4-2 start point)
    speeds = SPEEDS_MPS[::3] if quick else SPEEDS_MPS
    base, spaths = None, {}
    for U in speeds:
        try:
            r = plan(pa.with_speed(U), "pmp")
        except PlanningError as exc:
            res["speed_effect"][f"{U:g}"] = {"error": str(exc)}
            continue
        if base is None:
            base = r
        res["speed_effect"][f"{U:g}"] = {
            "J": r.J, "tf_s": r.tf_s, "max_delta_deg": float(np.degrees(np.abs(r.X[:, 5]).max())),
            "max_distance_to_2mps_m": _max_distance(r.X[:, 3:5], base.X[:, 3:5])}
        spaths[f"optimal {U:g} m/s"] = r.X[:, 3:5]
    if net is not None and base is not None:
        try:
            ra = plan(pa, "ann", ann=net)
            spaths["ANN 2 m/s"] = ra.X[:, 3:5]
            res["speed_effect"]["ann_2"] = {
                "J": ra.J, "max_distance_to_2mps_m": _max_distance(ra.X[:, 3:5], base.X[:, 3:5])}
        except PlanningError as exc:
            res["speed_effect"]["ann_2"] = {"error": str(exc)}
    if spaths:
        f = plot_paths(pa, spaths, out / "speed_effect.png",
                       "Speed effect (thesis sec. 4.4.3), start (0, 14)")
        res["figures"].append(f.name)
    res["total_time_s"] = time.perf_counter() - t_start
    return res


def markdown_tables(res: dict) -> str:
    """The docs/planner.md tables of a :func:`run_bench` result."""
    L = ["| scenario | method | J | solve time [s] | tf [s] | final error [m / deg] | "
         "closest obstacle [m] |", "|---|---|---|---|---|---|---|"]
    for name, rows in res["scenarios"].items():
        for m, r in rows.items():
            if "error" in r:
                L.append(f"| {name} | {m} | failed: {r['error']} | | | | |")
                continue
            obs = ", ".join(f"{v:.2f}" for v in r["min_obstacle_distance_m"]) or "-"
            L.append(f"| {name} | {m} | {r['J']:.3f} | {r['solve_time_s']:.2f} | "
                     f"{r['tf_s']:.2f} | {r['position_error_m']:.3f} / "
                     f"{r['heading_error_deg']:+.2f} | {obs} |")
    L += ["", f"DP against PMP ({res['thesis_claim']}):", "",
          "| scenario | J_dp / J_pmp | DP path before the NLP: J / J_pmp, end error [m] | "
          "J_direct / J_pmp | t_pmp / t_dp | PMP time saving | "
          "DP grid | finest level (delta, x, y, psi): active states | all levels' states | "
          "DP memory [MB] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in res["dp_vs_pmp"].items():
        jp, ep = r.get("J_dp_path_over_J_pmp"), r.get("dp_path_end_error_m")
        path = f"{jp:.4f}, {ep:.2f}" if jp is not None else "-"
        L.append(f"| {name} | {r['J_dp_over_J_pmp']:.4f} | {path} "
                 f"| {r.get('J_direct_over_J_pmp', math.nan):.5f} "
                 f"| {r['time_pmp_over_time_dp']:.3f} | {100 * r['pmp_time_saving']:.0f} % | "
                 f"{r.get('dp_grid_description', '-')} | {' x '.join(map(str, r['dp_grid']))}: "
                 f"{r['dp_states']} | {r.get('dp_states_all_levels', '-')} | "
                 f"{r.get('dp_memory_mb', math.nan):.0f} |")
    L += ["", "ANN (5-20-1) against the optimal path from start points not in the training grid:",
          "", "| start | J_ann / J_opt | final error [m / deg] | max distance to optimal [m] | "
          "inference [us/step] |", "|---|---|---|---|---|"]
    for r in res["ann_vs_optimal"]:
        if "error" in r:
            L.append(f"| {r.get('start', '-')} | failed: {r['error']} | | | |")
            continue
        L.append(f"| ({r['start'][0]:g}, {r['start'][1]:g}) | {r['J_ratio']:.4f} | "
                 f"{r['position_error_m']:.3f} / {r['heading_error_deg']:+.2f} | "
                 f"{r['max_distance_to_optimal_m']:.2f} | {r['inference_time_per_step_us']:.1f} |")
    L += ["", "Speed effect (thesis sec. 4.4.3), start (0, 14):", "",
          "| path | J | max distance to the 2 m/s path [m] |", "|---|---|---|"]
    for k, r in res["speed_effect"].items():
        label = "ANN at 2 m/s" if k == "ann_2" else f"optimal at {k} m/s"
        if "error" in r:
            L.append(f"| {label} | failed: {r['error']} | |")
        else:
            L.append(f"| {label} | {r['J']:.3f} | {r['max_distance_to_2mps_m']:.2f} |")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mwcv_planner.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", help="also write the numbers as JSON")
    a = ap.parse_args(argv)
    res = run_bench(a.out_dir, quick=a.quick)
    print(markdown_tables(res))
    if a.json:
        import json

        from .core.planner import _jsonable

        Path(a.json).write_text(json.dumps(_jsonable(res), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())


def _bench_entry(ctx) -> dict:
    """`mwcv bench` entry: the thesis scenarios per method (figures into bench/planner/)."""
    res = run_bench(Path("bench") / "planner", quick=ctx.quick, log=lambda *_a: None)
    out: dict = {}
    # flat figures for the report table: median over the scenarios (the full rows are in results)
    for method in ("pmp", "direct", "dp"):
        ts = [rows[method]["solve_time_s"] for rows in res["scenarios"].values()
              if "solve_time_s" in rows.get(method, {})]
        if ts:
            out[f"{method}_solve_time_median_s"] = float(np.median(ts))
    dvp = list(res["dp_vs_pmp"].values())
    if dvp:
        out["J_dp_over_J_pmp_median"] = float(np.median([r["J_dp_over_J_pmp"] for r in dvp]))
        out["time_pmp_over_time_dp_median"] = float(np.median([r["time_pmp_over_time_dp"] for r in dvp]))
    ann = [r for r in res["ann_vs_optimal"] if "inference_time_per_step_us" in r]
    if ann:
        us = float(np.median([r["inference_time_per_step_us"] for r in ann]))
        out["ann_step_us"] = us
        out["ratio_ann_step_us"] = ctx.ratio(us * 1e-6)
        out["J_ann_over_J_opt_median"] = float(np.median([r["J_ratio"] for r in ann]))
    out.update({"tables_markdown": markdown_tables(res), "results": res})
    return out


def _unseen(name, U, start, goal, tf, obstacles) -> dict:
    return {"name": name, "speed": U, "start": dict(zip(("x", "y", "psi_deg"), start)),
            "goal": dict(zip(("x", "y", "psi_deg"), goal)), "tf": tf,
            "weights": {"Q_diag": [1.0, 1.0, 0.0, 0.0, 1.0e-2, 10.0], "R": 10.0},
            "obstacles": [{"x": x, "y": y, "sigma": 2.0, "c": 1.0} for x, y in obstacles],
            "repulsor_weight": 30.0, "attractor": {"weight": 1.0, "sigma": 30.0}}


#: Issue 23's three kinds of scenario a user brings (shipped format, default vehicle, fixed
#: tf), written from the issue's description: the DP grid was not sized on them.
UNSEEN_SCENARIOS = {
    "A_7.8mps_s_route": _unseen("A_7.8mps_s_route", 7.8, (0, 0, 0), (80, 30, 0), 12.0,
                                [(40, 15)]),
    "B_4mps_two_obstacles": _unseen("B_4mps_two_obstacles", 4.0, (0, 0, 0), (60, 40, 45),
                                    21.0, [(20, 12), (42, 30)]),
    "C_2.5mps_turn_three_obstacles": _unseen("C_2.5mps_turn_three_obstacles", 2.5, (0, 0, 0),
                                             (40, 45, 90), 36.0, [(15, 2), (38, 18), (39, 32)]),
}


#: seeds of :func:`mwcv_planner.testing.fixed_tf_scenario` in the acceptance bench (the
#: tests use 1, 3 and 6 at smaller grids)
UNSEEN_GENERATED_SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)


#: issue 23, third pass: fresh seeds of :func:`mwcv_planner.testing.fixed_tf_scenario` with
#: 11-36 s horizons (:data:`FRESH_TF_RANGE`), first used to check the obstacle-side classes
#: (nobody tuned the DP to them; the tests use none of them)
FRESH_SEEDS = tuple(range(401, 413))
FRESH_TF_RANGE = (11.0, 36.0)
#: intervals of the multi-start reference J* of the fresh scenarios (twice the DP
#: refinement's: the reference is the finer solve)
REFERENCE_INTERVALS = 240


def _multistart_reference(p, row: dict) -> None:
    """J* of a scenario: the best of the blind multi-start of the direct method
    (:func:`~.core.direct.solve_multistart`, every guess, :data:`REFERENCE_INTERVALS`) and
    the default direct plan, both on the common evaluator (zoh replay)."""
    from .core.direct import solve_multistart
    from .core.errors import PlanningError
    from .core.evaluate import evaluate

    c0 = time.process_time()
    try:
        s, _tried = solve_multistart(p, N=REFERENCE_INTERVALS)
        ev = evaluate(p, s.t_s, np.append(s.u, s.u[-1]), "zoh")
        row.update(J_multistart=ev.J, multistart_guess=s.label)
        row["J_direct"] = min(ev.J, row.get("J_direct", math.inf))
    except PlanningError as exc:
        row["multistart_error"] = str(exc)
    row["reference_cpu_s"] = time.process_time() - c0


def run_dp_unseen(names=None, log=print, fresh: bool = False) -> dict:
    """DP (default grid) against the direct method on :data:`UNSEEN_SCENARIOS`, the
    generated fixed-tf scenarios of :data:`UNSEEN_GENERATED_SEEDS` and the shipped
    two_obstacles_9kmh: J ratio (final and the DP path's own), end error, clearance, grid,
    states, memory, time (wall and CPU of this process) and the load average.

    ``fresh``: instead, the scenarios of :data:`FRESH_SEEDS` (``fresh_<seed>``, horizons
    :data:`FRESH_TF_RANGE`) against J* = the best of the multi-start reference
    (:func:`_multistart_reference`) and the direct plan (``J_direct`` is then that best)."""
    from .core.errors import PlanningError
    from .core.planner import plan
    from .core.scenario import load_scenario, problem_from_dict
    from .testing import fixed_tf_scenario

    out = {}
    if fresh:
        cases = {f"fresh_{s}": problem_from_dict(fixed_tf_scenario(s, tf_range=FRESH_TF_RANGE))
                 for s in FRESH_SEEDS}
    else:
        cases = {k: problem_from_dict(v) for k, v in UNSEEN_SCENARIOS.items()}
        cases["two_obstacles_9kmh"] = load_scenario("two_obstacles_9kmh")
        for seed in UNSEEN_GENERATED_SEEDS:
            cases[f"generated_{seed}"] = problem_from_dict(fixed_tf_scenario(seed))
    for name, p in cases.items():
        if names and name not in names:
            continue
        row: dict = {"speed_mps": p.U, "tf_s": p.tf, "obstacles": len(p.obstacles)}
        try:
            ref = plan(p, "direct")
            row.update(J_direct=ref.J, direct_time_s=ref.solve_time_s)
        except PlanningError as exc:
            row["direct_error"] = str(exc)
        if fresh:
            _multistart_reference(p, row)
        try:
            c0 = time.process_time()
            r = plan(p, "dp")
            g = r.diagnostics["grid"]
            pol = g.get("polish") or {}
            rf = g.get("refine") or {}
            row.update(dp_cpu_s=time.process_time() - c0, load_avg_1m=os.getloadavg()[0],
                       J_dp_path=rf.get("J_dp_path"),
                       end_error_dp_path_m=rf.get("end_error_dp_path_m"),
                       refine_accepted=rf.get("accepted"), refine_seed_level=rf.get("seed_level"),
                       refine_seed_class=rf.get("seed_class"),
                       classes=[c for c in (g.get("classes") or {}).get("passes", [])],
                       refine_time_s=rf.get("time_s"), collision_free=bool(all(
                           d >= o[2] for d, o in zip(r.min_obstacle_distance_m, p.obstacles))))
            row.update(J_dp=r.J, dp_time_s=r.solve_time_s, end_error_m=r.position_error_m,
                       min_obstacle_distance_m=r.min_obstacle_distance_m,
                       grid=r.diagnostics["grid_description"],
                       n_states_finest=g["n_states"], n_states_all_levels=g["n_states_total"],
                       memory_mb_peak_level=g["memory_mb_peak_level"],
                       end_error_before_polish_m=pol.get("end_error_before_m"))
            if "J_direct" in row:
                row["J_dp_over_J_direct"] = r.J / row["J_direct"]
                if row["J_dp_path"]:
                    row["J_dp_path_over_J_direct"] = row["J_dp_path"] / row["J_direct"]
        except PlanningError as exc:
            row["dp_error"] = str(exc)
        if log:
            log(f"dp_unseen {name}: {row}")
        out[name] = row
    return out


def _bench_dp_unseen(ctx, fresh: bool = False) -> dict:
    """`mwcv bench` entry: issue 23's acceptance (DP on scenarios not in the repo)."""
    names = ([f"fresh_{FRESH_SEEDS[0]}"] if fresh else ["A_7.8mps_s_route"]) if ctx.quick else None
    res = run_dp_unseen(names, log=None, fresh=fresh)
    out: dict = {"results": res, "load_avg_1m_end": os.getloadavg()[0]}
    ratios = [r["J_dp_over_J_direct"] for r in res.values() if "J_dp_over_J_direct" in r]
    times = [r["dp_time_s"] for r in res.values() if "dp_time_s" in r]
    if ratios:
        out["J_dp_over_J_direct_max"] = float(max(ratios))
    if times:
        out["dp_time_max_s"] = float(max(times))
        out["dp_cpu_max_s"] = float(max(r["dp_cpu_s"] for r in res.values() if "dp_cpu_s" in r))
    out["dp_failures"] = sum("dp_error" in r for r in res.values())
    out["acceptance_misses"] = sorted(
        k for k, r in res.items() if "J_dp" not in r or r.get("J_dp_over_J_direct", 0) > 1.05
        or r["end_error_m"] > 0.2 or not r["collision_free"])
    out["table_markdown"] = dp_unseen_table(res)
    return out


def dp_unseen_table(res: dict) -> str:
    """The README table of a :func:`run_dp_unseen` result."""
    L = ["| scenario | U [m/s], tf [s], obstacles | J_dp / J* | DP path before the NLP: J / "
         "J*, end error [m] | end error [m] | clear | route from | all levels' states | peak "
         "memory [MB] | DP wall / CPU [s] (load) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for k, r in res.items():
        tf = r.get("tf_s")
        sc = (f"{r['speed_mps']:.2f}, {'free' if tf is None else f'{tf:.1f}'}, {r['obstacles']}"
              if "speed_mps" in r else "-")
        if "J_dp" not in r:
            L.append(f"| {k} | {sc} | failed: {r.get('dp_error', r.get('direct_error'))} "
                     "| | | | | | | |")
            continue
        jp = r.get("J_dp_path_over_J_direct")
        cls = r.get("refine_seed_class") or "-"
        cls = cls.replace("best path with ", "").replace(" on the other side", " flipped")
        L.append(f"| {k} | {sc} | {r.get('J_dp_over_J_direct', math.nan):.4f} | "
                 + (f"{jp:.3f}, {r['end_error_dp_path_m']:.2f}" if jp else "-")
                 + f" | {r['end_error_m']:.3f} | {'yes' if r['collision_free'] else 'NO'} | "
                 f"{cls} | {r['n_states_all_levels']} | {r['memory_mb_peak_level']:.0f} | "
                 f"{r['dp_time_s']:.1f} / {r['dp_cpu_s']:.1f} ({r['load_avg_1m']:.1f}) |")
    return "\n".join(L)



def _bench_dp_fresh(ctx) -> dict:
    """`mwcv bench` entry: issue 23's acceptance on :data:`FRESH_SEEDS` (11-36 s horizons)
    against the multi-start reference J* (its CPU is in each row, ``reference_cpu_s``)."""
    return _bench_dp_unseen(ctx, fresh=True)


BENCHES = {"planner.thesis": _bench_entry, "planner.dp_unseen": _bench_dp_unseen,
           "planner.dp_fresh": _bench_dp_fresh}


# ---------------------------------------------------------------- issue 18: planner speed
def _generated_scenarios(n: int) -> list[dict]:
    """Scenario dicts nobody tuned the planner to (seeds 100..): see :mod:`mwcv_planner.testing`."""
    from .testing import generated_scenario
    return [generated_scenario(seed) for seed in range(100, 100 + n)]


def _bench_replan(ctx) -> dict:
    """`mwcv bench` entry: replans as the node makes them (expanded NLP built once, warm start
    from the current plan) against the cold plan of the same problem (global stage) and the
    old blind multi-start, in the same run. A 70 m plan at the node's 1.5 m/s around one
    obstacle; replans from points along it 0.3 m off the path, with the obstacle where it was
    (pose drift) and moved 1 m (an obstacle update)."""
    from .core import direct
    from .core.planner import plan
    from .core.scenario import load_scenario

    base = dataclasses_replace_borders(load_scenario("two_points_9kmh")).with_speed(1.5)
    p = base.with_obstacles([(35.0, 9.0, 2.0, 1.0)]).with_goal(65.0, 25.0, math.radians(30.0))
    t0 = time.perf_counter()
    build_s = direct.prepare(p, expand=True)
    cold = plan(p, "direct", expand=True)
    t_cold = time.perf_counter() - t0 - build_s
    t0 = time.perf_counter()
    ms, _ = direct.solve_multistart(p, N=120, max_obstacles=4)
    t_ms = time.perf_counter() - t0
    shifts = (5.0, 15.0) if ctx.quick else (5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
    rows = []
    for obstacle_move in (0.0, 1.0):
        q0 = p.with_obstacles([(35.0 + obstacle_move, 9.0 - obstacle_move, 2.0, 1.0)])
        for sh in shifts:
            k = int(np.searchsorted(cold.t_s, sh))
            x, y, psi = cold.X[k, 3], cold.X[k, 4], cold.X[k, 2]
            q = q0.with_start(float(x - 0.3 * math.sin(psi)), float(y + 0.3 * math.cos(psi)), float(psi))
            t0, c0 = time.perf_counter(), time.process_time()
            r = plan(q, "direct", warm_start=(cold, float(cold.t_s[k])), expand=True)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            ref = plan(q, "direct", expand=True)
            rows.append({"shift_s": sh, "obstacle_moved_m": obstacle_move, "replan_s": wall, "replan_cpu_s": cpu,
                         "iterations": r.diagnostics["iterations"], "J": r.J, "J_cold": ref.J,
                         "cold_s": ref.solve_time_s})
    times = [r["replan_s"] for r in rows]
    med = float(np.median(times))
    return {"nlp_build_s": build_s, "cold_plan_s": t_cold, "multistart_s": t_ms,
            "replan_median_s": med, "replan_max_s": float(np.max(times)),
            "replan_cpu_median_s": float(np.median([r["replan_cpu_s"] for r in rows])),
            "replan_cpu_max_s": float(np.max([r["replan_cpu_s"] for r in rows])),
            "replan_iterations_median": float(np.median([r["iterations"] for r in rows])),
            "ratio_cold_over_replan": t_cold / med, "ratio_multistart_over_replan": t_ms / med,
            "J_replan_over_J_cold_max": float(max(r["J"] / r["J_cold"] for r in rows)),
            "aim_replan_s": 0.1, "load_avg_1m": os.getloadavg()[0], "results": rows}


def dataclasses_replace_borders(p):
    """The problem without its border repulsors (the node's default, ``keep_borders`` false)."""
    import dataclasses

    return dataclasses.replace(p, borders=np.zeros((0, 6)))


def _bench_cli(ctx) -> dict:
    """`mwcv bench` entry: the whole ``mwcv plan SCEN --method M`` command (a new process:
    imports, NLP load, global stage, replay, output) timed from outside, wall and user+system
    CPU (this machine's load moves the wall time, not the CPU): ``direct`` on every shipped
    scenario and on generated ones of the same size, ``pmp`` on the three 9 km/h thesis
    scenarios and ``dp`` (``--no-compare``) on the first, timed the same way for the thesis
    comparison (DP's solve times on all six are in ``planner.thesis``). The
    compiled NLPs are built first (once per machine: ``compile_once_s``). Same-run baselines:
    the bare start-up (``mwcv plan --help``) and the command on the MX backend
    (``MWCV_PLANNER_COMPILE=0``, the uncompiled NLP). Optimality: each direct J against the
    blind many-start reference (a full solve from every guess, up to 4 obstacles)."""
    import json
    import resource
    import shutil
    import subprocess

    import yaml

    from .core import direct
    from .core.evaluate import evaluate
    from .core.planner import as_problem
    from .core.scenario import shipped_scenarios

    exe = shutil.which("mwcv")
    cmd0 = [exe] if exe else [sys.executable, "-m", "mwcv_bringup.cli"]
    work = Path(ctx.work_dir) / "planner_cli"
    work.mkdir(parents=True, exist_ok=True)

    def run(args, **env):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        out = subprocess.run(cmd0 + args, capture_output=True, text=True,
                             env=dict(os.environ, **env))
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        return out, wall, cpu

    scen = {n: str(pth) for n, pth in sorted(shipped_scenarios().items())}
    gens = _generated_scenarios(2 if ctx.quick else 4)
    for d in gens:
        f = work / f"{d['name']}.yaml"
        f.write_text(yaml.safe_dump(d))
        scen[d["name"]] = str(f)
    if ctx.quick:
        scen = dict(list(scen.items())[:2] + list(scen.items())[-2:])
    # the compiled NLPs of the command's two grids (in the user's cache; a no-op when there)
    t0 = time.perf_counter()
    for path in scen.values():
        for N in (120, max(direct.COARSE_MIN, 120 // direct.COARSE_FACTOR)):
            k = direct.NlpKey.of(as_problem(path), N)
            direct.compile_structure(k.N, k.d, k.slots, k.border_slots)
    compile_s = time.perf_counter() - t0
    run(["plan", "--help"])  # warm-up: the file cache
    _o, base_wall, base_cpu = run(["plan", "--help"])
    rows = {}
    pmp_dp = THESIS_SCENARIOS[:1] if ctx.quick else THESIS_SCENARIOS[:3]
    dp_only = THESIS_SCENARIOS[:1]  # DP: 12-22 s of CPU per command (minutes of wall under load)
    for name, path in scen.items():
        methods = (("direct",) + (("pmp",) if name in pmp_dp else ())
                   + (("dp",) if name in dp_only else ()))
        for method in methods:
            j = work / f"{name}.{method}.json"
            out, wall, cpu = run(["plan", path, "--method", method, "--json", str(j),
                                  "--path-rows", "0"] + (["--no-compare"] if method == "dp" else []))
            row = {"wall_s": wall, "cpu_s": cpu, "exit": out.returncode}
            if out.returncode == 0:
                d = json.loads(j.read_text())
                row.update(J=d["J"], solve_time_s=d["solve_time_s"])
            if method == "direct":
                p = as_problem(path)
                ref, _ = direct.solve_multistart(p, N=120, max_obstacles=4)
                row["J_reference"] = evaluate(p, ref.t_s, np.append(ref.u, ref.u[-1]), "zoh").J
                row["J_over_reference"] = row.get("J", float("nan")) / row["J_reference"]
            rows[f"{name}:{method}"] = row
    mx_name = "two_obstacles_9kmh" if "two_obstacles_9kmh" in scen else next(iter(scen))
    _o, mx_wall, mx_cpu = run(["plan", scen[mx_name], "--method", "direct", "--path-rows", "0"],
                              MWCV_PLANNER_COMPILE="0")
    d_rows = {k: r for k, r in rows.items() if k.endswith(":direct")}
    walls = [r["wall_s"] for r in d_rows.values()]
    cpus = [r["cpu_s"] for r in d_rows.values()]
    out = {"compile_once_s": compile_s, "startup_wall_s": base_wall, "startup_cpu_s": base_cpu,
           "direct_wall_max_s": float(max(walls)), "direct_cpu_max_s": float(max(cpus)),
           "direct_wall_median_s": float(np.median(walls)),
           "direct_cpu_median_s": float(np.median(cpus)),
           "ratio_direct_wall_max_over_startup": float(max(walls)) / base_wall,
           "mx_backend_scenario": mx_name, "mx_backend_wall_s": mx_wall, "mx_backend_cpu_s": mx_cpu,
           "ratio_mx_over_compiled_wall": mx_wall / rows[f"{mx_name}:direct"]["wall_s"],
           "ratio_mx_over_compiled_cpu": mx_cpu / rows[f"{mx_name}:direct"]["cpu_s"],
           "J_over_reference_max": float(max(r["J_over_reference"] for r in d_rows.values())),
           "aim_wall_s": 2.0, "load_avg_1m": os.getloadavg()[0], "results": rows}
    for method in ("pmp", "dp"):
        m = [r for k, r in rows.items() if k.endswith(":" + method)]
        if m:
            out[f"{method}_wall_max_s"] = float(max(r["wall_s"] for r in m))
            out[f"{method}_cpu_max_s"] = float(max(r["cpu_s"] for r in m))
            out[f"{method}_solve_max_s"] = float(max(r.get("solve_time_s", np.nan) for r in m))
    return out


BENCHES["planner.replan"] = _bench_replan
BENCHES["planner.cli"] = _bench_cli
