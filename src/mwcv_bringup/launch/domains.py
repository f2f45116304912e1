"""ROS domain ids leased machine-wide, for every run that picks its own domain.

Decision: a run that chooses its domain (``mwcv up/replay --isolated``, the benchmarks, the test
plugin) leases the id with ``flock`` on one file per id (``/tmp/mwcv-domain-leases/<id>.lock``,
``MWCV_DOMAIN_LEASE_DIR``), so no two such runs on this machine ever share a domain. Until
2026-12-18 the CLI and the benchmarks hashed their pid into 1..101 without a lease while the test
plugin leased: a ``mwcv up mission --isolated`` started beside a ``make test`` landed in a test's
domain, its plant's IMU reached the test's fusion node (``input time jumped back, fusion reset``
51 times) and the test failed. A lease is held by an open file descriptor (not inherited by the
nodes a run starts: Python opens it non-inheritable), so it ends with the process, even a killed
one, and nothing goes stale. Each process keeps its :data:`LEASES_PER_PROCESS` newest leases.
"""
from __future__ import annotations

import collections
import os
from pathlib import Path

#: Domain ids leased: 1..232 (0 is the default domain; Fast DDS's port formula allows ids up to 232).
DOMAIN_RANGE = range(1, 233)
#: leases a process holds at once (a test or a bench entry uses one or two domains; older leases
#: are given back, by then the run that used them has stopped its processes)
LEASES_PER_PROCESS = 4
_leases: "collections.OrderedDict[int, int]" = collections.OrderedDict()  # domain id -> lock fd


def lease_dir() -> Path:
    d = Path(os.environ.get("MWCV_DOMAIN_LEASE_DIR", "/tmp/mwcv-domain-leases"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def lease_domain_id(start: int) -> int:
    """The first id of :data:`DOMAIN_RANGE` from ``start`` on (wrapping) that no other process on
    this machine holds, leased by this process. Raises RuntimeError when every id is held."""
    import fcntl
    ids = list(DOMAIN_RANGE)
    first = (start - ids[0]) % len(ids)
    d = lease_dir()
    for k in range(len(ids)):
        dom = ids[(first + k) % len(ids)]
        if dom in _leases:
            continue
        fd = os.open(d / f"{dom}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _leases[dom] = fd
        while len(_leases) > LEASES_PER_PROCESS:
            _old, ofd = _leases.popitem(last=False)
            os.close(ofd)  # closing the descriptor releases its lock
        return dom
    raise RuntimeError(f"every ROS domain id {ids[0]}..{ids[-1]} is leased by a run on this machine ({d})")
