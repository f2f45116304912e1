"""The error-state KF: filterpy wrapper vs the textbook equations, gating, SPD repair, and the
consistency of the whole loosely coupled filter on simulated data (NEES within chi-square)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.eskf import ErrorStateKF, chi2_gate
from mwcv_localization.core.fusion import FusionOutput, LooseFusion
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_eskf_update_matches_procedural_kalman_equations():
    """Thesis eq. 6-9/6-10 with the Joseph form, written out by hand, to 1e-12."""
    rng = np.random.default_rng(0)
    P = _spd(rng, 15)
    kf = ErrorStateKF(P)
    Phi = np.eye(15) + 0.01 * rng.normal(size=(15, 15))
    Q = _spd(rng, 15) * 1e-3
    kf.predict(Phi, Q)
    P = Phi @ P @ Phi.T + Q
    assert np.allclose(kf.P, P, atol=1e-12)
    H = rng.normal(size=(3, 15))
    R = _spd(rng, 3)
    y = rng.normal(size=3)
    res = kf.update(y, H, R)
    S_ = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S_)
    I_KH = np.eye(15) - K @ H
    assert res.accepted
    assert np.allclose(res.dx, K @ y, atol=1e-12)
    assert np.allclose(kf.P, I_KH @ P @ I_KH.T + K @ R @ K.T, atol=1e-12)
    assert res.nis == pytest.approx(float(y @ np.linalg.solve(S_, y)), rel=1e-12)


def test_eskf_gate_rejects_outlier_without_changing_the_state():
    kf = ErrorStateKF(np.eye(15))
    P0 = kf.P.copy()
    H = np.zeros((3, 15))
    H[:, :3] = np.eye(3)
    gate = chi2_gate(0.9999, 3)
    assert gate == pytest.approx(chi2.ppf(0.9999, 3))
    res = kf.update(np.array([100.0, 0.0, 0.0]), H, np.eye(3), gate)
    assert not res.accepted and res.dx is None and res.nis == pytest.approx(5000.0)
    assert np.array_equal(kf.P, P0)
    with pytest.raises(ValueError, match="finite"):
        kf.update(np.array([np.nan, 0.0, 0.0]), H, np.eye(3))
    with pytest.raises(ValueError, match="rows"):
        kf.update(np.zeros(2), H, np.eye(3))


def test_eskf_covariance_repair_keeps_spd():
    kf = ErrorStateKF(np.eye(3))
    kf.P = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # indefinite
    assert kf.check_and_repair() is False
    assert kf.repairs == 1
    assert np.all(np.linalg.eigvalsh(kf.P) > 0) and np.allclose(kf.P, kf.P.T)
    kf.P = np.full((3, 3), np.nan)
    with pytest.raises(FloatingPointError):
        kf.check_and_repair()


def _mc_run(seed: int, duration_s: float = 40.0):
    rng = np.random.default_rng(seed)
    model = S.ImuErrorModel()
    lever = (0.5, 0.2, 1.0)
    p = FusionParams(accel_noise_density=model.accel_noise_density,
                     gyro_noise_density=model.gyro_noise_density,
                     accel_bias_std=model.accel_bias_std, accel_bias_tau_s=model.accel_bias_tau_s,
                     gyro_bias_std=model.gyro_bias_std, gyro_bias_tau_s=model.gyro_bias_tau_s,
                     latency_window_s=0.0, output_rate_hz=5.0, lever_arm_m=list(lever),
                     vel_min_std_mps=0.01)
    traj = S.figure_eight()
    sim = S.make_sim(traj, duration_s, rng, model, fix_std_enu_m=(1.0, 1.0, 2.0),
                     vel_std_mps=0.1, lever_arm_b_m=lever)
    fu = LooseFusion(p)
    P0 = np.diag(np.r_[[4.0, 4.0, 9.0], [0.01] * 3, [1e-4, 1e-4, 4e-4],
                       [model.accel_bias_init_std**2] * 3, [model.gyro_bias_init_std**2] * 3])
    nav = S.truth(traj, 0.0)
    dx0 = rng.multivariate_normal(np.zeros(15), P0)
    # estimate = truth (-) dx0: initial position/velocity/attitude errors ~ N(0, P0). The bias
    # estimates stay 0, so their errors are the simulated turn-on biases, ~ N(0, P0) as well.
    dx0[9:] = 0.0
    nav.inject(-dx0)
    fu.initialize(0, nav, P0)
    nees = []
    for t, kind, k in sim.events():
        t_ns = int(round(t * NS))
        if kind == 0:
            if k == 0:
                continue
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif kind == 1:
            fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                        sim.fix_cov_enu_m2, cov_type=3)
        else:
            fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        for o in fu.process_until(t_ns):
            if isinstance(o, FusionOutput):
                i = int(round(o.stamp_ns / NS * 100.0))
                e = S.nav_error(traj, o.stamp_ns / NS, fu.nav, sim.b_g_radps[i], sim.b_a_mps2[i])
                nees.append(float(e @ np.linalg.solve(fu.P, e)))
    c = fu.counters
    return np.array(nees), c


def test_eskf_nees_within_chi2():
    """Monte Carlo NEES of the full 15-state filter (self-consistent noise model).

    M runs; at every output epoch the average NEES over the runs, times M, is chi-square with
    15 M degrees of freedom if the filter is consistent. At least 90 % of the epochs must lie
    in the two-sided 99 % interval (a consistent filter puts ~99 % there; an F, Q or update
    error by a factor of a few pushes most epochs out). The NIS per degree of freedom of the
    fixes must be ~1 too.
    """
    M = 5
    runs = [_mc_run(seed) for seed in range(M)]
    n = min(len(r[0]) for r in runs)
    anees = np.mean([r[0][:n] for r in runs], axis=0)
    lo, hi = chi2.ppf(0.005, 15 * M) / M, chi2.ppf(0.995, 15 * M) / M
    inside = np.mean((anees >= lo) & (anees <= hi))
    assert inside >= 0.9, (f"ANEES inside [{lo:.1f}, {hi:.1f}] only {inside:.0%}; "
                           f"mean {anees.mean():.1f}")
    nis = sum(r[1].nis_fix_sum for r in runs) / sum(r[1].nis_fix_dof_sum for r in runs)
    assert 0.8 < nis < 1.2
    assert all(r[1].fix_rejected <= 2 for r in runs)  # 1e-4 gate: ~0.004 false rejections/run


def test_scalar_innovation_is_the_cholesky_nis_and_refuses_non_positive_s():
    """The 1x1 fast path of ErrorStateKF.innovation (NHC, odometer, satellite rows) gives the
    NIS the general path gives (``y^T S^-1 y`` through a Cholesky factor, here a 2-row
    measurement with an uncorrelated second row that adds exactly zero), and inf when
    ``S`` is not positive (0, negative, NaN), as LAPACK's Cholesky refuses it."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(15, 15))
    kf = ErrorStateKF(A @ A.T + np.eye(15))
    for _ in range(50):
        h = rng.normal(size=(1, 15))
        y, r = rng.normal(size=1) * 3.0, rng.uniform(0.01, 2.0)
        S, nis = kf.innovation(y, h, np.array([[r]]))
        assert S.shape == (1, 1)
        assert nis == pytest.approx(float(y[0] ** 2 / (h @ kf.P @ h.T + r)[0, 0]), rel=1e-12)
        H2 = np.vstack([h, np.zeros((1, 15))])  # general path: 2 rows, the second y = 0
        _, nis2 = kf.innovation(np.array([y[0], 0.0]), H2, np.diag([r, 1.0]))
        assert nis == pytest.approx(nis2, rel=1e-12)
    kf0 = ErrorStateKF(np.eye(2))
    for r in (-1.0, -2.0, float("nan")):  # S = 1 + r <= 0, or NaN
        assert kf0.innovation(np.array([1.0]), np.array([[1.0, 0.0]]), np.array([[r]]))[1] == math.inf
