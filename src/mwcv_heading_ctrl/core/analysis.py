"""Linear closed-loop analysis of a controller bank on the discrete plant.

Used by the node to refuse a controller/rate pair that would be unstable, and to report the
largest stable sample time. Pure numpy: the loop is assembled by hand from the discrete
state-space pieces; the tests check it against python-control.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from mwcv_msgs_py.plant_model import PlantModel

LinearBank = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def closed_loop_matrix(model: PlantModel, ctrl_ss: tuple, dt_s: float, delay_steps: int = 0) -> np.ndarray:
    """State matrix of the sampled loop: ZOH plant, controller (A, B, C, D) from e to u.

    ``delay_steps`` adds whole-sample transport delays between controller and plant (a command
    computed from the heading at k is applied from k + delay_steps), as happens when the
    plant and controller are separate processes.
    """
    Ap, Bp, Cp = model.discretize(dt_s)
    Ac, Bc, Cc, Dc = ctrl_ss
    n_p, n_c, m = Ap.shape[0], Ac.shape[0], Bp.shape[1]
    d = int(delay_steps)
    n = n_p + n_c + d * m
    M = np.zeros((n, n))
    # e_k = -Cp x_k (r = 0)
    # controller output v_k = Cc xc_k + Dc e_k
    rows_v = np.zeros((m, n))
    rows_v[:, :n_p] = -Dc @ Cp
    rows_v[:, n_p:n_p + n_c] = Cc
    if d == 0:
        M[:n_p, :] = Bp @ rows_v
        M[:n_p, :n_p] += Ap
    else:
        # delay line z_1 .. z_d; plant input is z_d
        M[:n_p, :n_p] = Ap
        M[:n_p, n_p + n_c + (d - 1) * m:] = Bp
        off = n_p + n_c
        M[off:off + m, :] = rows_v
        for j in range(1, d):
            M[off + j * m:off + (j + 1) * m, off + (j - 1) * m:off + j * m] = np.eye(m)
    M[n_p:n_p + n_c, :n_p] = -Bc @ Cp
    M[n_p:n_p + n_c, n_p:n_p + n_c] = Ac
    return M


def spectral_radius(model: PlantModel, bank_at: LinearBank, dt_s: float, delay_steps: int = 0) -> float:
    """Largest |eigenvalue| of the sampled closed loop (< 1: stable)."""
    M = closed_loop_matrix(model, bank_at(dt_s), dt_s, delay_steps)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def max_stable_dt(model: PlantModel, bank_at: LinearBank, dt_lo: float = 1e-4, dt_hi: float = 1.0,
                  delay_steps: int = 0, margin: float = 1.0) -> float:
    """Largest sample time in [dt_lo, dt_hi] below which the loop is stable (log-grid + bisection).

    Returns 0.0 when the loop is unstable even at ``dt_lo``. ``margin`` < 1 asks for a spectral
    radius below ``margin`` (a robustness margin).
    """
    grid = np.geomspace(dt_lo, dt_hi, 25)  # ratio 1.47 between points; bisection refines
    ok = [spectral_radius(model, bank_at, h, delay_steps) < margin for h in grid]
    if not ok[0]:
        return 0.0
    k = next((i for i, v in enumerate(ok) if not v), None)
    if k is None:
        return float(dt_hi)
    lo, hi = grid[k - 1], grid[k]
    for _ in range(20):  # bracket / 2^20: well below 1e-6 relative
        mid = 0.5 * (lo + hi)
        if spectral_radius(model, bank_at, mid, delay_steps) < margin:
            lo = mid
        else:
            hi = mid
    return float(lo)
