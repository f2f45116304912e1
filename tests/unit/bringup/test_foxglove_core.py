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


# An explicit alphabet instead of st.text()'s full Unicode: drawing from all of Unicode makes
# hypothesis build its character map (unicode_data/, ~7-12 s per worker on a fresh clone without
# .hypothesis/), and so does st.text(alphabet=...) in hypothesis 6.175 (its from_characters_args
# checks the categories against the map), hence lists of sampled characters, joined. What check_client_channel must handle is all here: the ASCII of the real names
# (near misses such as '/goal_posE', 'cdR'), the C0/C1 controls and DEL, the line breaks
# str.splitlines() knows (\n \r \v \f \x1c-\x1e \x85 \u2028 \u2029: a refusal must stay one
# line), two-, three- and four-byte UTF-8 (astral: emoji, U+10000, U+10FFFF), a combining mark,
# zero-width and bidi controls, a noncharacter and a lone surrogate (a Python str may hold one
# even though it cannot be encoded).
_ALPHABET = ("".join(chr(c) for c in range(0x20, 0x7F))
             + "".join(chr(c) for c in range(0x00, 0x20)) + "\x7f\x80\x85\x9f\xa0"
             + "\u2028\u2029\u200b\u200e\u202e\ufeff\ufffd\uffff\ud800"
             + "éßΩяअ中\u0301" + "\U00010000\U0001F600\U0010FFFF")


def _text(max_size: int):
    return st.lists(st.sampled_from(_ALPHABET), max_size=max_size).map("".join)




@settings(max_examples=200, deadline=None)
@given(topic=st.one_of(st.sampled_from([t.name for t in C.ALL_TOPICS]), _text(30)),
       encoding=st.one_of(st.sampled_from(["cdr", "json", "protobuf", ""]), _text(8)),
       schema=st.one_of(st.none(), st.just(""), st.sampled_from([t.type for t in C.ALL_TOPICS]), _text(30)))
def test_only_goal_and_heading_ref_in_cdr_with_their_type_are_writable(topic, encoding, schema):
    why = core.check_client_channel(topic, encoding, schema)
    allowed = {"/goal_pose": "geometry_msgs/msg/PoseStamped", "/heading_ref": "mwcv_msgs/msg/HeadingReference"}
    ok = (topic in allowed and encoding == "cdr"
          and (not schema or schema in (allowed[topic], allowed[topic].replace("/msg/", "/"))))
    assert (why is None) == ok, (topic, encoding, schema, why)
    if why is not None:  # one line whatever the client sent (the log and the status message)
        assert len(why.splitlines()) == 1 and why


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
