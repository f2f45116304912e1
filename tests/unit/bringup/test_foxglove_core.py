"""The Foxglove bridge's pure decisions (mwcv_bringup.nodes.foxglove_core): schemas, what a client may
publish, the subscription QoS, lazy subscription counting, topic discovery changes."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import get_types_from_msg

from mwcv_bringup.nodes import foxglove_core as core
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore


def test_schema_text_is_the_full_definition_of_every_contract_type():
    ts = typestore()
    for t in C.ALL_TOPICS:
        text = core.schema_text(t.type)
        parsed = get_types_from_msg(text, t.type)  # parses alone: every nested type is inside
        for name, fields in parsed.items():
            assert fields == ts.fielddefs[name], name  # the same fields as the .msg files/ROS


def test_schema_text_unknown_type_is_a_clear_error():
    try:
        core.schema_text("nope_msgs/msg/Nothing")
    except KeyError as exc:
        assert "nope_msgs/msg/Nothing" in exc.args[0]
    else:
        raise AssertionError("no error for an unknown type")


def test_full_type():
    assert core.full_type("geometry_msgs/PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert core.full_type("geometry_msgs/msg/PoseStamped") == "geometry_msgs/msg/PoseStamped"


@settings(max_examples=200, deadline=None)
@given(topic=st.one_of(st.sampled_from([t.name for t in C.ALL_TOPICS]), st.text(max_size=30)),
       encoding=st.one_of(st.sampled_from(["cdr", "json", "protobuf", ""]), st.text(max_size=8)),
       schema=st.one_of(st.none(), st.just(""), st.sampled_from([t.type for t in C.ALL_TOPICS]),
                        st.text(max_size=30)))
def test_only_goal_and_heading_ref_in_cdr_with_their_type_are_writable(topic, encoding, schema):
    why = core.check_client_channel(topic, encoding, schema)
    allowed = {"/goal_pose": "geometry_msgs/msg/PoseStamped", "/heading_ref": "mwcv_msgs/msg/HeadingReference"}
    ok = (topic in allowed and encoding == "cdr"
          and (not schema or schema in (allowed[topic], allowed[topic].replace("/msg/", "/"))))
    assert (why is None) == ok, (topic, encoding, schema, why)
    if why is not None:
        assert "\n" not in why and why


def test_subscription_qos_adapts_to_the_publishers():
    assert core.subscription_qos([(True, True)], "/x") == core.SubQos(True, True)
    assert core.subscription_qos([(True, True), (True, False)], "/x") == core.SubQos(True, False)
    assert core.subscription_qos([(True, False), (False, False)], "/x") == core.SubQos(False, False)
    # no publisher yet: the contract's class, else best effort volatile
    assert core.subscription_qos([], "/goal_pose") == core.SubQos(True, True)
    assert core.subscription_qos([], "/odometry/filtered") == core.SubQos(True, False)
    assert core.subscription_qos([], "/imu/data") == core.SubQos(False, False)
    assert core.subscription_qos([], "/tf") == core.SubQos(False, False)


@given(st.lists(st.tuples(st.sampled_from(["sub", "unsub"]), st.integers(0, 3), st.integers(0, 3)), max_size=60))
def test_dds_is_subscribed_exactly_while_a_client_subscribes(ops):
    s = core.Subscribers()
    model: dict[int, set[int]] = {}
    dds: set[int] = set()
    for op, client, chan in ops:
        if op == "sub":
            if s.add(client, chan):
                assert chan not in dds
                dds.add(chan)
            model.setdefault(chan, set()).add(client)
        else:
            if s.remove(client, chan):
                dds.discard(chan)
            model.get(chan, set()).discard(client)
        assert dds == {c for c, clients in model.items() if clients} == s.channels()


def test_topic_changes():
    adv = {"/a": "std_msgs/msg/String", "/b": "std_msgs/msg/Int32"}
    graph = {"/a": ["std_msgs/msg/String"], "/b": ["std_msgs/msg/Float64"], "/c": ["std_msgs/Bool", "x/msg/Y"],
             "/d": []}
    new, gone = core.topic_changes(adv, graph)
    assert new == {"/b": "std_msgs/msg/Float64", "/c": "std_msgs/msg/Bool"}
    assert sorted(gone) == ["/b"]
    new, gone = core.topic_changes(adv, {"/a": ["std_msgs/msg/String"]})
    assert new == {} and gone == ["/b"]


def test_url_and_port_file(tmp_path):
    assert core.url("127.0.0.1", 8765) == "ws://localhost:8765"
    assert core.wait_port_file(tmp_path / "none", 0.2) is None
    (tmp_path / "p").write_text("41234\n")
    assert core.wait_port_file(tmp_path / "p", 1.0) == 41234
    assert core.wait_port_file(tmp_path / "none", 5.0, alive=lambda: False) is None


def test_cli_flags_and_the_bridge_node_of_a_graph(tmp_path):
    from mwcv_bringup.cli import build_parser
    from mwcv_bringup.registry import NODES
    ns = build_parser().parse_args(["up", "heading_loop", "--foxglove", "--foxglove-port", "9001"])
    assert ns.foxglove and ns.foxglove_port == 9001
    ns = build_parser().parse_args(["replay", "bags/x", "--foxglove"])
    assert ns.foxglove and ns.foxglove_port == core.DEFAULT_PORT == 8765
    assert not build_parser().parse_args(["up"]).foxglove
    spec = core.bridge_node(9001, port_file=tmp_path / "p")
    assert spec.node == "foxglove" and "foxglove" in NODES and not spec.required
    assert spec.parameters == {"port": 9001, "address": "127.0.0.1", "port_file": str(tmp_path / "p")}
