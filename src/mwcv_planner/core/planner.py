"""One interface for the four planning methods: ``plan(problem, method) -> PlanResult``.

Every method's control history is replayed on the full model by :func:`.evaluate.evaluate`,
so J, the final state error and the obstacle distances are computed the same way for all.
A method that cannot produce an acceptable path raises :class:`PlanningError` (never a
partial path): solver failure, final pose outside the tolerance, or a path that enters an
obstacle's core (closer to its centre than its sigma) or a border's band (closer than its
sigma).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PlanningError, ScenarioError
from .evaluate import Evaluation, evaluate
from .scenario import STATE_NAMES, Problem, load_scenario, problem_from_dict

METHODS = ("pmp", "direct", "dp", "ann")

#: Default acceptance of the replayed final pose per method: (position [m], heading [deg]).
#: pmp/direct meet the boundary conditions to solver precision; DP ends on its grid and the
#: ANN closed loop at its closest approach, hence the looser bounds.
DEFAULT_TOLERANCES = {"pmp": (0.1, 1.0), "direct": (0.1, 1.0), "dp": (2.0, 10.0),
                      "ann": (3.0, 15.0)}


@dataclass
class PlanResult:
    """A planned path and its figures of merit.

    Attributes
    ----------
    method, scenario : str
    t_s : ndarray (K,)   sample times [s], from 0
    X : ndarray (K, 6)   states [V r psi x y delta] at t_s
    u : ndarray (K,)     steer rate [rad/s]; ``hold`` says how it applies between samples
    hold : "zoh" or "linear"
    J : float            cost of eq. 3-19 (+ attractor) of the path replayed on the full model
    solve_time_s : float wall time of the method (including its warm start)
    final_state_error : ndarray (6,)  replayed X(tf) - X_goal
    min_obstacle_distance_m : list[float]  closest approach to each obstacle centre
    diagnostics : dict   method-specific checks (Hamiltonian constancy, grid sizes, ...)
    """

    method: str
    scenario: str
    t_s: np.ndarray
    X: np.ndarray
    u: np.ndarray
    hold: str
    J: float
    solve_time_s: float
    final_state_error: np.ndarray
    min_obstacle_distance_m: list[float]
    diagnostics: dict = field(default_factory=dict)

    @property
    def tf_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def position_error_m(self) -> float:
        return float(math.hypot(self.final_state_error[3], self.final_state_error[4]))

    @property
    def heading_error_deg(self) -> float:
        return float(math.degrees(self.final_state_error[2]))

    def to_dict(self, include_path: bool = True) -> dict:
        """JSON-ready dict (numbers as floats, path as lists)."""
        d = {"method": self.method, "scenario": self.scenario, "J": self.J,
             "solve_time_s": self.solve_time_s, "tf_s": self.tf_s,
             "final_state_error": dict(zip(STATE_NAMES, map(float, self.final_state_error))),
             "position_error_m": self.position_error_m,
             "heading_error_deg": self.heading_error_deg,
             "min_obstacle_distance_m": [float(v) for v in self.min_obstacle_distance_m],
             "diagnostics": _jsonable(self.diagnostics)}
        if include_path:
            d["path"] = {"hold": self.hold, "state_names": list(STATE_NAMES),
                         "t_s": self.t_s.tolist(), "X": self.X.tolist(), "u": self.u.tolist()}
        return d

    def summary(self) -> str:
        """Human-readable multi-line summary (what ``mwcv plan`` prints)."""
        e = self.final_state_error
        lines = [f"scenario {self.scenario}, method {self.method}",
                 f"  J = {self.J:.4f}   solve time = {self.solve_time_s:.3f} s   "
                 f"tf = {self.tf_s:.3f} s   samples = {self.t_s.size}",
                 "  final state error: " + ", ".join(
                     f"{n} {v:+.2e}" for n, v in zip(STATE_NAMES, e)),
                 f"  final position error = {self.position_error_m:.3f} m, heading error = "
                 f"{self.heading_error_deg:+.3f} deg"]
        for i, dist in enumerate(self.min_obstacle_distance_m):
            lines.append(f"  min distance to obstacle {i}: {dist:.3f} m")
        for k, v in self.diagnostics.items():
            if isinstance(v, (int, float, str)) or v is None:
                lines.append(f"  {k}: {v:.6g}" if isinstance(v, float) else f"  {k}: {v}")
        return "\n".join(lines)


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def as_problem(problem) -> Problem:
    """Accept a :class:`Problem`, a scenario dict, or a scenario path / shipped name."""
    if isinstance(problem, Problem):
        return problem
    if isinstance(problem, dict):
        return problem_from_dict(problem)
    if isinstance(problem, (str, Path)):
        return load_scenario(problem)
    raise ScenarioError(f"problem = {problem!r} must be a Problem, a scenario dict or a path")


def border_distances(p: Problem, X: np.ndarray) -> list[float]:
    """Closest approach of the path (X shape (6, K)) to each border segment [m]."""
    out = []
    for x0, y0, x1, y1, _s, _c in p.borders:
        dx, dy = x1 - x0, y1 - y0
        t = np.clip(((X[3] - x0) * dx + (X[4] - y0) * dy) / (dx * dx + dy * dy), 0, 1)
        out.append(float(np.min(np.hypot(X[3] - x0 - t * dx, X[4] - y0 - t * dy))))
    return out


def _finish(p: Problem, method: str, t_s, X, u, hold, solve_time_s, diag, tolerance) -> PlanResult:
    """Replay, check and package a method's path."""
    ev: Evaluation = evaluate(p, t_s, u, hold)
    res = PlanResult(method=method, scenario=p.name, t_s=np.asarray(t_s, float),
                     X=np.asarray(X, float).T.copy(), u=np.asarray(u, float), hold=hold, J=ev.J,
                     solve_time_s=solve_time_s, final_state_error=ev.final_error,
                     min_obstacle_distance_m=ev.min_obstacle_distance_m, diagnostics=diag)
    drift = float(np.max(np.hypot(ev.X[3] - X[3], ev.X[4] - X[4])))
    diag["replay_drift_m"] = drift  # max distance between the method's path and its replay
    diag["min_border_distance_m"] = border_distances(p, ev.X)
    tol_pos, tol_head = tolerance or DEFAULT_TOLERANCES[method]
    if res.position_error_m > tol_pos or abs(res.heading_error_deg) > tol_head:
        raise PlanningError("goal_not_reached", f"{method}: final pose off by "
                            f"{res.position_error_m:.3f} m and {res.heading_error_deg:+.2f} deg "
                            f"(tolerance {tol_pos:g} m, {tol_head:g} deg)")
    for i, (dist, (rx, ry, s, _c)) in enumerate(zip(ev.min_obstacle_distance_m, p.obstacles)):
        if dist < s:
            raise PlanningError("collision", f"{method}: path passes {dist:.2f} m from the centre "
                                f"of obstacles[{i}] at ({rx:g}, {ry:g}), inside its sigma = {s:g} m")
    for i, (dist, b) in enumerate(zip(diag["min_border_distance_m"], p.borders)):
        if dist < b[4]:
            raise PlanningError("collision", f"{method}: path passes {dist:.2f} m from "
                                f"borders[{i}], inside its sigma = {b[4]:g} m")
    return res


