"""mwcv_msgs_py.signals.end_process: a node process ends with its exit code and everything it
wrote (Python streams on a pipe, ``logging``, C stdio), without the interpreter's finalisation
(where a plant segfaulted after its ``main`` had returned: the decision in end_process)."""
import os
import subprocess
import sys
import textwrap

_CHILD = textwrap.dedent("""
    import ctypes, logging, sys
    from mwcv_msgs_py.signals import end_process

    class Finalised:
        def __del__(self):
            sys.stderr.write("finalisation ran\\n")

    KEEP = Finalised()  # a module global: only the interpreter's finalisation frees it
    logging.basicConfig(stream=sys.stderr, format="%(message)s")
    logging.getLogger("node").warning("logged before the end")
    print("printed before the end")          # a pipe: block-buffered, not yet written
    sys.stderr.write("stderr before the end")
    libc = ctypes.CDLL(None)
    libc.printf(b"c stdio before the end\\n")  # C stdio on a pipe: buffered too
    end_process(int(sys.argv[1]))
    print("after the end")
""")


#: buffered streams, as a node started without PYTHONUNBUFFERED has them (with it, Python makes C
#: stdio unbuffered too, and a missing flush would go unseen)
_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}


def _run(code: int, child: str = _CHILD) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", child, str(code)], capture_output=True, text=True,
                          timeout=60, env=_ENV)


def test_the_exit_code_and_everything_written_before_the_end_come_out():
    for code in (0, 2, 7):
        r = _run(code)
        assert r.returncode == code, r
        assert "printed before the end" in r.stdout and "c stdio before the end" in r.stdout, r.stdout
        assert "logged before the end" in r.stderr and "stderr before the end" in r.stderr, r.stderr
        assert "after the end" not in r.stdout


def test_the_interpreters_finalisation_does_not_run():
    r = _run(0)
    assert r.returncode == 0 and "finalisation ran" not in r.stderr, r
    # the same child ended by sys.exit does run it: the check above is not vacuous
    r2 = _run(0, _CHILD.replace("end_process(int(sys.argv[1]))", "sys.exit(0)"))
    assert r2.returncode == 0 and "finalisation ran" in r2.stderr, r2
