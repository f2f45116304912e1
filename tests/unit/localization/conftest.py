"""Fixtures shared by the localization unit tests."""
from __future__ import annotations

import fcntl
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def compiled_kernels() -> None:
    """The fusion core's numba kernels compiled once for all the suite's workers.

    Decision (issue 18, utest13): the kernels cache next to the source (core/jit.py), and
    ``make test`` finds them compiled (``tools/bootstrap.sh`` runs ``warm_kernels``). A cold
    cache (a clone tested without the bootstrap, any edit of a kernel's file) had every xdist
    worker that ran a compiled test compile the same kernels at once: 32.9 + 41.6 + 39.1 CPU s
    of compile on three workers of ``pytest -n 3`` over the five compiled files, against ~40 s
    compiled once, and the two longest of those tests over pytest's 300 s timeout at load 8-15
    (docs/testing.md, "utest13"). A test that runs compiled kernels asks for this fixture: each
    worker runs ``warm_kernels`` under an exclusive lock beside the cache, so the first one
    compiles and the others wait for it and load the machine code from the cache (~0.5 s). With
    the cache warm it is that load only, which the test's own first call would pay anyway."""
    from mwcv_localization.core import factory, jit

    lock_path = Path(jit.__file__).resolve().parent / "__pycache__" / "warm_kernels.lock"
    try:
        lock_path.parent.mkdir(exist_ok=True)
        lock = open(lock_path, "a")
    except OSError:  # a read-only tree: numba caches per user, no lock to share
        factory.warm_kernels()
        return
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            factory.warm_kernels()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
