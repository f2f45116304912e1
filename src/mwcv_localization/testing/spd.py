"""A random symmetric positive definite covariance for the kernel tests (tests/unit/localization:
test_fusion_jit.py, test_fusion_kernels5.py, test_fusion_batch.py): one definition."""
from __future__ import annotations

import numpy as np


def spd(seed: int, n: int = 15) -> np.ndarray:
    """An ``n x n`` SPD matrix from ``seed``: ``A A^T + 1e-9 I`` with the columns of ``A`` at
    unlike scales (``exp(U(-6, 1))``), so that a kernel's sums meet magnitudes far apart."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * np.exp(rng.uniform(-6.0, 1.0, n))  # columns of unlike scales
    return A @ A.T + 1e-9 * np.eye(n)


__all__ = ["spd"]
