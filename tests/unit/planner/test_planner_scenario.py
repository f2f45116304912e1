"""Scenario validation: malformed or infeasible scenarios are rejected with clear errors."""
import copy

import pytest
import yaml

from mwcv_planner.core.errors import PlanningError, ScenarioError
from mwcv_planner.core.planner import plan
from mwcv_planner.core.scenario import (load_scenario, problem_from_dict,
                                        resolve_scenario_path, shipped_scenarios)

BASE = yaml.safe_load(resolve_scenario_path("one_obstacle_9kmh").read_text())


def _with(path, value):
    d = copy.deepcopy(BASE)
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize("path, value, words", [
    (("speed",), -2.5, ["speed", "-2.5", "(0, 40]"]),
    (("speed",), "fast", ["speed", "fast", "not a number"]),
    (("vehicle",), {"m": -1.0}, ["vehicle.m", "-1", "[1, 1e+06]"]),
    (("vehicle",), {"a": [2.0, 1.0, 1.0]}, ["vehicle.a", "list of 4"]),
    (("vehicle",), {"a": [0.8, 2.0, 1.1, 2.3]}, ["vehicle.a", "a1 > a2"]),
    (("vehicle",), {"Ks": 1.5}, ["vehicle.Ks", "1.5", "[0, 1]"]),
    (("vehicle",), {"mass": 1.0}, ["vehicle", "unknown", "mass"]),
    (("weights", "Q_diag"), [1, 1, 1], ["weights.Q_diag", "6 numbers"]),
    (("weights", "R"), 0.0, ["weights.R", "(0, 1e+09]"]),
    (("obstacles",), [{"x": 20, "y": 1.6, "sigma": 2, "c": 0.5}], ["obstacles[0].c", "[1, 10]"]),
    (("obstacles",), [{"x": 20, "y": 1.6}], ["obstacles[0]", "missing", "sigma"]),
    (("obstacles",), [{"x": 20, "y": 1.6, "sigma": -1}], ["obstacles[0].sigma", "-1"]),
    (("borders",), [{"x0": 1, "y0": 1, "x1": 1, "y1": 1, "sigma": 1}], ["borders[0]",
                                                                        "zero length"]),
    (("start",), {"x": 0, "y": 0}, ["start", "missing", "psi_deg"]),
    (("goal", "psi_deg"), 720, ["goal.psi_deg", "720", "[-360, 360]"]),
    (("tf",), "soon", ["tf", "soon", "free"]),
    (("tf",), 10.0, ["tf = 10 s", "infeasible", "70.7 m"]),
    (("goal",), {"x": 20.5, "y": 1.0, "psi_deg": 0}, ["goal", "inside obstacles[0]"]),
    (("speed",), KeyError, ["missing", "speed"]),
    (("colour",), "green", ["unknown key", "colour"]),
])
def test_bad_scenarios_rejected_with_field_value_range(path, value, words):
    with pytest.raises(ScenarioError) as exc:
        problem_from_dict(_with(path, value))
    msg = str(exc.value)
    for w in words:
        assert w in msg, msg


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_start_equal_goal_rejected():
    d = _with(("goal",), dict(BASE["start"]))
    with pytest.raises(ScenarioError, match="same pose"):
        problem_from_dict(d)


def test_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("speed: [1, 2\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "missing.yaml")
    ok = tmp_path / "ok.yaml"
    ok.write_text(yaml.safe_dump(_with(("vehicle",), {"m": 0.0})))
    with pytest.raises(ScenarioError, match=r"ok.yaml: vehicle.m = 0.0"):
        load_scenario(ok)


def test_all_shipped_scenarios_load():
    names = shipped_scenarios()
    assert {"two_points_9kmh", "one_obstacle_9kmh", "two_obstacles_9kmh", "two_points_28kmh",
            "one_obstacle_28kmh", "two_obstacles_28kmh", "ann_ch4_2mps"} <= set(names)
    for name in names:
        assert load_scenario(name).free_tf


def test_plan_rejects_bad_method_and_options():
    with pytest.raises(PlanningError) as exc:
        plan("two_points_28kmh", "rrt")
    assert exc.value.reason == "bad_method" and "pmp" in str(exc.value)
    with pytest.raises(ScenarioError, match="nodes"):
        plan("two_points_28kmh", "direct", nodes=5)
    with pytest.raises(ScenarioError, match="must be a Problem"):
        plan(42, "direct")


def test_problem_helpers_for_the_node():
    import math

    p = load_scenario("two_points_28kmh")
    q = p.with_goal(40.0, 30.0, math.radians(45)).with_obstacles([(20.0, 5.0, 2.0, 1.0)])
    assert q.Xf.tolist() == pytest.approx([0, 0, math.radians(45), 40, 30, 0])
    assert q.goal_xy == (40.0, 30.0)  # the attractor follows the goal
    assert q.obstacles.tolist() == [[20.0, 5.0, 2.0, 1.0]]
    with pytest.raises(ScenarioError, match=r"obstacles\[0\].c"):
        p.with_obstacles([(20.0, 5.0, 2.0, 0.2)])
    with pytest.raises(ScenarioError, match="inside obstacles"):
        p.with_obstacles([(1.0, 0.0, 2.0, 1.0)])
    with pytest.raises(ScenarioError, match="start.x"):
        p.with_start(float("nan"), 0.0)
    with pytest.raises(ScenarioError, match="speed"):
        p.with_speed(-1.0)
