"""The mwcv command line: verbs present, bag info on good and bad bags."""
from __future__ import annotations

import json

import pytest

from mwcv_bringup.cli import build_parser, main
from mwcv_msgs_py.bag import BagWriter, typestore


def test_verbs_registered():
    sub = next(a for a in build_parser()._actions if a.dest == "verb")
    assert {"up", "node", "record", "bag"} <= set(sub.choices)


def _small_bag(path):
    ts = typestore()
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Ref = ts.types["mwcv_msgs/msg/HeadingReference"]
    with BagWriter(path) as w:
        w.add_topic("/heading_ref", "mwcv_msgs/msg/HeadingReference")
        for k in range(11):
            w.write("/heading_ref", 1_000_000_000 + k * 100_000_000,
                    Ref(header=Header(stamp=Time(sec=1, nanosec=k), frame_id="map"), heading_rad=0.1 * k,
                        yaw_rate_radps=0.0))


def test_bag_info_reports_topics_counts_rates(tmp_path, capsys):
    _small_bag(tmp_path / "b")
    assert main(["bag", "info", str(tmp_path / "b"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    t = info["topics"]["/heading_ref"]
    assert t["count"] == 11 and abs(t["rate_hz"] - 10.0) < 1e-6
    assert abs(info["duration_s"] - 1.0) < 1e-9


def test_bag_info_on_missing_or_truncated_bag_is_a_clear_error(tmp_path, capsys):
    assert main(["bag", "info", str(tmp_path / "nope")]) == 1
    assert "does not exist" in capsys.readouterr().err
    _small_bag(tmp_path / "b")
    mcap = next((tmp_path / "b").glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    assert main(["bag", "info", str(tmp_path / "b")]) == 1
    assert "error" in capsys.readouterr().err


def test_bench_harness_reports_ratios(tmp_path):
    import json

    from mwcv_bringup.bench import markdown, run_benches
    out = tmp_path / "report.json"
    rep = run_benches(only=["control.cores"], quick=True, out=out, log=lambda _s: None)
    res = json.loads(out.read_text())["results"]["control.cores"]
    assert res["pid_step_us"] > 0 and res["ratio_pid_step_us"] > 0
    # the ratio is the figure over the calibration unit measured in the same run
    assert abs(res["ratio_pid_step_us"] - res["pid_step_us"] * 1e-6 / rep["calibration"]["seconds"]) < 1e-9
    assert "| control.cores | pid_step_us |" in markdown(rep)


def test_up_set_overrides_a_node_parameter_with_its_ros_type():
    from mwcv_bringup.graph import GraphError, load_graph
    from mwcv_bringup.launch.up import apply_override
    g = load_graph("mission")
    apply_override(g, "plant.gnss_pr_correlated_sigma_m=2")
    assert g.node("plant").parameters["gnss_pr_correlated_sigma_m"] == 2.0
    assert isinstance(g.node("plant").parameters["gnss_pr_correlated_sigma_m"], float)
    apply_override(g, "planner.initial_goal=[60, 5, 0]")
    assert g.node("planner").parameters["initial_goal"] == [60.0, 5.0, 0.0]
    apply_override(g, "heading_ctrl.controller=pid")
    assert g.node("heading_ctrl").parameters["controller"] == "pid"
    for bad, match in (("plant.no_such=1", "no parameter"), ("nobody.x=1", "no node"), ("plant=1", "NODE.PARAM")):
        with pytest.raises(GraphError, match=match):
            apply_override(g, bad)
