"""PMP and direct methods: costates against automatic differentiation, agreement of the two
methods, boundary conditions, obstacle clearance (thesis sec. 3.4, eq. 3-20..3-24)."""
import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from mwcv_planner.core.errors import PlanningError
from mwcv_planner.core.evaluate import evaluate
from mwcv_planner.core.model import CA, dynamics, running_cost
from mwcv_planner.core.planner import plan
from mwcv_planner.core.pmp import costate_rhs, hamiltonian, optimal_control
from mwcv_planner.core.scenario import load_scenario, problem_from_dict
from mwcv_planner.testing import shipped_multistart, shipped_plan


@pytest.fixture(scope="module")
def obstacle_problem():
    return load_scenario("one_obstacle_28kmh")


@pytest.fixture(scope="module")
def pmp_and_direct(obstacle_problem):
    # the direct plan is shared with test_planner_speed's global-stage case (the same call)
    return plan(obstacle_problem, "pmp"), shipped_plan("one_obstacle_28kmh", "direct")


def test_costate_equation_against_ad_of_hamiltonian():
    """eq. 3-21: d lambda/dt = -dH/dX, H = L + lambda' f (eq. 3-20), by CasADi AD; and
    eq. 3-22: dH/du = 0 at u* = -lambda_6 / 2R."""
    p = problem_from_dict(dict(
        speed=7.7778, start=dict(x=0, y=0, psi_deg=0), goal=dict(x=50, y=50, psi_deg=90),
        tf="free", weights=dict(Q_diag=[1, 2, 0.3, 1e-3, 1e-2, 10], R=7),
        obstacles=[dict(x=20, y=1.6, sigma=2, c=1), dict(x=40, y=25, sigma=3, c=2)],
        repulsor_weight=30, attractor=dict(weight=1, sigma=30),
        borders=[dict(x0=44, y0=35, x1=44, y1=56, sigma=1, c=1.5)]))
    X = ca.SX.sym("X", 6)
    lam = ca.SX.sym("lam", 6)
    u = ca.SX.sym("u")
    xs = [X[i] for i in range(6)]
    H = running_cost(p, xs, u, CA) + ca.dot(lam, ca.vertcat(*dynamics(p, xs, u, CA)))
    dHdX = ca.Function("dHdX", [X, lam, u], [ca.gradient(H, X)])
    dHdu = ca.Function("dHdu", [X, lam, u], [ca.gradient(H, u)])
    rng = np.random.default_rng(0)
    Xs = rng.normal(0, [0.3, 0.2, 1.0, 15, 15, 0.2], (25, 6)) + [0, 0, 0, 25, 20, 0]
    Xs[:3, 3:5] = [[21, 2], [41, 23], [44.5, 40]]
    L = rng.normal(0, 5, (25, 6))
    rhs = costate_rhs(p, Xs.T, L.T)
    ustar = optimal_control(p, L.T)
    for k in range(25):
        ref = -np.array(dHdX(Xs[k], L[k], 0.37)).ravel()  # u-independent: any u
        np.testing.assert_allclose(rhs[:, k], ref, rtol=1e-9, atol=1e-9)
        assert float(dHdu(Xs[k], L[k], ustar[k])) == pytest.approx(0.0, abs=1e-12)
    Hn = hamiltonian(p, Xs.T[:, :1], L.T[:, :1])
    Hc = ca.Function("H", [X, lam, u], [H])(Xs[0], L[0], ustar[0])
    assert float(Hn[0]) == pytest.approx(float(Hc), rel=1e-12)


def test_pmp_and_direct_agree_and_meet_boundary_conditions(obstacle_problem, pmp_and_direct):
    p = obstacle_problem
    rp, rd = pmp_and_direct
    assert abs(rp.J - rd.J) / rp.J < 2e-3        # a fraction of a percent
    assert rp.J <= rd.J * (1 + 1e-6)              # PMP is the continuous optimum
    assert rp.tf_s == pytest.approx(rd.tf_s, rel=2e-3)
    for r in (rp, rd):
        np.testing.assert_allclose(r.X[0], p.X0, atol=1e-9)      # start exactly
        np.testing.assert_allclose(r.X[-1], p.Xf, atol=1e-6)     # goal in the solver
        assert r.position_error_m < 0.02 and abs(r.heading_error_deg) < 0.05  # replayed
        assert r.diagnostics["replay_drift_m"] < 0.02


