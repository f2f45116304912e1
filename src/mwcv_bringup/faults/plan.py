"""Fault injection (issue 8): the fault file, its validation, and the per-message decisions.

Pure Python (no rclpy): ``mwcv up GRAPH --faults FILE.yaml`` and the test plugin
(``mwcv_graph(..., faults=FILE_or_dict)``) parse the file here *before any node starts*, so a
bad file fails with one line naming the key; the relay node (:mod:`mwcv_bringup.nodes.fault_node`)
and the unit tests call the same decision functions.

The fault file (examples with every key documented: ``mwcv_bringup/config/faults/*.yaml``)::

    seed: 0                      # seeds every probabilistic fault (same seed + same input = same faults)
    faults:
      - {kind: gnss_outage, start_s: 15.0, end_s: 23.0}       # no /gps/fix, /gps/vel, /gnss/raw
      - {kind: satellites, times_s: [0.0, 30.0], counts: [-1, 3]}   # -> the plant's schedule
      - {kind: spike, topic: /imu/data, start_s: 5.0, end_s: 8.0, probability: 0.05, magnitude: 20.0}
      - {kind: nan, topic: /imu/data, start_s: 5.0, end_s: 8.0, probability: 0.05}
      - {kind: freeze, topic: /odometry/filtered, start_s: 10.0, end_s: 12.0}
      - {kind: drop, topic: /odometry/filtered, start_s: 14.0, end_s: 16.0, probability: 1.0}
      - {kind: delay, topic: /gps/fix, delay_s: 0.3, probability: 1.0}
      - {kind: kill, node: heading_ctrl, at_s: 20.0, signal: SIGKILL}

Design (decisions made here):

* **Times** are seconds of the graph's time: sim time under ``use_sim_time`` (the plant's
  ``/clock`` starts at 0), otherwise wall seconds since the start (the orchestrator's start for
  kills, the relay's for topic faults: the relay is started first, a fraction of a second later). Windows are closed
  ``[start_s, end_s]``; ``end_s`` omitted or ``null`` = until the end of the run. A message
  is in a window by its **header stamp** (read from the CDR bytes without decoding), so which
  sensor samples a fault hits does not depend on transport timing.
* **Where each fault acts.** ``satellites`` is not relayed: it *becomes* the plant's
  ``gnss_schedule_times_s`` / ``gnss_schedule_counts`` parameters (the receiver model then
  loses the fix below four satellites by itself). ``kill`` is done by the orchestrator (SIGKILL
  by default, once the graph's time passes ``at_s``; its respawn and required-node policies
  then apply). Every other kind targets a **topic** of the contract: the producer of that topic
  gets the remap ``topic -> /faults/in/topic`` and the ``fault_injector`` node republishes on
  the original name with the contract's QoS, so consumers are unchanged. One relay hop per
  faulted topic; topics without faults are not relayed at all.
* **Per-message decision** (:meth:`TopicFaults.decide`), several faults on one topic combine:
  ``drop`` (in its window, with its probability) wins; else ``freeze`` repeats the last message
  that passed (verbatim, stamp included, so a consumer sees it age; ``restamp: true`` writes the
  new stamp into the old payload instead: a stuck value that looks fresh); else ``nan`` sets
  and ``spike`` adds +-``magnitude`` to the chosen float ``fields``; finally ``delay`` holds the
  message for ``delay_s`` (of the relay's clock; resolution: the ``/clock`` period). Each
  probabilistic fault draws once per message inside its window from one ``random.Random(seed)``.
* **Low cost.** The relay forwards serialized bytes (no decode) unless a message is corrupted;
  the stamp is read at a fixed offset of the CDR payload (every faultable contract type starts
  with ``std_msgs/Header``).
"""
from __future__ import annotations

import json
import math
import random
import signal as _signal
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence


from mwcv_msgs_py import contract as C