def plan(problem, method: str, *, nodes: int = 120, dp_grid=None, ann=None,
         tolerance: tuple[float, float] | None = None,
         warm_start: tuple[PlanResult, float] | None = None, expand: bool = False) -> PlanResult:
    """Plan a path between the problem's two poses.

    Parameters
    ----------
    problem : Problem, dict or path
        The scenario (see :mod:`.scenario`).
    method : {"pmp", "direct", "dp", "ann"}
        ``pmp``: indirect BVP (eq. 3-20..3-24) by solve_bvp, warm-started by ``direct``;
        ``direct``: collocation + IPOPT, the homotopy class picked by a cheap global stage
        (:func:`~.direct.solve_global`); ``dp``: dynamic
        programming on a grid (ch.5); ``ann``: the 5-20-1 network of ch.4 in closed loop
        (a feedback law for the goal it was trained for; it ignores a fixed tf and stops at
        the closest approach to the goal).
    nodes : int
        Shooting intervals of the direct method (also the warm start of pmp), 20..2000.
    dp_grid : DPGrid, optional
        DP resolution (default :class:`~.dp.DPGrid`).
    ann : Ann or path, optional
        The network (default: the shipped weights, ``data/ann_weights.json``).
    tolerance : (position_m, heading_deg), optional
        Acceptance of the final pose (default :data:`DEFAULT_TOLERANCES`).
    warm_start : (PlanResult, shift_s), optional
        ``direct`` only: a replan. One NLP solve from the previous direct plan shifted by
        ``shift_s`` (:func:`~.direct.shifted_guess`; it keeps the previous plan's homotopy
        class), no global stage.
    expand : bool
        ``direct``/``pmp``: build the NLP expanded (slower to build, faster to solve; a node).

    Raises
    ------
    ScenarioError
        Malformed scenario or option.
    PlanningError
        The method failed or its path is not acceptable (reason in ``.reason``).
    """
    if method not in METHODS:
        raise PlanningError("bad_method", f"method = {method!r} must be one of {METHODS}")
    if not (isinstance(nodes, int) and 20 <= nodes <= 2000):
        raise ScenarioError(f"nodes = {nodes!r} is out of range: must be an integer in [20, 2000]")
    p = as_problem(problem)
    if method == "direct":
        return _plan_direct(p, nodes, tolerance, warm_start, expand)
    if method == "pmp":
        return _plan_pmp(p, nodes, tolerance, expand)
    if method == "dp":
        return _plan_dp(p, dp_grid, tolerance)
    return _plan_ann(p, ann, tolerance)


