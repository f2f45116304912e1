"""The physical limit of a step: the least 2 % settling time any controller can reach (issue 21).

An optimal-control problem on the identified ch.7 model (the four G_i as one 8-state model),
solved with CasADi + IPOPT (the project's optimisation tools, like the planner's direct method):

* **settling bound** (:func:`min_settling_time`): free final time T, commands piecewise constant
  on ``n_move`` equal intervals of [0, T] with ``|u_i| <= limit``; from T on the heading must stay
  inside the band ``|psi - step| <= band * |step|`` for ``hold_s`` (30 s, on ``n_hold`` intervals,
  checked at their ends) and the trajectory must end at an equilibrium (``A x + B u = 0`` with
  the last command, so it stays in the band for ever). Minimise T.
* **equilibrium bound** (``exact=True``): the least time to reach ``psi = step`` exactly *at* an
  equilibrium (the same without the hold phase).

Transcription: RK4 multiple shooting (``substeps`` RK4 steps per interval), decision variables
the states at the interval ends, the commands and T. The result is then checked by the exact
zero-order-hold solution of the model at ``check_dt_s`` through the hold phase
(``band_violation_deg``: how far the exact heading leaves the band between the shooting nodes).
Piecewise-constant commands on a finite grid make T an upper bound of the continuous-time
optimum (a finer ``n_move`` can only lower it); the node checks in the hold phase make it a
slight relaxation there, which ``band_violation_deg`` quantifies.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import signal

from mwcv_msgs_py.plant_model import PlantModel


@dataclass
class MinTimeResult:
    T_s: float  # the bound: least settling (or equilibrium) time [s]
    t_s: np.ndarray  # interval boundaries of the whole trajectory [s]
    u: np.ndarray  # (n_intervals, 4) piecewise-constant commands
    heading_deg: np.ndarray  # at t_s (RK4 shooting nodes)
    band_violation_deg: float  # exact ZOH heading outside the band in the hold phase [deg] (0: none)
    solve_time_s: float
    status: str
    options: dict


def min_settling_time(step_deg: float = 25.0, limit: float = 3.0, band: float = 0.02, hold_s: float = 30.0,
                      n_move: int = 40, n_hold: int = 150, substeps: int = 4, exact: bool = False,
                      model: PlantModel | None = None, T_guess: float = 0.5, check_dt_s: float = 0.001
                      ) -> MinTimeResult:
    """The least time to bring the heading from rest into the band (see the module docstring)."""
    import casadi as ca

    if not (np.isfinite(step_deg) and step_deg != 0.0):
        raise ValueError(f"step_deg must be finite and non-zero, got {step_deg}")
    if not (np.isfinite(limit) and limit > 0.0):
        raise ValueError(f"limit must be finite and > 0, got {limit}")
    model = model or PlantModel()
    reach = model.max_holdable_heading_deg(limit)
    if abs(step_deg) * (1.0 - (0.0 if exact else band)) > reach:
        raise ValueError(f"a {step_deg:g} deg step is outside the reach of limit {limit:g} ({reach:.2f} deg)")
    A, B, C = model.state_space()
    n = A.shape[0]
    Ac, Bc, Cc = ca.DM(A), ca.DM(B), ca.DM(C)
    xs, us = ca.MX.sym("x", n), ca.MX.sym("u", 4)
    f = ca.Function("f", [xs, us], [Ac @ xs + Bc @ us])
    h = ca.MX.sym("h")
    xk = xs
    for _ in range(substeps):
        hh = h / substeps
        k1 = f(xk, us)
        k2 = f(xk + hh / 2 * k1, us)
        k3 = f(xk + hh / 2 * k2, us)
        k4 = f(xk + hh * k3, us)
        xk = xk + hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function("F", [xs, us, h], [xk])

    n_h = 0 if exact else int(n_hold)
    opti = ca.Opti()
    T = opti.variable()
    X = opti.variable(n, n_move + n_h + 1)
    U = opti.variable(4, n_move + n_h)
    opti.minimize(T)
    opti.subject_to(X[:, 0] == 0)
    for k in range(n_move):
        opti.subject_to(X[:, k + 1] == F(X[:, k], U[:, k], T / n_move))
    hb = hold_s / n_h if n_h else 0.0
    tol = band * abs(step_deg)
    for k in range(n_move, n_move + n_h):
        opti.subject_to(X[:, k + 1] == F(X[:, k], U[:, k], hb))
    for k in range(n_move, n_move + n_h + 1):
        opti.subject_to(opti.bounded(step_deg - tol, Cc @ X[:, k], step_deg + tol))
    last = n_move + n_h
    opti.subject_to(Ac @ X[:, last] + Bc @ U[:, last - 1] == 0)  # an equilibrium with the last command
    if exact:
        opti.subject_to(Cc @ X[:, last] == step_deg)
    opti.subject_to(opti.bounded(-limit, ca.vec(U), limit))
    opti.subject_to(opti.bounded(1e-3, T, 60.0))
    # initial guess: every wheel at the limit with the sign of its DC gain, then the held command
    g = model.dc_gains()
    u_hold = np.sign(g) * step_deg / np.sum(np.abs(g))
    opti.set_initial(T, T_guess)
    opti.set_initial(U[:, :n_move], np.tile((np.sign(g) * np.sign(step_deg) * limit).reshape(4, 1), (1, n_move)))
    if n_h:
        opti.set_initial(U[:, n_move:], np.tile(u_hold.reshape(4, 1), (1, n_h)))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 3000, "tol": 1e-9,
                                                   "sb": "yes"})
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        status = "solved"
    except RuntimeError as exc:  # infeasible / not converged: report, do not invent a bound
        raise RuntimeError(f"minimum-time OCP not solved ({opti.stats().get('return_status', exc)})") from exc
    dt_solve = time.perf_counter() - t0
    Ts = float(sol.value(T))
    Xv = np.asarray(sol.value(X)).reshape(n, -1)
    Uv = np.asarray(sol.value(U)).reshape(4, -1).T
    durations = np.r_[np.full(n_move, Ts / n_move), np.full(n_h, hb)]
    t = np.r_[0.0, np.cumsum(durations)]
    viol = _band_violation(model, Uv, durations, n_move, step_deg, tol, check_dt_s) if n_h else 0.0
    opts = dict(step_deg=step_deg, limit=limit, band=band, hold_s=hold_s, n_move=n_move, n_hold=n_h,
                substeps=substeps, exact=exact)
    return MinTimeResult(Ts, t, Uv, (C @ Xv)[0], viol, dt_solve, status, opts)


def _band_violation(model: PlantModel, U: np.ndarray, durations: np.ndarray, n_move: int, step: float,
                    tol: float, dt: float) -> float:
    """Exact ZOH solution of the commands, sampled every ``dt`` inside each hold interval: the
    largest distance outside the band [deg]."""
    A, B, C = model.state_space()
    x = np.zeros(A.shape[0])
    worst = 0.0
    for k, (u, d) in enumerate(zip(U, durations)):
        m = max(1, int(np.ceil(d / dt)))
        Ad, Bd, _, _, _ = signal.cont2discrete((A, B, C, np.zeros((1, 4))), d / m, method="zoh")
        for _ in range(m):
            x = Ad @ x + Bd @ u
            if k >= n_move:
                worst = max(worst, abs(float(C[0] @ x) - step) - tol)
    return max(0.0, worst)
