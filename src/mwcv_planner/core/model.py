"""Four-axle bicycle model (thesis eq. 3-11..3-13), potential fields (eq. 3-14, 3-15) and the
running cost (eq. 3-17..3-19), written once for numpy (vectorised) and CasADi (symbolic).

State ``X = [V, r, psi, x, y, delta]`` (eq. 3-13): lateral velocity of the CG [m/s], yaw rate
[rad/s], heading [rad], planar position [m] (see :func:`dynamics`), steer of axle 1 [rad];
control ``u = d delta / dt`` [rad/s].
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .scenario import Problem


class _Np:
    """numpy backend of the shared formulas."""

    exp, sin, cos, sqrt = (staticmethod(f) for f in (np.exp, np.sin, np.cos, np.sqrt))

    @staticmethod
    def clip(v, lo, hi):
        return np.clip(v, lo, hi)


class _Ca:
    """CasADi backend of the shared formulas."""

    exp, sin, cos, sqrt = (staticmethod(f) for f in (ca.exp, ca.sin, ca.cos, ca.sqrt))

    @staticmethod
    def clip(v, lo, hi):
        return ca.fmin(ca.fmax(v, lo), hi)


NP, CA = _Np(), _Ca()


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer))


def _pow(q, c):
    # exponent c of eq. 3-15 applied to the normalised squared distance; c == 1: a Gaussian.
    # A symbolic c (the parametric NLP, :class:`SymProblem`) is q^c of q + 1e-12: the second
    # derivative c (c - 1) q^(c - 2) would be 0 * inf = NaN where q = 0 (a path through a
    # centre, or an inactive slot parked at the goal the path ends on); the offset changes
    # exp(-q^c / 2) by less than 1e-12.
    if _is_number(c):
        return q if c == 1.0 else q ** c
    return (q + 1e-12) ** c


def dynamics(p: Problem, X, u, xp=NP):
    """State derivative ``dX/dt = f(X) + B u`` of thesis eq. 3-13.

    Parameters
    ----------
    p : Problem
    X : sequence of 6 arrays (numpy, any common shape) or CasADi expressions
        ``[V, r, psi, x, y, delta]``.
    u : array or CasADi expression
        Steer rate [rad/s].
    xp : backend, ``NP`` (default) or ``CA``.

    Returns
    -------
    list of 6 derivatives, same type as the inputs.

    Notes
    -----
    Thesis gap: the first row of f(X) in eq. 3-13 is printed ``-a11 V + a12 V + b11 delta``;
    eq. 3-7 and eq. 3-11 have a12 multiplying r. We use ``-a11 V + a12 r + b11 delta``.

    The position rows are eq. 3-12 in full trigonometric form (the thesis prints them that
    way; no small-angle approximation)::

        dx/dt = U cos psi - (V + a1 r) sin psi
        dy/dt = U sin psi + (V + a1 r) cos psi

    ``V + a1 r`` is the lateral velocity of the point a1 ahead of the CG, so (x, y) of eq.
    3-12 is the position of the centre of the first axle, not of the CG (its velocity is
    ``U e_psi + (V + a1 r) e_psi_perp``). As the issue asks, the potential fields and the
    boundary conditions use this (x, y); the CG is at ``(x, y) - a1 (cos psi, sin psi)``.
    """
    k = p.coef
    V, r, psi, _x, _y, delta = X
    lat = V + k.a1 * r
    c, s = xp.cos(psi), xp.sin(psi)
    return [
        -k.a11 * V + k.a12 * r + k.b11 * delta,   # eq. 3-11 row 1 (a12 r, not a12 V)
        k.a21 * V + k.a22 * r + k.b21 * delta,    # eq. 3-11 row 2
        r,                                        # eq. 3-11 row 3
        k.U * c - lat * s,                        # eq. 3-12
        k.U * s + lat * c,                        # eq. 3-12
        u,                                        # B u, u = d delta / dt
    ]


def dynamics_jacobian(p: Problem, X: np.ndarray) -> np.ndarray:
    """Analytic Jacobian df/dX of :func:`dynamics` (numpy).

    Parameters
    ----------
    X : ndarray, shape (6, n)

    Returns
    -------
    ndarray, shape (6, 6, n): ``J[i, j] = d f_i / d X_j``.
    """
    k = p.coef
    V, r, psi = X[0], X[1], X[2]
    n = X.shape[1]
    J = np.zeros((6, 6, n))
    J[0, 0], J[0, 1], J[0, 5] = -k.a11, k.a12, k.b11
    J[1, 0], J[1, 1], J[1, 5] = k.a21, k.a22, k.b21
    J[2, 1] = 1.0
    c, s = np.cos(psi), np.sin(psi)
    lat = V + k.a1 * r
    J[3, 0], J[3, 1], J[3, 2] = -s, -k.a1 * s, -k.U * s - lat * c
    J[4, 0], J[4, 1], J[4, 2] = c, k.a1 * c, k.U * c - lat * s
    return J


def _segment_q(x, y, seg, xp):
    """Normalised squared distance d^2 / sigma^2 from (x, y) to a border segment."""
    x0, y0, x1, y1, sig = seg[:5]
    dx, dy = x1 - x0, y1 - y0
    L2 = dx * dx + dy * dy
    t = xp.clip(((x - x0) * dx + (y - y0) * dy) / L2, 0.0, 1.0)
    ex, ey = x - x0 - t * dx, y - y0 - t * dy
    return (ex * ex + ey * ey) / sig**2, ex, ey


def _slot_weight(row, i: int):
    """Weight of an obstacle/border slot: an extra column ``row[i]`` when present (the
    parametric NLP of :mod:`.direct` pads the obstacles to a fixed count with weight-0 slots),
    else 1."""
    return row[i] if len(row) > i else 1.0


def potential(p: Problem, x, y, xp=NP):
    """Potential-field part of the running cost, eq. 3-17 plus the goal attractor.

    ``W * (sum_i f_R,i(x, y) + sum_j f_B,j(x, y)) + W_A * f_A(x, y)`` with

    * ``f_R = exp(-0.5 (((x - rx)^2 + (y - ry)^2) / sigma^2)^c)`` (eq. 3-15; the exponent c is
      applied to the normalised squared distance, c = 1 gives a Gaussian),
    * ``f_B`` the same function of the distance to a border segment (the thesis draws the
      "destination borders" as repulsor lines, Fig. 3-4; the distance to the segment replaces
      the distance to a centre),
    * ``f_A = 1 - exp(-((x - ax)^2 + (y - ay)^2) / (2 sigma_A^2))`` (eq. 3-14), centred on the
      goal position.

    An obstacle row may carry a fifth column and a border row a seventh: the slot's weight
    (1 active, 0 an inactive padding slot of the parametric NLP, :class:`.direct.ParametricNlp`).
    """
    total = 0.0 * x
    for row in p.obstacles:
        rx, ry, sig, c = row[:4]
        q = ((x - rx) ** 2 + (y - ry) ** 2) / sig**2
        total = total + _slot_weight(row, 4) * p.W * xp.exp(-0.5 * _pow(q, c))
    for seg in p.borders:
        q, _, _ = _segment_q(x, y, seg, xp)
        total = total + _slot_weight(seg, 6) * p.W * xp.exp(-0.5 * _pow(q, seg[5]))
    if not _is_number(p.W_A) or p.W_A > 0.0:  # a symbolic weight (parametric NLP): always
        ax, ay = p.goal_xy
        total = total + p.W_A * (1.0 - xp.exp(-((x - ax) ** 2 + (y - ay) ** 2)
                                               / (2.0 * p.sigma_A**2)))
    return total


def potential_gradient(p: Problem, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic gradient (d/dx, d/dy) of :func:`potential` (numpy).

    For ``f = exp(-0.5 q^c)``: ``df/dx = -0.5 c q^(c-1) f dq/dx`` with ``dq/dx = 2 (x - rx) /
    sigma^2``; for a segment ``dq/dp = 2 (p - p_closest) / sigma^2`` (the gradient of a squared
    distance to a convex set). For the attractor ``df_A/dx = (x - ax) / sigma_A^2 (1 - f_A)``.
    """
    gx = np.zeros_like(x, dtype=float)
    gy = np.zeros_like(y, dtype=float)
    for rx, ry, sig, c in p.obstacles:
        q = ((x - rx) ** 2 + (y - ry) ** 2) / sig**2
        f = np.exp(-0.5 * _pow(q, c))
        dfdq = -0.5 * f * (1.0 if c == 1.0 else c * q ** (c - 1.0))
        gx += p.W * dfdq * 2.0 * (x - rx) / sig**2
        gy += p.W * dfdq * 2.0 * (y - ry) / sig**2
    for seg in p.borders:
        q, ex, ey = _segment_q(x, y, seg, NP)
        c = seg[5]
        f = np.exp(-0.5 * _pow(q, c))
        dfdq = -0.5 * f * (1.0 if c == 1.0 else c * q ** (c - 1.0))
        gx += p.W * dfdq * 2.0 * ex / seg[4] ** 2
        gy += p.W * dfdq * 2.0 * ey / seg[4] ** 2
    if p.W_A > 0.0:
        ax, ay = p.goal_xy
        e = np.exp(-((x - ax) ** 2 + (y - ay) ** 2) / (2.0 * p.sigma_A**2))
        gx += p.W_A * e * (x - ax) / p.sigma_A**2
        gy += p.W_A * e * (y - ay) / p.sigma_A**2
    return gx, gy


