"""The 15-state error model: F of thesis eq. 6-28 against numerical differentiation of the
mechanisation, and the discretisation (eq. 6-4, 6-5) against the exact Van Loan exponential."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm, logm

from mwcv_localization.core import ins
from mwcv_localization.core.rotation import log_so3, rpy_to_dcm

TAU_A, TAU_G = 300.0, 500.0
BLOCKS = ("r", "v", "phi", "ba", "bg")


def _state():
    return ins.NavState(math.radians(43.9), math.radians(-78.9), 120.0,
                        np.array([25.0, -18.0, 1.5]), rpy_to_dcm(0.1, -0.2, 2.0),
                        np.array([0.05, -0.03, 0.02]), np.array([1e-3, -2e-3, 5e-4]))


def _prop(x, w_meas, f_meas, dt):
    """One mechanisation step of a state with its own biases (the nonlinear model)."""
    x = x.copy()
    f_n = ins.mechanize(x, w_meas - x.b_g_radps, f_meas - x.b_a_mps2, dt)
    x.b_a_mps2 = x.b_a_mps2 * math.exp(-dt / TAU_A)
    x.b_g_radps = x.b_g_radps * math.exp(-dt / TAU_G)
    return x, f_n


def _diff(t, e):
    """x_true - x_est in the error-state convention."""
    d = np.zeros(15)
    d[ins.POS] = e.position_error_to(t.lat_rad, t.lon_rad, t.h_m)
    d[ins.VEL] = t.v_enu_mps - e.v_enu_mps
    d[ins.ATT] = log_so3(t.C_bn @ e.C_bn.T)
    d[ins.BA] = t.b_a_mps2 - e.b_a_mps2
    d[ins.BG] = t.b_g_radps - e.b_g_radps
    return d


def test_eskf_F_matches_numerical_differentiation():
    """Central differences of the mechanisation over dt give Phi; log(Phi)/dt must be F.

    F is evaluated at the mid-interval state (mean attitude, position, velocity), which is
    how the filter uses it. Tolerance per 3x3 block: 1 % of the block's largest entry, or,
    for blocks that are zero in theory, the size of the mechanisation's own O(dt)
    discretisation terms (it is a second-order integrator, not the continuous flow).
    """
    nav = _state()
    w_meas = np.array([0.05, -0.1, 0.3])
    f_meas = np.array([1.5, -0.7, 9.9])
    dt = 1e-3
    eps = np.array([1000.0] * 3 + [0.5] * 3 + [1e-2] * 3 + [1e-1] * 3 + [1e-2] * 3)
    x1, f_n = _prop(nav, w_meas, f_meas, dt)
    Phi = np.zeros((15, 15))
    for i in range(15):
        cols = []
        for s in (1.0, -1.0):
            dx = np.zeros(15)
            dx[i] = s * eps[i]
            xp = nav.copy()
            xp.inject(dx)
            cols.append(_diff(_prop(xp, w_meas, f_meas, dt)[0], x1))
        Phi[:, i] = (cols[0] - cols[1]) / (2.0 * eps[i])
    F_num = logm(Phi).real / dt
    mid = nav.copy()
    mid.lat_rad = 0.5 * (nav.lat_rad + x1.lat_rad)
    mid.h_m = 0.5 * (nav.h_m + x1.h_m)
    mid.v_enu_mps = 0.5 * (nav.v_enu_mps + x1.v_enu_mps)
    F = ins.error_dynamics(mid, f_n, 0.5 * (nav.C_bn + x1.C_bn), TAU_A, TAU_G)
    zero_block_tol = {"r": 2e-3, "v": 1e-5, "phi": 1e-8, "ba": 1e-12, "bg": 1e-12}
    for bi, ni in enumerate(BLOCKS):
        for bj, nj in enumerate(BLOCKS):
            a = F[3 * bi:3 * bi + 3, 3 * bj:3 * bj + 3]
            b = F_num[3 * bi:3 * bi + 3, 3 * bj:3 * bj + 3]
            scale = np.abs(a).max()
            tol = 0.01 * scale if scale > 0 else zero_block_tol[ni]
            assert np.abs(a - b).max() <= tol, f"block F_{ni},{nj}:\n{a}\nnumerical:\n{b}"
    # the small Earth-rate / transport-rate / gravity-gradient terms are really checked
    assert abs(F[5, 2]) == pytest.approx(3.09e-6, rel=0.01)  # free-air gradient
    assert np.abs(F[3:6, 3:6]).max() > 1e-4  # Coriolis
    assert np.abs(F[6:9, 6:9]).max() > 5e-5  # Earth rate in the attitude error


def test_eskf_F_velocity_attitude_block_is_minus_specific_force_skew():
    """Thesis eq. 6-15/6-16 (dv_dot = -F^l eps + ...), sign checked from geometry alone.

    With ``C_true = exp([phi x]) C_hat`` the true specific force in ENU is ``f + phi x f``, so
    the velocity error rate is ``phi x f = -[f x] phi``: a tilt about east (phi_e > 0) under
    gravity (f = [0, 0, g]) makes the error grow towards -north.
    """
    nav = _state()
    f_n = np.array([0.0, 0.0, 9.8])
    F = ins.error_dynamics(nav, f_n)
    phi = np.array([1e-3, 0.0, 0.0])
    # true attitude = exp(phi) C: the true specific force is rotated by phi about east,
    # f_true_n = f_n + phi x f_n, so the velocity error rate is phi x f_n
    assert np.allclose(F[3:6, 6:9] @ phi, np.cross(phi, f_n), atol=1e-12)


def _van_loan(F, Qc, T):
    n = F.shape[0]
    A = np.zeros((2 * n, 2 * n))
    A[:n, :n] = -F
    A[:n, n:] = Qc
    A[n:, n:] = F.T
    B = expm(A * T)
    Phi = B[n:, n:].T
    return Phi, Phi @ B[:n, n:]


@pytest.mark.parametrize("T", [0.01, 0.05, 0.1])
def test_eskf_discretization_matches_van_loan(T):
    nav = _state()
    F = ins.error_dynamics(nav, np.array([1.5, -0.7, 9.9]), tau_a_s=TAU_A, tau_g_s=TAU_G)
    Qc = ins.process_noise(2e-3, 1e-4, 0.02, TAU_A, 5e-4, TAU_G)
    Phi, Qd = ins.discretize(F, Qc, T)
    Phi_x, Qd_x = _van_loan(F, Qc, T)
    # truncation after (FT)^2/2 and Q T^3 / 3: relative errors of order |F T|^3 / 6
    FT = np.linalg.norm(F * T, 2)
    assert np.linalg.norm(Phi - Phi_x, 2) <= FT**3 / 6 * math.exp(FT)
    rel_q = np.linalg.norm(Qd - Qd_x, 2) / np.linalg.norm(Qd_x, 2)
    assert rel_q <= FT**3 / 6 * math.exp(FT)
    # on a realistic covariance the propagated P agrees to < 1e-3 relative
    P = np.diag([4, 4, 9, .01, .01, .01, 1e-4, 1e-4, 4e-4, 1e-2, 1e-2, 1e-2, 1e-6, 1e-6, 1e-6])
    P1 = Phi @ P @ Phi.T + Qd
    P1x = Phi_x @ P @ Phi_x.T + Qd_x
    d = np.sqrt(np.diag(P1x))
    assert np.abs((P1 - P1x) / np.outer(d, d)).max() < 1e-3


def test_eskf_gauss_markov_bias_steady_state_is_sigma():
    """Thesis eq. 6-26: driving noise sqrt(2 beta sigma^2) keeps the bias variance at sigma^2."""
    sigma, tau = 0.02, 50.0
    Qc = ins.process_noise(1e-3, 1e-4, sigma, tau, 1e-4, tau)
    F = np.zeros((15, 15))
    F[ins.BA, ins.BA] = -np.eye(3) / tau
    F[ins.BG, ins.BG] = -np.eye(3) / tau
    Phi, Qd = ins.discretize(F, Qc, 0.1)
    p = 0.0
    for _ in range(int(20 * tau / 0.1)):
        p = Phi[9, 9] ** 2 * p + Qd[9, 9]
    assert math.sqrt(p) == pytest.approx(sigma, rel=2e-3)