def test_pmp_hamiltonian_constant_and_zero_for_free_tf(pmp_and_direct):
    rp, _ = pmp_and_direct
    d = rp.diagnostics
    assert d["hamiltonian_drift_rel"] < 1e-6
    assert abs(d["hamiltonian_mean"]) < 1e-6   # transversality H(tf) = 0, H constant
    assert d["J_bvp"] == pytest.approx(rp.J, rel=1e-3)   # own quadrature vs replay


def test_obstacle_is_cleared_where_the_free_path_would_hit_it(obstacle_problem, pmp_and_direct):
    p = obstacle_problem
    free = plan(replace(p, obstacles=np.zeros((0, 4)), name="free"), "pmp")
    rx, ry, sigma, _ = p.obstacles[0]
    d_free = np.min(np.hypot(free.X[:, 3] - rx, free.X[:, 4] - ry))
    assert d_free < sigma            # without the repulsor the path runs through it
    for r in pmp_and_direct:
        assert r.min_obstacle_distance_m[0] > 2 * sigma
        dist = np.min(np.hypot(r.X[:, 3] - rx, r.X[:, 4] - ry))
        assert dist == pytest.approx(r.min_obstacle_distance_m[0], abs=0.05)


def test_dual_costates_close_to_pmp_costates(obstacle_problem):
    """The direct method's multipliers estimate the costates (the warm start of pmp)."""
    from mwcv_planner.core.pmp import solve_pmp, warm_costates

    p = obstacle_problem
    # shared with test_planner_speed (max_obstacles=4 there: with one obstacle the same
    # guesses as the default 3, so the same solve)
    best, _ = shipped_multistart("one_obstacle_28kmh", N=120, max_obstacles=4)
    uk = np.concatenate([[best.u[0]], 0.5 * (best.u[1:] + best.u[:-1]), [best.u[-1]]])
    lam0 = warm_costates(p, best.t_s, best.X, uk, best.lam)
    s = solve_pmp(p, best.t_s, best.X, lam0)
    lam_true = s.sol.sol(best.t_s / best.T_s)[6:]
    mid = slice(20, 100)
    for i in (2, 3, 4):  # psi, x, y costates on the middle of the path
        scale = np.max(np.abs(lam_true[i]))
        assert np.max(np.abs(best.lam[i, mid] - lam_true[i, mid])) < 0.05 * scale
        assert np.max(np.abs(lam0[i, mid] - lam_true[i, mid])) < 0.05 * scale


def test_fixed_final_time(obstacle_problem, pmp_and_direct):
    q = replace(obstacle_problem, tf=14.0, name="fixed")
    rp, rd = plan(q, "pmp"), plan(q, "direct")
    assert rp.tf_s == pytest.approx(14.0) and rd.tf_s == pytest.approx(14.0)
    assert abs(rp.J - rd.J) / rp.J < 2e-3
    assert rp.position_error_m < 0.02
    # the free-tf optimum (about 11.7 s) is cheaper than a fixed tf = 14 s
    assert pmp_and_direct[0].J < rp.J


def test_evaluator_matches_analytic_straight_run():
    """Straight path, no steering: x = U t exactly and J = integral of W_A f_A in closed form."""
    p = problem_from_dict(dict(speed=2.0, start=dict(x=0, y=0, psi_deg=0),
                               goal=dict(x=20, y=0, psi_deg=0), tf=10.0,
                               weights=dict(Q_diag=[0, 0, 0, 0, 0, 0], R=1),
                               attractor=dict(weight=1.0, sigma=5.0)))
    t = np.linspace(0, 10, 11)
    ev = evaluate(p, t, np.zeros(11), "zoh")
    assert ev.X_end[3] == pytest.approx(20.0, abs=1e-9)
    # integral_0^10 1 - exp(-(2t - 20)^2 / (2 s^2)) dt = 10 - (s sqrt(2 pi) / 4) erf(20 / (s sqrt 2))
    s = 5.0
    exact = 10.0 - 0.5 * s * math.sqrt(2 * math.pi) * 0.5 * math.erf(20 / (s * math.sqrt(2)))
    assert ev.J == pytest.approx(exact, rel=1e-7)


def test_goal_tolerance_violation_raises():
    with pytest.raises(PlanningError) as exc:
        plan("two_points_28kmh", "direct", nodes=30, tolerance=(1e-9, 1e-9))
    assert exc.value.reason == "goal_not_reached"