def running_cost(p: Problem, X, u, xp=NP):
    """Lagrangian L(X, u) of thesis eq. 3-17..3-19 plus the attractor.

    ``L = X' Q X + R u^2 + W sum_i f_R,i(x, y) + W_A f_A(x, y)`` with diagonal Q.
    """
    quad = 0.0
    for i in range(6):
        if not _is_number(p.Q[i]) or p.Q[i] != 0.0:  # symbolic weights (parametric NLP): all
            quad = quad + p.Q[i] * X[i] * X[i]
    return quad + p.R * u * u + potential(p, X[3], X[4], xp)


def running_cost_gradient(p: Problem, X: np.ndarray) -> np.ndarray:
    """dL/dX, shape (6, n) for X of shape (6, n) (numpy)."""
    g = 2.0 * p.Q[:, None] * X
    gx, gy = potential_gradient(p, X[3], X[4])
    g[3] += gx
    g[4] += gy
    return g


def rk4_step(p: Problem, X: np.ndarray, u: float, dt_s: float, substeps: int = 1) -> np.ndarray:
    """Integrate eq. 3-13 over ``dt_s`` with constant u (classic RK4, numpy, X shape (6,))."""
    h = dt_s / substeps
    X = np.asarray(X, dtype=float)
    for _ in range(substeps):
        k1 = np.array(dynamics(p, X, u))
        k2 = np.array(dynamics(p, X + 0.5 * h * k1, u))
        k3 = np.array(dynamics(p, X + 0.5 * h * k2, u))
        k4 = np.array(dynamics(p, X + h * k3, u))
        X = X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return X


