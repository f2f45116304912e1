"""launch.hang.arm_exit_dump: a process still alive after its run is done writes its threads'
stacks into the run folder; one that exits normally leaves no file (what `mwcv up` arms after
its report, issue 18 suite12: an `mwcv up` that did not exit left nothing that said where)."""
import subprocess
import sys
import textwrap


def _run(tmp_path, after: str) -> subprocess.CompletedProcess:
    code = textwrap.dedent(f"""
        import atexit, sys, time
        from pathlib import Path
        from mwcv_bringup.launch.hang import arm_exit_dump
        atexit.register(lambda: {after})  # an exit step of the process (a zygote's close, ...)
        arm_exit_dump(Path(sys.argv[1]), after_s=0.3)
    """)
    return subprocess.run([sys.executable, "-c", code, str(tmp_path / "exit_stacks.txt")], timeout=60)


def test_a_hang_at_exit_leaves_the_stacks(tmp_path):
    assert _run(tmp_path, "time.sleep(1.5)").returncode == 0
    text = (tmp_path / "exit_stacks.txt").read_text()
    assert "most recent call first" in text and "<lambda>" in text, text  # where it hung


def test_a_normal_exit_leaves_no_file(tmp_path):
    assert _run(tmp_path, "None").returncode == 0
    assert not (tmp_path / "exit_stacks.txt").exists()
