"""A preloading launcher: a "zygote" process that has the node modules imported forks each node.

Decision (issue 18 aim 4): every node used to be a fresh ``python -m mwcv_bringup.cli node NAME``
whose interpreter start and imports (numpy, scipy.linalg, rclpy, the node's package) were
0.2-0.6 CPU s of its 0.35-0.8 CPU s to readiness, paid ~157 times a suite run
(docs/testing.md, "What a node start costs"). One zygote per process (:meth:`Zygote.shared`:
a test worker's graphs, a ``mwcv up``, share it; ``python -m mwcv_bringup.launch.preload``,
started with its first graph's environment) imports the modules the orchestrator names (the
CLI and every registered node kind's module), and then only forks: each child is a node
process that finds its imports done. The zygote creates no rclpy context, no thread and no
DDS participant (checked before it serves: a fork copies only the forking thread, and a
participant's threads and sockets do not survive one), so a child starts like a fresh process
from ``python -m mwcv_bringup.cli`` on.

Why not the standard library's ``multiprocessing`` forkserver: its children are reaped by a
server that is never waited for, with their CPU reported nowhere (``--cpu-table`` needs it);
a child runs inside multiprocessing's bootstrap (``os._exit`` after a target function: no
atexit, no interpreter finalisation, no ``-m``/``-c`` command line), and a per-child stdout and
environment need fd and state passing it does not offer. The zygote here is a child of the
process that started it, reaps its children with ``wait4`` and sends each one's exit code and
CPU back (:func:`forked_cpu_s`, which ``tests/conftest.py``'s ``--cpu-table`` adds to
``RUSAGE_CHILDREN``), and is waited for at exit (atexit), so its children's CPU also reaches
the parent's ``RUSAGE_CHILDREN`` (``/usr/bin/time``) in the end.

What a forked node gets, the same as a Popen'd one (tests/unit/bringup/test_preload.py):

* its own session and process group (``os.setsid``): ``os.killpg`` and SIGUSR1 reach it alone;
  SIGINT/SIGTERM at their defaults until the CLI installs its stop flag; PR_SET_PDEATHSIG
  (SIGTERM when the zygote ends; the zygote gets it when its parent's thread ends);
* stdin ``/dev/null``, stdout and stderr on a pipe of its own that the orchestrator's pump
  reads into its log (the write end is passed over the control socket, SCM_RIGHTS);
* its graph's environment (replaced after the fork: ``os.environ`` and the C environment; no
  node module reads the environment at import, checked), working directory, ``sys.argv`` and a
  fresh ``__main__`` (``runpy``) from the command line :meth:`Orchestrator.command` builds;
  numpy's legacy global RNG reseeded (the standard ``random`` reseeds itself at fork);
* the same exit as a Popen'd node: ``mwcv_bringup.cli`` ends a node process with
  :func:`mwcv_msgs_py.signals.end_process` once its node is closed (streams flushed, no
  interpreter finalisation); a command that returns instead leaves through ``sys.exit`` of this
  module's ``__main__`` (atexit, thread joins, C++ destructors run); its exit status as
  ``Popen.returncode`` gives it (negative signal number when killed).

Not the same: ``/proc/<pid>/cmdline`` is the zygote's (nothing here reads it: the hang report
reads status, stat, wchan and maps); the string hash seed is the zygote's; a node's exit is
learnt from the zygote a moment after it happens (no zombie holds the pid until the
orchestrator polls); C libraries that read the environment when loaded (OpenBLAS's thread
count) saw the zygote's. Nodes with a placement prefix (``ip netns exec``) keep Popen.
"""
from __future__ import annotations

import json
import os
import select
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

#: the largest request (argv + environment) one control packet carries
_PACKET = 1 << 20


