"""``mwcv`` verbs of the planner: ``plan`` and ``train-ann``.

``register(subparsers)`` adds them to the lead's ``mwcv`` entry point; every verb function
takes the parsed args, imports its heavy modules lazily and returns an exit code
(0 ok, 1 planning failed, 2 bad input).

Examples::

    mwcv plan two_obstacles_9kmh --method pmp --json out.json --plot out.png
    mwcv plan my_scenario.yaml --method dp --dp-grid coarse
    mwcv train-ann            # regenerates mwcv_planner/data/ann_weights.json
"""
from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    """Add the ``plan`` and ``train-ann`` verbs to an argparse subparsers object."""
    sp = subparsers.add_parser(
        "plan", help="plan a path for a scenario (thesis ch.3-5)",
        description="Plan the vehicle's path between two poses around obstacles. Prints (and "
                    "with --json writes) J, solve time, final state error, minimum distance "
                    "to each obstacle centre and the path (t, X, u). Scenario: a YAML file "
                    "or the name of a shipped one (two_points_9kmh, one_obstacle_9kmh, "
                    "two_obstacles_9kmh, ..._28kmh, ann_ch4_2mps).")
    sp.add_argument("scenario", help="scenario YAML path or shipped scenario name")
    sp.add_argument("--method", choices=("pmp", "direct", "dp", "ann"), default="pmp")
    sp.add_argument("--json", metavar="OUT", help="write the result (with the path) as JSON")
    sp.add_argument("--plot", metavar="OUT.png", help="write a path/time-history figure")
    sp.add_argument("--nodes", type=int, default=120,
                    help="collocation intervals of the direct method / pmp warm start "
                         "(20..2000, default 120)")
    sp.add_argument("--dp-grid", choices=("default", "coarse"), default="default",
                    help="DP grid: default = 4 m / 10 deg / 0.07 rad box sized from the "
                         "scenario + 2 tube levels to 1 m / 2.5 deg; coarse = the box only")
    sp.add_argument("--dp-levels", type=int, default=None,
                    help="DP grid levels (1 = box only, each further level halves x, y, psi "
                         "spacings in a tube around the previous path; 1..5)")
    sp.add_argument("--ann", metavar="WEIGHTS.json", help="network weights (default: shipped)")
    sp.add_argument("--no-compare", action="store_true",
                    help="for dp/ann: skip the reference pmp run (ratios, ANN vs optimal)")
    sp.add_argument("--path-rows", type=int, default=25,
                    help="rows of the path table printed (0 = none; --json has all)")
    sp.set_defaults(func=cmd_plan)

    st = subparsers.add_parser(
        "train-ann", help="train the 5-20-1 planning network (thesis ch.4)",
        description="Compute optimal (PMP) paths from a grid of start points in parallel, "
                    "train the 5-20-1 network on them (deterministic for a seed) and write its "
                    "weights; the defaults regenerate the shipped weights. Then checks the "
                    "network in closed loop from start points not in the training grid.")
    st.add_argument("--scenario", default="ann_ch4_2mps", help="scenario (default ann_ch4_2mps)")
    st.add_argument("--x0", type=float, nargs="+", help="start x grid [m]")
    st.add_argument("--y0", type=float, nargs="+", help="start y grid [m]")
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    st.add_argument("--max-iter", type=int, default=1500, help="L-BFGS iterations")
    st.add_argument("--out", help="weights file (default: the shipped data/ann_weights.json)")
    st.add_argument("--no-check", action="store_true", help="skip the unseen-start check")
    st.set_defaults(func=cmd_train_ann)


