"""Graph files and node parameter tables: clear errors, YAML mirrors the tables."""
import importlib
import math
from pathlib import Path

import pytest
import yaml

from mwcv_bringup.graph import GraphError, builtin_graph, load_graph
from mwcv_bringup.registry import NODES, resolve


def _write(tmp_path, data) -> Path:
    p = tmp_path / "g.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_default_graph_loads_and_names_known_nodes():
    g = load_graph("heading_loop")
    assert g.use_sim_time and any(n.clock_source for n in g.nodes)
    assert {n.node for n in g.nodes} <= set(NODES)
    assert all(p.is_file() for n in g.nodes for p in n.params_files)


@pytest.mark.parametrize("data, match", [
    ({"name": "x", "nodes": [{"name": "a", "node": "plant"}], "bogus": 1}, "unknown graph keys"),
    ({"name": "x", "nodes": [{"name": "a", "node": "plant", "prams": {}}]}, "unknown keys"),
    ({"name": "x", "nodes": [{"name": "a", "node": "no_such_node"}]}, "unknown executable"),
    ({"name": "x", "nodes": [{"name": "a", "node": "plant"}, {"name": "a", "node": "plant"}]}, "duplicate node"),
    ({"name": "x", "nodes": [{"name": "a", "node": "plant", "params_files": ["nope.yaml"]}]}, "not found"),
    ({"name": "x", "use_sim_time": True, "nodes": [{"name": "a", "node": "plant"}]}, "clock_source"),
    ({"name": "x", "nodes": []}, "at least one node"),
    ({"name": "x", "duration_s": -1, "nodes": [{"name": "a", "node": "plant"}]}, "duration_s"),
])
def test_bad_graphs_give_clear_errors(tmp_path, data, match):
    with pytest.raises(GraphError, match=match):
        load_graph(_write(tmp_path, data))


def test_namespaced_nodes_with_same_name_are_distinct(tmp_path):
    g = load_graph(_write(tmp_path, {"name": "x", "nodes": [
        {"name": "plant", "node": "plant", "namespace": "v1"},
        {"name": "plant", "node": "plant", "namespace": "v2"}]}))
    assert [n.fqn for n in g.nodes] == ["/v1/plant", "/v2/plant"]


def test_unknown_registry_name_lists_known_ones():
    with pytest.raises(KeyError, match="known nodes"):
        resolve("nope")


@pytest.mark.parametrize("module, yaml_path", [
    ("mwcv_sim.plant_node", "mwcv_sim/params/plant.yaml"),
    ("mwcv_heading_ctrl.node", "mwcv_heading_ctrl/params/heading_ctrl.yaml"),
    ("mwcv_planner.node", "mwcv_planner/params/planner.yaml"),
    ("mwcv_bringup.nodes.foxglove_node", "mwcv_bringup/params/foxglove.yaml"),
])
def test_params_yaml_mirrors_the_node_table(module, yaml_path):
    """Every key of the shipped YAML is a declared parameter with the table's default."""
    mod = importlib.import_module(module)
    table = {p.name: p for p in mod.PARAMS}
    root = Path(importlib.import_module(module.split(".")[0]).__file__).parent.parent
    data = yaml.safe_load((root / yaml_path).read_text())
    params = data["/**"]["ros__parameters"]
    assert set(params) == set(table), f"YAML and table differ: {set(params) ^ set(table)}"
    for k, v in params.items():
        d = table[k].default
        if isinstance(d, float):
            assert math.isclose(v, d), k
        else:
            assert v == d, k
        if table[k].lo is not None and isinstance(v, (int, float)) and not isinstance(v, bool):
            assert table[k].lo <= v <= (table[k].hi if table[k].hi is not None else math.inf), k


def test_reference_profile_function():
    from mwcv_heading_ctrl.reference_node import reference_deg
    times, values = [0.0, 2.0, 5.0], [0.0, 10.0, -5.0]
    assert reference_deg(1.9, times, values, 0.0, 1.0) == (0.0, 0.0)
    assert reference_deg(2.0, times, values, 0.0, 1.0)[0] == 10.0
    assert reference_deg(9.0, times, values, 0.0, 1.0)[0] == -5.0
    r, rate = reference_deg(0.25, [0.0], [0.0], 10.0, 1.0)  # quarter period of a 1 s sine
    assert r == pytest.approx(10.0) and rate == pytest.approx(0.0, abs=1e-9)


def test_readme_documents_the_whole_contract():
    from mwcv_msgs_py.contract import ALL_TOPICS, markdown_table
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    assert markdown_table() in readme, "README contract table is out of date: paste markdown_table()"
    assert all(f"`{t.name}`" in readme for t in ALL_TOPICS)


def test_default_graph_is_the_mission_and_shipped_missions_extend_it():
    from mwcv_bringup.cli import build_parser
    assert build_parser().parse_args(["up"]).config == "mission"
    base = load_graph("mission")
    assert {n.node for n in base.nodes} >= {"plant", "fusion", "heading_ctrl", "planner"}
    assert base.node("fusion").parameters["mode"] == "switching"
    two = load_graph("mission_two_obstacles_9kmh")
    assert [n.name for n in two.nodes] == [n.name for n in base.nodes]
    assert two.node("plant").parameters["actuator_limit"] == 8.0
    assert two.node("plant").parameters["speed_command_enabled"] is True  # kept from the base
    one = load_graph("mission_one_obstacle_9kmh")  # extends the two-obstacle one: two levels
    assert one.node("planner").parameters["obstacles"] == [20.0, 1.6, 2.0, 1.0]
    assert one.node("heading_ctrl").parameters["actuator_limit"] == 8.0


def test_extends_merges_node_parameters_and_rejects_unknown_nodes(tmp_path):
    (tmp_path / "base.yaml").write_text(
        "name: base\nnodes:\n  - {name: a, node: plant, params_files: [p.yaml], parameters: {x: 1, y: 2}}\n")
    (tmp_path / "p.yaml").write_text("/**:\n  ros__parameters: {}\n")
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "child.yaml").write_text("extends: ../base.yaml\nname: child\nnode_parameters: {a: {y: 3}}\n")
    g = load_graph(sub / "child.yaml")
    assert g.name == "child" and g.node("a").parameters == {"x": 1, "y": 3}
    assert g.node("a").params_files == [tmp_path / "p.yaml"]  # relative to the base's folder
    (sub / "bad.yaml").write_text("extends: ../base.yaml\nnode_parameters: {zz: {y: 3}}\n")
    with pytest.raises(GraphError, match="zz"):
        load_graph(sub / "bad.yaml")
    (sub / "nobase.yaml").write_text("extends: nowhere_graph\n")
    with pytest.raises(GraphError, match="no such graph"):
        load_graph(sub / "nobase.yaml")
