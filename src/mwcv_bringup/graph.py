"""Graph files: which nodes to start, with which parameters and remaps (what launch files hold).

A graph is a YAML file::

    name: heading_loop
    use_sim_time: true          # every node but the clock source gets use_sim_time
    duration_s: 30.0            # run length (sim seconds under use_sim_time), 0: until Ctrl-C
    ready_timeout_s: 20.0
    record: [/heading_ref, /wheel_cmd, /ground_truth/odom]   # or "all", or [] for no bag
    progress: {reference: /heading_ref, heading: /ground_truth/odom}
    nodes:
      - name: plant             # node name (unique in the graph)
        node: plant             # executable: a key of mwcv_bringup.registry.NODES
        namespace: ""
        params_files: [pkg://mwcv_sim/params/plant.yaml]   # or paths relative to this file
        parameters: {publish_clock: true}
        remap: {}
        clock_source: true      # publishes /clock: runs on wall time
        required: true          # its exit ends the run
        respawn: false          # restart it when it exits (respawn_delay_s, max_respawns)
        ready_topic: /ground_truth/odom   # up = a message seen on this topic
        host: sim               # run on this host of the graph's hosts layout (docs/two_hosts.md)

A graph may also name a hosts layout (``hosts: two_hosts``, a file relative to the graph, or
the layout inline): its nodes then run split over network namespaces (mwcv_bringup.launch.placement).

A graph can build on another (like a launch file including one with arguments)::

    extends: mission            # a shipped graph or a path relative to this file
    name: mission_two_obstacles # every top-level key given here replaces the base's ...
    node_parameters:            # ... and these are merged into the base nodes' parameters
      plant: {actuator_limit: 8.0}

Unknown keys are errors (a typo must not be silently ignored).
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

from mwcv_bringup.registry import NODES

NODE_KEYS = {"name", "node", "namespace", "params_files", "parameters", "remap", "clock_source",
             "required", "respawn", "respawn_delay_s", "max_respawns", "ready_topic", "args", "host"}
GRAPH_KEYS = {"name", "description", "use_sim_time", "duration_s", "ready_timeout_s", "record",
              "progress", "nodes", "summary", "hosts"}  # + extends / node_parameters (_extend)


class GraphError(ValueError):
    pass


@dataclass
class NodeSpec:
    name: str
    node: str
    namespace: str = ""
    params_files: list[Path] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    remap: dict[str, str] = field(default_factory=dict)
    clock_source: bool = False
    required: bool = False
    respawn: bool = False
    respawn_delay_s: float = 1.0
    max_respawns: int = 3
    ready_topic: str | None = None
    args: list[str] = field(default_factory=list)
    host: str | None = None  # a host of the graph's hosts layout (None: the layout's default)

    @property
    def fqn(self) -> str:
        ns = self.namespace.strip("/")
        return f"/{ns}/{self.name}" if ns else f"/{self.name}"


@dataclass
class Graph:
    name: str
    nodes: list[NodeSpec]
    source: Path | None = None
    description: str = ""
    use_sim_time: bool = False
    duration_s: float = 0.0
    ready_timeout_s: float = 30.0
    record: list[str] = field(default_factory=list)
    progress: dict[str, str] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    hosts: str | dict | None = None  # hosts layout (mwcv_bringup.launch.layout): split over network namespaces

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)


def resolve_path(ref: str, base: Path | None) -> Path:
    """``pkg://package/relative/path`` or a path relative to the graph file."""
    if ref.startswith("pkg://"):
        pkg, _, rel = ref[len("pkg://"):].partition("/")
        try:
            root = importlib.resources.files(pkg)
        except ModuleNotFoundError:
            raise GraphError(f"{ref}: no Python package '{pkg}'") from None
        p = Path(str(root.joinpath(rel)))
    else:
        p = Path(ref)
        if not p.is_absolute() and base is not None:
            p = base / p
    if not p.is_file():
        raise GraphError(f"parameter file not found: {ref} ({p})")
    return p


def builtin_graph(name: str) -> Path:
    """A graph shipped in mwcv_bringup/config (name without .yaml)."""
    return Path(str(importlib.resources.files("mwcv_bringup").joinpath("config", f"{name}.yaml")))


def read_yaml_file(ref: str | Path, shipped: Callable[[str], Path], error: type[Exception], what: str
                   ) -> tuple[Path, Any]:
    """``ref``, a path or the name of a shipped file (no ``.yaml``), -> (path, parsed YAML); else
    ``error`` with one line (graphs, fault files and hosts layouts are all found and read so)."""
    path = Path(ref)
    if not path.exists() and not path.suffix:
        path = shipped(str(ref))
    if not path.is_file():
        raise error(f"{what} not found: {ref}")
    try:
        return path, yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None


