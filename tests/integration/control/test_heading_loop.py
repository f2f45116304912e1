"""The plant and the heading controllers as real processes over DDS, through the orchestrator,
written with the project's pytest plugin (fixtures ``mwcv_graph`` / ``mwcv_domain``)."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mwcv_bringup.launch.report import heading_metrics, load_heading_series
from mwcv_bringup.launch.shm import mapped_files, segments_of
from mwcv_bringup.testing import GraphTestError, assert_run_exit_codes
from mwcv_msgs_py.bag import bag_info

from .._graphs import heading_loop, yaw_deg

pytestmark = pytest.mark.integration
RECORD = ["/heading_ref", "/wheel_cmd", "/ground_truth/odom"]


def _assert_gone(pids) -> None:
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_heading_settles_on_reference_within_limit(mwcv_graph):
    g = mwcv_graph(heading_loop(reference=False), record=RECORD)
    g.sleep(1.0)
    assert abs(yaw_deg(g.latest("/ground_truth/odom"))) < 0.05  # no reference yet: no motion
    g.publish_heading_ref(deg=10.0)
    g.wait_for("/ground_truth/odom", lambda m: abs(yaw_deg(m) - 10.0) < 0.5, timeout=10.0, clock="sim",
               description="heading within 0.5 deg of 10 deg")
    # held: every heading stamped from 1 sim s after the settling on stays within 0.5 deg. Waited
    # on evidence: until the best-effort probe has caught 101 such headings (at least 1 sim s of
    # the plant's 100 Hz; a fixed 3 s window caught only 64 of its 200 in a run beside three other
    # integration tests at load 21), at most 30 sim s
    def stamp(m):
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

    t_hold = g.now() + 1.0
    for _ in range(60):
        tail = [yaw_deg(m) for m in g.messages("/ground_truth/odom") if stamp(m) > t_hold]
        if len(tail) > 100:
            break
        g.sleep(0.5)
    assert len(tail) > 100, f"the probe caught only {len(tail)} headings in 30 sim s"
    assert np.abs(np.array(tail) - 10.0).max() < 0.5, "heading did not stay on the reference"
    # 100 Hz of sim time, from the plant's own stamps (the probe's receipt rate would depend on
    # the load): on the 10 ms grid, and mostly consecutive (the probe is best effort)
    st = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in g.messages("/ground_truth/odom")])
    d = np.diff(st)
    assert len(d) > 100 and np.all(d > 0) and np.all(d % 10_000_000 == 0) and np.median(d) == 10_000_000
    pids = [g.pid(n) for n in g.orch.procs]
    g.assert_exit_codes()
    _assert_gone(pids)
    m = heading_metrics(load_heading_series(g.run_dir / "bag"), limit=3.0)
    assert m["commands_within_limit"] and m["max_abs_command"] > 2.9  # the step does saturate


REFERENCE_ONLY = {"name": "rec_ready", "nodes": [
    {"name": "heading_reference", "node": "heading_reference", "parameters": {"step_values_deg": [4.0]},
     "required": True, "ready_topic": "/heading_ref"}]}


def test_the_graph_is_up_only_once_the_bag_has_each_ready_topic(mwcv_graph):
    """The recorder is part of the readiness (issue 18: the graph was "up" while the recorder's
    subscriptions matched 2 s later, and the bag missed the step the test then published): it
    reports ready (``/recorder/_ready``) only once the first message of each ready topic of the
    graph it records is in its bag, and the graph is up only then."""
    g = mwcv_graph(REFERENCE_ONLY, record=["/heading_ref"])
    rec = g.orch.procs["recorder"]
    assert rec.spec.ready_topic == "/recorder/_ready" and rec.ready
    assert rec.spec.parameters["ready_topics"] == ["/heading_ref"]
    deadline = time.monotonic() + 30.0  # its log reaches the file through the orchestrator's pipe
    while "ready after" not in g.log("recorder") and time.monotonic() < deadline:
        time.sleep(0.1)
    log = g.log("recorder")
    # the evidence, in order: the first /heading_ref taken into the bag, then the readiness
    assert 0 <= log.index("/heading_ref: first message received") < log.index("ready after"), log[-2000:]
    g.assert_exit_codes()
    # a ready topic that never flows: the recorder never reports ready, so the graph never comes
    # up (the old orchestrator, with no ready topic for the recorder, called this graph up at once)
    with pytest.raises(GraphTestError, match=r"recorder \(no message on /recorder/_ready\)"):
        mwcv_graph(REFERENCE_ONLY, record=["/heading_ref", "/nobody/publishes"], ready_timeout=8.0,
                   parameters={"recorder": {"ready_topics": ["/heading_ref", "/nobody/publishes"]}})


def test_respawned_controller_recovers_the_loop(mwcv_graph):
    g = mwcv_graph(heading_loop(ctrl_respawn=True, ctrl_required=False, reference=False))
    g.publish_heading_ref(deg=10.0)
    g.wait_for("/ground_truth/odom", lambda m: abs(yaw_deg(m) - 10.0) < 0.5, timeout=10.0, clock="sim")
    first = g.pid("heading_ctrl")
    g.kill("heading_ctrl", signal.SIGKILL)
    deadline = time.monotonic() + 30.0
    while g.orch.procs["heading_ctrl"].starts < 2 and time.monotonic() < deadline:
        g.check_required()
        time.sleep(0.05)
    assert g.pid("heading_ctrl") != first
    g.wait_for("/wheel_cmd", lambda m: m.status == 0 or m.status == 1, timeout=30.0,
               description="a non-stale command from the respawned controller")
    g.publish_heading_ref(deg=-8.0)
    g.wait_for("/ground_truth/odom", lambda m: abs(yaw_deg(m) + 8.0) < 0.5, timeout=10.0, clock="sim",
               description="heading within 0.5 deg of -8 deg after the respawn")
    codes = g.assert_exit_codes(killed={"heading_ctrl": signal.SIGKILL})
    assert len(codes["heading_ctrl"]) == 2  # killed once, respawned once


def test_required_node_death_ends_run_with_clear_reason_and_finalised_bag(mwcv_graph):
    from mwcv_bringup.testing import NodeDied
    g = mwcv_graph(heading_loop(duration_s=60.0), record=RECORD)
    g.sleep(1.0)
    segments = sorted(segments_of(g.pid("plant")))
    # the leak check below needs something to check: on one host (fastdds.xml) Fast DDS maps
    # its shared-memory segments; none found means the check would pass without looking
    assert segments and all(Path(f).exists() for f in segments), \
        f"the plant maps no Fast DDS shared-memory segment ({sorted(mapped_files(g.pid('plant')))}): nothing to check"
    pids = [g.pid(n) for n in g.orch.procs]
    g.kill("plant", signal.SIGKILL)
    with pytest.raises(NodeDied, match="required node 'plant' exited with code -9"):
        g.sleep(10.0, clock="wall")
    g.assert_exit_codes(killed={"plant": signal.SIGKILL})
    _assert_gone(pids)
    left = [f for f in segments if Path(f).exists()]
    assert not left, f"shared-memory segments of the killed plant left behind: {left}"
    info = bag_info(g.run_dir / "bag")  # finalised: metadata written, readable
    assert info["topics"]["/ground_truth/odom"]["count"] > 0


def _mwcv(*args) -> list[str]:
    return [sys.executable, "-m", "mwcv_bringup.cli", *args]


def test_mwcv_up_leaves_bag_plot_and_summary(tmp_path, mwcv_domain):
    run = tmp_path / "run"
    r = subprocess.run(_mwcv("up", "heading_loop", "--duration", "6", "--rate", "2", "--domain", str(mwcv_domain),
                             "--run-dir", str(run), "--quiet"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for f in ("summary.txt", "plot.png", "run.json", "bag/metadata.yaml", "logs/plant.log"):
        assert (run / f).exists(), f
    summary = (run / "summary.txt").read_text()
    assert "tracking_rms_deg" in summary and "commands_within_limit     : True" in summary
    assert "all 4 nodes up" in r.stdout
    info = bag_info(run / "bag")
    run_info = json.loads((run / "run.json").read_text())
    # the run ended on its duration (exact), and the bag, whose recorder is stopped last, holds
    # its end: the sim time past 6 s less 1 sim s (100 truth samples at 100 Hz, best effort, of
    # which the recorder needs one). No upper bound: the ordered shutdown runs on at 2x sim time,
    # so how far past 6 s the bag goes is the machine's load (was: 5 < duration < 8 s)
    assert run_info["stop_reason"] == "scenario finished (6 sim s)", run_info["stop_reason"]
    assert info["end_ns"] >= 5.0e9, info["end_ns"]
    assert_run_exit_codes(run_info["exit_codes"], run)


def test_mwcv_up_stops_cleanly_on_sigint(tmp_path, mwcv_domain):
    run = tmp_path / "run"
    proc = subprocess.Popen(_mwcv("up", "heading_loop", "--duration", "0", "--domain", str(mwcv_domain), "--run-dir", str(run)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            lines.append(line)
            if "all 4 nodes up" in line or time.monotonic() > deadline:
                break
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        # a guard, not a speed check: the ordered stop (up to 3 x 5 s) plus plot and summary on a
        # loaded machine
        out, _ = proc.communicate(timeout=120)
        lines.append(out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = "".join(lines)
    assert proc.returncode == 0, text[-3000:]
    assert "SIGINT received" in text
    assert (run / "bag" / "metadata.yaml").exists()
    assert (run / "summary.txt").exists()
    assert_run_exit_codes(json.loads((run / "run.json").read_text())["exit_codes"], run)
    pids = [int(x) for x in re.findall(r"started \w+ \(pid (\d+)", text)]
    assert len(pids) == 4
    _assert_gone(pids)
