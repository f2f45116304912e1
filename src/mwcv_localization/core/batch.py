"""The plain IMU samples of the fusion loop in one kernel call per run (issue 18 aim 2, sixth pass).

A *plain* sample is one at which nothing but the per-sample arithmetic happens: no standstill
test, no NHC row, no output or status, no covariance step with appended blocks, no spike, no gap,
no re-orthonormalisation, no failure. Nine in ten samples of a 100 Hz drive are plain (events at
20 Hz outputs and 10 Hz constraints), and each used to cross the Python of
:meth:`~.fusion.FusionCore._on_imu` (the screen, the running IMU interval, the trapezoid means,
:meth:`~.navfilter.NavFilter.propagate` with its kernel call and two new ``NavState`` arrays,
the standstill window, the three rate sums, the schedule's test) once each.

:func:`imu_run` does that Python's arithmetic for consecutive plain samples in one call (a kernel,
:mod:`.jit`: compiled in ``mwcv fuse``, the same source run as Python otherwise): it holds the
nominal state, ``P`` and the loop's per-sample state as floats while it runs, and stops *before*
the first sample that is not plain (it then has not touched that sample), which
:meth:`~.fusion.FusionCore._on_imu` takes as before. Every number is computed by the same
operations in the same order as the per-sample path (:func:`~.ins.imu_step` itself, the screen's
six differences, ``dt += 0.01 (gap - dt)``, ``0.5 (previous + current)``, the rate sums' additions
one sample at a time), so the outputs are byte-identical (tests/unit/localization/test_fusion_batch.py).
What stays per sample in Python: the standstill window's deque of ``(stamp, w, f)``
(:meth:`~.fusion.FusionCore._commit_run`, one append each).
"""
from __future__ import annotations

import numpy as np

from .ins import imu_step
from .jit import kernel


@kernel(calls=(imu_step,))
def imu_run(ts: np.ndarray, W: np.ndarray, Fs: np.ndarray, m0: int, t_stop: int, t_ns: int,
            last_ns: int, wl: tuple, fl: tuple, gyro_jump: float, accel_jump: float,
            max_gap_s: float, dt_imu: float, steps: int, lat: float, lon: float, h: float,
            ve: float, vn: float, vu: float, C: tuple, bg: tuple, ba: tuple, fa: tuple,
            Ca: tuple, T_acc: float, cov_period_s: float, P: np.ndarray, Qc: np.ndarray,
            tau_a_s: float, tau_g_s: float, sums: np.ndarray, use: tuple, buf_w: np.ndarray,
            buf_f: np.ndarray, k: int) -> tuple:
    """The plain samples ``ts[m0:], W[m0:], Fs[m0:]`` (stamps [ns], raw rates and specific forces
    in ``base_link``) from ``m0`` up to the first one that is not plain (module docstring).

    ``t_stop``: the first stamp at which an event is due (the output or status grid, the next
    standstill test, the next NHC step); ``t_ns``, ``last_ns``: the filter time and the last IMU
    stamp; ``wl``, ``fl``: the last sample as floats (the screen's last accepted one);
    ``dt_imu``: the running mean IMU interval; ``steps``: the mechanisation's step count (every
    128th re-orthonormalises: not plain); the nominal state, the covariance accumulators and
    ``P`` as :func:`~.ins.imu_step` takes them; ``sums`` (3, 3): the standstill, NHC and
    odometer rate sums, each added to when its ``use`` flag is set; ``buf_w``, ``buf_f``, ``k``:
    the standstill window's row buffers and the next row (written when ``use[0]``; a full buffer
    is not plain: its compaction is Python's).

    Returns ``(m, t_ns, dt_imu, steps, lat, lon, h, ve, vn, vu, C, bg, ba, fa, Ca, T_acc, P,
    wl, fl, k)``: ``m`` the index of the first sample not taken (``m0``: none taken), the rest
    after the last sample taken (``sums`` and the buffers written in place)."""
    m = m0
    n = ts.shape[0]
    while m < n:
        s = int(ts[m])
        if s >= t_stop or s <= last_ns:  # an event is due, or a repeated stamp
            break
        w0, w1, w2 = float(W[m, 0]), float(W[m, 1]), float(W[m, 2])
        f0, f1, f2 = float(Fs[m, 0]), float(Fs[m, 1]), float(Fs[m, 2])
        a, b, c = w0 - wl[0], w1 - wl[1], w2 - wl[2]  # the spike screen's differences
        d, e, g = f0 - fl[0], f1 - fl[1], f2 - fl[2]
        if (a > gyro_jump or -a > gyro_jump or b > gyro_jump or -b > gyro_jump or c > gyro_jump
                or -c > gyro_jump or d > accel_jump or -d > accel_jump or e > accel_jump
                or -e > accel_jump or g > accel_jump or -g > accel_jump):
            break
        gap_s = (s - last_ns) / 1_000_000_000
        dt = (s - t_ns) / 1_000_000_000
        if gap_s > max_gap_s or not (dt > 0.0 and dt <= 0.05) or (steps + 1) % 128 == 0:
            break  # a gap (warned), sub-steps, or the re-orthonormalisation
        if use[0] and k >= buf_w.shape[0]:
            break
        r = imu_step(lat, lon, h, ve, vn, vu, C,
                     (0.5 * (wl[0] + w0), 0.5 * (wl[1] + w1), 0.5 * (wl[2] + w2)),
                     (0.5 * (fl[0] + f0), 0.5 * (fl[1] + f1), 0.5 * (fl[2] + f2)),
                     bg, ba, dt, fa, Ca, T_acc, cov_period_s, P, Qc, tau_a_s, tau_g_s)
        if r[13] >= 2:  # the state or the covariance became non-finite: the Python path raises
            break
        lat, lon, h, ve, vn, vu, C, fa, Ca, T_acc, P, bg, ba = r[0], r[1], r[2], r[3], r[4], \
            r[5], r[6], r[7], r[8], r[9], r[10], r[11], r[12]
        dt_imu += 0.01 * (gap_s - dt_imu)
        for i in range(3):
            if use[i]:
                sums[i, 0] += w0
                sums[i, 1] += w1
                sums[i, 2] += w2
        if use[0]:
            buf_w[k, 0], buf_w[k, 1], buf_w[k, 2] = w0, w1, w2
            buf_f[k, 0], buf_f[k, 1], buf_f[k, 2] = f0, f1, f2
            k += 1
        steps += 1
        t_ns = s
        last_ns = s
        wl = (w0, w1, w2)
        fl = (f0, f1, f2)
        m += 1
    return (m, t_ns, dt_imu, steps, lat, lon, h, ve, vn, vu, C, bg, ba, fa, Ca, T_acc, P, wl,
            fl, k)


__all__ = ["imu_run"]
