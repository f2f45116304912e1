"""The navigation filter (core/navfilter.py): appended state blocks propagate with the
15-state INS Phi/Qd on the diagonal (against a covariance propagated by hand), their nominal
values follow, injections reach them, and the along-track consider update leaves an
along-track block alone."""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import block_diag

from mwcv_localization.core import ins
from mwcv_localization.core.imu_noise import ImuNoise
from mwcv_localization.core.navfilter import NavFilter, StateBlock
from mwcv_localization.core.params import FusionParams
from mwcv_localization.core.rotation import rpy_to_dcm
from mwcv_localization.core.types import Counters


class _Drift(StateBlock):
    """A 2-state block ``[b, d]`` with ``b_dot = d``: Phi ``[[1, T], [0, 1]]``, Qd diag."""

    size = 2

    def __init__(self):
        self.value = np.array([3.0, 0.5])

    def transition(self, T):
        return np.array([[1.0, T], [0.0, 1.0]]), np.diag([1e-2 * T, 1e-4 * T])

    def propagate_nominal(self, T):
        self.value[0] += self.value[1] * T

    def inject(self, dx):
        self.value = self.value + dx


class _Scale(StateBlock):
    along_track = True

    def __init__(self):
        self.value = 0.0

    def transition(self, T):
        return None, np.array([[1e-6 * T]])

    def inject(self, dx):
        self.value += float(dx[0])


def _filter(rng):
    p = FusionParams()
    nf = NavFilter(p, ImuNoise(p.gyro_noise_density, p.accel_noise_density), Counters())
    C = rpy_to_dcm(0.02, -0.01, 0.7)
    nav = ins.NavState(math.radians(45.0), math.radians(7.0), 300.0, np.array([8.0, 3.0, 0.1]), C)
    A = rng.normal(size=(15, 15)) * 0.05
    nf.start(nav, A @ A.T + np.eye(15) * 1e-3)
    return nf


def test_blocks_propagate_on_the_diagonal_with_the_ins_phi():
    rng = np.random.default_rng(0)
    nf = _filter(rng)
    drift, scale = _Drift(), _Scale()
    nf.add_block(drift, np.diag([4.0, 0.25]))
    nf.add_block(scale, np.array([[1e-4]]))
    assert (drift.index, scale.index, nf.kf.n) == (15, 17, 18)
    P0 = nf.kf.P.copy()
    assert np.all(P0[:15, 15:] == 0.0) and P0[15, 15] == 4.0 and P0[17, 17] == 1e-4
    nav0 = nf.nav.copy()
    w, f = np.array([0.01, -0.02, 0.1]), np.array([0.3, 0.1, 9.81])
    nf.propagate(0.01, w, f)  # below cov_period_s: mechanised, covariance pending
    assert np.array_equal(nf.kf.P, P0)
    # the same step by hand: INS Phi/Qd from the mean f^n and attitude, blocks beside it
    nav1 = nav0.copy()
    f_n = ins.mechanize(nav1, w - nav1.b_g_radps, f - nav1.b_a_mps2, 0.01)
    np.testing.assert_allclose(nf.nav.C_bn, nav1.C_bn)
    p = nf.p
    F = ins.error_dynamics(nav1, f_n, nav1.C_bn, p.accel_bias_tau_s, p.gyro_bias_tau_s)
    Phi15, Qd15 = ins.discretize(F, nf.Qc, 0.01)
    Phi = block_diag(Phi15, [[1.0, 0.01], [0.0, 1.0]], [[1.0]])
    Qd = block_diag(Qd15, np.diag([1e-4, 1e-6]), [[1e-8]])
    nf.propagate_cov()
    np.testing.assert_allclose(nf.kf.P, Phi @ P0 @ Phi.T + Qd, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(drift.value, [3.0 + 0.5 * 0.01, 0.5])
    dx = np.zeros(18)
    dx[15:] = [0.1, 0.2, 0.003]
    nf.inject(dx)
    np.testing.assert_allclose(drift.value, [3.105, 0.7])
    assert scale.value == 0.003


def test_along_track_consider_update_leaves_an_along_track_block_alone():
    rng = np.random.default_rng(1)
    nf = _filter(rng)
    scale = _Scale()
    nf.add_block(scale, np.array([[1e-4]]))
    P = nf.kf.P.copy()
    P[3, 15] = P[15, 3] = 5e-4  # the scale correlated with the east velocity
    nf.kf.P = P
    H = np.zeros((1, 16))
    H[0, 3] = 1.0
    before = nf.kf.P[15, 15]
    r = nf.consider_update(np.array([0.5]), H, np.array([[0.01]]))
    assert r.accepted and r.dx[15] == 0.0 and scale.value == 0.0
    assert nf.kf.P[15, 15] == before
    r = nf.update(np.array([0.5]), H, np.array([[0.01]]))  # the optimal update moves it
    assert r.accepted and scale.value != 0.0 and nf.kf.P[15, 15] < before