# ------------------------------------------------------------------ the zygote (its own process)
def _serve(sock: socket.socket, modules: list[str]) -> tuple[dict, list[int]] | None:
    """Import ``modules``, then fork a child per request; returns in each child (its request and
    fds), and ``None`` in the zygote once the orchestrator closes the socket."""
    import importlib
    for name in modules:
        importlib.import_module(name)
    # a fork copies only the forking thread: a library that started one (a BLAS pool, a DDS
    # thread: not visible to `threading`) would leave its copy broken in every child. The one
    # library that does is LTTng-UST (ROS 2 tracetools, loaded with rclpy's implementation: two
    # listener threads waiting for a session daemon), made for it: its fork hooks (_Lttng) make
    # the child start its own, as liblttng-ust-fork.so does around fork().
    lttng = _Lttng.find()
    tasks = os.listdir("/proc/self/task")
    if len(tasks) != 1 + (lttng.threads if lttng else 0) or threading.active_count() != 1:
        raise RuntimeError(f"preload: {len(tasks)} threads after the imports of {modules}"
                           f"{' (LTTng-UST loaded)' if lttng else ''}: not forking")
    import gc
    gc.freeze()  # what the imports made stays out of every collection: a child's GC does not touch (copy) those pages
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # only to wake the select (set_wakeup_fd)
    signal.set_wakeup_fd(wake_w)
    sel = selectors.DefaultSelector()
    sel.register(sock, selectors.EVENT_READ)
    sel.register(wake_r, selectors.EVENT_READ)
    children: set[int] = set()
    try:
        while True:
            for key, _ in sel.select():
                if key.fileobj is sock:
                    data, fds, _flags, _addr = socket.recv_fds(sock, _PACKET, 4)
                    if not data:
                        return None  # the orchestrator is done (or gone)
                    req = json.loads(data)
                    sys.stdout.flush()
                    sys.stderr.flush()
                    pid = lttng.fork() if lttng else os.fork()
                    if pid == 0:
                        sel.close()
                        signal.set_wakeup_fd(-1)
                        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
                        os.close(wake_r)
                        os.close(wake_w)
                        sock.close()
                        return req, fds
                    children.add(pid)
                    for fd in fds:
                        os.close(fd)
                    sock.send(json.dumps({"pid": pid}).encode())
                else:
                    try:
                        while os.read(wake_r, 512):
                            pass
                    except BlockingIOError:
                        pass
            # reap after every event: a SIGCHLD may coincide with a request
            while children:
                try:
                    pid, status, ru = os.wait4(-1, os.WNOHANG)
                except ChildProcessError:
                    break
                if pid == 0:
                    break
                children.discard(pid)
                try:
                    sock.send(json.dumps({"exit": pid, "code": os.waitstatus_to_exitcode(status),
                                          "cpu_s": ru.ru_utime + ru.ru_stime}).encode())
                except OSError:  # the orchestrator is gone; any children left get PDEATHSIG
                    return None
    finally:
        sel.close()


_PR_SET_PDEATHSIG = 1


