"""The fusion core for a parameter set, and the topics it reads: one factory for the node, the
offline ``mwcv fuse`` and the test benches (issue 19: the node no longer takes it from the
offline tool)."""
from __future__ import annotations

from mwcv_msgs_py import contract as C

from .fusion import FusionCore, LooseFusion
from .jit import wanted
from .params import FusionParams

INPUT_TOPICS = (C.IMU.name, C.GPS_FIX.name, C.GPS_VEL.name, C.COMPASS.name, C.VEHICLE_SPEED.name)
RAW_INPUT_TOPICS = (C.IMU.name, C.COMPASS.name, C.GNSS_RAW.name,
                    C.VEHICLE_SPEED.name)  # modes on /gnss/raw


def make_fusion(params: FusionParams, jit: bool | None = None) -> FusionCore:
    """The core for ``params.mode``: LooseFusion on gps/fix for 'loose', else TightFusion on
    the raw epochs (loose_raw, tight, switching; core/tight.py).

    ``jit``: run the numba-compiled kernels (core/jit.py); None: only when
    ``MWCV_FUSION_JIT=1`` (the node's default: no numba import, no compile at its start);
    ``mwcv fuse`` passes ``jit.wanted(True)`` (on unless ``MWCV_FUSION_JIT=0``)."""
    if jit is None:
        jit = wanted(False)
    if params.mode == "loose":
        return LooseFusion(params, jit=jit)
    from .tight import TightFusion  # imported on demand: the loose mode never needs the raw models

    return TightFusion(params, jit=jit)


def input_topics(params: FusionParams) -> tuple[str, ...]:
    return INPUT_TOPICS if params.mode == "loose" else RAW_INPUT_TOPICS


def warm_kernels() -> float:
    """Compile the fusion core's kernels into numba's on-disk cache (or load them from it) by
    running a compiled core over a short synthetic input: ``tools/bootstrap.sh`` calls it after
    the install, so the first ``mwcv fuse`` and the suite's first compiled test do not pay the
    compile (~10 s of CPU, more under load). Returns the CPU seconds it took; 0.0 without
    numba."""
    import math
    import time

    import numpy as np

    from .jit import wanted

    if not wanted(True):
        return 0.0
    from .ins import NavState

    t0 = time.process_time()
    fu = LooseFusion(FusionParams(), jit=True)
    fu.initialize(10**9, NavState(math.radians(48.0), math.radians(11.0), 500.0,
                                  np.array([5.0, 0.0, 0.0])), np.eye(15) * 1e-2)
    nf = fu.filter  # the calls the loop makes: the IMU step, the updates, the tests, the output
    for _ in range(10):
        nf.propagate(0.01, np.array([0.0, 0.0, 0.01]), np.array([0.1, 0.0, 9.81]))
    H = np.zeros((1, 15))
    H[0, 4] = 1.0
    nf.update(np.array([0.01]), H, np.array([[0.01]]))
    fu.nhc.step(fu.time_ns, False)  # the NHC row update (the filter moves at 5 m/s)
    buf = np.zeros((60, 3))  # the standstill detector's tests, on a window of its buffers
    buf[:, 2] = 9.81
    fu.standstill.test(np.zeros((60, 3))[5:], buf[5:], full=False)
    fu.output()  # the output kernel
    t = fu.time_ns  # a queue of IMU samples: the plain ones through the run kernel (core/batch.py)
    for k in range(1, 31):
        fu.push_imu(t + k * 10**7, (0.0, 0.0, 0.01), (0.1, 0.0, 9.81))
    fu.process_until(t + 31 * 10**7 + fu.latency_ns)
    from .constraints import ScaleState  # an appended state: the block covariance kernel
    nf.add_block(ScaleState(fu.odometer, 1e-4), np.array([[1e-4]]))
    nf.propagate(0.06, np.array([0.0, 0.0, 0.01]), np.array([0.1, 0.0, 9.81]))
    return time.process_time() - t0