from mwcv_msgs_py.units import NS_PER_S as NS
RELAY_PREFIX = "faults/in"  # producers publish /faults/in/<topic>; the relay republishes <topic>
GNSS_TOPICS = (C.GPS_FIX.name, C.GPS_VEL.name, C.GNSS_RAW.name)
TOPIC_KINDS = ("drop", "delay", "freeze", "nan", "spike")
KINDS = ("gnss_outage", "satellites", "kill") + TOPIC_KINDS
FILE_KEYS = {"seed", "description", "faults"}
_COMMON = {"kind", "description"}
KEYS = {
    "gnss_outage": {"start_s", "end_s"},
    "satellites": {"times_s", "counts"},
    "kill": {"node", "at_s", "signal"},
    "drop": {"topic", "start_s", "end_s", "probability", "producer"},
    "delay": {"topic", "start_s", "end_s", "probability", "delay_s", "producer"},
    "freeze": {"topic", "start_s", "end_s", "restamp", "producer"},
    "nan": {"topic", "start_s", "end_s", "probability", "fields", "producer"},
    "spike": {"topic", "start_s", "end_s", "probability", "fields", "magnitude", "producer"},
}
REQUIRED = {"gnss_outage": ("start_s", "end_s"), "satellites": ("times_s", "counts"), "kill": ("node", "at_s"),
            "drop": ("topic",), "delay": ("topic", "delay_s"), "freeze": ("topic", "start_s"),
            "nan": ("topic",), "spike": ("topic", "magnitude")}
# float fields corrupted by nan/spike when the fault does not list its own
DEFAULT_FIELDS = {
    "sensor_msgs/msg/Imu": ("angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
                            "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z"),
    "mwcv_msgs/msg/HeadingReference": ("heading_rad",),
    "sensor_msgs/msg/NavSatFix": ("latitude", "longitude", "altitude"),
    "geometry_msgs/msg/TwistWithCovarianceStamped": ("twist.twist.linear.x", "twist.twist.linear.y",
                                                     "twist.twist.linear.z"),
    "nav_msgs/msg/Odometry": ("pose.pose.position.x", "pose.pose.position.y", "pose.pose.orientation.z",
                              "pose.pose.orientation.w"),
    "mwcv_msgs/msg/WheelCommands": ("r1", "r2", "l1", "l2"),
}
# registry executables that publish a contract topic (the contract's 'publisher' column, plus
# the reference/scenario nodes that stand in for the planner in small graphs)
EXTRA_PRODUCERS = {C.HEADING_REF.name: ("heading_reference", "ctrl_scenario")}


class FaultError(ValueError):
    """A fault file is invalid (one line: file, key, what is wrong)."""


# ----------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Fault:
    index: int  # position in the file's 'faults' list (for messages and logs)
    kind: str
    topic: str | None = None
    start_ns: int = 0
    end_ns: int | None = None  # None: until the end
    probability: float = 1.0
    delay_ns: int = 0
    restamp: bool = False
    fields: tuple[str, ...] = ()
    magnitude: float = 0.0
    producer: str | None = None
    origin: str = ""  # the file's kind when it differs (gnss_outage -> drop on each GNSS topic)

    def active(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns and (self.end_ns is None or t_ns <= self.end_ns)

    def label(self) -> str:
        win = f"[{self.start_ns / NS:g}, {'end' if self.end_ns is None else f'{self.end_ns / NS:g}'}] s"
        return f"faults[{self.index}] {self.origin or self.kind} {self.topic} {win}"

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "kind": self.kind, "topic": self.topic, "start_ns": self.start_ns,
                "end_ns": self.end_ns, "probability": self.probability, "delay_ns": self.delay_ns,
                "restamp": self.restamp, "fields": list(self.fields), "magnitude": self.magnitude,
                "producer": self.producer, "origin": self.origin}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Fault":
        return cls(**{**d, "fields": tuple(d.get("fields", ()))})


@dataclass(frozen=True)
class Kill:
    index: int
    node: str
    at_s: float
    signal: int = int(_signal.SIGKILL)