def child_preexec() -> None:
    """In a node's process before it runs (between fork and exec for a Popen'd one): a node
    never inherits an ignored SIGINT/SIGTERM (a shell's background job, nohup, a CI runner): until
    it installs its stop flag (mwcv_msgs_py.signals) the defaults apply; and it gets SIGTERM when
    its parent's thread that forked it ends."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    # PR_SET_PDEATHSIG fires when the *thread* that forked the child ends (prctl(2)), not only
    # the process: nodes are spawned (start, respawns in wait) from the thread that drives the
    # orchestrator, which must outlive them (every caller uses the main thread; so do pytest-xdist
    # 3.9 workers, checked when the escalation test's flake was diagnosed: not this, see there);
    # a forked node's parent is the zygote, single-threaded
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class _Lttng:
    """LTTng-UST's fork hooks (``ust_before_fork`` / ``ust_after_fork_parent`` /
    ``ust_after_fork_child``, 2.12; ``lttng_ust_*`` in 2.13): what liblttng-ust-fork.so calls
    around fork() so the child re-registers (its listener threads started anew) instead of
    holding the parent's thread handles."""

    threads = 2  # the global and the per-user session daemon listeners

    def __init__(self, lib, prefix: str) -> None:
        self.before = getattr(lib, prefix + "before_fork")
        self.parent = getattr(lib, prefix + "after_fork_parent")
        self.child = getattr(lib, prefix + "after_fork_child")

    @classmethod
    def find(cls) -> "_Lttng | None":
        import ctypes
        import re
        with open("/proc/self/maps") as f:
            paths = {m.group(0) for m in re.finditer(r"/\S*/liblttng-ust-(?!tracepoint)[^/\s]*\.so[.\d]*", f.read())}
        for path in sorted(paths):
            lib = ctypes.CDLL(path)
            for prefix in ("ust_", "lttng_ust_"):
                if hasattr(lib, prefix + "before_fork"):
                    return cls(lib, prefix)
        if paths:
            raise RuntimeError(f"preload: LTTng-UST loaded ({sorted(paths)}) without its fork hooks: not forking")
        return None

    def fork(self) -> int:
        import ctypes
        sigset = ctypes.create_string_buffer(256)  # a sigset_t (128 bytes on Linux), saved by before_fork
        self.before(sigset)
        try:
            pid = os.fork()
        except BaseException:
            self.parent(sigset)
            raise
        (self.child if pid == 0 else self.parent)(sigset)
        return pid


def _become_node(req: dict, fds: list[int]) -> int:
    """In the forked child: the process state a fresh ``python -m mwcv_bringup.cli ...`` has."""
    os.setsid()
    child_preexec()  # PR_SET_PDEATHSIG: its parent is the zygote
    # what a fresh interpreter does with a SIGINT at its default: raise KeyboardInterrupt
    signal.signal(signal.SIGINT, signal.default_int_handler)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(fds[0], 1)
    os.dup2(fds[0], 2)
    for fd in {devnull, *fds} - {0, 1, 2}:
        os.close(fd)
    os.environ.clear()
    os.environ.update(req["env"])
    os.chdir(req["cwd"])
    if "numpy" in sys.modules:  # np.random's legacy global state was seeded once, in the zygote
        sys.modules["numpy"].random.seed()
    return run_python_args(req["argv"])


def run_python_args(argv: list[str]) -> int:
    """Run ``python ARGV`` (``-m MODULE ARGS...`` or ``-c CODE ARGS...``) in this process as
    the interpreter would: a fresh ``__main__``, ``sys.argv`` as it sets it; a SystemExit or an
    exception leaves as it would (exit code, traceback)."""
    import runpy
    if argv[0] == "-m":
        sys.argv = [argv[1], *argv[2:]]  # run_module puts the module's file in argv[0]
        runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
    elif argv[0] == "-c":
        import types
        main_mod = types.ModuleType("__main__")
        sys.modules["__main__"] = main_mod
        sys.argv = ["-c", *argv[2:]]
        exec(compile(argv[1], "<string>", "exec"), main_mod.__dict__)
    else:
        raise ValueError(f"preload: cannot run python {argv[:1]} (only -m and -c)")
    return 0


def forkable(cmd: list[str]) -> bool:
    """Whether a command line is one the zygote can run: this interpreter with ``-m`` or ``-c``
    first (no interpreter options, no command prefix such as ``ip netns exec``)."""
    return len(cmd) >= 3 and cmd[0] == sys.executable and cmd[1] in ("-m", "-c")


def main(argv: list[str]) -> int:
    sock = socket.socket(fileno=int(argv[0]))
    got = _serve(sock, argv[1:])
    if got is None:
        return 0
    return _become_node(*got)


# ------------------------------------------------------------------ the orchestrator's side
class ZygoteError(RuntimeError):
    """The zygote died or did not answer (its log says why)."""


