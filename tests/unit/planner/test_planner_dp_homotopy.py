"""DP and the route around obstacles (issue 23): the coarse grid's cost estimate can rank the
two sides of an obstacle wrongly, so the DP must not commit to the side its coarse pass
prefers (:func:`mwcv_planner.core.dp.solve_dp`, the obstacle-side classes)."""
import numpy as np
import pytest

from mwcv_planner.core.dp import (DPGrid, _coarse_level, _crosses, _gains, _n_sub, _repulsors,
                                  _stage_cost, _stage_cost_level, solve_dp)
from mwcv_planner.core.planner import plan
from mwcv_planner.core.scenario import load_scenario, problem_from_dict
from mwcv_planner.testing import fixed_tf_scenario


def _side(X, ox, oy):
    """+1 if the obstacle at (ox, oy) is left of the path X (K, 6) where it passes closest."""
    k = int(np.argmin(np.hypot(X[:, 3] - ox, X[:, 4] - oy)))
    c, s = np.cos(X[k, 2]), np.sin(X[k, 2])
    return int(np.sign(c * (oy - X[k, 4]) - s * (ox - X[k, 3])))


def test_dp_does_not_commit_to_the_coarse_grids_side():
    """Generated scenario 4 (7.5 m/s, 96 m in 13.6 s, two obstacles near the straight line):
    the 4 m coarse box ranks the route south of both obstacles first (its J_grid is 5x the
    paths' real cost, too coarse to rank the two routes), the optimum (the direct method's,
    J* = 23.84, the same as its blind multi-start's) goes north of both. The DP must find the
    optimum's route: J_dp <= 1.05 J*, each obstacle on J*'s side, the end pose within 0.2 m.
    Before the obstacle-side classes the DP returned the southern route at J_dp / J* = 1.87
    (this test failed so); with the classes but without the continuation (``nlp_inflate=1``)
    both other-class seeds refined back into that class (44.6, 1.87 J*)."""
    p = problem_from_dict(fixed_tf_scenario(4))
    ref = plan(p, "direct")
    r = plan(p, "dp")
    assert r.position_error_m <= 0.2
    assert r.J <= 1.05 * ref.J, (r.J, ref.J)
    for ox, oy, _s, _c in p.obstacles:
        assert _side(r.X, ox, oy) == _side(ref.X, ox, oy)


def test_ray_crossing_against_a_brute_force_intersection():
    """:func:`_crosses` (the barrier of a class pass) against an independent test: the step
    sampled at 2001 points, a sign change of the side of the ray's line between two
    neighbours at a point ahead of the ray's origin. Random steps and rays, steps that touch
    the line only behind the origin do not cross."""
    rng = np.random.default_rng(7)
    n = 400
    x0, y0, x1, y1 = rng.uniform(-10, 10, (4, n))
    for _ in range(5):
        ox, oy = rng.uniform(-3, 3, 2)
        a = rng.uniform(-np.pi, np.pi)
        dx, dy = np.cos(a), np.sin(a)
        got = _crosses(x0, y0, x1, y1, [(ox, oy, dx, dy)])
        s = np.linspace(0.0, 1.0, 2001)[:, None]
        X, Y = x0 + s * (x1 - x0), y0 + s * (y1 - y0)
        side = dx * (Y - oy) - dy * (X - ox) < 0.0
        ahead = (X - ox) * dx + (Y - oy) * dy
        flip = side[1:] != side[:-1]
        want = np.any(flip & (ahead[1:] >= 0.0), axis=0)
        # the sampled test can miss a crossing within 1/2000 of the step of the origin
        near_origin = np.min(np.hypot(X - ox, Y - oy), axis=0) < 0.02
        assert np.array_equal(got[~near_origin], want[~near_origin])
        assert 0 < want.sum() < n  # both kinds present


def test_a_class_pass_goes_around_the_other_side():
    """One obstacle 2 m left of the straight line (two_obstacles' format, fixed tf):
    the DP's best path passes it on one side; the class pass (the ray from the obstacle
    through that path's side barred) passes it on the other (by the side seen from the
    path, not by the ray), and both refined paths are reported."""
    p = problem_from_dict({
        "name": "one_side", "speed": 4.0, "start": {"x": 0.0, "y": 0.0, "psi_deg": 0.0},
        "goal": {"x": 60.0, "y": 0.0, "psi_deg": 0.0}, "tf": 19.0,
        "weights": {"Q_diag": [1.0, 1.0, 0.0, 0.0, 1.0e-2, 10.0], "R": 10.0},
        "obstacles": [{"x": 30.0, "y": 2.0, "sigma": 2.0, "c": 1.0}],
        "repulsor_weight": 30.0, "attractor": {"weight": 1.0, "sigma": 30.0}})
    g = DPGrid(levels=1, classes=2)
    seen = {}
    import mwcv_planner.core.dp as dp
    orig = dp._refine_nlp

    def spy(p_, g_, t, X, u, *args, **kw):
        seen[len(seen)] = X
        return orig(p_, g_, t, X, u, *args, **kw)

    dp._refine_nlp = spy
    try:
        s = solve_dp(p, g)
    finally:
        dp._refine_nlp = orig
    cl = s.grid["classes"]
    assert [c["result"] for c in cl["passes"]] == ["new class"]
    seeds = s.grid["refine"]["seeds"]
    assert [r["seed_class"] for r in seeds] == [
        "the DP's best path", "best path with obstacles[0] on the other side"]
    ox, oy = p.obstacles[0, :2]
    assert _side(seen[0].T, ox, oy) == -_side(seen[1].T, ox, oy) != 0
    # the winner is the cheaper of the two refined paths (then solved once more on 0.15 s
    # intervals: 19 s > 120 x 0.15 s, so no dearer)
    J = [r["J_nlp"] for r in seeds if r["accepted"]]
    assert len(J) == 2
    rf = s.grid["refine"]
    assert rf["seed_class"] == seeds[int(np.argmin(J))]["seed_class"]
    assert rf["final"]["intervals"] == 240 and rf["J_nlp"] <= min(J) * (1 + 1e-9)


def test_stage_cost_of_a_level_equals_the_per_cell_sums():
    """The level's stage costs (displacements per heading node, gathered) against
    :func:`_stage_cost` evaluated cell by cell from each cell's own state, on a scenario with
    obstacles and borders (shipped two_obstacles_9kmh) and steers/rates off the grid's."""
    p = load_scenario("two_obstacles_9kmh")
    g = DPGrid()
    lev = _coarse_level(p, g, g.margin_m, np.radians(g.psi_margin_deg), g.delta_max_rad)
    dt = g.step_cells * g.dxy_m / p.U
    gains, reps, nsub = _gains(p), _repulsors(p), _n_sub(p, dt)
    rng = np.random.default_rng(3)
    cells = rng.choice(lev.n, 80, replace=False)
    for dm, u in ((0.0, 0.0), (0.11, 0.05), (-0.23, -0.09)):
        fast = _stage_cost_level(p, lev, dm, dt, u, nsub, gains, reps)[cells]
        slow = np.array([_stage_cost(p, lev.X[c], lev.Y[c], lev.P[c], dm, dt, u, nsub,
                                     gains, None, reps) for c in cells]).ravel()
        np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-10)