@dataclass
class FaultPlan:
    seed: int = 0
    topic_faults: list[Fault] = field(default_factory=list)  # relayed (incl. gnss_outage expanded)
    satellites: tuple[list[float], list[int]] | None = None
    kills: list[Kill] = field(default_factory=list)
    source: str = "<faults>"

    @property
    def topics(self) -> list[str]:
        """Relayed topics, in first-mention order."""
        return list(dict.fromkeys(f.topic for f in self.topic_faults))

    def for_topic(self, topic: str) -> "TopicFaults":
        return TopicFaults(topic, [f for f in self.topic_faults if f.topic == topic])

    # the relay node gets the relayed part as one JSON string parameter
    def relay_json(self) -> str:
        return json.dumps({"seed": self.seed, "faults": [f.to_dict() for f in self.topic_faults]})

    @classmethod
    def from_relay_json(cls, text: str) -> "FaultPlan":
        d = json.loads(text)
        return cls(seed=int(d["seed"]), topic_faults=[Fault.from_dict(f) for f in d["faults"]])

    def summary(self) -> str:
        parts = [f.label() for f in self.topic_faults]
        if self.satellites:
            parts.append(f"satellites {list(zip(*self.satellites))}")
        parts += [f"kill {k.node} at {k.at_s:g} s ({_signal.Signals(k.signal).name})" for k in self.kills]
        return "; ".join(parts) if parts else "no faults"


# ----------------------------------------------------------------------------- parsing
def _field_type(type_name: str, path: str) -> str | None:
    """Base type ('float64', ...) of a dotted field path of a ROS type, None if it is no scalar field."""
    from mwcv_msgs_py.bag import typestore
    from rosbags.typesys.base import Nodetype

    defs = typestore().fielddefs
    t = type_name
    parts = path.split(".")
    for i, name in enumerate(parts):
        fields = dict(defs[t][1]) if t in defs else {}
        if name not in fields:
            return None
        kind, detail = fields[name]
        if kind == Nodetype.NAME:
            t = detail
        elif kind == Nodetype.BASE and i == len(parts) - 1:
            return detail[0]
        else:
            return None
    return None


def _has_header(type_name: str) -> bool:
    from mwcv_msgs_py.bag import typestore
    fields = typestore().fielddefs[type_name][1]
    return bool(fields) and fields[0][0] == "header" and fields[0][1][1] == "std_msgs/msg/Header"


