"""The mwcv pytest plugin's own tests: examples that pass and fail (through pytester), teardown
after failure, parallel graphs isolated from each other, parameters, bags as fixtures."""
from __future__ import annotations

import math
import os
import textwrap

import pytest

from mwcv_bringup.testing import GraphTestError
from mwcv_msgs_py.bag import BagWriter, typestore

from .._graphs import heading_loop, yaw_deg

pytestmark = pytest.mark.integration

EXAMPLE = textwrap.dedent('''
    import math, os, json
    from mwcv_msgs_py.conv import quaternion_to_yaw

    GRAPH = {GRAPH!r}

    def yaw_deg(m):
        return math.degrees(quaternion_to_yaw(m.pose.pose.orientation))

    def test_heading_settles(mwcv_graph):
        g = mwcv_graph(GRAPH)
        g.publish_heading_ref(deg=10.0)
        g.wait_for("/ground_truth/odom", lambda m: abs(yaw_deg(m) - 10.0) < 0.5, timeout=10.0, clock="sim")

    def test_deliberately_failing(mwcv_graph):
        g = mwcv_graph(GRAPH)
        with open(os.environ["PIDS_FILE"], "w") as f:
            json.dump([g.pid(n) for n in g.orch.procs], f)
        g.wait_for("/ground_truth/odom", lambda m: yaw_deg(m) > 90.0, timeout=2.0,
                   description="heading above 90 deg")
''')


@pytest.mark.timeout(300 + 60)  # longer than the pytester run's own 240 s plus the checks
def test_passing_and_failing_examples_and_teardown_after_failure(pytester, tmp_path, monkeypatch):
    pids_file = tmp_path / "pids.json"
    monkeypatch.setenv("PIDS_FILE", str(pids_file))
    pytester.makepyfile(test_example=EXAMPLE.replace("{GRAPH!r}", repr(heading_loop(reference=False))))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:xdist", timeout=240)
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "/ground_truth/odom: expected heading above 90 deg within 2 s" in out
    assert "message(s) arrived in" in out and "none matched; last:" in out
    assert "mwcv node log: plant" in out and "holds at most 38.82 deg" in out  # the plant's log tail
    import json
    pids = json.loads(pids_file.read_text())
    assert len(pids) == 2
    for pid in pids:  # torn down although the test failed
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def _constant_reference_graph(value_deg: float) -> dict:
    return {"name": f"ref_{value_deg:g}", "nodes": [
        {"name": "heading_reference", "node": "heading_reference", "ready_topic": "/heading_ref",
         "parameters": {"step_times_s": [0.0], "step_values_deg": [value_deg], "rate_hz": 50.0}}]}


def test_parallel_graphs_do_not_see_each_other(mwcv_graph):
    a = mwcv_graph(_constant_reference_graph(11.0))
    b = mwcv_graph(_constant_reference_graph(-22.0))
    assert a.domain_id != b.domain_id
    a.wait_for("/heading_ref", timeout=5.0)
    b.wait_for("/heading_ref", timeout=5.0)
    for g in (a, b):  # a few dozen each (a count, not a wall-clock window: 50 Hz publishers slow under load)
        g.wait_for("/heading_ref", lambda _m, _g=g: len(_g.messages("/heading_ref")) >= 25, timeout=60.0,
                   description="25 messages")
    va = {round(math.degrees(m.heading_rad), 6) for m in a.messages("/heading_ref")}
    vb = {round(math.degrees(m.heading_rad), 6) for m in b.messages("/heading_ref")}
    assert va == {11.0} and vb == {-22.0}


def test_parameters_of_a_running_node(mwcv_graph):
    g = mwcv_graph(heading_loop(reference=False))
    assert g.get_param("heading_ctrl", "stale_timeout_s") == pytest.approx(0.2)
    assert g.set_param("heading_ctrl", "stale_timeout_s", 0.5) == (True, "")
    assert g.get_param("heading_ctrl", "stale_timeout_s") == pytest.approx(0.5)
    ok, reason = g.set_param("heading_ctrl", "stale_timeout_s", -1.0)
    assert not ok and "range" in reason.lower(), reason
    ok, reason = g.set_param("heading_ctrl", "rate_hz", 10.0)
    assert not ok and "read-only" in reason.lower().replace("read only", "read-only"), reason
    assert g.get_param("plant", "use_sim_time") is False and g.get_param("heading_ctrl", "use_sim_time") is True


def test_wait_for_reports_what_arrived(mwcv_graph):
    g = mwcv_graph(_constant_reference_graph(5.0))
    with pytest.raises(GraphTestError, match=r"/heading_ref: expected above 6 deg within 0.5 s; \d+ message"):
        g.wait_for("/heading_ref", lambda m: m.heading_rad > math.radians(6.0), timeout=0.5,
                   description="above 6 deg")
    # nobody publishes it: the message says that nothing arrived and what to look at (not the
    # "none matched; last: ..." of a topic that flows)
    with pytest.raises(GraphTestError, match=r"^/wheel_cmd: expected any message within 0\.5 s; 0 message\(s\) "
                                             r"arrived in [\d.]+ s wall \(is the publisher running and matched\? QoS\?\)"):
        g.wait_for("/wheel_cmd", timeout=0.5)


def test_history_of_an_unwatched_topic_raises_and_latest_waits_for_a_message(mwcv_graph):
    """The plugin's answers on a topic the test never asked for (ready topics are dropped once
    the graph is up): messages() and rate() raise saying how to watch it, instead of [] and 0.0;
    latest() watches it and waits for its first message; on a silent topic it raises."""
    g = mwcv_graph(_constant_reference_graph(7.0))
    for call in (lambda: g.messages("/heading_ref"), lambda: g.rate("/heading_ref")):
        with pytest.raises(GraphTestError, match=r"not watching /heading_ref.*call g\.topic\('/heading_ref'\) before"):
            call()
    m = g.latest("/heading_ref")  # not watched yet: waits for the first message
    assert m is not None and math.degrees(m.heading_rad) == pytest.approx(7.0)
    assert len(g.messages("/heading_ref")) >= 1  # watched from now on
    with pytest.raises(GraphTestError, match=r"/wheel_cmd: expected a first message \(latest\('/wheel_cmd'\)\) within 0\.5 s"):
        g.latest("/wheel_cmd", timeout=0.5)  # nobody publishes it


def _reference_bag(path, value_deg: float, seconds: float = 30.0) -> None:
    ts = typestore()
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    Ref = ts.types["mwcv_msgs/msg/HeadingReference"]
    with BagWriter(path) as w:
        w.add_topic("/heading_ref", "mwcv_msgs/msg/HeadingReference")
        for k in range(int(seconds * 20)):
            t_ns = 1_000_000_000 + k * 50_000_000
            w.write("/heading_ref", t_ns, Ref(header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                                                            frame_id="map"),
                                               heading_rad=math.radians(value_deg), yaw_rate_radps=0.0))


def test_bag_as_fixture_drives_the_loop(mwcv_graph, tmp_path):
    """A recorded heading reference replayed into plant + controllers (wall time) is tracked."""
    _reference_bag(tmp_path / "ref_bag", 12.0)
    graph = heading_loop(reference=False)
    graph["use_sim_time"] = False
    graph["nodes"][0]["parameters"]["publish_clock"] = False
    g = mwcv_graph(graph, replay=tmp_path / "ref_bag")
    g.wait_for("/ground_truth/odom", lambda m: abs(yaw_deg(m) - 12.0) < 0.5, timeout=15.0,
               description="heading within 0.5 deg of the replayed 12 deg")
    g.assert_alive("player", "plant", "heading_ctrl")