def _plan_direct(p, nodes, tolerance, warm_start=None, expand=False):
    from .direct import NlpKey, Transcription, get_nlp, shifted_guess, solve_global

    t0 = time.perf_counter()
    if warm_start is not None:
        prev, shift = warm_start
        if prev.method != "direct":
            raise PlanningError("bad_method", f"warm_start must be a direct plan, not {prev.method}")
        g = shifted_guess(p, prev.t_s, prev.X.T, prev.u, shift, nodes)
        best = Transcription(p, nodes, T_guess=g.T_s, expand=expand).solve(g)
        tried = [{"guess": g.label, "J": best.J, "status": "ok", "iterations": best.iterations}]
    else:
        best, tried = solve_global(p, N=nodes, expand=expand)
    elapsed = time.perf_counter() - t0
    nlp = get_nlp(NlpKey.of(p, nodes, expand=expand))
    diag = {"J_nlp": best.J, "intervals": nodes, "best_guess": best.label,
            "iterations": best.iterations, "guesses": tried, "warm_start": warm_start is not None,
            "nlp_backend": nlp.backend + (f" ({nlp.note})" if nlp.note else "")}
    u = np.append(best.u, best.u[-1])
    return _finish(p, "direct", best.t_s, best.X, u, "zoh", elapsed, diag, tolerance)


def _plan_pmp(p, nodes, tolerance, expand=False):
    from .direct import solve_global
    from .pmp import solve_pmp, warm_costates

    t0 = time.perf_counter()
    best, tried = solve_global(p, N=nodes, expand=expand)
    u_knots = np.concatenate([[best.u[0]], 0.5 * (best.u[1:] + best.u[:-1]), [best.u[-1]]])
    lam0 = warm_costates(p, best.t_s, best.X, u_knots, best.lam)
    t_warm = time.perf_counter() - t0
    s = solve_pmp(p, best.t_s, best.X, lam0)
    elapsed = time.perf_counter() - t0
    from .model import running_cost
    L = running_cost(p, s.X, s.u)
    J_bvp = float(np.trapezoid(L, s.t_s))
    scale = float(np.mean(np.abs(L)))
    diag = {"J_bvp": J_bvp, "J_direct_warm_start": best.J,
            "hamiltonian_mean": float(np.mean(s.H)),
            "hamiltonian_drift": s.hamiltonian_drift,
            "hamiltonian_drift_rel": s.hamiltonian_drift / max(scale, 1e-12),
            "bvp_nodes": s.n_nodes, "bvp_time_s": s.solve_time_s, "warm_start_time_s": t_warm,
            "warm_start_guess": best.label, "guesses": tried}
    return _finish(p, "pmp", s.t_s, s.X, s.u, "linear", elapsed, diag, tolerance)


def _plan_dp(p, grid, tolerance):
    from .dp import DPGrid, solve_dp

    g = grid or DPGrid()
    s = solve_dp(p, g)
    # the figures the thesis comparison needs next to the DP time (issue 23): the grid, the
    # number of states, memory and time; every level's figures are in diag["grid"]["levels"]
    diag = {"J_grid": s.J_grid, "sweeps": s.sweeps, "grid_description": g.describe(),
            "n_states": s.grid["n_states"], "n_states_all_levels": s.grid["n_states_total"],
            "memory_mb": s.grid["memory_mb_peak_level"], "levels_used": s.grid["levels_used"],
            "grid_growths": len(s.grid["grows"]),
            "polish_end_error_before_m": (s.grid["polish"] or {}).get("end_error_before_m"),
            "grid": s.grid}
    return _finish(p, "dp", s.t_s, s.X, s.u, "zoh", s.solve_time_s, diag, tolerance)


def _plan_ann(p, ann, tolerance):
    from .ann import Ann, closed_loop, load_shipped

    net = load_shipped() if ann is None else (ann if isinstance(ann, Ann) else Ann.load(ann))
    goal = net.meta.get("goal")
    if goal is not None and not np.allclose(goal, [p.Xf[3], p.Xf[4], p.Xf[2]], atol=1e-6):
        # the network is a feedback law for one goal (and field): it knows no other
        raise PlanningError("bad_method", f"the network was trained for the goal "
                            f"(x, y, psi) = {tuple(round(g, 4) for g in goal)} of scenario "
                            f"'{net.meta.get('scenario')}', not ({p.Xf[3]:g}, {p.Xf[4]:g}, "
                            f"{p.Xf[2]:.4f}); train one with `mwcv train-ann --scenario ...`")
    run = closed_loop(p, net)
    diag = {"inference_time_per_step_s": run.inference_time_s, "steps": int(run.u.size - 1),
            "dt_s": run.dt_s, "network": net.meta.get("source", "custom"),
            "network_scenario": net.meta.get("scenario"),
            "network_speed_mps": net.meta.get("speed_mps")}
    return _finish(p, "ann", run.t_s, run.X, run.u, "zoh", run.solve_time_s, diag, tolerance)
