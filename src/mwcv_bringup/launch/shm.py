"""Fast DDS shared-memory segments of the nodes a run started: which ones a process maps, and
removing those of a SIGKILLed node once nobody holds them.

Decision (2026-12-18): the orchestrator used to run Fast DDS's own ``fastdds shm clean`` after a
node was SIGKILLed. That tool removes EVERY segment and port in /dev/shm whose lock it can take,
machine-wide, and a participant that is starting in another run (it creates its segment file,
then its ``_el`` lock file, then locks it) has an unlocked segment for a moment. Two fresh-clone
``make test`` runs at ``-n 3`` failed the same test the same way: a fusion node that started
while another worker's kill test cleaned up never received a message (60 s, no output, an
empty log). Now each node's own segments are read from ``/proc/<pid>/maps`` while it lives, and
after a SIGKILL only those are removed, each only if its lock is free (the same test the Fast DDS
tool makes). Ports (``fastrtps_port*``) are shared by every participant of a domain and are left
to Fast DDS, which checks a port's health when it opens it.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path

SHM_DIR = Path("/dev/shm")


def mapped_files(pid: int, missing_ok: bool = True) -> set[str]:
    """Every Fast DDS shared-memory file (segments, ports, locks) process ``pid`` has mapped: the
    one reading of ``/proc/<pid>/maps`` the orchestrator and the tests share (a process that
    uses no shared-memory transport maps none). A process that is gone (or not ours to read)
    maps nothing, unless ``missing_ok`` is false (then the OSError is raised)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        if not missing_ok:
            raise
        return set()
    prefix = str(SHM_DIR) + "/fastrtps_"
    return {f for line in maps.splitlines() if (f := line.rsplit(" ", 1)[-1]).startswith(prefix)}


def segments_of(pid: int) -> set[str]:
    """The Fast DDS segment files (not ports, not lock files) process ``pid`` has mapped."""
    return {f for f in mapped_files(pid) if not (name := f.rsplit("/", 1)[-1]).startswith("fastrtps_port")
            and not name.endswith(("_el", "_sl"))}


def _locked(path: str) -> bool:
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def remove_unheld(segments) -> tuple[int, int]:
    """Remove each segment file and its ``_el`` lock file when no live process holds the lock.
    Returns (removed, still held)."""
    removed = held = 0
    for seg in sorted(segments):
        lock = seg + "_el"
        if _locked(lock):
            held += 1
            continue
        gone = False
        for f in (seg, lock):
            try:
                os.unlink(f)
                gone = True
            except FileNotFoundError:
                pass
        removed += gone
    return removed, held
