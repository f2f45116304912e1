"""One cost evaluator for every method (so that their J compare): the control history a
method returns is replayed open loop on the full model (eq. 3-13) by fine-step RK4, with the
running cost L (eq. 3-19) integrated alongside.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .model import dynamics, running_cost
from .scenario import Problem

#: Control holds: "zoh" = u[k] applies on [t_k, t_k+1) (direct, DP, ANN), "linear" = linear
#: interpolation between the samples (PMP, whose u = -lambda_6 / 2R is continuous).
HOLDS = ("zoh", "linear")


@dataclass
class Evaluation:
    """Result of :func:`evaluate`.

    J : cost (eq. 3-19 + attractor) of the replayed path.
    X_end : (6,) replayed final state; final_error : X_end - Xf (psi not wrapped).
    t_s, X : the replayed trajectory, shapes (K,), (6, K).
    min_obstacle_distance_m : per obstacle, the closest approach of (x, y) to its centre.
    """

    J: float
    X_end: np.ndarray
    final_error: np.ndarray
    t_s: np.ndarray
    X: np.ndarray
    min_obstacle_distance_m: list[float]

    @property
    def position_error_m(self) -> float:
        return float(math.hypot(self.final_error[3], self.final_error[4]))

    @property
    def heading_error_deg(self) -> float:
        return float(math.degrees(self.final_error[2]))


def _f_aug(p: Problem, Z: np.ndarray, u: float) -> np.ndarray:
    X = Z[:6]
    return np.array(dynamics(p, X, u) + [running_cost(p, X, u)])


def _rk4_function(p: Problem):
    """One RK4 step of the augmented system [X; cost] as a CasADi SX function
    ``(Z (7,), [u_a, u_mid, u_b, h]) -> Z'``, the same formulas as the numpy loop of
    :func:`evaluate_python` (built per problem in ~10 ms; called through ``mapaccum``, it
    replays a path ~50x faster than the Python loop: 0.85 s of CPU for a 36 s path with 0.01 s
    steps, which was the largest part of ``mwcv plan --method direct``).

    Decision (issue 18, measured): the parametric form (the problem's numbers as inputs, one
    function for all, as the NLP) replays 3.5x slower (0.11 s instead of 0.03 s for a 50 s
    path): every padded obstacle and border slot is computed, with a general power q^c; a
    replay is one evaluation, so the per-problem build pays."""
    import casadi as ca

    from .model import CA

    Z = ca.SX.sym("Z", 7)
    w = ca.SX.sym("w", 4)
    ua, um, ub, h = w[0], w[1], w[2], w[3]

    def f(Zv, u):
        xs = [Zv[i] for i in range(6)]
        return ca.vertcat(*dynamics(p, xs, u, CA), running_cost(p, xs, u, CA))

    k1 = f(Z, ua)
    k2 = f(Z + 0.5 * h * k1, um)
    k3 = f(Z + 0.5 * h * k2, um)
    k4 = f(Z + h * k3, ub)
    return ca.Function("rk4", [Z, w], [Z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])


_REPLAYS: "OrderedDict[tuple, object]" = OrderedDict()


def _replay_function(p: Problem, steps: int):
    """``mapaccum`` of :func:`_rk4_function` over ``steps`` steps, kept for the last 8
    (problem numbers, steps) seen: a replan of the node with the same obstacles and goal (a
    pose drift) replays without rebuilding it (~14 ms of a ~110 ms replan). The key is every
    number the function reads (:func:`~.model.problem_parameters`), not the start."""
    from .model import problem_parameters

    key = (len(p.obstacles), len(p.borders), steps,
           problem_parameters(p, len(p.obstacles), len(p.borders)).tobytes())
    f = _REPLAYS.get(key)
    if f is None:
        f = _REPLAYS[key] = _rk4_function(p).mapaccum("replay", steps)
        while len(_REPLAYS) > 8:
            _REPLAYS.popitem(last=False)
    else:
        _REPLAYS.move_to_end(key)
    return f


def _fine_steps(t_s: np.ndarray, u: np.ndarray, hold: str, h_max_s: float):
    """Per fine RK4 step: [u_a, u_mid, u_b, h] (4, M), and the index of each sample's last
    step (K - 1,). The same steps as the loop of :func:`evaluate_python`, vectorised."""
    dt = np.diff(t_s)
    n = np.maximum(1, np.ceil(dt / h_max_s - 1e-9).astype(int))
    h = dt / n
    k = np.repeat(np.arange(dt.size), n)
    i = np.arange(k.size) - np.repeat(np.cumsum(n) - n, n)  # step index within its interval
    hk = h[k]
    if hold == "zoh":
        ua = um = ub = u[k]
    else:
        w = i * hk / dt[k]
        du = u[k + 1] - u[k]
        ua = u[k] + du * w
        um = u[k] + du * (w + 0.5 * hk / dt[k])
        ub = u[k] + du * (w + hk / dt[k])
    return np.vstack([ua, um, ub, hk]), np.cumsum(n) - 1


def _check_inputs(t_s, u, hold):
    if hold not in HOLDS:
        raise ValueError(f"hold = {hold!r} must be one of {HOLDS}")
    t_s = np.asarray(t_s, dtype=float)
    u = np.asarray(u, dtype=float)
    if t_s.ndim != 1 or u.shape != t_s.shape or t_s.size < 2:
        raise ValueError(f"t_s and u must be 1-D arrays of the same length >= 2, got "
                         f"{t_s.shape} and {u.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.diff(t_s) > 0)):
        raise ValueError("u must be finite and t_s strictly increasing")
    return t_s, u


def evaluate(p: Problem, t_s: np.ndarray, u: np.ndarray, hold: str, h_max_s: float = 0.01) -> Evaluation:
    """Replay a control history on the full model from ``p.X0`` and integrate the cost.

    Fine-step RK4 (steps of at most ``h_max_s``, an integer number per sample interval),
    compiled by CasADi (:func:`_rk4_function`); :func:`evaluate_python` is the same
    computation in a Python loop (the tests compare them).

    Parameters
    ----------
    t_s : ndarray (K,)
        Sample times, starting at 0 [s].
    u : ndarray (K,)
        Steer rate samples [rad/s] (for "zoh" the last one is unused).
    hold : {"zoh", "linear"}
    h_max_s : float
        Largest RK4 step [s].
    """
    t_s, u = _check_inputs(t_s, u, hold)
    W, ends = _fine_steps(t_s, u, hold, h_max_s)
    Z0 = np.concatenate([p.X0, [0.0]])
    Zs = np.asarray(_replay_function(p, W.shape[1])(Z0, W))
    X = np.hstack([Z0[:6, None], Zs[:6, ends]])
    F = np.hstack([Z0[3:5, None], Zs[3:5]])
    Z = Zs[:, -1]
    dmin = [float(np.min(np.hypot(F[0] - rx, F[1] - ry))) for rx, ry, _s, _c in p.obstacles]
    return Evaluation(J=float(Z[6]), X_end=Z[:6].copy(), final_error=Z[:6] - p.Xf,
                      t_s=t_s.copy(), X=X, min_obstacle_distance_m=dmin)


def evaluate_python(p: Problem, t_s: np.ndarray, u: np.ndarray, hold: str,
                    h_max_s: float = 0.01) -> Evaluation:
    """:func:`evaluate` as a Python loop over the RK4 steps (the reference of the tests).

    Parameters
    ----------
    t_s : ndarray (K,)
        Sample times, starting at 0 [s].
    u : ndarray (K,)
        Steer rate samples [rad/s] (for "zoh" the last one is unused).
    hold : {"zoh", "linear"}
    h_max_s : float
        Largest RK4 step [s].
    """
    t_s, u = _check_inputs(t_s, u, hold)
    Z = np.concatenate([p.X0, [0.0]])
    ts, Xs = [0.0], [Z[:6].copy()]
    fine_xy = [Z[3:5].copy()]
    for k in range(t_s.size - 1):
        t0, t1 = t_s[k], t_s[k + 1]
        n = max(1, int(math.ceil((t1 - t0) / h_max_s - 1e-9)))
        h = (t1 - t0) / n
        for i in range(n):
            ta = t0 + i * h
            if hold == "zoh":
                ua = um = ub = u[k]
            else:
                w = (ta - t0) / (t1 - t0)
                ua = u[k] + (u[k + 1] - u[k]) * w
                um = u[k] + (u[k + 1] - u[k]) * (w + 0.5 * h / (t1 - t0))
                ub = u[k] + (u[k + 1] - u[k]) * (w + h / (t1 - t0))
            k1 = _f_aug(p, Z, ua)
            k2 = _f_aug(p, Z + 0.5 * h * k1, um)
            k3 = _f_aug(p, Z + 0.5 * h * k2, um)
            k4 = _f_aug(p, Z + h * k3, ub)
            Z = Z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            fine_xy.append(Z[3:5].copy())
        ts.append(t1)
        Xs.append(Z[:6].copy())
    # closest approach on the fine RK4 points (<= U h_max_s apart: 2.5 cm at 2.5 m/s)
    X = np.array(Xs).T
    F = np.array(fine_xy).T
    dmin = [float(np.min(np.hypot(F[0] - rx, F[1] - ry))) for rx, ry, _s, _c in p.obstacles]
    return Evaluation(J=float(Z[6]), X_end=Z[:6].copy(), final_error=Z[:6] - p.Xf,
                      t_s=np.array(ts), X=X, min_obstacle_distance_m=dmin)
