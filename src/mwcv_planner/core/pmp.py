"""Indirect method: Pontryagin's Minimum Principle (thesis sec. 3.4, eq. 3-20..3-24) as a
two-point boundary value problem solved by :func:`scipy.integrate.solve_bvp` (the Python
analogue of MATLAB's bvp4c used in the thesis).

Hamiltonian (eq. 3-20) ``H = L(X, u) + lambda' (f(X) + B u)``; costates (eq. 3-21)
``d lambda/dt = -dH/dX = -dL/dX - (df/dX)' lambda``; optimal control (eq. 3-22)
``dH/du = 2 R u + lambda_6 = 0  ->  u = -lambda_6 / (2 R)``. Boundary conditions on all six
states at both ends (eq. 3-23; the thesis prints the labels X(t_f) and X(t_o) swapped: the
values listed under X(t_f) are the initial ones). With a free final time the extra condition
is the transversality condition ``H(t_f) = 0`` and time is scaled, ``t = T tau``, tau in [0, 1],
with T an unknown parameter of the BVP.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .errors import PlanningError
from .model import dynamics, dynamics_jacobian, running_cost, running_cost_gradient
from .scenario import Problem


def optimal_control(p: Problem, lam: np.ndarray) -> np.ndarray:
    """u* from dH/du = 0 (eq. 3-22): ``u = -lambda_6 / (2 R)``; lam shape (6, n)."""
    return -lam[5] / (2.0 * p.R)


def costate_rhs(p: Problem, X: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Costate equation (eq. 3-21) ``d lambda/dt = -dL/dX - (df/dX)' lambda``; shapes (6, n).

    L does not depend on X through u, and f is affine in u, so the right-hand side is the same
    at any u. Written out with :func:`dynamics_jacobian` and :func:`running_cost_gradient`
    (the tests check it against CasADi's automatic differentiation of H).
    """
    J = dynamics_jacobian(p, X)
    return -running_cost_gradient(p, X) - np.einsum("ijn,in->jn", J, lam)


