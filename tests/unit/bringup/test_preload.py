"""A node forked by the preloading zygote (mwcv_bringup.launch.preload) behaves for the
orchestrator exactly as a Popen'd one: every test runs both ways (``preload`` on and off) on the
same stand-in processes and asserts the same observable facts (exit codes, respawns, log lines,
signals, process group, environment, CPU accounting), plus the fact that tells the two paths
apart (the child's parent: the zygote, or this process), so a preload run that silently fell
back to Popen fails too."""
import json
import re
import os
import resource
import signal
import sys
import textwrap
import time

import pytest

from mwcv_bringup.graph import Graph, NodeSpec
from mwcv_bringup.launch.orchestrator import Orchestrator
from mwcv_bringup.launch.preload import forkable, forked_cpu_s

STAND_IN = textwrap.dedent("""
    import ctypes, faulthandler, json, os, signal, sys, time
    mode = sys.argv[1]
    if mode == "exit3":
        print("bye", flush=True)
        sys.exit(3)
    if mode == "raise":
        raise RuntimeError("stand-in failed on purpose")
    if mode == "threads":
        from rclpy.impl.implementation_singleton import rclpy_implementation  # loads LTTng-UST
        print("TASKS %d" % len(os.listdir("/proc/self/task")), flush=True)
        sys.exit(0)
    if mode == "participant":  # a DDS participant (rclpy's default context), then wait
        import rclpy
        rclpy.init()
        node = rclpy.create_node("stand_in")
        print("PARTICIPANT", flush=True)
        while True:
            time.sleep(0.05)
    if mode == "burn":
        t0 = time.process_time()
        while time.process_time() - t0 < float(sys.argv[2]):
            pass
        sys.exit(0)
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # as mwcv_msgs_py.signals does
    libc = ctypes.CDLL(None)
    libc.getenv.restype = ctypes.c_char_p
    print("FACTS " + json.dumps({
        "pid": os.getpid(), "ppid": os.getppid(), "pgid": os.getpgid(0), "sid": os.getsid(0),
        "env": os.environ.get("MWCV_TEST_VAR"), "c_env": (libc.getenv(b"MWCV_TEST_VAR") or b"").decode(),
        "domain": os.environ.get("ROS_DOMAIN_ID"), "cwd": os.getcwd(), "argv": sys.argv,
        "stdin": os.readlink("/proc/self/fd/0"), "main": __name__,
        "sigint": str(signal.getsignal(signal.SIGINT)), "sigterm_default": signal.getsignal(signal.SIGTERM) == signal.SIG_DFL}), flush=True)

    def waiting_for_signals():
        while True:
            time.sleep(0.05)

    waiting_for_signals()
""")


class _StandIns(Orchestrator):
    def command(self, spec):
        return [sys.executable, "-c", STAND_IN, *spec.args]


def _orch(tmp_path, preload, *specs, **kw):
    orch = _StandIns(Graph(name="t", nodes=list(specs)), tmp_path / "run", 7, echo=False, print_fn=lambda _s: None,
                     extra_env={"MWCV_TEST_VAR": "per-graph value"}, preload=preload, **kw)
    orch.log_dir.mkdir(parents=True)
    if preload:
        orch.start_zygote()
        assert orch.zygote is not None
    return orch