class Forked:
    """A forked node as the orchestrator sees it: the part of :class:`subprocess.Popen` it uses
    (``pid``, ``stdout``, ``returncode``, ``poll()``, ``wait()``)."""

    def __init__(self, zygote: "Zygote", pid: int, stdout) -> None:
        self.zygote = zygote
        self.pid = pid
        self.stdout = stdout
        self.returncode: int | None = None
        self.cpu_s: float | None = None  # user + sys CPU of the process, from the zygote's wait4
        self.args = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.zygote.drain()
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.returncode is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(f"forked node pid {self.pid}", timeout)
            self.zygote.drain(0.1 if left is None else min(0.1, left))
        return self.returncode


class Zygote:
    """The orchestrator's handle on its zygote: :meth:`spawn` forks a node, :meth:`close` ends it."""

    def __init__(self, proc: subprocess.Popen, sock: socket.socket, log_path: Path) -> None:
        self.proc = proc
        self.sock = sock
        self.log_path = log_path
        self.children: dict[int, Forked] = {}
        self.modules: list[str] = []
        self.is_shared = False
        self._lock = threading.RLock()
        self.dead = False
        self._readable = select.poll()  # drain(0)'s cheap look first (below)
        self._readable.register(sock, select.POLLIN)

    @classmethod
    def start(cls, modules: list[str], env: dict[str, str], log_path: Path,
              preexec_fn: Callable[[], None] | None = None) -> "Zygote":
        """Start a zygote (``env`` its environment) that imports ``modules`` and then serves."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        log = open(log_path, "ab", buffering=0)
        try:
            proc = subprocess.Popen([sys.executable, "-m", "mwcv_bringup.launch.preload", str(theirs.fileno()),
                                     *dict.fromkeys(modules)], pass_fds=(theirs.fileno(),), env=env,
                                    stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True, preexec_fn=preexec_fn)
        finally:
            theirs.close()
            log.close()
        z = cls(proc, ours, log_path)
        z.modules = list(modules)
        return z

    @classmethod
    def shared(cls, modules: list[str], env: dict[str, str], log_path: Path,
               preexec_fn: Callable[[], None] | None = None) -> "Zygote":
        """This process's zygote, started on first use (``env``, ``log_path``: the first caller's),
        or again if the last one died; every orchestrator of the process forks from it.

        Decision (issue 18, measured in docs/testing.md): one zygote per orchestrator paid its
        0.6-0.8 CPU s of imports per graph, and a test graph starts 2-3 nodes (135 starts in 57
        graphs): it saved 49 of the 86 CPU s the nodes took to readiness and spent ~40 of them
        again. One per process (a test worker, a ``mwcv up``) pays them once. Its environment at
        import time is its first graph's: what differs between graphs (ROS_DOMAIN_ID,
        ROS_LOG_DIR, a test's extra variables) is read by rcl and by our modules at run time
        (checked: no node module reads the environment at import), and each child gets its
        own graph's environment before it runs."""
        global _SHARED
        with _SHARED_LOCK:
            z = _SHARED
            if z is None or z.dead or z.proc.poll() is not None or not set(modules) <= set(z.modules):
                if z is not None:
                    z.close()
                import atexit
                z = _SHARED = cls.start(modules, env, log_path, preexec_fn)
                z.is_shared = True
                if not _SHARED_EXIT:
                    atexit.register(close_shared)
                    _SHARED_EXIT.append(True)
            return z

    def _handle(self, data: bytes) -> dict | None:
        global _forked_cpu_s
        if not data:
            self._died()
            return None
        msg = json.loads(data)
        if "exit" in msg:
            child = self.children.pop(msg["exit"], None)
            _forked_cpu_s += msg["cpu_s"]
            if child is not None:
                child.cpu_s = msg["cpu_s"]
                child.returncode = msg["code"]
        return msg

    def _died(self) -> None:
        """The zygote is gone: its children got SIGTERM (PR_SET_PDEATHSIG); their exit codes with it."""
        self.dead = True
        for child in self.children.values():
            while Path(f"/proc/{child.pid}").exists() and _state(child.pid) not in ("Z", "X", None):
                time.sleep(0.02)
            child.returncode = -signal.SIGTERM
        self.children.clear()

    def drain(self, timeout: float = 0.0) -> None:
        """Take the zygote's messages (exit codes) waiting on the socket, for up to ``timeout`` s."""
        with self._lock:
            if self.dead:
                return
            # Decision (issue 18, suite12): the orchestrator polls each forked node hundreds of
            # times a second while a test waits (Forked.poll); a poll(2) that finds nothing is
            # 1.7-1.9 us CPU where the settimeout + recv + BlockingIOError it spares are 5-6 us
            # (Popen's waitpid: 2-3 us). POLLHUP/POLLERR also wake it: recv then sees the end
            if timeout <= 0 and not self._readable.poll(0):
                return
            self.sock.settimeout(timeout if timeout > 0 else 0.0)
            try:
                while True:
                    self._handle(self.sock.recv(_PACKET))
                    if self.dead:
                        return
                    self.sock.settimeout(0.0)
            except (BlockingIOError, socket.timeout, InterruptedError):
                pass
            except OSError:
                self._died()

    def spawn(self, cmd: list[str], env: dict[str, str], cwd: str | None = None,
              reply_timeout_s: float = 120.0) -> Forked:
        """Fork a process running ``cmd`` (:func:`forkable`); its stdout+stderr on a new pipe.

        The first call waits for the zygote's imports (its reply comes once they are done)."""
        r, w = os.pipe()
        try:
            with self._lock:
                if self.dead:
                    raise ZygoteError("the zygote has exited")
                if not forkable(cmd):
                    raise ValueError(f"not a command the zygote runs: {cmd[:3]}")
                req = json.dumps({"argv": list(cmd[1:]), "env": dict(env), "cwd": cwd or os.getcwd()}).encode()
                socket.send_fds(self.sock, [req], [w])
                deadline = time.monotonic() + reply_timeout_s
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise ZygoteError(f"no answer from the zygote after {reply_timeout_s:g} s")
                    self.sock.settimeout(left)
                    try:
                        msg = self._handle(self.sock.recv(_PACKET))
                    except socket.timeout:
                        continue
                    except OSError as exc:
                        self._died()
                        raise ZygoteError(f"the zygote's socket failed: {exc}") from None
                    if msg is None:
                        raise ZygoteError("the zygote has exited")
                    if "pid" in msg:
                        child = Forked(self, msg["pid"], os.fdopen(r, "rb"))
                        r = None
                        self.children[child.pid] = child
                        return child
        except OSError as exc:
            raise ZygoteError(f"could not reach the zygote: {exc}") from None
        finally:
            os.close(w)
            if r is not None:
                os.close(r)

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def close(self, timeout_s: float = 5.0) -> int | None:
        """End the zygote (after the nodes: any still running get SIGTERM) and wait for it, so
        that its children's CPU is in this process's ``RUSAGE_CHILDREN``."""
        with self._lock:
            try:
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()
            self.dead = True
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


def _state(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


_SHARED: Zygote | None = None
_SHARED_LOCK = threading.Lock()
_SHARED_EXIT: list[bool] = []
_forked_cpu_s = 0.0


def close_shared() -> None:
    """End this process's shared zygote, if any, and wait for it (its children's CPU is then in
    ``RUSAGE_CHILDREN``); the next graph that needs one starts another. Also run at exit."""
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is not None:
            _SHARED.close()
            _SHARED = None


def forked_cpu_s() -> float:
    """User + sys CPU seconds of every forked child of this process's zygotes that has exited so
    far (what ``RUSAGE_CHILDREN`` holds for the Popen'd ones: the zygote reaps them, and a shared
    zygote is waited for only when the process exits)."""
    return _forked_cpu_s


def enabled(env: dict[str, str], default: bool) -> bool:
    """``MWCV_PRELOAD`` (1/0) of ``env``, else ``default``."""
    v = env.get("MWCV_PRELOAD", "").strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    return default


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