def hamiltonian(p: Problem, X: np.ndarray, lam: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
    """H = L + lambda' f (eq. 3-20) at each column of X, lam (u defaults to the optimal one)."""
    if u is None:
        u = optimal_control(p, lam)
    f = np.array(dynamics(p, X, u))
    return running_cost(p, X, u) + np.sum(lam * f, axis=0)


def warm_costates(p: Problem, t_s: np.ndarray, X: np.ndarray, u_knots: np.ndarray,
                  lam_dual: np.ndarray) -> np.ndarray:
    """Costate warm start from a direct solution, robust to ill-conditioned multipliers.

    The multipliers of the shooting constraints estimate the costates, but near t_f the
    estimates of the fast lateral/yaw modes are amplified by the inverse of their decay over
    one interval (exp(19 * 0.3 s) ~ 300 at 2.5 m/s) and can be far off. So:

    * ``lambda_6 = -2 R u`` (eq. 3-22, from the direct solution's control);
    * ``lambda_4, lambda_5`` (x, y) and then ``lambda_3`` (psi) integrate their costate
      equations (eq. 3-21; they do not depend on lambda_1, lambda_2) along the direct path,
      with the three integration constants fitted to the multipliers on the middle 80 % of
      the path;
    * ``lambda_1, lambda_2`` (V, r) take their quasi-steady values (d lambda/dt = 0 in their
      two fast equations), the analogue of the reduced model used by the DP.

    Parameters
    ----------
    t_s : (K,), X : (6, K), u_knots : (K,) control at the knots, lam_dual : (6, K)
    """
    from scipy.integrate import cumulative_trapezoid

    K = t_s.size
    lam = np.zeros((6, K))
    lam[5] = -2.0 * p.R * u_knots
    gL = running_cost_gradient(p, X)
    J = dynamics_jacobian(p, X)
    mid = slice(int(0.1 * K), max(int(0.9 * K), int(0.1 * K) + 1))
    for i in (3, 4):  # d lambda_x/dt = -dL/dx, d lambda_y/dt = -dL/dy (f is free of x, y)
        base = -cumulative_trapezoid(gL[i], t_s, initial=0.0)
        lam[i] = base + np.mean(lam_dual[i, mid] - base[mid])
    rate3 = -gL[2] - J[3, 2] * lam[3] - J[4, 2] * lam[4]
    base = cumulative_trapezoid(rate3, t_s, initial=0.0)
    lam[2] = base + np.mean(lam_dual[2, mid] - base[mid])
    # quasi-steady lambda_1, lambda_2: 0 = -dL/dV - (df/dV)' lam, 0 = -dL/dr - (df/dr)' lam
    A = np.array([[J[0, 0, 0], J[1, 0, 0]], [J[0, 1, 0], J[1, 1, 0]]])  # constant block
    rhs0 = -gL[0] - J[3, 0] * lam[3] - J[4, 0] * lam[4]
    rhs1 = -gL[1] - J[2, 1] * lam[2] - J[3, 1] * lam[3] - J[4, 1] * lam[4]
    sol = np.linalg.solve(A, np.vstack([rhs0, rhs1]))
    lam[0], lam[1] = sol[0], sol[1]
    return lam


@dataclass
class PMPSolution:
    """Solution of the PMP boundary value problem.

    ``t_s`` (K,), ``X`` (6, K), ``lam`` (6, K), ``u`` (K,) on a dense grid; ``H`` the
    Hamiltonian there; ``sol`` the raw :class:`scipy.integrate._bvp.BVPResult`.
    """

    t_s: np.ndarray
    X: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    H: np.ndarray
    T_s: float
    n_nodes: int
    solve_time_s: float
    sol: object

    @property
    def hamiltonian_drift(self) -> float:
        """max |H - mean H| along the path (H is constant for an autonomous problem)."""
        return float(np.max(np.abs(self.H - np.mean(self.H))))


def solve_pmp(p: Problem, t_s: np.ndarray, X: np.ndarray, lam: np.ndarray, tol: float = 1e-6,
              max_nodes: int = 50000, n_out: int = 801) -> PMPSolution:
    """Solve the PMP two-point BVP from a warm start.

    Parameters
    ----------
    p : Problem
    t_s, X, lam : ndarray, shapes (K,), (6, K), (6, K)
        Initial mesh and guess of states and costates (e.g. from the direct method).
    tol : float
        solve_bvp's relative residual tolerance.

    Raises
    ------
    PlanningError
        ``not_converged`` when solve_bvp fails (status != 0).
    """
    # imported here: scipy.integrate costs 0.5 s of CPU to import, and the direct method uses
    # this module's costate equation only (costates_from_duals)
    from scipy.integrate import solve_bvp

    T0 = float(t_s[-1] - t_s[0])
    tau = (t_s - t_s[0]) / T0
    free = p.tf is None

    def ode(tau_, Y, par=None):
        T = par[0] if free else T0
        Xv, lv = Y[:6], Y[6:]
        u = optimal_control(p, lv)
        f = np.array(dynamics(p, Xv, u))
        return T * np.vstack([f, costate_rhs(p, Xv, lv)])

    def bc(Ya, Yb, par=None):
        res = [Ya[:6] - p.X0, Yb[:6] - p.Xf]
        if free:
            # transversality for a free final time with fixed final state: H(t_f) = 0
            res.append(hamiltonian(p, Yb[:6, None], Yb[6:, None]))
        return np.concatenate(res)

    Y0 = np.vstack([X, lam])
    t0 = time.perf_counter()
    if free:
        sol = solve_bvp(ode, bc, tau, Y0, p=[T0], tol=tol, max_nodes=max_nodes)
    else:
        sol = solve_bvp(lambda a, b: ode(a, b), lambda a, b: bc(a, b), tau, Y0, tol=tol,
                        max_nodes=max_nodes)
    elapsed = time.perf_counter() - t0
    if sol.status != 0:
        raise PlanningError("not_converged", f"solve_bvp failed: {sol.message} "
                            f"(max residual {np.max(sol.rms_residuals):.2e}, "
                            f"{sol.x.size} nodes)")
    T = float(sol.p[0]) if free else T0
    tau_out = np.union1d(np.linspace(0.0, 1.0, n_out), sol.x)
    tau_out = tau_out[np.concatenate([[True], np.diff(tau_out) > 1e-9])]  # drop near-duplicates
    Y = sol.sol(tau_out)
    Xo, lo = Y[:6], Y[6:]
    u = optimal_control(p, lo)
    return PMPSolution(t_s=tau_out * T, X=Xo, lam=lo, u=u, H=hamiltonian(p, Xo, lo, u), T_s=T,
                       n_nodes=int(sol.x.size), solve_time_s=elapsed, sol=sol)
