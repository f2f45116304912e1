"""Continuous SISO controllers per wheel, model reduction and a discrete controller bank.

Used by the H-infinity designs (thesis ch.9): each wheel has its own continuous controller
C_i(s) from the (shared) heading error e [deg] to its command u_i. This module

* residualises the modes of a controller that are far faster than any sample rate
  (:func:`residualize_fast`, singular perturbation that keeps the DC gain),
* discretises the four controllers into one block-diagonal bank (:func:`discretize_bank`),
* steps that bank with clipping and a bumpless restart (:class:`LtiBank`).

Pure numpy/scipy; python-control only converts transfer functions to state space.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy import linalg

# ``scipy.signal`` is imported where it is used (tf2ss, cont2discrete): importing it pulls in
# scipy.stats, optimize, interpolate, ... (about 2 s of CPU at every start of a heading_ctrl
# node, issue 18), while the PID, allocation and fuzzy controllers never call it.

SS = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def as_ss(sys) -> SS:
    """(A, B, C, D) float arrays of a SISO system: a (num, den) pair, a python-control system
    or an (A, B, C, D) tuple."""
    if isinstance(sys, tuple) and len(sys) == 2:
        from scipy import signal

        A, B, C, D = signal.tf2ss(np.asarray(sys[0], float), np.asarray(sys[1], float))
    elif isinstance(sys, tuple) and len(sys) == 4:
        A, B, C, D = sys
    elif hasattr(sys, "A"):
        A, B, C, D = sys.A, sys.B, sys.C, sys.D
    else:
        import control as ct
        s = ct.ss(sys)
        A, B, C, D = s.A, s.B, s.C, s.D
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0] if A.size else 0
    A = A.reshape(n, n)
    B = np.asarray(B, float).reshape(n, -1)
    C = np.asarray(C, float).reshape(-1, n)
    D = np.atleast_2d(np.asarray(D, float))
    return A, B, C, D


def residualize_fast(sys, cutoff_radps: float) -> SS:
    """Remove the modes with |pole| > ``cutoff_radps`` by singular perturbation.

    The state space is brought to a real Schur form with the slow poles first, block-diagonalised
    (Sylvester equation), and the fast block is set to its quasi-steady state. The result is
    ``C_slow(s) + C_fast(0)``: the slow modes exactly, the fast ones by their DC contribution, so
    the DC gain is preserved and the phase near the loop crossover changes by about
    ``w_c / p_fast`` rad.

    Parameters
    ----------
    sys : SISO system (see :func:`as_ss`)
    cutoff_radps : float
        Poles with magnitude above this [rad/s] are residualised; ``inf`` keeps all.

    Returns
    -------
    (A, B, C, D) of the reduced system.

    Notes
    -----
    Needed because the controllers of thesis eq. 9-7..9-13 have poles at 8 000-13 000 rad/s
    (and python-control's synthesis gives poles near 1e9-1e10 rad/s): discretised at any
    practical rate such a pole acts as one sample of extra delay (ZOH) or as a lightly damped
    pole near z = -1 (Tustin).
    """
    if not cutoff_radps > 0.0:
        raise ValueError(f"cutoff_radps must be > 0 (inf to keep every pole), got {cutoff_radps}")
    A, B, C, D = as_ss(sys)
    n = A.shape[0]
    if n == 0:
        return A, B, C, D
    T, Z, k = linalg.schur(A, output="real", sort=lambda re, im: abs(complex(re, im)) <= cutoff_radps)
    if k == n:
        return A, B, C, D
    Bz, Cz = Z.T @ B, C @ Z
    A11, A12, A22 = T[:k, :k], T[:k, k:], T[k:, k:]
    # block-diagonalise: z1 = x1 + X x2 removes the coupling A12 (A11 X - X A22 = A12)
    X = linalg.solve_sylvester(A11, -A22, A12) if k else np.zeros((0, n - k))
    B1 = Bz[:k] + X @ Bz[k:]
    B2 = Bz[k:]
    C1 = Cz[:, :k]
    C2 = Cz[:, k:] - C1 @ X
    # fast block at quasi-steady state: x2 = -A22^-1 B2 e
    Dr = D - C2 @ np.linalg.solve(A22, B2)
    return A11.copy(), B1, C1, Dr


def block_bank(channels: Sequence) -> SS:
    """One (A, B, C, D) from e (1 input) to u (len(channels) outputs), block-diagonal states."""
    parts = [as_ss(c) for c in channels]
    n = sum(p[0].shape[0] for p in parts)
    m = len(parts)
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C = np.zeros((m, n))
    D = np.zeros((m, 1))
    i = 0
    for j, (a, b, c, d) in enumerate(parts):
        k = a.shape[0]
        A[i:i + k, i:i + k] = a
        B[i:i + k, 0] = b[:, 0]
        C[j, i:i + k] = c[0]
        D[j, 0] = d[0, 0]
        i += k
    return A, B, C, D


def discretize_bank(channels: Sequence, dt_s: float, method: str = "zoh") -> SS:
    """Block-diagonal discrete bank of continuous SISO controllers at sample time ``dt_s``.

    ``method``: 'zoh' (step invariant, the default: a stable continuous pole stays stable and
    inside the unit circle for every dt) or 'tustin' (bilinear).
    """
    if method not in ("zoh", "tustin"):
        raise ValueError(f"discretisation method must be 'zoh' or 'tustin', got '{method}'")
    if not (np.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
    A, B, C, D = block_bank(channels)
    if A.shape[0] == 0:
        return A, B, C, D
    method = "bilinear" if method == "tustin" else "zoh"
    from scipy import signal

    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt_s, method=method)
    return Ad, Bd, Cd, Dd


class LtiBank:
    """A discrete controller bank ``x+ = A x + B e``, ``u = clip(C x + D e)``; e = ref - meas [deg].

    The thesis's H-infinity designs assume unlimited commands: this bank only clips (no
    anti-windup), as the thesis controllers would behave on a limited actuator.

    Parameters
    ----------
    ss : (A, B, C, D)
        Discrete bank, 1 input (heading error [deg]), 4 outputs (R1 R2 L1 L2).
    dt_s : float
        Its sample time [s].
    limit : float
        Output clip per wheel; ``inf`` for none.
    """

    def __init__(self, ss: SS, dt_s: float, limit: float = np.inf) -> None:
        if not limit > 0.0:
            raise ValueError(f"limit must be > 0 (inf for none), got {limit}")
        self.A, self.B, self.C, self.D = (np.asarray(m, float) for m in ss)
        if self.C.shape[0] != 4 or self.B.shape[1] != 1:
            raise ValueError(f"controller bank must map 1 input to 4 outputs, got C {self.C.shape}, B {self.B.shape}")
        self.dt_s = float(dt_s)
        self.limit = float(limit)
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.A.shape[0])
        self.u = np.zeros(4)
        self.saturated = False

    def reset_bumpless(self, u_applied, ref_deg: float, meas_deg: float) -> None:
        """Set the state so that the next output, for the same error, equals ``u_applied``
        (least-norm solution of ``C x = u_applied - D e``; the blocks are independent)."""
        e = ref_deg - meas_deg
        target = np.asarray(u_applied, float).reshape(4) - self.D[:, 0] * e
        if self.A.shape[0]:
            self.x = np.linalg.lstsq(self.C, target, rcond=None)[0]
        self.u = np.asarray(u_applied, float).reshape(4).copy()

    def step(self, ref_deg: float, meas_deg: float) -> np.ndarray:
        e = ref_deg - meas_deg
        v = self.C @ self.x + self.D[:, 0] * e
        self.x = self.A @ self.x + self.B[:, 0] * e
        u = np.clip(v, -self.limit, self.limit)
        self.saturated = bool(np.any(u != v))
        self.u = u
        return u.copy()

    def linear_ss(self) -> SS:
        return self.A, self.B, self.C, self.D
