"""Error-state Kalman filter: covariance bookkeeping, gated updates, health checks.

The filter estimates the error of the INS (thesis Sec. 6.3, eq. 6-7 .. 6-10) in closed loop:
after every update the estimate ``dx`` is handed back to be injected into the nominal state
and the error state is reset to zero, so it is always zero between updates and only the
covariance ``P`` propagates.

The linear-algebra steps are those of filterpy's ``KalmanFilter`` (predict
``P = Phi P Phi^T + Q``, update with the Joseph form ``P = (I-KH) P (I-KH)^T + K R K^T``),
behind a small API so that no other module depends on a filter library. Decision (issue 18):
they are written out here, the same numpy calls in the same order, so the results are
bit-identical to filterpy's (tests/unit/localization/test_fusion_fast.py runs both), without
its per-call bookkeeping (copies of the prior and posterior, ``deepcopy`` of ``z``, a state
vector that is always zero in closed loop): that was half the cost of an update. The state dimension is a parameter, so the tightly coupled follow-up can append
states (receiver clock offset/drift) without touching this class; updates take any
``(y, H, R)``, so position, velocity, pseudorange, zero-velocity and non-holonomic constraints
all go through :meth:`ErrorStateKF.update`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
# the chi-square quantile from scipy.special (what scipy.stats.chi2.ppf evaluates: chdtri of the
# upper tail): importing scipy.stats costs about 1.8 s of CPU at every fusion node start (issue 18)
from scipy.linalg.lapack import dpotrf as _potrf
from scipy.special import chdtri

from .jit import kernel


class NonFiniteError(FloatingPointError, ValueError):
    """A non-finite covariance or measurement inside the filter (the fusion core catches it:
    re-initialise and report, never crash, never publish NaN)."""


@lru_cache(maxsize=256)
def chi2_gate(probability: float, dof: int) -> float:
    """Chi-square quantile used as the innovation gate (NIS threshold) for ``dof`` rows."""
    return float(chdtri(dof, 1.0 - probability))


@dataclass
class UpdateResult:
    """Outcome of one measurement update."""

    accepted: bool
    nis: float  # normalised innovation squared y^T S^-1 y
    dof: int  # rows of the measurement
    dx: np.ndarray | None  # error-state estimate to inject (None when rejected)


def _spd_ok_numba(P: np.ndarray) -> bool:
    """:func:`spd_ok` as numba compiles it: ``np.linalg.cholesky`` is LAPACK's ``potrf`` there
    too (on a copy; the factor is not used), and it raises on a matrix that is not definite
    (or not finite)."""
    try:
        np.linalg.cholesky(P)
        return True
    except Exception:  # noqa: BLE001 (numba catches any exception or none)
        return False


@kernel(twin=_spd_ok_numba)
def spd_ok(P: np.ndarray) -> bool:
    """LAPACK's Cholesky factorisation ``potrf`` of the symmetric ``P`` succeeds (a primitive of
    the kernels, :mod:`.jit`: scipy's wrapper of ``potrf`` here, numba's ``np.linalg.cholesky``
    compiled; only the success counts. ``np.linalg.cholesky``'s Python wrapper cost 3x the
    factorisation of a 15x15, twice per update: issue 18)."""
    return _potrf(P, lower=1, clean=0)[1] == 0


@kernel()
def scalar_update(P: np.ndarray, h: np.ndarray, y0: float, r: float, gate: float) -> tuple:
    """The arithmetic of :meth:`ErrorStateKF.update_scalar` (a kernel, :mod:`.jit`): ``b = P h``,
    ``s = h^T b + r``, the NIS ``y0^2 / s`` gated, ``K = b / s``, ``P - K b^T`` and
    ``dx = K y0``. Returns ``(accepted, nis, P, dx)`` (``P`` and ``dx`` unchanged / zero
    when refused)."""
    b = np.dot(P, h)  # P H^T (P is symmetric)
    s = np.dot(h, b) + r
    if not s > 0.0:
        return False, math.inf, P, b * 0.0
    nis = y0 * y0 / s
    if not nis <= gate:
        return False, nis, P, b * 0.0
    K = b * (1.0 / s)
    return True, nis, P - np.outer(K, b), K * y0


class ErrorStateKF:
    """Closed-loop error-state KF (filterpy's ``KalmanFilter`` arithmetic, module docstring).

    Parameters
    ----------
    P0 : ndarray, shape (n, n)
        Initial error covariance (symmetric positive definite).

    Examples
    --------
    >>> kf = ErrorStateKF(np.eye(2))
    >>> r = kf.update(np.array([1.0]), np.array([[1.0, 0.0]]), np.array([[1.0]]))
    >>> bool(r.accepted), r.dx.round(3).tolist(), kf.P[0, 0].round(3)
    (True, [0.5, 0.0], np.float64(0.5))
    """

    def __init__(self, P0: np.ndarray) -> None:
        P0 = np.asarray(P0, dtype=float)
        if P0.ndim != 2 or P0.shape[0] != P0.shape[1]:
            raise ValueError(f"P0 must be square, got shape {P0.shape}")
        self.n = P0.shape[0]
        self._P = 0.5 * (P0 + P0.T)
        self._I = np.eye(self.n)
        self.repairs = 0  # times P had to be repaired (not symmetric positive definite)

    @property
    def P(self) -> np.ndarray:
        return self._P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape != (self.n, self.n):
            raise ValueError(f"P must be {self.n}x{self.n}, got {value.shape}")
        self._P = 0.5 * (value + value.T)

    def predict(self, Phi: np.ndarray, Qd: np.ndarray) -> None:
        """Covariance propagation, thesis eq. 6-8: ``P <- Phi P Phi^T + Qd`` (the error
        estimate stays zero in closed loop, so only ``P`` propagates)."""
        P = np.dot(np.dot(Phi, self._P), Phi.T) + Qd  # filterpy's predict (alpha = 1)
        self._P = 0.5 * (P + P.T)

    def innovation(self, y: np.ndarray, H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, float]:
        """Innovation covariance ``S = H P H^T + R`` and NIS ``y^T S^-1 y`` (no state change)."""
        S = H @ self._P @ H.T + R
        if S.shape == (1, 1):  # scalar rows (NHC, odometer, satellites): the same arithmetic
            s = float(S[0, 0])  # as the Cholesky path below, without its per-call overhead
            if not s > 0.0:  # LAPACK's potrf refuses s <= 0 and NaN alike
                return S, math.inf
            w = float(np.asarray(y, dtype=float).reshape(-1)[0]) / math.sqrt(s)
            return S, w * w
        try:
            L = np.linalg.cholesky(S)
            w = np.linalg.solve(L, y)
            nis = float(w @ w)
        except np.linalg.LinAlgError:
            nis = math.inf
        return S, nis

    def update(self, y, H, R, gate: float = math.inf, R_gate=None) -> UpdateResult:
        """Measurement update on the error state (thesis eq. 6-9, 6-10), with an NIS gate.

        Parameters
        ----------
        y : ndarray, shape (m,)
            Innovation ``z - h(x_hat)`` (the thesis' eq. 6-30 "H" is this difference).
        H : ndarray, shape (m, n)
            Measurement design matrix w.r.t. the error state.
        R : ndarray, shape (m, m)
            Measurement noise covariance.
        gate : float
            Reject (no state change) when the NIS exceeds this value.
        R_gate : ndarray, shape (m, m), optional
            Noise used for the gate test only (``S_gate = H P H^T + R_gate``; a floored ``R``,
            :mod:`.divergence`); the gain and the returned NIS use ``R``.

        Returns
        -------
        UpdateResult
            ``dx`` is the error-state estimate the caller must inject into the nominal state;
            the filter's own error state is reset to zero. ``nis`` is computed with ``R``.
        """
        y = np.asarray(y, dtype=float).reshape(-1)
        H = np.asarray(H, dtype=float)
        R = np.asarray(R, dtype=float)
        m = y.shape[0]
        if H.shape != (m, self.n) or R.shape != (m, m):
            raise ValueError(f"update: y has {m} rows, H must be ({m}, {self.n}) and R ({m}, {m}); "
                             f"got H {H.shape}, R {R.shape}")
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(H)) and np.all(np.isfinite(R))):
            raise NonFiniteError("update: y, H and R must be finite")
        _, nis = self.innovation(y, H, R)
        nis_gate = nis if R_gate is None else self.innovation(y, H, np.asarray(R_gate))[1]
        if not nis_gate <= gate:
            return UpdateResult(False, nis, m, None)
        # filterpy's KalmanFilter.update at x = 0 (innovation z - H x = y), call for call
        P = self._P
        PHT = np.dot(P, H.T)
        if m == 1:  # scalar rows (NHC, odometer, ZUPT's are 3): 1/s is LAPACK's inverse of a 1x1
            # and PHT times it filterpy's product, bit for bit, without inv's per-call cost (issue 18)
            K = PHT * (1.0 / float(np.dot(H, PHT)[0, 0] + R[0, 0]))
        else:
            K = np.dot(PHT, np.linalg.inv(np.dot(H, PHT) + R))
        dx = np.dot(K, y.reshape(m, 1))[:, 0]
        I_KH = self._I - np.dot(K, H)
        self._P = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)
        self.check_and_repair()
        return UpdateResult(True, nis, m, dx)

    def update_scalar(self, y, H, R, gate: float = math.inf) -> UpdateResult:
        """:meth:`update` of one row (NHC, odometer) in O(n^2): the fast path of
        :class:`~.navfilter.NavFilter` (issue 18; its ``reference=True`` keeps :meth:`update`).

        With the optimal gain ``K = P h / s`` (``s = h^T P h + R``) the Joseph form equals
        ``P - K (P h)^T`` exactly in real arithmetic; here it is that rank-1 downdate (one
        matrix-vector product and one outer product instead of filterpy's six 15x15 products),
        symmetrised and checked by :meth:`check_and_repair` as before. The NIS is ``y^2 / s``
        from the same ``s``. The results differ from :meth:`update` by rounding only
        (tests/unit/localization/test_fusion_fast.py: 1e-12 relative on random covariances,
        and the whole-drive comparison with the reference path).
        """
        h = np.asarray(H, dtype=float).reshape(-1)
        y0 = float(np.asarray(y, dtype=float).reshape(-1)[0])
        r = float(np.asarray(R, dtype=float).reshape(-1)[0])
        if h.shape[0] != self.n or np.size(H) != self.n or np.size(R) != 1 or np.size(y) != 1:
            raise ValueError(f"update_scalar: y must have 1 row, H be (1, {self.n}) and R (1, 1); "
                             f"got y {np.shape(y)}, H {np.shape(H)}, R {np.shape(R)}")
        if not math.isfinite(y0 + r + float(np.add.reduce(h))):  # finite iff every term is
            raise NonFiniteError("update: y, H and R must be finite")
        accepted, nis, P, dx = self.scalar_kernel(self._P, np.ascontiguousarray(h), y0, r,
                                                  float(gate))
        if not accepted:
            return UpdateResult(False, nis, 1, None)
        self._P = P
        self.check_and_repair()
        return UpdateResult(True, nis, 1, dx)

    scalar_kernel = staticmethod(scalar_update)  # or its compiled version (NavFilter, jit.py)

    def consider_update(self, y, H, R, M: np.ndarray, gate: float = math.inf) -> UpdateResult:
        """Update with the gain restricted to ``K = M K_opt`` (Schmidt "consider" states: ``M``
        projects out the components of the error state this measurement must not correct).

        The covariance is exact for that gain (Joseph form
        ``P = (I - K H) P (I - K H)^T + K R K^T``), so it stays consistent although ``K`` is not
        optimal. Same gate and result as :meth:`update`.
        """
        y = np.asarray(y, dtype=float).reshape(-1)
        S, nis = self.innovation(y, H, R)
        if not nis <= gate:
            return UpdateResult(False, nis, len(y), None)
        P = self._P
        K = M @ (P @ H.T @ np.linalg.inv(S))
        A = np.eye(self.n) - K @ H
        self.P = A @ P @ A.T + K @ R @ K.T
        self.check_and_repair()
        return UpdateResult(True, nis, len(y), K @ y)

    def reset_jacobian(self, G: np.ndarray) -> None:
        """Covariance of the reset error after injection: ``P <- G P G^T``."""
        self.P = G @ self._P @ G.T

    def check_and_repair(self, min_eig: float = 1e-15) -> bool:
        """Keep ``P`` symmetric positive definite; returns False when it had to be repaired.

        Symmetrises, then tries a Cholesky factorisation; on failure clips the eigenvalues at
        ``min_eig`` times the largest one (counted in :attr:`repairs`). NaN/Inf cannot be
        repaired and raise ``FloatingPointError``.
        """
        P = 0.5 * (self._P + self._P.T)
        # LAPACK's potrf itself (spd_ok). The finiteness test after it, on the sum (finite iff
        # every entry is: 225 variances cannot overflow a double) when potrf succeeded,
        # elementwise when it failed: the same verdicts as the elementwise test first, at half
        # its cost (issue 18, third pass)
        if spd_ok(P) and math.isfinite(float(np.add.reduce(P.ravel()))):
            self._P = P
            return True
        if not np.all(np.isfinite(P)):
            raise NonFiniteError("error covariance became non-finite")
        w, V = np.linalg.eigh(P)
        w = np.maximum(w, min_eig * max(float(w.max()), 1e-30))
        self._P = (V * w) @ V.T
        self.repairs += 1
        return False
