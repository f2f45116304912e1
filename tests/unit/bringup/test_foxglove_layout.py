"""The shipped Foxglove layout (docs/foxglove/mwcv.json) is the generator's output and names only
topics and fields that exist: a typo in a message path would show an empty plot, silently."""
from __future__ import annotations

import json
import re
from pathlib import Path

from mwcv_bringup.nodes import foxglove_layout as L
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore

ROOT = Path(__file__).resolve().parents[3]
# not (yet) contract topics: the diagnostics aggregate (issue "frames") and the scripts' outputs
EXTRA = {"/diagnostics": "diagnostic_msgs/msg/DiagnosticArray", L.ERROR_TOPIC: None, L.LIMIT_TOPIC: None}
TOPIC_KEYS = {"value", "topicPath", "followTopic", "topicToRender", "poseTopic"}


def _strings(node, key=None):
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ("topics", "topicColors"):
                yield from ((k, t) for t in v)
            yield from _strings(v, k)
    elif isinstance(node, list):
        for v in node:
            yield from _strings(v, key)
    elif isinstance(node, str) and key in TOPIC_KEYS:
        yield key, node


def _check_path(path: str) -> None:
    known = {t.name: t.type for t in C.ALL_TOPICS} | EXTRA
    topic = max((t for t in known if path == t or path.startswith(t + ".")), key=len, default=None)
    assert topic is not None, f"{path}: no such topic"
    type_name = known[topic]
    if type_name is None or path == topic:
        return
    ts = typestore()
    for field in path[len(topic) + 1:].split("."):
        if field.startswith("@"):
            break  # FoxQL functions (@degrees, @rpy.yaw, ...) act on the value reached so far
        fields = dict(ts.fielddefs[type_name][1])
        assert field in fields, f"{path}: {type_name} has no field '{field}'"
        kind, sub = fields[field]
        type_name = sub if getattr(kind, "name", "") == "NAME" else None
        if type_name is None:
            break


def test_shipped_layout_is_the_generated_one():
    assert (ROOT / "docs/foxglove/mwcv.json").read_text() == L.layout_json(), \
        "regenerate: python -m mwcv_bringup.nodes.foxglove_layout docs/foxglove/mwcv.json"


def test_layout_names_only_existing_topics_and_fields():
    d = json.loads(L.layout_json())
    paths = [s for _k, s in _strings(d["content"])]
    assert len(paths) >= 15
    for p in paths:
        _check_path(p)
    for script in d["userScripts"].values():
        inputs = re.search(r"inputs = \[(.*?)\]", script["sourceCode"]).group(1)
        for t in re.findall(r'"([^"]+)"', inputs):
            assert t in C.BY_NAME, t
    # what the issue asks to see
    text = json.dumps(d)
    for t in ("/gps/fix", "/gps/filtered", "/heading_ref", "/wheel_cmd", "/localization/status", "/diagnostics",
              "/planner/markers", "ThreeDee", "Map"):
        assert t in text


def test_a_wrong_field_is_caught():
    import pytest
    with pytest.raises(AssertionError, match="no field"):
        _check_path("/heading_ref.heading_deg")
    with pytest.raises(AssertionError, match="no such topic"):
        _check_path("/headingref.heading_rad")