def _path_table(res, rows: int) -> str:
    n = res.t_s.size
    if rows <= 0:
        return ""
    idx = sorted(set(list(range(0, n, max(1, n // rows))) + [n - 1]))
    out = ["      t_s      V_mps   r_radps   psi_deg       x_m       y_m  delta_rad     u_radps"]
    import math

    for i in idx:
        V, r, psi, x, y, d = res.X[i]
        out.append(f"{res.t_s[i]:9.3f} {V:10.4f} {r:9.4f} {math.degrees(psi):9.3f} {x:9.3f} "
                   f"{y:9.3f} {d:10.5f} {res.u[i]:11.5f}")
    return "\n".join(out)


def cmd_plan(args) -> int:
    """``mwcv plan``: run one method on one scenario."""
    from .core.errors import PlanningError, ScenarioError
    from .core.planner import as_problem, plan

    try:
        p = as_problem(args.scenario)
        kw = {"nodes": args.nodes}
        if args.method == "dp":
            from .core.dp import DPGrid

            from dataclasses import replace

            grid = DPGrid.coarse() if args.dp_grid == "coarse" else DPGrid()
            if args.dp_levels is not None:
                try:
                    grid = replace(grid, levels=args.dp_levels)
                except ValueError as exc:
                    raise ScenarioError(f"--dp-levels: {exc}") from None
            kw["dp_grid"] = grid
        if args.method == "ann" and args.ann:
            kw["ann"] = args.ann
        res = plan(p, args.method, **kw)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except PlanningError as exc:
        print(f"planning failed ({exc.reason}): {exc}", file=sys.stderr)
        return 1
    print(res.summary())
    out = res.to_dict()
    if args.method in ("dp", "ann") and not args.no_compare:
        try:
            ref = plan(p, "pmp", nodes=args.nodes)
        except PlanningError as exc:
            print(f"  (reference pmp run failed: {exc})")
        else:
            cmp = compare_to_pmp(res, ref)
            out["versus_pmp"] = cmp
            for k, v in cmp.items():
                print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")
    table = _path_table(res, args.path_rows)
    if table:
        print("path (every few samples; --json has them all):")
        print(table)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")
    if args.plot:
        from .plots import plot_results

        plot_results(p, [res], args.plot)
        print(f"wrote {args.plot}")
    return 0


def compare_to_pmp(res, ref) -> dict:
    """Cost and time ratios of a DP or ANN result against the PMP result of the same problem."""
    import numpy as np

    d = {"J_pmp": ref.J, "solve_time_pmp_s": ref.solve_time_s,
         "J_ratio_to_pmp": res.J / ref.J,
         "time_ratio_pmp_to_" + res.method: ref.solve_time_s / res.solve_time_s}
    if res.method == "dp":
        d["pmp_time_saving_vs_dp"] = 1.0 - ref.solve_time_s / res.solve_time_s
    # largest distance from a point of this path to the PMP path
    A, B = res.X[:, 3:5], ref.X[:, 3:5]
    dist = np.min(np.hypot(A[:, None, 0] - B[None, :, 0], A[:, None, 1] - B[None, :, 1]), axis=1)
    d["max_distance_to_pmp_path_m"] = float(dist.max())
    return d


def cmd_train_ann(args) -> int:
    """``mwcv train-ann``: training data in parallel, fit, write weights, check unseen starts."""
    from .core import ann, ann_train
    from .core.errors import PlanningError, ScenarioError
    from .core.planner import as_problem, plan

    try:
        p = as_problem(args.scenario)
        if not (1 <= args.jobs <= 64):
            raise ScenarioError(f"--jobs = {args.jobs} is out of range [1, 64]")
        x0s = tuple(args.x0) if args.x0 else ann.TRAIN_X0
        y0s = tuple(args.y0) if args.y0 else ann.TRAIN_Y0
        net, report = ann_train.train_from_scenario(p, x0s, y0s, seed=args.seed, jobs=args.jobs,
                                                    max_iter=args.max_iter)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except PlanningError as exc:
        print(f"training failed ({exc.reason}): {exc}", file=sys.stderr)
        return 1
    failed = [r for r in report if r["status"] != "ok"]
    print(f"{len(report) - len(failed)}/{len(report)} optimal paths, "
          f"{net.meta['samples']} samples (with noisy copies), train MSE "
          f"{net.meta['train_mse_rad2']:.3g} rad^2, {net.meta['iterations']} L-BFGS iterations")
    for r in failed:
        print(f"  start ({r['x0']:g}, {r['y0']:g}) failed: {r['status']}")
    out = args.out or str(ann.shipped_weights_path())
    net.save(out)
    print(f"wrote {out}")
    if args.no_check:
        return 0
    print("closed loop from start points not in the training grid:")
    worst = 0
    for x0, y0 in ann.TEST_STARTS:
        q = p.with_start(x0, y0)
        try:
            ra = plan(q, "ann", ann=net)
            ro = plan(q, "pmp")
        except PlanningError as exc:
            print(f"  ({x0:g}, {y0:g}): FAILED {exc}")
            worst = 1
            continue
        print(f"  ({x0:g}, {y0:g}): J_ann/J_opt = {ra.J / ro.J:.4f}, final error "
              f"{ra.position_error_m:.3f} m / {ra.heading_error_deg:+.2f} deg, "
              f"{ra.diagnostics['inference_time_per_step_s'] * 1e6:.1f} us per step")
    return worst


def main(argv=None) -> int:  # pragma: no cover - the lead's `mwcv` is the real entry point
    parser = argparse.ArgumentParser(prog="python -m mwcv_planner.cli")
    sub = parser.add_subparsers(dest="verb", required=True)
    register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