def _extend(path: Path, data: dict[str, Any], depth: int = 0) -> dict[str, Any]:
    """``data`` on top of the graph it ``extends`` (base node parameters updated by ``node_parameters``)."""
    ref = str(data.pop("extends"))
    base_path = Path(ref) if Path(ref).is_absolute() else path.parent / ref
    if not base_path.is_file():
        base_path = builtin_graph(ref)
    if not base_path.is_file() or base_path.resolve() == path.resolve() or depth > 8:
        raise GraphError(f"{path}: 'extends: {ref}': no such graph (a shipped name or a path) or a cycle")
    base = yaml.safe_load(base_path.read_text())
    if "extends" in base:
        base = _extend(base_path, base, depth + 1)
    # the base's relative parameter files stay relative to the base's own folder
    for nd in base.get("nodes", []):
        nd["params_files"] = [f if str(f).startswith("pkg://") or Path(f).is_absolute() else str((base_path.parent / f).resolve())
                              for f in nd.get("params_files", []) or []]
    extra = data.pop("node_parameters", {}) or {}
    merged = {**base, **data}
    names = {nd.get("name") for nd in merged.get("nodes", [])}
    for name, params in extra.items():
        if name not in names or not isinstance(params, dict):
            raise GraphError(f"{path}: node_parameters: '{name}' must be a node of the graph with a mapping "
                             f"(nodes: {', '.join(sorted(map(str, names)))})")
        for nd in merged["nodes"]:
            if nd.get("name") == name:
                nd["parameters"] = {**(nd.get("parameters") or {}), **params}
    return merged


def load_graph(path: str | Path, overrides: dict[str, Any] | None = None) -> Graph:
    path, data = read_yaml_file(path, builtin_graph, GraphError, "graph file")
    if not isinstance(data, dict):
        raise GraphError(f"{path}: a graph must be a mapping with 'name' and 'nodes'")
    data.update(overrides or {})
    if "extends" in data:
        data = _extend(path, data)
    bad = set(data) - GRAPH_KEYS
    if bad:
        raise GraphError(f"{path}: unknown graph keys {sorted(bad)} (allowed: {sorted(GRAPH_KEYS)})")
    if not data.get("nodes"):
        raise GraphError(f"{path}: 'nodes' must list at least one node")
    nodes = []
    seen = set()
    for i, nd in enumerate(data["nodes"]):
        if not isinstance(nd, dict):
            raise GraphError(f"{path}: nodes[{i}] must be a mapping")
        bad = set(nd) - NODE_KEYS
        if bad:
            raise GraphError(f"{path}: nodes[{i}] has unknown keys {sorted(bad)} (allowed: {sorted(NODE_KEYS)})")
        for key in ("name", "node"):
            if not isinstance(nd.get(key), str) or not nd[key]:
                raise GraphError(f"{path}: nodes[{i}] needs a non-empty string '{key}'")
        if nd["node"] not in NODES:
            raise GraphError(f"{path}: node '{nd['name']}': unknown executable '{nd['node']}' "
                             f"(known: {', '.join(sorted(NODES))})")
        spec = NodeSpec(
            name=nd["name"], node=nd["node"], namespace=nd.get("namespace", "") or "",
            params_files=[resolve_path(str(f), path.parent) for f in nd.get("params_files", []) or []],
            parameters=dict(nd.get("parameters", {}) or {}),
            remap={str(k): str(v) for k, v in (nd.get("remap", {}) or {}).items()},
            clock_source=bool(nd.get("clock_source", False)), required=bool(nd.get("required", False)),
            respawn=bool(nd.get("respawn", False)), respawn_delay_s=float(nd.get("respawn_delay_s", 1.0)),
            max_respawns=int(nd.get("max_respawns", 3)), ready_topic=nd.get("ready_topic"),
            args=[str(a) for a in nd.get("args", []) or []], host=nd.get("host"))
        if spec.host is not None and (not isinstance(spec.host, str) or not spec.host):
            raise GraphError(f"{path}: node '{spec.name}': 'host' must be a host name of the hosts layout")
        if spec.fqn in seen:
            raise GraphError(f"{path}: duplicate node {spec.fqn} (node names must be unique: "
                             "duplicates break parameter services)")
        seen.add(spec.fqn)
        nodes.append(spec)
    rec = data.get("record", [])
    if rec == "all":  # every topic on the graph (the recorder's `all`, like ros2 bag record -a)
        rec = ["all"]
    g = Graph(name=str(data.get("name", path.stem)), nodes=nodes, source=path,
              description=str(data.get("description", "")), use_sim_time=bool(data.get("use_sim_time", False)),
              duration_s=float(data.get("duration_s", 0.0)), ready_timeout_s=float(data.get("ready_timeout_s", 30.0)),
              record=list(rec or []), progress=dict(data.get("progress", {}) or {}),
              summary=dict(data.get("summary", {}) or {}), hosts=data.get("hosts"))
    if g.hosts is not None and not isinstance(g.hosts, (str, dict)):
        raise GraphError(f"{path}: 'hosts' must name a hosts layout (e.g. two_hosts) or be one (a mapping)")
    if g.duration_s < 0:
        raise GraphError(f"{path}: duration_s must be >= 0, got {g.duration_s}")
    if g.use_sim_time and not any(n.clock_source for n in nodes):
        raise GraphError(f"{path}: use_sim_time is set but no node is the clock_source")
    return g
