"""The sixth pass's covariance kernel (issue 18: ``ins.propagate_cov_blocks``, the covariance step of
a filter with appended states: the tight coupling's receiver clock, the odometer's scale) on
hypothesis-drawn inputs: compiled against its Python form, against the numpy block path it
replaced (``NavFilter(reference=True).propagate_cov``: ``error_dynamics``, ``discretize``, the
blocks placed on ``Phi``/``Qd``'s diagonal, ``ErrorStateKF.predict``) bit for bit, and against
``Phi P Phi^T + Qd`` written out here with the clock's ``[[1, T], [0, 1]]`` and the scale's
random walk. The whole-loop comparison (batched or not, on the bench drive and the comma
segment) is in test_fusion_batch.py and docs/fusion.md.

Checked to fail (planted, then restored): ``Phi_n[m:, m:] = Phi_x.T`` for ``Phi_x`` (the clock's
drift coupling transposed), and ``Qd_n[m:, m:]`` left zero.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mwcv_localization.core import ins, jit
from mwcv_localization.core.constraints import ScaleState
from mwcv_localization.core.imu_noise import ImuNoise
from mwcv_localization.core.navfilter import NavFilter
from mwcv_localization.core.params import FusionParams
from mwcv_localization.core.rotation import exp_so3
from mwcv_localization.core.tight import ClockState
from mwcv_localization.core.types import Counters
from mwcv_localization.testing.spd import spd

pytest.importorskip("numba")

unit = st.floats(-1.0, 1.0)
vec3 = st.tuples(unit, unit, unit)


def _filter(blocks, lat, h, v, rot, seed, reference):
    p = FusionParams()
    nf = NavFilter(p, ImuNoise(p.gyro_noise_density, p.accel_noise_density), Counters(),
                   reference=reference)
    nav = ins.NavState(lat, 0.3, h, 30.0 * np.array(v), exp_so3(3.0 * np.array(rot)))
    nf.start(nav, spd(seed))
    for b, Pb in blocks:
        nf.add_block(b, Pb)
    nf.kf._P = spd(seed, nf.kf.n)  # correlated with the INS errors
    return nf


class _Gnss:  # what ClockState.propagate_nominal touches
    clk = np.zeros(2)


@settings(max_examples=30, deadline=None)
@given(lat=st.floats(-1.3, 1.3), h=st.floats(-100.0, 3000.0), v=vec3, rot=vec3, f=vec3,
       seed=st.integers(0, 2**31), T=st.floats(0.005, 0.2),
       which=st.sampled_from(["clock", "scale", "clock+scale"]))
def test_covariance_kernel_with_appended_states(lat, h, v, rot, f, seed, T, which):
    def blocks():
        out = []
        if "clock" in which:
            out.append((ClockState(_Gnss(), 1e-19, 2e-20), np.diag([100.0, 1.0])))
        if "scale" in which:
            out.append((ScaleState(None, 1e-4), np.array([[4e-4]])))
        return out

    fn = 5.0 * np.array(f) + np.array([0.0, 0.0, 9.8])
    runs = {}
    for name, reference in (("python", False), ("reference", True)):
        nf = _filter(blocks(), lat, h, v, rot, seed, reference)
        P0 = nf.kf.P.copy()
        nf._T_acc, nf._fn_acc, nf._C_acc = T, fn * T, nf.nav.C_bn * T
        nf.propagate_cov()
        runs[name] = nf.kf.P
    assert np.array_equal(runs["python"], runs["reference"])  # the same numpy calls
    nf = _filter(blocks(), lat, h, v, rot, seed, False)
    nav = nf.nav
    Phi_x, Qd_x = nf._block_transition(T)
    fm, Cm = (fn * T) / T, (nav.C_bn * T) / T  # the period's means as propagate_cov takes them
    args = (P0, nav.lat_rad, nav.h_m, *nav.v_enu_mps.tolist(), *fm.tolist(), Cm, nf.Qc, T,
            float(nf.p.accel_bias_tau_s), float(nf.p.gyro_bias_tau_s), Phi_x, Qd_x)
    py = ins.propagate_cov_blocks(*args)
    nb = jit.compiled(ins.propagate_cov_blocks)(*args)
    assert np.array_equal(py, runs["python"])
    assert float(np.max(np.abs(nb - py))) <= 1e-13 * float(np.max(np.abs(py)))
    # written out: the INS block from F, the clock [[1, T], [0, 1]] with its Qd, the scale's
    # random walk rw^2 T, nothing coupling them in Phi or Qd
    F = ins.error_dynamics(nav, fm, Cm, nf.p.accel_bias_tau_s, nf.p.gyro_bias_tau_s)
    n = P0.shape[0]
    Phi = np.eye(n)
    Phi[:15, :15] = np.eye(15) + F * T + (F @ F) * (T * T / 2.0)
    Qd = np.zeros((n, n))
    FQ = F @ nf.Qc
    Qd[:15, :15] = nf.Qc * T + (FQ + FQ.T) * (T * T / 2.0) + FQ @ F.T * (T**3 / 3.0)
    k = 15
    if "clock" in which:
        Phi[k, k + 1] = T
        Qd[k:k + 2, k:k + 2] = nf.blocks[0].transition(T)[1]
        k += 2
    if "scale" in which:
        Qd[k, k] = 1e-4**2 * T
    want = Phi @ P0 @ Phi.T + Qd
    assert float(np.max(np.abs(nb - want))) <= 1e-12 * float(np.max(np.abs(want)))
    assert math.isfinite(float(nb.sum()))
