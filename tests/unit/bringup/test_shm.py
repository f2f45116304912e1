"""mwcv_bringup.launch.shm: a node's own Fast DDS segments from /proc/<pid>/maps, and removing
only those nobody holds (not the machine-wide `fastdds shm clean`, which also removed the
unlocked segment of a participant starting in another run)."""
import subprocess
import sys
import textwrap

import pytest

from mwcv_bringup.launch import shm


@pytest.fixture
def shm_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(shm, "SHM_DIR", tmp_path)
    return tmp_path


def _holder(seg, lock):
    """A process that maps ``seg`` and holds the flock of ``lock`` (as a live participant does)."""
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import fcntl, mmap, os, sys
        f = open({str(seg)!r}, "r+b"); m = mmap.mmap(f.fileno(), 4096)
        fd = os.open({str(lock)!r}, os.O_RDWR); fcntl.flock(fd, fcntl.LOCK_EX)
        print("ready", flush=True); sys.stdin.readline()
    """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _files(d, name):
    seg, lock = d / name, d / (name + "_el")
    seg.write_bytes(b"\0" * 4096)
    lock.write_bytes(b"")
    return seg, lock


def test_a_live_nodes_segment_is_found_and_kept_a_dead_ones_removed(shm_dir):
    live_seg, live_lock = _files(shm_dir, "fastrtps_0123456789abcdef")
    dead_seg, dead_lock = _files(shm_dir, "fastrtps_fedcba9876543210")
    port = shm_dir / "fastrtps_port7411"
    port.write_bytes(b"\0" * 4096)
    p = _holder(live_seg, live_lock)
    try:
        assert p.stdout.readline().strip() == "ready"
        assert shm.segments_of(p.pid) == {str(live_seg)}  # its mapped segment; not ports, not locks
        removed, held = shm.remove_unheld({str(live_seg), str(dead_seg)})
        assert (removed, held) == (1, 1)
        assert live_seg.exists() and live_lock.exists()  # held: a live participant's, kept
        assert not dead_seg.exists() and not dead_lock.exists()
        assert port.exists()  # never touched: ports are shared, Fast DDS checks them itself
    finally:
        p.stdin.write("\n")
        p.stdin.flush()
        p.wait(timeout=30)
    assert shm.remove_unheld({str(live_seg)}) == (1, 0)  # its holder ended: now it goes
    assert not live_seg.exists() and not live_lock.exists()


def test_a_process_that_is_gone_has_no_segments():
    p = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    assert shm.segments_of(int(p.stdout)) == set()


def test_no_code_path_runs_the_machine_wide_clean():
    """Every cleanup is per run (remove_unheld of the killed process's own segments): the
    orchestrator's and the executor benchmark's (bench/executor.py called the global
    ``fastdds shm clean`` through orchestrator.clean_shm until issue 18's flake pass)."""
    from pathlib import Path

    import mwcv_bringup
    root = Path(mwcv_bringup.__file__).parent.parent
    offenders = [str(f.relative_to(root)) for f in root.rglob("*.py")
                 if any(s in f.read_text(errors="replace") for s in ('"shm", "clean"', "clean_shm("))]
    assert not offenders, f"machine-wide Fast DDS shm clean called from {offenders}"