def _wait(cond, timeout=60.0, poll=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if poll:
            poll()
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError("timed out")


def _out(orch, p) -> str:
    """What the process wrote into its log (the orchestrator's ``# start`` lines, which hold the
    stand-in's source, left out)."""
    return re.sub(_start_re(orch, p), "", p.log_path.read_text())


def _start_re(orch, p) -> str:
    return r"# start \d+: " + re.escape(" ".join(orch.command(p.spec))) + r"( \[forked by the preload zygote, pid \d+\])?\n"


def _facts(orch, p) -> dict:
    _wait(lambda: "FACTS " in _out(orch, p))
    line = next(ln for ln in _out(orch, p).splitlines() if ln.startswith("FACTS "))
    return json.loads(line[len("FACTS "):])


def _check_path(orch, p, facts, preload):
    """The child's parent says which launcher ran it (a silent fallback to Popen fails here)."""
    if preload:
        assert facts["ppid"] == orch.zygote.proc.pid != os.getpid()
        assert re.match(_start_re(orch, p), p.log_path.read_text()).group(1)
    else:
        assert facts["ppid"] == os.getpid()
        assert re.match(_start_re(orch, p), p.log_path.read_text()).group(1) is None


@pytest.mark.parametrize("preload", [False, True], ids=["popen", "preload"])
def test_a_node_runs_in_its_own_session_with_the_graphs_environment(tmp_path, preload):
    orch = _orch(tmp_path, preload, NodeSpec(name="a", node="stand_in", args=["facts"]))
    p = orch.procs["a"]
    orch._spawn(p)
    f = _facts(orch, p)
    _check_path(orch, p, f, preload)
    assert f["pid"] == p.popen.pid == f["pgid"] == f["sid"]  # own session and process group
    assert f["env"] == f["c_env"] == "per-graph value"  # os.environ and the C environment
    assert f["domain"] == "7" and f["cwd"] == os.getcwd() and f["stdin"] == "/dev/null"
    assert f["argv"] == ["-c", "facts"] and f["main"] == "__main__"
    assert "default_int_handler" in f["sigint"] and f["sigterm_default"]
    os.killpg(p.popen.pid, signal.SIGTERM)  # the group, as the shutdown sends it
    _wait(lambda: p.record_exit() is not None)
    assert p.exit_codes == [-signal.SIGTERM]
    orch.shutdown()


@pytest.mark.parametrize("preload", [False, True], ids=["popen", "preload"])
def test_exit_codes_respawns_and_the_log_are_the_same(tmp_path, preload):
    orch = _orch(tmp_path, preload,
                 NodeSpec(name="quits", node="stand_in", args=["exit3"], respawn=True, max_respawns=1,
                          respawn_delay_s=0.05),
                 NodeSpec(name="fails", node="stand_in", args=["raise"]))
    for p in orch.procs.values():
        orch._spawn(p)
    quits, fails = orch.procs["quits"], orch.procs["fails"]
    _wait(lambda: len(quits.exit_codes) == 2 and fails.exit_codes, poll=orch._poll_processes)
    assert quits.exit_codes == [3, 3] and quits.starts == 2  # respawned once, then left
    assert fails.exit_codes == [1]  # an uncaught exception: exit code 1, its traceback in the log
    text = quits.log_path.read_text()
    assert [ln.split(":")[0] for ln in text.splitlines() if ln.startswith("# start")] == ["# start 1", "# start 2"]
    assert _out(orch, quits).splitlines() == ["bye", "bye"]
    ftext = _out(orch, fails)
    assert "Traceback (most recent call last)" in ftext and "RuntimeError: stand-in failed on purpose" in ftext
    assert orch.shutdown() == {"quits": [3, 3], "fails": [1]}


@pytest.mark.parametrize("preload", [False, True], ids=["popen", "preload"])
def test_a_killed_node_reports_the_signal_and_dumps_stacks_on_sigusr1(tmp_path, preload):
    orch = _orch(tmp_path, preload, NodeSpec(name="a", node="stand_in", args=["facts"]),
                 NodeSpec(name="b", node="stand_in", args=["facts"]))
    for p in orch.procs.values():
        orch._spawn(p)
    a, b = orch.procs["a"], orch.procs["b"]
    _check_path(orch, a, _facts(orch, a), preload)
    _facts(orch, b)
    os.kill(a.popen.pid, signal.SIGUSR1)
    _wait(lambda: "waiting_for_signals" in _out(orch, a))
    assert "most recent call first" in _out(orch, a) and a.alive  # a dump, not an exit
    orch.kill_node("b", signal.SIGKILL)
    _wait(lambda: b.record_exit() is not None)
    assert b.exit_codes == [-signal.SIGKILL] and a.alive
    # the shutdown's SIGINT: an unhandled KeyboardInterrupt, which the interpreter ends with SIGINT
    assert orch.shutdown() == {"a": [-signal.SIGINT], "b": [-signal.SIGKILL]}


@pytest.mark.parametrize("preload", [False, True], ids=["popen", "preload"])
def test_a_nodes_cpu_is_counted_once_it_has_exited(tmp_path, preload):
    """``--cpu-table`` counts a test's children by RUSAGE_CHILDREN plus what the zygote reports
    of its forked ones (``forked_cpu_s``: the shared zygote is waited for only at exit): a
    node's CPU must be in that sum once it has exited, either way."""
    def total():
        c = resource.getrusage(resource.RUSAGE_CHILDREN)
        return c.ru_utime + c.ru_stime + forked_cpu_s()
    orch = _orch(tmp_path, preload, NodeSpec(name="burn", node="stand_in", args=["burn", "0.4"]))
    before = total()
    orch._spawn(orch.procs["burn"])
    _wait(lambda: orch.procs["burn"].record_exit() is not None)
    orch.shutdown()
    assert orch.procs["burn"].exit_codes == [0]
    assert 0.4 <= total() - before < 5.0


@pytest.mark.parametrize("preload", [False, True], ids=["popen", "preload"])
def test_the_cli_runs_the_same_in_a_fork(tmp_path, preload):
    """The real command line (``-m mwcv_bringup.cli node ...``) through both launchers: an
    unknown node's one-line error and exit code 2."""

    class Cli(Orchestrator):
        def command(self, spec):
            return [sys.executable, "-m", "mwcv_bringup.cli", "node", "no_such_node", "--ros-args"]

    orch = Cli(Graph(name="t", nodes=[NodeSpec(name="n", node="heading_reference")]), tmp_path / "run", 7,
               echo=False, print_fn=lambda _s: None, preload=preload)
    orch.log_dir.mkdir(parents=True)
    if preload:
        orch.start_zygote()
    p = orch.procs["n"]
    orch._spawn(p)
    _wait(lambda: p.record_exit() is not None)
    assert orch.shutdown() == {"n": [2]}
    assert "error: unknown node 'no_such_node'; known nodes:" in p.log_path.read_text()
    assert ("[forked by the preload zygote" in p.log_path.read_text()) == preload


THREADS_CODE = ("import os; from rclpy.impl.implementation_singleton import rclpy_implementation; "
                "print(len(os.listdir('/proc/self/task')))")


@pytest.mark.parametrize("preload", [False, True], ids=["popen", "preload"])
def test_a_node_has_the_threads_a_fresh_process_has(tmp_path, preload):
    """The zygote has rclpy's implementation loaded (a graph of ROS node kinds), whose LTTng-UST
    starts listener threads at load: a fork copies none, so the child must start its own (the
    library's fork hooks) to be the process a fresh start makes."""
    import subprocess
    fresh = int(subprocess.run([sys.executable, "-c", THREADS_CODE], capture_output=True, text=True,
                               check=True).stdout)
    orch = _orch(tmp_path, preload, NodeSpec(name="t", node="heading_reference", args=["threads"]))
    p = orch.procs["t"]
    orch._spawn(p)
    _wait(lambda: p.record_exit() is not None)
    orch.shutdown()
    assert p.exit_codes == [0] and f"TASKS {fresh}" in _out(orch, p).splitlines(), (fresh, _out(orch, p))
    assert (re.match(_start_re(orch, p), p.log_path.read_text()).group(1) is not None) == preload


def _dds_state(pid: int) -> dict:
    """What a DDS participant leaves in a process: sockets (Fast DDS's UDP ones besides anything
    else), Fast DDS shared-memory segments mapped, threads."""
    fds = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
    maps = open(f"/proc/{pid}/maps").read()
    return {"sockets": sum(f.startswith("socket:") for f in fds), "shm": "/dev/shm/fastrtps" in maps,
            "threads": len(os.listdir(f"/proc/{pid}/task")), "lttng": "liblttng-ust" in maps}


def test_the_zygote_holds_no_dds_participant_while_its_children_do(tmp_path):
    """Issue 18 (suite13): a node forked from a process that already had a participant (its
    threads, sockets and shared-memory ports copied half-alive) would be a fork effect on DDS
    readers. The zygote has rclpy and Fast DDS loaded but never initialises them: with a forked
    child's participant up, the zygote holds its control socket alone, maps no Fast DDS segment
    and runs no thread but LTTng-UST's two listeners; the child has the participant's sockets
    and segments (so the check sees a participant where there is one)."""
    orch = _orch(tmp_path, True, NodeSpec(name="a", node="stand_in", args=["participant"]))
    p = orch.procs["a"]
    orch._spawn(p)
    _wait(lambda: "PARTICIPANT" in _out(orch, p))
    child, zygote = _dds_state(p.popen.pid), _dds_state(orch.zygote.proc.pid)
    assert child["sockets"] >= 2 and child["shm"], child
    assert zygote == {"sockets": 1, "shm": False, "threads": 3 if zygote["lttng"] else 1, "lttng": zygote["lttng"]}
    assert len(orch.shutdown()["a"]) == 1


def test_a_fork_gets_the_environment_it_is_given_not_the_zygotes(tmp_path):
    """The zygote's own environment is the one it was started with; each child's is the one its
    request carries (os.environ and the C environment: what rcl's getenv reads)."""
    orch = _orch(tmp_path, True, NodeSpec(name="a", node="stand_in", args=["facts"]))
    p = orch.procs["a"]
    p.log_path = orch.log_dir / "a.log"
    child = orch.zygote.spawn(orch.command(p.spec), {**orch.env, "MWCV_TEST_VAR": "this child's"})
    out = b""
    while b"FACTS " not in out or not out.endswith(b"\n"):
        out += child.stdout.read1(65536)
    f = json.loads(out.decode().split("FACTS ", 1)[1].splitlines()[0])
    assert f["env"] == f["c_env"] == "this child's" and f["ppid"] == orch.zygote.proc.pid
    os.kill(child.pid, signal.SIGKILL)
    assert child.wait(30) == -signal.SIGKILL
    orch.shutdown()


def test_only_plain_interpreter_commands_are_forked():
    assert forkable([sys.executable, "-m", "mwcv_bringup.cli", "node", "plant"])
    assert forkable([sys.executable, "-c", "pass"])
    assert not forkable(["ip", "netns", "exec", "h1", sys.executable, "-m", "mwcv_bringup.cli"])
    assert not forkable([sys.executable, "-X", "importtime", "-m", "x"])
    assert not forkable(["/usr/bin/other-python", "-m", "x"])


def test_the_zygote_is_waited_for_when_the_session_ends_so_its_childrens_cpu_is_counted(pytester):
    """The plugin ends the process's zygote at the end of the session (before an xdist worker
    reports that it has finished, which the controller may follow with a SIGKILL): by
    ``pytest_unconfigure`` the forked child's CPU is in RUSAGE_CHILDREN. Left to atexit (after
    unconfigure), it would not be there yet."""
    pytester.makepyfile(test_burn=textwrap.dedent(f"""
        import os, sys
        from mwcv_bringup.launch.preload import Zygote

        def test_burn(tmp_path):
            z = Zygote.shared(["json"], dict(os.environ), tmp_path / "zygote.log")
            child = z.spawn([sys.executable, "-c", {STAND_IN!r}, "burn", "1.5"], dict(os.environ))
            assert child.wait(60) == 0 and child.cpu_s >= 1.5
    """))
    pytester.makeconftest(textwrap.dedent("""
        import resource

        def pytest_unconfigure(config):
            c = resource.getrusage(resource.RUSAGE_CHILDREN)
            print("CHILDREN_CPU %.3f" % (c.ru_utime + c.ru_stime))
    """))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:xdist", "-s", timeout=120)
    result.assert_outcomes(passed=1)
    cpu = [float(line.split()[1]) for line in result.outlines if line.startswith("CHILDREN_CPU")]
    assert cpu and cpu[0] >= 1.5, result.outlines[-20:]