# ------------------------------------------------------- parametric (CasADi) form of a problem
#: Obstacle slots of a parametric function: at least this many (inactive ones have weight 0),
#: so that one more or less obstacle (a replan) reuses the built function.
MIN_OBSTACLE_SLOTS = 3
#: Border slots likewise: the shipped scenarios have 3 (the bay around the goal) or none.
MIN_BORDER_SLOTS = 3
#: Weights of the parameter vector after the coefficients and the goal: Q (6), R, W, W_A,
#: sigma_A.
N_WEIGHTS = 10


class SymCoef:
    """Coefficients of eq. 3-11 as CasADi symbols (the speed is a parameter of the NLP)."""

    NAMES = ("U", "a11", "a12", "a21", "a22", "b11", "b21", "a1")

    def __init__(self, v):
        for i, n in enumerate(self.NAMES):
            setattr(self, n, v[i])


class SymProblem:
    """What :func:`~.model.dynamics` and :func:`~.model.running_cost` read of a Problem, all
    of it as CasADi symbols: the coefficients (the speed and the vehicle), the goal (the
    attractor's centre), the weights Q, R, W, W_A, sigma_A, the obstacles (``slots`` padded
    slots: x, y, sigma, c and a 0/1 weight) and the borders (``border_slots``: x0, y0, x1, y1,
    sigma, c and a 0/1 weight). So one function serves every scenario with at most that many
    obstacles and borders (issue 18: unseen scenarios reuse the built, or compiled, NLP)."""

    def __init__(self, slots: int, border_slots: int, P):
        self.coef = SymCoef(P[:8])
        self.goal_xy = (P[8], P[9])
        o = 10
        self.Q = [P[o + i] for i in range(6)]
        self.R, self.W, self.W_A, self.sigma_A = P[o + 6], P[o + 7], P[o + 8], P[o + 9]
        o += N_WEIGHTS
        self.obstacles = []
        for _ in range(slots):
            self.obstacles.append([P[o], P[o + 1], P[o + 2], P[o + 3], P[o + 4]])
            o += 5
        self.borders = []
        for _ in range(border_slots):
            self.borders.append([P[o + i] for i in range(7)])
            o += 7

    @staticmethod
    def size(slots: int, border_slots: int) -> int:
        return 10 + N_WEIGHTS + 5 * slots + 7 * border_slots


def problem_parameters(p: Problem, slots: int, border_slots: int) -> np.ndarray:
    """The parameter vector of :class:`SymProblem` for problem ``p``: coefficients of eq.
    3-11, goal, weights, obstacles (x, y, sigma, c, weight 1; inactive slots weight 0, placed
    at the goal with a unit size and c = 1: finite terms), borders (x0, y0, x1, y1, sigma, c,
    weight 1; inactive ones a 1 m segment at the goal, weight 0). A problem without an
    attractor (W_A = 0) gets sigma_A = 1 (its term is 0 times a finite number)."""
    if len(p.obstacles) > slots or len(p.borders) > border_slots:
        raise ValueError(f"problem '{p.name}' has {len(p.obstacles)} obstacles and "
                         f"{len(p.borders)} borders, more than this NLP's {slots} and "
                         f"{border_slots} slots (another structure)")
    k = p.coef
    gx, gy = p.Xf[3], p.Xf[4]
    v = [k.U, k.a11, k.a12, k.a21, k.a22, k.b11, k.b21, k.a1, *p.goal_xy]
    v += [float(q) for q in p.Q] + [p.R, p.W, p.W_A, p.sigma_A if p.W_A > 0.0 else 1.0]
    for i in range(slots):
        if i < len(p.obstacles):
            rx, ry, sig, c = p.obstacles[i]
            v += [rx, ry, sig, c, 1.0]
        else:
            v += [gx, gy, 1.0, 1.0, 0.0]
    for i in range(border_slots):
        if i < len(p.borders):
            v += list(p.borders[i][:6]) + [1.0]
        else:
            v += [gx, gy, gx + 1.0, gy, 1.0, 1.0, 0.0]
    return np.array(v, dtype=float)
