"""The fusion core's compiled kernels (issue 18, fourth pass): one source of the arithmetic, run
either as plain Python or compiled by numba.

A *kernel* is a plain function of the core (the IMU step with the covariance step when it is
due, ``ins.imu_step``; the scalar update and the attitude reset; fifth pass: one NHC row's
whole update, ``constraints.nhc_update``; the standstill detector's statistics,
``standstill.standstill_tests``; the 20 Hz output, ``outputs.output_arrays``; ...) written on
floats, tuples of floats and float64 arrays in the subset of Python numba compiles; it is
marked with :func:`kernel` and stays an ordinary function the core calls as it is.
:func:`compiled` returns the numba version of the same function (``@njit(cache=True)``; the
kernels it calls, listed in ``calls``, compiled the same way), so the arithmetic is written once.
Two *primitives* have a compiled *twin* (``kernel(twin=...)``) because their Python form calls
what numba cannot compile: the Cholesky test ``eskf.spd_ok`` (scipy's wrapper of LAPACK's
``potrf``; the twin: ``np.linalg.cholesky``, the same ``potrf``) and the window statistic
``standstill.window_scatter`` (numpy's reductions; the twin writes numpy's summation orders out,
tested equal bit for bit).

Decisions (measured 2026-12-18, docs/fusion.md "A fourth pass"):

* **Who compiles.** ``mwcv fuse`` (:func:`~..offline.fuse_bag`: ``wanted(True)``, on unless
  ``MWCV_FUSION_JIT=0``) runs the compiled kernels; every other caller of
  :func:`~.factory.make_fusion` (``jit=None``: ``wanted(False)``), the fusion node among them,
  runs the Python ones unless asked (``MWCV_FUSION_JIT=1``): with a warm cache, importing numba and
  loading the kernels cost ~0.55 s of CPU at a node start (0.2 s + 0.35 s), the limit of what
  an integration test's node start may add, and a cold cache (a fresh clone, any edit of a
  kernel's file) 15-16 s of compile at load 8, minutes under heavy load, inside the start of
  a node a test waits for; the integration tests start dozens of fusion nodes.
* **Cache.** ``cache=True``: the machine code goes next to the source in ``__pycache__``
  (numba falls back to a per-user directory when that is not writable, and ``NUMBA_CACHE_DIR``
  overrides both); numba recompiles when a kernel's source file changes, and
  :func:`_check_dependencies` when the file of a kernel it calls does. The first
  ``mwcv fuse`` after a change compiles (15-16 s of CPU, once);
  ``tools/bootstrap.sh`` warms it (:func:`~.factory.warm_kernels`).
* **Without numba** (not installed, or ``MWCV_FUSION_JIT=0``): :func:`wanted` says False and
  :func:`pick` gives the Python function: the same results, the speed of the Python path.
"""
from __future__ import annotations

import os
import types
import warnings
from typing import Callable

ENV = "MWCV_FUSION_JIT"

_compiled: dict[Callable, Callable] = {}
_calls: dict[Callable, tuple] = {}
_twins: dict[Callable, Callable] = {}


def kernel(calls: tuple = (), twin: Callable | None = None) -> Callable:
    """Mark a function as a kernel that :func:`compiled` can compile; ``calls``: the kernels it
    calls (compiled with it). The function itself is returned unchanged (the Python path).

    ``twin``: for a *primitive* only (one LAPACK call whose Python form goes through scipy's
    wrapper, which numba cannot compile: :func:`~.eskf.spd_ok`), the function numba compiles
    in its place; both ask the same LAPACK routine the same question."""
    def mark(fn: Callable) -> Callable:
        _calls[fn] = tuple(calls)
        if twin is not None:
            _twins[fn] = twin
        return fn
    return mark


def wanted(default: bool) -> bool:
    """Whether to run the compiled kernels: ``MWCV_FUSION_JIT`` (``0``/``1``) overrides
    ``default``; False when numba is not importable."""
    env = os.environ.get(ENV, "").strip()
    if env not in ("", "0", "1"):
        raise ValueError(f"{ENV} must be 0 or 1, got {env!r}")
    on = default if env == "" else env == "1"
    if not on:
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def compiled(fn: Callable) -> Callable:
    """The numba-compiled version of the kernel ``fn`` (``njit(cache=True)``); compiled lazily at
    its first call (or loaded from the cache)."""
    if fn in _compiled:
        return _compiled[fn]
    import numba

    src = _twins.get(fn, fn)
    glb = dict(src.__globals__)
    for callee in _calls[fn]:  # the kernels it calls: their compiled versions under their names
        glb[callee.__name__] = compiled(callee)
    f = types.FunctionType(src.__code__, glb, fn.__name__, src.__defaults__, src.__closure__)
    f.__qualname__, f.__module__, f.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
    # the attitude reset multiplies column slices ('@' on non-contiguous arrays): numba's
    # performance hint at their compile is not for the user
    warnings.filterwarnings("ignore", category=numba.NumbaPerformanceWarning)
    nb = numba.njit(cache=True)(f)
    _check_dependencies(fn, nb)
    _compiled[fn] = nb
    return nb


def _sources(fn: Callable, seen: set | None = None) -> set:
    """The source files of ``fn`` and of every kernel it calls, transitively."""
    seen = set() if seen is None else seen
    seen.add(fn.__code__.co_filename)
    for callee in _calls.get(fn, ()):
        _sources(callee, seen)
    return seen


def _check_dependencies(fn: Callable, nb) -> None:
    """numba's cache of a kernel is keyed by its own file only: a cached kernel would keep the
    machine code of a callee in another file (``normal_gravity``, ``exp_so3_floats``) after that
    file changed. A stamp of every file it depends on (mtime, size) is kept beside the cache;
    when it differs, the kernel's cache index is flushed, so it compiles again."""
    try:
        stamp = repr(sorted((f, os.stat(f).st_mtime_ns, os.stat(f).st_size)
                            for f in _sources(fn)))
        path = os.path.join(nb._cache._cache_path, f"{fn.__module__}.{fn.__qualname__}.deps")
        try:
            with open(path) as fh:
                old = fh.read()
        except OSError:
            old = None
        if old != stamp:
            nb._cache.flush()
            with open(path, "w") as fh:
                fh.write(stamp)
    except (AttributeError, OSError):  # numba's internals moved, or a read-only cache
        pass


def pick(fn: Callable, jit: bool) -> Callable:
    """``compiled(fn)`` when ``jit``, else ``fn``."""
    return compiled(fn) if jit else fn


__all__ = ["ENV", "kernel", "wanted", "compiled", "pick"]
