"""Dynamic programming (thesis ch.5): grid interpolation, grid sizing from the scenario, grid
growth, the reduced model against the full model, and the final-pose polish (issue 23)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from mwcv_planner.core.dp import (DPGrid, _coarse_level, _lag_gains, _Level, _reduced_step,
                                  solve_dp)
from mwcv_planner.core.model import rk4_step
from mwcv_planner.core.planner import plan
from mwcv_planner.core.scenario import load_scenario

@pytest.fixture(scope="module")
def problem():
    return load_scenario("two_points_28kmh")


def _level(p, g):
    return _coarse_level(p, g, g.margin_m, math.radians(g.psi_margin_deg), g.delta_max_rad)


def test_trilinear_interpolation_exact_for_affine_values(problem):
    lev = _level(problem, DPGrid.coarse())
    V = np.append(3.0 * lev.X - 2.0 * lev.Y + 7.0 * lev.P + 1.0, 1e12)
    rng = np.random.default_rng(0)
    xq = rng.uniform(lev.x[0], lev.x[-1], 200)
    yq = rng.uniform(lev.y[0], lev.y[-1], 200)
    pq = rng.uniform(lev.psi[0], lev.psi[-1], 200)
    np.testing.assert_allclose(_Level.lerp(V, lev.corners(xq, yq, pq)),
                               3 * xq - 2 * yq + 7 * pq + 1, rtol=1e-6, atol=1e-5)
    out = _Level.lerp(V, lev.corners(np.array([lev.x[-1] + 1.0]), np.array([lev.y[0]]),
                                     np.array([lev.psi[0]])))
    assert out[0] >= 1e11  # off the grid = forbidden (eq. 5-14 state constraints)


def test_inactive_cells_are_forbidden(problem):
    """Cells outside a level's active set (tube, ellipse) interpolate to the forbidden value."""
    lev = _level(problem, DPGrid.coarse())
    active = np.zeros((lev.x.size, lev.y.size, lev.psi.size), bool)
    active[: lev.x.size // 2] = True
    half = _Level(lev.x, lev.y, lev.psi, lev.delta, active)
    V = np.append(np.zeros(half.n), 1e12)
    inside = _Level.lerp(V, half.corners(np.array([lev.x[1]]), np.array([lev.y[1]]),
                                         np.array([lev.psi[1]])))
    outside = _Level.lerp(V, half.corners(np.array([lev.x[-2]]), np.array([lev.y[1]]),
                                          np.array([lev.psi[1]])))
    assert inside[0] == 0.0 and outside[0] >= 1e11


def test_dp_goal_node_on_grid(problem):
    lev = _level(problem, DPGrid())
    assert np.min(np.abs(lev.x - 50.0)) < 1e-12 and np.min(np.abs(lev.y - 50.0)) < 1e-12
    assert np.min(np.abs(lev.psi - np.pi / 2)) < 1e-12 and np.min(np.abs(lev.delta)) < 1e-12


def test_grid_is_sized_from_the_horizon(problem):
    """A fixed tf longer than the straight line widens the box and the heading range (the
    path must be able to use its length up); the box never leaves the reachable ellipse."""
    g = DPGrid()
    short, long_ = _level(replace(problem, tf=11.5), g), _level(replace(problem, tf=20.0), g)
    assert long_.psi[-1] - long_.psi[0] > short.psi[-1] - short.psi[0] + math.radians(20)
    assert long_.x.size * long_.y.size > short.x.size * short.y.size
    L = problem.U * 20.0
    S, G = problem.X0[3:5], problem.Xf[3:5]
    reach = np.hypot(long_.X - S[0], long_.Y - S[1]) + np.hypot(long_.X - G[0], long_.Y - G[1])
    assert reach.max() <= L + 2 * g.dxy_m + 1e-9


def test_reduced_model_with_lag_follows_the_full_model(problem):
    """The grid's step (quasi-steady V, r plus the first-order lag in u) against RK4 of the
    full model over a steer ramp from a settled state: the lag term must shrink the error."""
    p = problem
    gV, gr = p.coef.steady_state_gains()
    d0, u, dt = 0.05, 0.3, 0.5
    cV, cr = _lag_gains(p)
    # settled on the ramp: V, r on the slow manifold at delta = d0 with steer rate u
    X = np.array([gV * d0 + cV * u, gr * d0 + cr * u, 0.0, 0.0, 0.0, d0])
    ref = rk4_step(p, X, u, dt, substeps=50)
    dm = d0 + 0.5 * u * dt
    with_lag = _reduced_step(p, 0.0, 0.0, 0.0, dm, dt, u)
    no_lag = _reduced_step(p, 0.0, 0.0, 0.0, dm, dt, 0.0)
    err = lambda s: math.hypot(s[0] - ref[3], s[1] - ref[4]) + 10 * abs(s[2] - ref[2])  # noqa
    assert err(with_lag) < 0.2 * err(no_lag)


def test_dp_fixed_final_time_beyond_the_old_grid(problem):
    """13 s at 7.8 m/s is 15 m more path than needed: the old fixed 45-deg heading margin
    had no room to use it up ('infeasible'); the sized grid does."""
    q = replace(problem, tf=13.0, name="long")
    r = plan(q, "dp", dp_grid=DPGrid.coarse())
    assert r.tf_s == pytest.approx(13.0, abs=1e-9)
    assert r.position_error_m < 0.2 and abs(r.heading_error_deg) < 2.0
    assert r.J > 0.99 * plan(q, "direct", nodes=60).J


def test_dp_grows_a_grid_that_is_too_small(problem):
    """A steer range too small for the turn is grown, and the growth is reported."""
    q = replace(problem, tf=11.5, name="fixed")  # fixed tf: no value iteration
    r = plan(q, "dp", dp_grid=replace(DPGrid.coarse(), delta_max_rad=0.07))
    grows = r.diagnostics["grid"]["grows"]
    assert grows and any("delta" in gr["edges"] or "start" in gr["edges"] for gr in grows)
    assert r.diagnostics["grid"]["delta_range_rad"][1] > 0.07


def test_polish_off_keeps_grid_controls(problem):
    """Without the NLP refinement and the polish the controls are whole steer-grid steps per stage and the DP's own
    end error is reported; with it the end pose is met and the correction is small."""
    g = DPGrid.coarse()
    problem = replace(problem, tf=11.5, name="fixed")  # fixed tf: no value iteration
    g = replace(g, refine_nlp=False)  # the polish is the fallback of the NLP refinement
    raw = solve_dp(problem, replace(g, polish=False))
    du = (raw.grid["delta_range_rad"][1] - raw.grid["delta_range_rad"][0]) / (
        raw.grid["shape_delta_x_y_psi"][0] - 1) / raw.grid["dt_s"]
    steps = raw.u[:-2] / du
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    pol = solve_dp(problem, g)
    rep = pol.grid["polish"]
    assert rep["end_error_before_m"] == pytest.approx(
        math.hypot(raw.X[3, -1] - 50.0, raw.X[4, -1] - 50.0), rel=0.2)
    assert rep["max_correction_radps"] < 0.5 * rep["max_control_radps"]


def test_dp_grid_validation():
    with pytest.raises(ValueError, match="dxy_m"):
        DPGrid(dxy_m=-1.0)
    with pytest.raises(ValueError, match="n_u"):
        DPGrid(n_u=0)
    with pytest.raises(ValueError, match="levels"):
        DPGrid(levels=0)
