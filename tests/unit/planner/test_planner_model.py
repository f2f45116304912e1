"""Model, potential fields and cost of the planner against independent computations
(thesis eq. 3-1..3-15, 3-17..3-19)."""
import math

import casadi as ca
import numpy as np
import pytest

from mwcv_planner.core.model import (CA, dynamics, dynamics_jacobian, potential,
                                     potential_gradient, running_cost, running_cost_gradient)
from mwcv_planner.core.scenario import load_scenario, problem_from_dict
from mwcv_planner.core.vehicle import coefficients, default_vehicle_dict, vehicle_from_dict


def _problem(**over):
    d = dict(speed=2.5, start=dict(x=0, y=0, psi_deg=0), goal=dict(x=50, y=50, psi_deg=90),
             tf="free", weights=dict(Q_diag=[1, 2, 0.5, 1e-3, 1e-2, 10], R=10),
             obstacles=[dict(x=20, y=1.6, sigma=2.0, c=1), dict(x=35, y=20, sigma=3.0, c=2.5)],
             repulsor_weight=30, attractor=dict(weight=1.5, sigma=25),
             borders=[dict(x0=44, y0=35, x1=44, y1=56, sigma=1.0, c=1),
                      dict(x0=10, y0=30, x1=30, y1=45, sigma=2.0, c=2)])
    d.update(over)
    return problem_from_dict(d)


def test_lateral_yaw_rows_match_axle_forces():
    """Rows 1-2 of eq. 3-13 against eq. 3-1..3-5 written out per axle (independent of a11..b21;
    catches the printed a22 sign mix and the "a12 V" misprint)."""
    p = _problem()
    veh = p.vehicle
    rng = np.random.default_rng(0)
    for _ in range(20):
        V, r, d1 = rng.normal(0, [0.3, 0.2, 0.1])
        U = p.U
        a1, a2, a3, a4 = veh.a
        alpha = [d1 - (V + a1 * r) / U, veh.Ks * d1 - (V + a2 * r) / U,
                 -(V - a3 * r) / U, -(V - a4 * r) / U]                # eq. 3-3, 3-4
        F = [C * al for C, al in zip(veh.C, alpha)]                   # eq. 3-5
        Vdot = sum(F) / veh.m - r * U                                 # eq. 3-1
        rdot = (a1 * F[0] + a2 * F[1] - a3 * F[2] - a4 * F[3]) / veh.Izz  # eq. 3-2
        f = dynamics(p, [V, r, 0.3, 1.0, 2.0, d1], 0.0)
        assert f[0] == pytest.approx(Vdot, rel=1e-12, abs=1e-12)
        assert f[1] == pytest.approx(rdot, rel=1e-12, abs=1e-12)


def test_yaw_damping_all_negative():
    k = coefficients(vehicle_from_dict({}), 2.5)
    v = vehicle_from_dict({})
    expected = -sum(a * a * C for a, C in zip(v.a, v.C)) / (v.Izz * 2.5)
    assert k.a22 == pytest.approx(expected) and k.a22 < 0
    assert np.all(np.linalg.eigvals(k.A2).real < 0)  # stable lateral/yaw modes


def test_position_rows_are_velocity_of_first_axle():
    """Eq. 3-12: (x, y) moves like the point a1 ahead of the CG: d/dt (p_cg + a1 e_psi)."""
    p = _problem()
    a1 = p.vehicle.a[0]
    V, r, psi = 0.2, 0.15, 0.7
    e = np.array([math.cos(psi), math.sin(psi)])
    n = np.array([-math.sin(psi), math.cos(psi)])
    v_point = p.U * e + V * n + a1 * r * n
    f = dynamics(p, [V, r, psi, 0.0, 0.0, 0.05], 0.0)
    assert f[3:5] == pytest.approx(v_point.tolist(), abs=1e-12)
    assert f[2] == r


def _ad_functions(p):
    X = ca.SX.sym("X", 6)
    u = ca.SX.sym("u")
    xs = [X[i] for i in range(6)]
    f = ca.vertcat(*dynamics(p, xs, u, CA))
    L = running_cost(p, xs, u, CA)
    P = potential(p, X[3], X[4], CA)
    return (ca.Function("J", [X, u], [ca.jacobian(f, X)]),
            ca.Function("gL", [X, u], [ca.gradient(L, X)]),
            ca.Function("gP", [X], [ca.gradient(P, X)]))


