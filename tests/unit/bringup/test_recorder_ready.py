"""The recorder is part of a graph's readiness (issue 18: a graph was "up" while its bag did not
listen yet, and a test's bag missed the saturation it asserted): the orchestrator gives every
recorder a ready topic and the ready topics of the graph it records (recorder_readiness), with
the recorder's own selection rule (recorder.records)."""
from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.launch.orchestrator import recorder_readiness
from mwcv_bringup.nodes.recorder import READY_TYPE, records


def _graph(rec_params: dict, *, extra=(), rec_ready=None) -> Graph:
    nodes = [NodeSpec(name="plant", node="plant", ready_topic="/ground_truth/odom"),
             NodeSpec(name="heading_ctrl", node="heading_ctrl", ready_topic="/wheel_cmd"),
             NodeSpec(name="fusion", node="fusion", ready_topic="/localization/status"),
             NodeSpec(name="planner", node="planner"),  # no ready topic: nothing to wait for
             *extra,
             NodeSpec(name="recorder", node="recorder", parameters=dict(rec_params), ready_topic=rec_ready)]
    return Graph(name="g", nodes=nodes)


def test_a_recorder_waits_for_the_ready_topics_it_records():
    g = _graph({"topics": ["/heading_ref", "/wheel_cmd", "/ground_truth/odom"], "output": "bag"})
    added = recorder_readiness(g)
    rec = g.node("recorder")
    # the old orchestrator left the recorder without a ready topic: the graph was up before the bag listened
    assert rec.ready_topic == "/recorder/_ready" and added == {"/recorder/_ready": READY_TYPE}
    assert rec.parameters["ready_topics"] == ["/ground_truth/odom", "/wheel_cmd"]  # not /heading_ref: no node declares it
    assert recorder_readiness(g) == {}  # idempotent: a recorder that has a ready topic is left alone
    assert rec.parameters["ready_topics"] == ["/ground_truth/odom", "/wheel_cmd"]


def test_every_ready_topic_under_all_and_the_selection_rules():
    g = _graph({"topics": ["all"], "exclude": "^/wheel"})
    recorder_readiness(g)
    assert g.node("recorder").parameters["ready_topics"] == ["/ground_truth/odom", "/localization/status"]
    g = _graph({"regex": "^/local", "topics": ["ground_truth/odom"]})  # relative names as the node takes them
    recorder_readiness(g)
    assert g.node("recorder").parameters["ready_topics"] == ["/ground_truth/odom", "/localization/status"]
    g = _graph({"topics": ["/gps/fix"]})  # records no ready topic: ready once built and subscribed
    recorder_readiness(g)
    assert g.node("recorder").parameters["ready_topics"] == [""]


def test_given_ready_settings_are_kept_and_namespaced_recorders_get_their_own_topic():
    g = _graph({"topics": ["/wheel_cmd"]}, rec_ready="/my/ready")
    assert recorder_readiness(g) == {}
    assert g.node("recorder").ready_topic == "/my/ready" and "ready_topics" not in g.node("recorder").parameters
    g = _graph({"topics": ["/wheel_cmd"], "ready_topics": ["/ground_truth/odom"]},
               extra=[NodeSpec(name="recorder", node="recorder", namespace="v2", parameters={"topics": ["all"]})])
    added = recorder_readiness(g)
    assert added == {"/recorder/_ready": READY_TYPE, "/v2/recorder/_ready": READY_TYPE}
    assert g.nodes[-1].parameters["ready_topics"] == ["/ground_truth/odom"]  # given: kept
    assert g.nodes[-2].parameters["ready_topics"] == ["/ground_truth/odom", "/localization/status", "/wheel_cmd"]


def test_records_is_the_recorders_rule():
    assert records({"topics": ["/a"]}, "/a") and not records({"topics": ["/a"]}, "/b")
    assert records({}, "/anything")  # nothing selected: everything, as the node does
    assert records({"all": True}, "/x") and not records({"all": True}, "/_hidden/x")
    assert records({"topics": ["/_hidden/x"]}, "/_hidden/x")  # a listed hidden topic is recorded
    assert not records({"topics": ["all"], "exclude": "x$"}, "/x")
    assert records({"regex": "^/gps"}, "/gps/fix") and not records({"regex": "^/gps"}, "/imu/data")