class _Entry:
    """Typed access to one fault mapping with errors that name the key."""

    def __init__(self, src: str, index: int, data: dict) -> None:
        self.src, self.index, self.d = src, index, data

    def err(self, key: str | None, msg: str) -> FaultError:
        where = f"faults[{self.index}]" + (f".{key}" if key else "")
        return FaultError(f"{self.src}: {where}: {msg}")

    def num(self, key: str, default=None, lo: float | None = None, hi: float | None = None,
            allow_none: bool = False) -> float | None:
        v = self.d.get(key, default)
        if v is None and (allow_none or default is None and key not in self.d):
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(key, f"must be a finite number, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
            raise self.err(key, f"must be in {rng}, got {v!r}")
        return float(v)


def _parse_entry(src: str, i: int, d: Any, node_names: Sequence[str] | None) -> list:
    if not isinstance(d, dict):
        raise FaultError(f"{src}: faults[{i}]: must be a mapping with a 'kind', got {d!r}")
    e = _Entry(src, i, d)
    kind = d.get("kind")
    if kind not in KINDS:
        raise e.err("kind", f"unknown kind {kind!r} (known: {', '.join(KINDS)})")
    bad = sorted(set(d) - KEYS[kind] - _COMMON)
    if bad:
        raise e.err(bad[0], f"unknown key for kind '{kind}' (allowed: {', '.join(sorted(KEYS[kind] | _COMMON))})")
    for k in REQUIRED[kind]:
        if k not in d or d[k] is None:
            raise e.err(k, f"required for kind '{kind}'")

    if kind == "satellites":
        times, counts = d["times_s"], d["counts"]
        if not isinstance(times, list) or not times:
            raise e.err("times_s", f"must be a non-empty list of times [s], got {times!r}")
        if not isinstance(counts, list) or len(counts) != len(times):
            raise e.err("counts", f"must be a list as long as times_s ({len(times)}), got {counts!r}")
        for j, t in enumerate(times):
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
                raise e.err(f"times_s[{j}]", f"must be a finite time >= 0 [s], got {t!r}")
            if j and t <= times[j - 1]:
                raise e.err(f"times_s[{j}]", f"times must increase strictly, got {times!r}")
        for j, c in enumerate(counts):
            if isinstance(c, bool) or not isinstance(c, int) or c < -1:
                raise e.err(f"counts[{j}]", f"must be an integer >= -1 (-1 all above the mask, 0 outage), got {c!r}")
        return [("satellites", ([float(t) for t in times], [int(c) for c in counts]))]

    if kind == "kill":
        node = d["node"]
        if not isinstance(node, str) or not node:
            raise e.err("node", f"must be a node name, got {node!r}")
        if node_names is not None and node not in node_names:
            raise e.err("node", f"no node '{node}' in the graph (nodes: {', '.join(node_names)})")
        sig = d.get("signal", "SIGKILL")
        try:
            signum = int(_signal.Signals[sig]) if isinstance(sig, str) else int(_signal.Signals(sig))
        except (KeyError, ValueError):
            raise e.err("signal", f"unknown signal {sig!r} (e.g. SIGKILL, SIGTERM, SIGINT)") from None
        return [("kill", Kill(i, node, e.num("at_s", lo=0.0), signum))]

    start = e.num("start_s", 0.0, lo=0.0)
    end = e.num("end_s", None, lo=0.0, allow_none=True)
    if end is not None and end < start:
        raise e.err("end_s", f"must be >= start_s ({start:g}), got {end:g}")
    win = dict(index=i, start_ns=int(round(start * NS)), end_ns=None if end is None else int(round(end * NS)))
    if kind == "gnss_outage":
        return [("topic", Fault(kind="drop", topic=t, origin="gnss_outage", **win)) for t in GNSS_TOPICS]

    topic = d["topic"]
    t = C.BY_NAME.get(topic) if isinstance(topic, str) else None
    if t is None or t is C.CLOCK or not _has_header(t.type):
        names = ", ".join(x.name for x in C.ALL_TOPICS if x is not C.CLOCK)
        raise e.err("topic", f"{topic!r} is not a faultable contract topic (one of: {names})")
    producer = d.get("producer")
    if producer is not None and (not isinstance(producer, str) or (node_names is not None and producer not in node_names)):
        raise e.err("producer", f"no node {producer!r} in the graph (nodes: {', '.join(node_names or [])})")
    kw: dict[str, Any] = dict(kind=kind, topic=topic, producer=producer, **win)
    if "probability" in KEYS[kind]:
        kw["probability"] = e.num("probability", 1.0, lo=0.0, hi=1.0)
    if kind == "delay":
        kw["delay_ns"] = int(round(e.num("delay_s", lo=1e-6, hi=60.0) * NS))
    if kind == "freeze":
        r = d.get("restamp", False)
        if not isinstance(r, bool):
            raise e.err("restamp", f"must be true or false, got {r!r}")
        kw["restamp"] = r
    if kind == "spike":
        kw["magnitude"] = e.num("magnitude", lo=0.0)
    if kind in ("nan", "spike"):
        fields = d.get("fields", DEFAULT_FIELDS.get(t.type))
        if fields is None:
            raise e.err("fields", f"required for {t.type} (float fields to corrupt, e.g. [header.stamp.sec])")
        if isinstance(fields, str):
            fields = [fields]
        if not isinstance(fields, (list, tuple)) or not fields:
            raise e.err("fields", f"must be a non-empty list of field paths, got {fields!r}")
        for f in fields:
            base = _field_type(t.type, f) if isinstance(f, str) else None
            if base not in ("float32", "float64"):
                raise e.err("fields", f"{f!r} is not a float field of {t.type}")
        kw["fields"] = tuple(fields)
    return [("topic", Fault(**kw))]


def parse(data: Any, source: str = "<faults>", node_names: Sequence[str] | None = None) -> FaultPlan:
    """Validate a fault file's content; FaultError (one line, naming the key) on any problem.

    ``node_names``: the graph's nodes, to check ``kill.node`` and ``producer`` (None: not checked).
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise FaultError(f"{source}: a fault file must be a mapping with 'faults' (and 'seed'), got {type(data).__name__}")
    bad = sorted(set(data) - FILE_KEYS)
    if bad:
        raise FaultError(f"{source}: {bad[0]}: unknown key (allowed: {', '.join(sorted(FILE_KEYS))})")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise FaultError(f"{source}: seed: must be an integer, got {seed!r}")
    entries = data.get("faults", []) or []
    if not isinstance(entries, list):
        raise FaultError(f"{source}: faults: must be a list of faults, got {type(entries).__name__}")
    plan = FaultPlan(seed=seed, source=source)
    for i, d in enumerate(entries):
        for what, obj in _parse_entry(source, i, d, node_names):
            if what == "topic":
                plan.topic_faults.append(obj)
            elif what == "kill":
                plan.kills.append(obj)
            else:
                if plan.satellites is not None:
                    raise FaultError(f"{source}: faults[{i}]: only one 'satellites' schedule per file")
                plan.satellites = obj
    plan.kills.sort(key=lambda k: k.at_s)
    return plan


def load(path_or_data: str | Path | dict, node_names: Sequence[str] | None = None) -> FaultPlan:
    """A fault file (path) or its content (dict) -> :class:`FaultPlan`."""
    if isinstance(path_or_data, dict):
        return parse(path_or_data, "<faults>", node_names)
    from mwcv_bringup.graph import read_yaml_file
    path, data = read_yaml_file(path_or_data, builtin_faults, FaultError, "fault file")
    return parse(data, str(path), node_names)


def builtin_faults(name: str) -> Path:
    """A fault file shipped in mwcv_bringup/config/faults (name without .yaml)."""
    import importlib.resources
    return Path(str(importlib.resources.files("mwcv_bringup").joinpath("config", "faults", f"{name}.yaml")))


# ----------------------------------------------------------------------------- the graph
def producers(topic: str) -> tuple[str, ...]:
    """Registry executables that publish ``topic`` (contract publisher column + stand-ins)."""
    t = C.BY_NAME[topic]
    own = tuple(p.strip() for p in t.publisher.split("/"))
    return own + EXTRA_PRODUCERS.get(topic, ())


def relay_name(topic: str) -> str:
    """``/imu/data`` -> ``faults/in/imu/data`` (relative, like the contract's ``rel``)."""
    return f"{RELAY_PREFIX}/{topic.lstrip('/')}"


def apply_to_graph(graph, plan: FaultPlan, node_name: str = "fault_injector") -> list[tuple[float, str, int]]:
    """Wire ``plan`` into ``graph`` (in place); returns the kill schedule (at_s, node, signal).

    * ``satellites`` -> every plant node's ``gnss_schedule_times_s`` / ``gnss_schedule_counts``;
    * relayed topics -> producer remap ``topic:=faults/in/topic`` and one ``fault_injector`` node
      (first in start order, required: without it the faulted topics stop).
    """
    from mwcv_bringup.graph import NodeSpec

    names = [n.name for n in graph.nodes]
    src = plan.source
    if plan.satellites is not None:
        plants = [n for n in graph.nodes if n.node == "plant"]
        if not plants:
            raise FaultError(f"{src}: satellites: the graph has no plant node to take the schedule")
        for n in plants:
            n.parameters["gnss_schedule_times_s"] = list(plan.satellites[0])
            n.parameters["gnss_schedule_counts"] = list(plan.satellites[1])
    for k in plan.kills:
        if k.node not in names:
            raise FaultError(f"{src}: faults[{k.index}].node: no node '{k.node}' in the graph (nodes: {', '.join(names)})")
    if plan.topic_faults:
        if node_name in names:
            raise FaultError(f"{src}: the graph already has a node named '{node_name}'")
        for topic in plan.topics:
            fs = [f for f in plan.topic_faults if f.topic == topic]
            named = {f.producer for f in fs if f.producer}
            if len(named) > 1:
                raise FaultError(f"{src}: faults[{fs[0].index}].producer: faults on {topic} name different producers {sorted(named)}")
            if named:
                prods = [graph.node(next(iter(named)))]
            else:
                prods = [n for n in graph.nodes if n.node in producers(topic)]
            if not prods:
                raise FaultError(f"{src}: faults[{fs[0].index}].topic: no node of the graph publishes {topic} "
                                 f"(publishers: {', '.join(producers(topic))}); name one with 'producer'")
            rel = topic.lstrip("/")
            for n in prods:
                if n.namespace.strip("/"):
                    raise FaultError(f"{src}: faults[{fs[0].index}].topic: producer '{n.name}' of {topic} is in "
                                     f"namespace '{n.namespace}' (only root-namespace producers can be relayed)")
                if n.remap.get(rel, rel) != rel or n.remap.get(topic, topic) != topic:
                    raise FaultError(f"{src}: faults[{fs[0].index}].topic: producer '{n.name}' already remaps {topic}")
                n.remap[rel] = relay_name(topic)
        graph.nodes.insert(0, NodeSpec(name=node_name, node="fault_injector", required=True,
                                       parameters={"plan": plan.relay_json()}))
    return [(k.at_s, k.node, k.signal) for k in plan.kills]


# ----------------------------------------------------------------------------- per message
@dataclass(frozen=True)
class Decision:
    """What the relay does with one message."""

    drop: bool = False
    freeze: bool = False  # publish the last passed message instead
    restamp: bool = False  # ... with this message's stamp written into it
    corrupt: tuple[tuple[str, float], ...] = ()  # (field path, value): NaN = set NaN, else add
    delay_ns: int = 0
    faults: tuple[int, ...] = ()  # indices of the faults that acted

    @property
    def passthrough(self) -> bool:
        return not (self.drop or self.freeze or self.corrupt or self.delay_ns)


PASS = Decision()


class TopicFaults:
    """The faults of one topic, with the decision function the relay calls per message."""

    def __init__(self, topic: str, faults: Iterable[Fault]) -> None:
        self.topic = topic
        self.faults = list(faults)
        order = {"drop": 0, "freeze": 1, "nan": 2, "spike": 3, "delay": 4}
        self.faults.sort(key=lambda f: order[f.kind])

    def decide(self, stamp_ns: int, rng: random.Random) -> Decision:
        """Decide for a message stamped ``stamp_ns``; draws from ``rng`` once per active probabilistic fault."""
        acted: list[int] = []
        freeze = restamp = False
        corrupt: list[tuple[str, float]] = []
        delay = 0
        for f in self.faults:
            if not f.active(stamp_ns):
                continue
            if f.probability < 1.0 and rng.random() >= f.probability:
                continue
            if f.kind == "drop":
                return Decision(drop=True, faults=(f.index,))
            acted.append(f.index)
            if f.kind == "freeze":
                freeze, restamp = True, restamp or f.restamp
            elif freeze:
                if f.kind == "delay":
                    delay = max(delay, f.delay_ns)
            elif f.kind == "nan":
                corrupt += [(p, math.nan) for p in f.fields]
            elif f.kind == "spike":
                sign = 1.0 if rng.random() < 0.5 else -1.0
                corrupt += [(p, sign * f.magnitude) for p in f.fields]
            elif f.kind == "delay":
                delay = max(delay, f.delay_ns)
        if not acted:
            return PASS
        return Decision(freeze=freeze, restamp=restamp, corrupt=tuple(corrupt), delay_ns=delay, faults=tuple(acted))


# ----------------------------------------------------------------------------- bytes and fields
_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


def header_stamp_ns(raw: bytes) -> int:
    """Header stamp of a serialized (CDR) message whose first field is std_msgs/Header."""
    s = (_STAMP if raw[1] & 1 else _STAMP_BE).unpack_from(raw, 4)
    return s[0] * NS + s[1]


def with_stamp(raw: bytes, stamp_ns: int) -> bytes:
    """``raw`` with its header stamp replaced (same length; frame_id and payload untouched)."""
    out = bytearray(raw)
    (_STAMP if raw[1] & 1 else _STAMP_BE).pack_into(out, 4, stamp_ns // NS, stamp_ns % NS)
    return bytes(out)


def apply_corruption(msg: Any, corrupt: Sequence[tuple[str, float]]) -> Any:
    """Apply a decision's corruption to a message object (rclpy or rosbags): in place, returned."""
    for path, value in corrupt:
        *parents, leaf = path.split(".")
        obj = msg
        for p in parents:
            obj = getattr(obj, p)
        setattr(obj, leaf, math.nan if math.isnan(value) else float(getattr(obj, leaf)) + value)
    return msg