def test_jacobians_and_gradients_against_casadi_ad():
    p = _problem()
    Jf, gL, gP = _ad_functions(p)
    rng = np.random.default_rng(0)
    Xs = np.column_stack([rng.normal(0, [0.3, 0.2, 1.0, 15, 15, 0.2]) + [0, 0, 0, 25, 20, 0]
                          for _ in range(30)])
    Xs[3, :3], Xs[4, :3] = [20.5, 36, 44.3], [1.0, 21, 40]  # near obstacles and a border
    J = dynamics_jacobian(p, Xs)
    G = running_cost_gradient(p, Xs)
    gx, gy = potential_gradient(p, Xs[3], Xs[4])
    for k in range(Xs.shape[1]):
        np.testing.assert_allclose(J[:, :, k], np.array(Jf(Xs[:, k], 0.01)), atol=1e-12)
        np.testing.assert_allclose(G[:, k], np.array(gL(Xs[:, k], 0.01)).ravel(), rtol=1e-9,
                                   atol=1e-12)
        gp = np.array(gP(Xs[:, k])).ravel()
        np.testing.assert_allclose([gx[k], gy[k]], gp[3:5], rtol=1e-9, atol=1e-12)


def test_repulsor_attractor_values():
    """Eq. 3-14/3-15 at distances where the values are known in closed form."""
    base = dict(obstacles=[], borders=[], repulsor_weight=1.0, attractor=dict(weight=0.0, sigma=1))
    for c, d, expected in ((1.0, 2.0, math.exp(-0.5)), (2.0, 2.0, math.exp(-0.5)),
                           (2.0, 2.0 * math.sqrt(2), math.exp(-2.0)), (1.0, 0.0, 1.0)):
        p = _problem(**{**base, "obstacles": [dict(x=10, y=5, sigma=2.0, c=c)]})
        assert potential(p, 10.0 + d, 5.0) == pytest.approx(expected, rel=1e-12)
    p = _problem(**{**base, "repulsor_weight": 0.0, "attractor": dict(weight=2.0, sigma=4.0)})
    assert potential(p, 50.0, 50.0) == pytest.approx(0.0, abs=1e-15)
    assert potential(p, 54.0, 50.0) == pytest.approx(2.0 * (1 - math.exp(-0.5)))
    # border: the distance is to the segment, also beyond its end points
    p = _problem(**{**base, "borders": [dict(x0=0, y0=0, x1=10, y1=0, sigma=1.0, c=1)]})
    assert potential(p, 5.0, 1.0) == pytest.approx(math.exp(-0.5))
    assert potential(p, 13.0, 4.0) == pytest.approx(math.exp(-0.5 * 25.0))


def test_running_cost_is_thesis_lagrangian():
    p = _problem()
    X = np.array([0.1, -0.05, 0.4, 12.0, 3.0, 0.02])
    u = 0.03
    expected = float(X @ np.diag(p.Q) @ X) + p.R * u * u + potential(p, X[3], X[4])
    assert running_cost(p, list(X), u) == pytest.approx(expected, rel=1e-14)


def test_default_vehicle_documented_numbers():
    d = default_vehicle_dict()
    assert d["m"] == 16950.0 and d["Izz"] == 8.0e4
    assert d["a"] == [2.07, 0.87, 1.13, 2.33] and d["C"] == [2e5] * 4
    # Ks = Ackermann ratio about the middle of axles 3-4
    rear = (d["a"][2] + d["a"][3]) / 2
    assert d["Ks"] == pytest.approx((d["a"][1] + rear) / (d["a"][0] + rear), abs=5e-4)


def test_shipped_scenarios_are_the_thesis_ones():
    for name, kmh, n_obs in (("two_points_9kmh", 9, 0), ("one_obstacle_28kmh", 28, 1),
                             ("two_obstacles_9kmh", 9, 2), ("two_obstacles_28kmh", 28, 2)):
        p = load_scenario(name)
        assert p.U * 3.6 == pytest.approx(kmh, rel=1e-4)
        assert p.X0.tolist() == [0, 0, 0, 0, 0, 0]
        assert p.Xf.tolist() == pytest.approx([0, 0, math.pi / 2, 50, 50, 0])
        assert p.obstacles[:, :2].tolist() == [[20, 1.6], [50, 20]][:n_obs]
