"""The test plugin's pure parts: its one exit-code policy at shutdown
(mwcv_bringup.testing.check_exit_codes) and the handle's answers on watched and unwatched
topics, with a stand-in probe (the same answers over DDS: tests/integration/plugin/test_plugin.py)."""
import signal
from types import SimpleNamespace

import pytest

from mwcv_bringup.nodes.probe import TopicLog
from mwcv_bringup.testing import RCLPY_SIGINT_RACE, GraphHandle, GraphTestError, check_exit_codes

RACE_LOG = ("# start 1: python -m mwcv_bringup.cli node plant\n[INFO] up\nTraceback (most recent call last):\n"
            f"  ...take_message\nTypeError: {RCLPY_SIGINT_RACE}\n")
CLEAN_LOG = "# start 1: python -m mwcv_bringup.cli node plant\n[INFO] up\n"


def test_zero_passes_and_a_bare_exit_1_fails():
    assert check_exit_codes({"plant": [0], "ctrl": [0]}, {}) == []
    problems = check_exit_codes({"plant": [1]}, {"plant": CLEAN_LOG})
    assert len(problems) == 1 and problems[0].startswith("plant: exit code 1 at start 1")
    assert check_exit_codes({"plant": [1]}) != []  # no log: no proof of the race
    assert check_exit_codes({"plant": [2]}, {"plant": RACE_LOG}) != []  # the race exits 1, nothing else


def test_exit_1_with_the_rclpy_race_in_that_start_s_log_passes():
    assert check_exit_codes({"plant": [1]}, {"plant": RACE_LOG}) == []
    # the race in the first start's output does not excuse an exit 1 of the second
    two = RACE_LOG + CLEAN_LOG
    assert check_exit_codes({"plant": [-9, 1]}, {"plant": two}, killed={"plant": signal.SIGKILL}) != []
    assert check_exit_codes({"plant": [-9, 1]}, {"plant": CLEAN_LOG + RACE_LOG.replace("# start 1", "# start 2")},
                            killed={"plant": signal.SIGKILL}) == []


def test_killed_nodes_first_code_is_the_signal():
    assert check_exit_codes({"ctrl": [-9, 0]}, {}, killed={"ctrl": signal.SIGKILL}) == []
    assert check_exit_codes({"ctrl": [-9]}, {}, killed={"ctrl": signal.SIGKILL}) == []  # not respawned
    assert "expected -9" in check_exit_codes({"ctrl": [0]}, {}, killed={"ctrl": signal.SIGKILL})[0]
    assert check_exit_codes({"ctrl": [-9]}, {}) != []  # a kill the test did not announce
    assert "not in the graph" in check_exit_codes({"a": [0]}, {}, killed={"b": signal.SIGKILL})[0]
    assert "no exit code" in check_exit_codes({"a": []}, {})[0]


class _Probe:
    """Stands in for mwcv_bringup.probe.Probe: watch() makes a TopicLog the test fills."""

    def __init__(self):
        self.logs, self.t = {}, 100.0

    def watch(self, name, type_name=None, qos=None, lazy=False):
        return self.logs.setdefault(name, TopicLog(name, type_name or "std_msgs/msg/String", 100_000))

    def now_s(self):
        return self.t


def _handle():
    probe = _Probe()
    orch = SimpleNamespace(monitor=probe, graph=SimpleNamespace(use_sim_time=True), domain_id=0, run_dir=None,
                           failed=False, _poll_processes=lambda: None, procs={})
    return GraphHandle(orch), probe


def test_a_run_s_failure_message_carries_the_offending_node_s_log_tail(tmp_path):
    """A CI run's tmp folders are gone when the failure is read (issue 18's ctrl_scenario -9):
    the message itself holds the log tail of each node that broke the policy, not of the others."""
    from mwcv_bringup.testing import assert_run_exit_codes
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "ctrl_scenario.log").write_text("# start 1: x\n" + "".join(f"line {i}\n" for i in range(100))
                                            + "Thread 0x1 (most recent call first):\n  File x, line 1 in run\n")
    (logs / "plant.log").write_text("# start 1: x\nplant was fine\n")
    with pytest.raises(GraphTestError) as e:
        assert_run_exit_codes({"plant": [0], "ctrl_scenario": [-9]}, tmp_path)
    msg = str(e.value)
    assert "ctrl_scenario: exit code -9" in msg and "most recent call first" in msg and "line 99" in msg
    assert "line 10\n" not in msg and "plant was fine" not in msg  # the last 40 lines, the offender's only


def test_history_needs_the_topic_watched_first():
    g, probe = _handle()
    probe.watch("/x").add(1.0, "orchestrator's")  # watched by the orchestrator, not by the test
    for call in (g.messages, g.rate):
        with pytest.raises(GraphTestError, match=r"not watching /x.*call g\.topic\('/x'\)"):
            call("/x")
    log = g.topic("/x")
    assert g.messages("/x") == ["orchestrator's"]
    for k in range(1, 51):  # 50 Hz on the probe's clock for one second
        log.add(1.0 + k / 50.0, k)
    assert g.rate("/x", window=0.5) == pytest.approx(50.0)
    assert g.latest("/x") == 50


def test_latest_on_an_unwatched_topic_waits_for_a_message_and_raises_on_silence():
    g, probe = _handle()
    with pytest.raises(GraphTestError, match=r"/y: expected a first message .* within 0.2 s; 0 message"):
        g.latest("/y", timeout=0.2)
    g2, probe2 = _handle()
    probe2.watch("/z").add(1.0, "old")  # already there: latest() does not wait for a newer one
    assert g2.latest("/z") == "old"


def test_an_xdist_worker_leads_a_session_of_its_own_and_the_switch_keeps_it_in_pytests(pytester, tmp_path):
    """Under autogroup scheduling a session is the unit the kernel shares CPU by (the plugin's
    ``own_session``): a worker that stayed in pytest's session would share one session's CPU with
    every other worker while each node it starts has a session's share of its own."""
    import json
    out = tmp_path / "sid.json"
    pytester.makepyfile(test_sid=(
        "import json, os\n"
        "def test_sid():\n"
        f"    open({str(out)!r}, 'w').write(json.dumps([os.getsid(0) == os.getpid(), "
        "os.getsid(0) == os.getsid(os.getppid())]))\n"))
    for switch, own in ((None, True), ("0", False)):
        if switch is not None:
            pytester._monkeypatch.setenv("MWCV_TEST_SESSION", switch)
        result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-n", "1", timeout=120)
        result.assert_outcomes(passed=1)
        # a session leader of its own, or still in its controller's session
        assert json.loads(out.read_text()) == [own, not own], switch
