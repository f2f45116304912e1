"""The one GNSS weighted least squares (mwcv_msgs_py.gnss_wls) against exact geometry.

Satellites on a GPS-like shell above a receiver anywhere on the Earth; noise-free corrected
pseudoranges and rates from a known position, clock bias, velocity and drift. The solver must
recover them, its covariance must be the inverse normal matrix of a finite-difference Jacobian
(computed here, not taken from the solver), and its DOPs must equal the ECEF-frame values (DOP
is rotation invariant; the solver computes them in ENU).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_msgs_py.geodesy import geodetic_to_ecef, rot_ecef_to_enu
from mwcv_msgs_py.gnss_wls import solve_position, solve_velocity

R_GPS_M = 26_560_000.0


def _scene(seed: int, n: int):
    rng = np.random.default_rng(seed)
    lat, lon, h = rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi), rng.uniform(-100.0, 3000.0)
    r = geodetic_to_ecef(lat, lon, h)
    R = rot_ecef_to_enu(lat, lon)
    sats = []
    while len(sats) < n:  # directions above 10 deg elevation, on the orbit shell
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(math.radians(10), math.radians(89))
        u_enu = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])
        u = R.T @ u_enu
        # distance along u to the shell |r + t u| = R_GPS
        b = r @ u
        t = -b + math.sqrt(b * b - (r @ r - R_GPS_M**2))
        sats.append(r + t * u)
    S = np.array(sats)
    return rng, r, S


@pytest.mark.parametrize("seed", range(8))
def test_position_clock_and_covariance_from_exact_pseudoranges(seed):
    rng, r, S = _scene(seed, 5 + seed % 5)
    b = rng.uniform(-3e5, 3e5)  # c * dt_r [m]
    rho = np.linalg.norm(S - r, axis=1) + b
    sig = rng.uniform(0.5, 5.0, len(S))
    sol = solve_position(S, rho, sig)
    assert sol is not None
    assert np.linalg.norm(sol.r_ecef_m - r) < 1e-4 and abs(sol.clock_bias_m - b) < 1e-4
    assert np.abs(sol.residuals_m).max() < 1e-4

    def model(x):
        return np.linalg.norm(S - x[:3], axis=1) + x[3]
    x = np.r_[r, b]
    J = np.column_stack([(model(x + e) - model(x - e)) / 2.0 for e in np.eye(4)])  # 1 m steps
    P = np.linalg.inv(J.T @ np.diag(sig**-2) @ J)
    assert np.allclose(sol.cov_ecef_m2, P, rtol=1e-5)
    G = np.linalg.inv(J.T @ J)  # unweighted geometry, ECEF
    assert sol.dop["pdop"] == pytest.approx(math.sqrt(np.trace(G[:3, :3])), rel=1e-6)
    assert sol.dop["gdop"] == pytest.approx(math.sqrt(np.trace(G)), rel=1e-6)
    assert sol.dop["tdop"] == pytest.approx(math.sqrt(G[3, 3]), rel=1e-6)
    assert sol.dop["hdop"] ** 2 + sol.dop["vdop"] ** 2 == pytest.approx(sol.dop["pdop"] ** 2, rel=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_velocity_and_drift_from_exact_rates(seed):
    rng, r, S = _scene(100 + seed, 6)
    V = rng.normal(0.0, 3000.0, S.shape)
    v, d = rng.normal(0.0, 20.0, 3), rng.uniform(-100.0, 100.0)
    u = (S - r) / np.linalg.norm(S - r, axis=1)[:, None]
    prr = np.sum(u * (V - v), axis=1) + d  # range rate + c * clock drift
    sol = solve_velocity(S, V, r, prr, np.full(len(S), 0.1))
    assert sol is not None
    assert np.allclose(sol.v_ecef_mps, v, atol=1e-7) and sol.clock_drift_mps == pytest.approx(d, abs=1e-7)
    assert abs(np.linalg.norm(sol.v_enu_mps) - np.linalg.norm(v)) < 1e-7  # a rotation of v


def test_refuses_too_few_or_degenerate_satellites():
    _, r, S = _scene(7, 6)
    rho = np.linalg.norm(S - r, axis=1)
    assert solve_position(S[:3], rho[:3], np.ones(3)) is None
    same = np.repeat(S[:1], 5, axis=0)  # every satellite in one place: no geometry
    assert solve_position(same, np.repeat(rho[:1], 5), np.ones(5)) is None
    assert solve_velocity(same, np.zeros((5, 3)), r, np.zeros(5), np.ones(5)) is None
