"""Planner core (thesis ch.3-5): pure numpy/scipy/CasADi, no ROS.

Main entry points::

    from mwcv_planner.core import load_scenario, plan, PlanningError
    p = load_scenario("two_obstacles_9kmh")          # or a YAML path, or problem_from_dict
    p = p.with_goal(50.0, 50.0, 1.5708).with_obstacles([(20.0, 1.6, 2.0, 1.0)])
    res = plan(p, "pmp")                              # "pmp" | "direct" | "dp" | "ann"
    res.t_s, res.X, res.u, res.J, res.diagnostics

``plan`` returns a complete, checked :class:`PlanResult` or raises :class:`PlanningError`
(``.reason`` in not_converged / goal_not_reached / collision / infeasible / bad_method);
malformed input raises :class:`ScenarioError` (a ValueError).
"""
from .errors import PlanningError, ScenarioError
from .planner import METHODS, PlanResult, plan
from .scenario import STATE_NAMES, Problem, load_scenario, problem_from_dict, shipped_scenarios

__all__ = ["DPGrid", "METHODS", "PlanResult", "PlanningError", "Problem", "STATE_NAMES",
           "ScenarioError", "load_scenario", "plan", "problem_from_dict", "shipped_scenarios"]


def __getattr__(name):
    # DPGrid on first use (PEP 562): core.dp imports scipy.sparse/spatial (~0.7 s), which a
    # direct or pmp plan (`mwcv plan --method direct`, the node) never needs (issue 18)
    if name == "DPGrid":
        from .dp import DPGrid

        return DPGrid
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
