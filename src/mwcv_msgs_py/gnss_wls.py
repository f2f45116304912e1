"""GNSS single-point weighted least squares with its DOP, one solver for the simulator's
receiver (``mwcv_sim.core.gnss``) and the estimator's raw-measurement start and checks
(``mwcv_localization.core.raw.solve_ls``) (pure numpy, no rclpy; issue 19: two copies before).

Position + receiver clock from corrected pseudoranges (Gauss-Newton), velocity + clock drift
from corrected pseudorange rates (linear); the DOPs are those of the unweighted geometry in
ENU at the solution. What each caller corrects the measurements for (satellite clock, iono,
tropo) and how it propagates the orbits stays with the caller: the simulator's orbit
propagation and the estimator's are deliberately separate models, so that a test of the
estimator on simulated data is not a test of one model against itself.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geodesy import ecef_to_geodetic, rot_ecef_to_enu


@dataclass
class PositionSolution:
    """Receiver least-squares position + clock solution."""

    r_ecef_m: np.ndarray  # (3,)
    clock_bias_m: float  # c * dt_r [m]
    cov_ecef_m2: np.ndarray  # (4, 4) over (x, y, z, c dt_r), from the measurement sigmas
    cov_enu_m2: np.ndarray  # (3, 3) position covariance in ENU at the solution
    dop: dict  # {"gdop", "pdop", "hdop", "vdop", "tdop"} (unweighted geometry)
    iterations: int
    residuals_m: np.ndarray  # (n,) post-fit

    @property
    def lla(self) -> tuple[float, float, float]:
        lat, lon, h = ecef_to_geodetic(self.r_ecef_m)
        return math.degrees(lat), math.degrees(lon), float(h)


@dataclass
class VelocitySolution:
    v_ecef_mps: np.ndarray  # (3,)
    v_enu_mps: np.ndarray  # (3,)
    clock_drift_mps: float  # c * ddt_r [m/s]
    cov_enu_m2ps2: np.ndarray  # (3, 3)
    cov_ecef: np.ndarray  # (4, 4) over (vx, vy, vz, c ddt_r)


def dop(H_enu: np.ndarray) -> dict:
    """Dilutions of precision of a geometry matrix with rows ``[-u_enu, 1]``."""
    Qd = np.linalg.inv(H_enu.T @ H_enu)
    return {"gdop": float(math.sqrt(np.trace(Qd))), "pdop": float(math.sqrt(np.trace(Qd[:3, :3]))),
            "hdop": float(math.sqrt(Qd[0, 0] + Qd[1, 1])), "vdop": float(math.sqrt(Qd[2, 2])),
            "tdop": float(math.sqrt(Qd[3, 3]))}


def solve_position(sat_pos_m: np.ndarray, pr_corrected_m: np.ndarray, sigma_m: np.ndarray,
                   x0: np.ndarray | None = None, max_iter: int = 30, tol_m: float = 1e-4,
                   max_cond: float = 1e14) -> PositionSolution | None:
    """Iterative weighted least squares for (x, y, z, c dt_r) from corrected pseudoranges.

    ``pr_corrected = |s_i - r| + c dt_r`` (satellite clock, iono and tropo removed; ``s_i`` in
    the receive-time ECEF frame). Gauss-Newton from ``x0`` (default the Earth's centre, which
    converges for any GPS geometry). Returns None with fewer than 4 satellites, a normal matrix
    whose condition number exceeds ``max_cond`` (a singular geometry), or no convergence within
    ``max_iter`` steps (a step below ``tol_m``).
    """
    S = np.asarray(sat_pos_m, dtype=float).reshape(-1, 3)
    rho = np.asarray(pr_corrected_m, dtype=float).reshape(-1)
    sig = np.asarray(sigma_m, dtype=float).reshape(-1)
    if S.shape[0] < 4:
        return None
    Wd = 1.0 / sig ** 2
    x = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float).copy()
    it = 0
    for it in range(1, max_iter + 1):
        d = S - x[:3]
        r = np.linalg.norm(d, axis=1)
        H = np.hstack([-d / r[:, None], np.ones((len(r), 1))])
        res = rho - (r + x[3])
        N = H.T @ (Wd[:, None] * H)
        if np.linalg.cond(N) > max_cond:
            return None
        try:
            dx = np.linalg.solve(N, H.T @ (Wd * res))
        except np.linalg.LinAlgError:
            return None
        x += dx
        if np.linalg.norm(dx) < tol_m:
            break
    else:
        return None
    d = S - x[:3]
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    H = np.hstack([-u, np.ones((len(r), 1))])
    N = H.T @ (Wd[:, None] * H)
    if np.linalg.cond(N) > max_cond:
        return None
    P = np.linalg.inv(N)
    lat, lon, _ = ecef_to_geodetic(x[:3])
    R = rot_ecef_to_enu(lat, lon)
    H_enu = np.hstack([-(R @ u.T).T, np.ones((len(r), 1))])
    return PositionSolution(x[:3].copy(), float(x[3]), P, R @ P[:3, :3] @ R.T, dop(H_enu), it,
                            rho - (r + x[3]))


def solve_velocity(sat_pos_m: np.ndarray, sat_vel_mps: np.ndarray, r_rx_ecef_m: np.ndarray,
                   prr_corrected_mps: np.ndarray, sigma_mps: np.ndarray,
                   max_cond: float = 1e14) -> VelocitySolution | None:
    """Weighted least squares for (v, c ddt_r) from corrected pseudorange rates.

    ``prr_corrected = u_i . (v_s,i - v) + c ddt_r`` with the unit line of sight ``u_i`` from the
    receiver to the satellite (satellite clock drift removed). Linear: one solve. None with
    fewer than 4 rates or a normal matrix whose condition number exceeds ``max_cond``.
    """
    S = np.asarray(sat_pos_m, dtype=float).reshape(-1, 3)
    if S.shape[0] < 4:
        return None
    V = np.asarray(sat_vel_mps, dtype=float).reshape(-1, 3)
    r = np.asarray(r_rx_ecef_m, dtype=float).reshape(3)
    d = S - r
    u = d / np.linalg.norm(d, axis=1)[:, None]
    y = np.asarray(prr_corrected_mps, dtype=float) - np.sum(u * V, axis=1)
    H = np.hstack([-u, np.ones((len(y), 1))])
    Wd = 1.0 / np.asarray(sigma_mps, dtype=float) ** 2
    N = H.T @ (Wd[:, None] * H)
    if np.linalg.cond(N) > max_cond:
        return None
    P = np.linalg.inv(N)
    x = P @ (H.T @ (Wd * y))
    lat, lon, _ = ecef_to_geodetic(r)
    R = rot_ecef_to_enu(lat, lon)
    return VelocitySolution(x[:3], R @ x[:3], float(x[3]), R @ P[:3, :3] @ R.T, P)
